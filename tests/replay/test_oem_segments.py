"""An OEM pair's segments and time order: each epoch's state comes from the segment holding it
(a chief split at a manoeuvre is never interpolated across the burn), USEABLE times decide
which segment holds, and states or covariances that go back in time, repeat with other
values or overlap between segments are refused in one line."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from rvops.bodies import EARTH, ChiefOrbit
from rvops.dynamics.kepler import kepler_propagate
from rvops.dynamics.orbit import chief_state_at
from rvops.errors import InputError, TimeOrderError
from rvops.frames import inertial_delta_to_ric
from rvops.replay.oem_pair import read_ephemeris, read_oem_pair
from rvops.telemetry.ccsds import Ephemeris, read_oem, write_oem
from tests._support.cli import assert_one_line_error, run_cli_clean
from tests.replay.test_oem_pair import CONFIG, EPOCH_NS, POSITION_ATOL_M, options, pair

ORBIT = ChiefOrbit.circular(EARTH, 500e3, 0.9)
BURN_S = 600.0
BURN_DV_M_S = 0.05  # along the velocity: the chief's position departs ~0.05 m/s x dt after it


def ns(t_s):
    return EPOCH_NS + np.round(np.asarray(t_s) * 1e9).astype(np.int64)


def segment(t_s, states, **useable) -> Ephemeris:
    n = len(t_s)
    cov = np.tile(np.diag([0.04, 0.09, 0.01, 1e-8, 1e-8, 1e-8]), (n, 1, 1))
    return Ephemeris(
        "CHIEF", "C", "EARTH", "EME2000", ns(t_s), states, ns(t_s), cov, ("EME2000",) * n,
        **{k: int(ns(v)) for k, v in useable.items()},
    )  # fmt: skip


def write_segments(path, *segments: Ephemeris):
    """One KVN OEM of several segments: the first file whole, the others from META_START."""
    texts = []
    for k, seg in enumerate(segments):
        part = path.with_name(f".{path.name}.{k}")
        write_oem(part, seg, "FD", EPOCH_NS)
        text = part.read_text()
        texts.append(text if k == 0 else text[text.index("META_START") :])
        part.unlink()
    path.write_text("".join(texts))
    return path


def post_burn(t_s):
    """The chief's two-body states on its orbit after a BURN_S burn of BURN_DV_M_S along its
    velocity (before BURN_S too: that orbit propagated back)."""
    x_b = chief_state_at(ORBIT, np.array([BURN_S]), j2=False)[0]
    x_b[3:] += BURN_DV_M_S * x_b[3:] / np.linalg.norm(x_b[3:])
    return kepler_propagate(EARTH.mu_m3_s2, x_b, np.asarray(t_s) - BURN_S)


def burn_truth(t_s):
    """The chief's exact states: ORBIT until BURN_S, ``post_burn`` after."""
    return np.where((t_s <= BURN_S)[:, None], chief_state_at(ORBIT, t_s, j2=False), post_burn(t_s))


def chief_split_at_the_burn(path, step_s=7.0):
    """Two segments meeting at the burn: both state BURN_S, before and after the burn."""
    t1 = np.append(np.arange(0.0, BURN_S, step_s), BURN_S)
    t2 = np.arange(BURN_S, 1300.0, step_s)
    return write_segments(path, segment(t1, burn_truth(t1)), segment(t2, post_burn(t2)))


def test_a_chief_split_at_a_burn_is_interpolated_within_each_segment(tmp_path):
    # The chief's OEM on a 7 s grid, the deputy every 10 s. Joined into one list, the burn
    # epoch was a repeated Lagrange node: a division by zero and "differ by nan m" refused the
    # pair. Each epoch now takes its own segment's states: the exact two-body states to 1e-5 m
    # (at and just after the burn, the post-burn segment's).
    c = chief_split_at_the_burn(tmp_path / "chief.oem")
    chief = read_ephemeris(c)
    assert len(chief.segments) == 2
    t = np.arange(0.0, 1200.0, 10.0)
    got = chief.state_at(ns(t))
    truth = np.where((t < BURN_S)[:, None], burn_truth(t), post_burn(t))
    np.testing.assert_allclose(got[:, :3], truth[:, :3], rtol=0, atol=1e-5)
    # the tolerance tells the segments apart: 10 s after the burn they are ~0.5 m apart
    gap = np.linalg.norm(post_burn(t) - chief_state_at(ORBIT, t, j2=False), axis=1)[t == 610.0]
    assert gap > 0.4


def test_the_fixes_of_a_pair_with_a_chief_burn_follow_the_burn(tmp_path):
    d, _, rel, _, deputy, *_ = pair(tmp_path, n=120)
    c = chief_split_at_the_burn(tmp_path / "chief_burn.oem")
    fixes = read_oem_pair(d, c, options(tmp_path)).telemetry.measurements
    t = np.arange(120) * 10.0
    truth = inertial_delta_to_ric(burn_truth(t), deputy - burn_truth(t))[:, :3]
    np.testing.assert_allclose([m.z for m in fixes], truth, atol=POSITION_ATOL_M)
    # the burn shows in the fixes: ~0.05 m/s x (t - BURN_S) away from the unburnt relative path
    moved = np.linalg.norm(np.array([m.z for m in fixes]) - rel[:, :3], axis=1)
    assert moved[t <= BURN_S].max() < 1e-2
    assert moved[-1] > 10.0


def test_overlapping_segments_need_useable_times_to_say_which_holds(tmp_path):
    # the pre-burn orbit to 693 s, the post-burn one from 500 s
    t1, t2 = np.arange(0.0, 700.0, 7.0), np.arange(500.0, 1300.0, 7.0)
    pre, post = chief_state_at(ORBIT, t1, j2=False), post_burn(t2)
    c = write_segments(tmp_path / "c.oem", segment(t1, pre), segment(t2, post))
    with pytest.raises(InputError, match=r"c\.oem: segments 1 and 2 overlap in time "
                       r"\(2030-01-01T00:08:20.000000 to 2030-01-01T00:11:33.000000\)"):  # fmt: skip
        read_ephemeris(c)
    # USEABLE times that meet at the burn: each segment holds its side, its states beyond
    # serving interpolation only
    c = write_segments(
        tmp_path / "u.oem",
        segment(t1, pre, useable_stop_ns=BURN_S),
        segment(t2, post, useable_start_ns=BURN_S),
    )
    t = np.array([590.0, 595.0, 600.0, 604.0, 610.0])
    got = read_ephemeris(c).state_at(ns(t))
    np.testing.assert_allclose(
        got[:2, :3], chief_state_at(ORBIT, t[:2], j2=False)[:, :3], atol=1e-5
    )
    np.testing.assert_allclose(got[2:, :3], post_burn(t[2:])[:, :3], atol=1e-5)


def test_deputy_states_outside_their_useable_time_are_not_fixes_and_are_counted(tmp_path):
    d, c, *_ = pair(tmp_path, n=40)
    (seg,) = read_oem(d)
    seg = dataclasses.replace(
        seg, useable_start_ns=int(seg.epoch_ns[5]), useable_stop_ns=int(seg.epoch_ns[-4])
    )
    write_oem(d, seg, "FD", EPOCH_NS)
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(CONFIG)
    out = tmp_path / "o" / "p.rrd"
    run = run_cli_clean(["analyze", d, "--chief-oem", c, "--config", cfg, "-o", out, "-q"])
    assert run.code == 0, run.err
    s = json.loads(out.with_name("p.summary.json").read_text())
    assert s["measurements"] == 40 - 5 - 3
    assert s["skipped_records"] == {"outside_useable_time": 8}
    assert s["epoch_utc"] == "2030-01-01T00:00:50.000Z"  # the first useable deputy state


def _state_lines(path):
    lines = path.read_text().splitlines()
    return lines, [
        i for i, line in enumerate(lines) if line[:4].isdigit() and len(line.split()) == 7
    ]


def swap_states(path, k):
    lines, idx = _state_lines(path)
    lines[idx[k]], lines[idx[k + 1]] = lines[idx[k + 1]], lines[idx[k]]
    path.write_text("\n".join(lines) + "\n")


def repeat_state(path, k, shift_m=0.0):
    lines, idx = _state_lines(path)
    tokens = lines[idx[k]].split()
    tokens[1] = repr(float(tokens[1]) + shift_m / 1000.0)
    lines.insert(idx[k] + 1, " ".join(tokens))
    path.write_text("\n".join(lines) + "\n")


def repeat_covariance_epoch(path, k):
    """Give the k-th covariance block the epoch of the one before it (other values)."""
    lines = path.read_text().splitlines()
    epochs = [i for i, line in enumerate(lines) if line.startswith("EPOCH ")]
    lines[epochs[k]] = lines[epochs[k - 1]]
    lines[epochs[k] + 2] = "9e-7"  # its first variance: not the same matrix
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize("which", ["deputy", "chief"])
@pytest.mark.parametrize(
    "damage, error, match",
    [
        (lambda p: swap_states(p, 3), TimeOrderError,
         r"segment 1 state #5 \(2030-01-01T00:00:30.000000\) is before state #4: an OEM's "
         r"states go forward in time"),
        (lambda p: repeat_state(p, 5, shift_m=10.0), TimeOrderError,
         r"segment 1 states #6 and #7 are at the same epoch \(2030-01-01T00:00:50.000000\) "
         r"with different values"),
        (lambda p: repeat_covariance_epoch(p, 4), TimeOrderError,
         r"segment 1 covariance #5 \(2030-01-01T00:00:30.000000\): at the epoch of, and "
         r"different from, covariance #4"),
    ],
)  # fmt: skip
def test_states_and_covariances_that_go_back_or_disagree_are_refused(
    tmp_path, which, damage, error, match
):
    # Sorted by epoch without a word, a time regression in the chief's OEM was read as
    # given and a repeated epoch with other values took one of the two at random.
    d, c, *_ = pair(tmp_path, n=20)
    damage(d if which == "deputy" else c)
    with pytest.raises(error, match=match):
        read_oem_pair(d, c, options(tmp_path))


def test_a_state_line_given_twice_is_dropped_and_counted(tmp_path):
    d, c, rel, *_ = pair(tmp_path, n=20)
    repeat_state(d, 5)
    repeat_state(c, 7)  # the chief's too: Lagrange would have a repeated node
    p = read_oem_pair(d, c, options(tmp_path))
    np.testing.assert_allclose(
        [m.z for m in p.telemetry.measurements], rel[:, :3], atol=POSITION_ATOL_M
    )
    assert p.origin.skipped == {"repeated_state": 2}


def test_a_pair_of_one_object_twice_is_refused(tmp_path):
    d, _, *_ = pair(tmp_path, n=20)
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(CONFIG)
    run = run_cli_clean(["analyze", d, "--chief-oem", d, "--config", cfg, "-o", tmp_path / "x.rrd"])
    assert_one_line_error(
        run,
        "the deputy and the chief OEM (" + str(d) + ") are of the same object (DEPUTY, "
        "OBJECT_ID D)",
    )
    assert not list(tmp_path.glob("x*"))


def test_a_deputy_split_at_a_burn_gives_one_fix_at_the_burn_from_the_later_segment(tmp_path):
    # Both segments state the burn epoch, the later one with a larger covariance (the burn's
    # execution error): one fix there, with the later segment's covariance.
    d, c, rel, *_ = pair(tmp_path, n=120)
    (seg,) = read_oem(d)
    first = dataclasses.replace(
        seg, epoch_ns=seg.epoch_ns[:61], states_m=seg.states_m[:61],
        cov_epoch_ns=seg.cov_epoch_ns[:61], covs_m2=seg.covs_m2[:61], cov_frames=seg.cov_frames[:61],
    )  # fmt: skip
    covs = seg.covs_m2[60:].copy()
    covs[0, :3, :3] *= 4.0
    second = dataclasses.replace(
        seg, epoch_ns=seg.epoch_ns[60:], states_m=seg.states_m[60:],
        cov_epoch_ns=seg.cov_epoch_ns[60:], covs_m2=covs, cov_frames=seg.cov_frames[60:],
    )  # fmt: skip
    write_segments(d, first, second)
    fixes = read_oem_pair(d, c, options(tmp_path)).telemetry.measurements
    assert len(fixes) == 120
    np.testing.assert_allclose([m.z for m in fixes], rel[:, :3], atol=POSITION_ATOL_M)
    traces = np.array([np.trace(m.R) for m in fixes])
    assert traces[60] > 2.0 * traces[59]
    assert traces[61] == pytest.approx(traces[59], rel=1e-3)
