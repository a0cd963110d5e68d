"""CCSDS out: the OEM of the estimated relative trajectory and a CDM per WARNING/ABORT
episode, read back with the same library (its validate() is part of reading)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from rvops.bodies import ChiefOrbit, get_body
from rvops.cli import main as cli_main
from rvops.dynamics.cw import cw_stm
from rvops.dynamics.orbit import propagate_relative
from rvops.errors import InputError
from rvops.frames import inertial_delta_to_ric
from rvops.replay import analyze, export
from rvops.telemetry.ccsds import read_cdm, read_oem

POSITION_ATOL_M = 1e-6  # KVN prints 16-17 significant digits of km
COV_RTOL = 1e-12


@pytest.fixture
def analysed(tmp_path, synth):
    rrd, _, _ = analyze.write_outputs(synth, tmp_path / "synth.rrd")
    return rrd, synth


def test_episodes_are_maximal_runs_of_warning_and_abort():
    states = np.array(["NOMINAL", "WARNING", "ABORT", "NOMINAL", "ABORT", "CAPTURED", "WARNING"])
    assert export.episodes(states) == [(1, 2), (4, 4), (6, 6)]
    assert export.episodes(np.array(["NOMINAL", "CAUTION"])) == []


def test_the_oem_holds_the_estimate_and_its_full_covariance(analysed, tmp_path):
    rrd, r = analysed
    out = export.export_run(rrd, tmp_path / "ccsds")
    (eph,) = read_oem(out.oem)
    assert (eph.center, eph.frame, eph.object_name) == ("TARGET", "RTN", "CHASER")
    t_ns = r.epoch_utc_ns + np.round(r.epochs.t_s * 1e9).astype(np.int64)
    np.testing.assert_array_equal(eph.epoch_ns, t_ns)
    np.testing.assert_allclose(eph.states_m, r.epochs.x, atol=POSITION_ATOL_M)
    np.testing.assert_allclose(eph.covs_m2, r.epochs.P, rtol=COV_RTOL, atol=1e-18)
    assert set(eph.cov_frames) == {"RTN"}


def test_one_cdm_per_episode_at_its_maximum_pc(analysed, tmp_path):
    rrd, r = analysed
    out = export.export_run(rrd, tmp_path / "ccsds")
    assert len(out.cdms) == len(export.episodes(r.epochs.state)) == 1
    cdm = read_cdm(out.cdms[0])
    first, last = export.episodes(r.epochs.state)[0]
    k = first + int(np.argmax(r.epochs.pc_max[first : last + 1]))
    assert cdm.collision_probability == pytest.approx(r.epochs.pc_max[k], rel=1e-12)
    tca_s = r.epochs.pc_max_time_s[k]
    assert cdm.tca_ns == r.epoch_utc_ns + round(tca_s * 1e9)
    assert cdm.hardbody_radius_m == r.hardbody_radius_m
    assert cdm.method == export.PC_METHOD
    # relative state: the epoch's estimate carried to TCA by the CW transition
    chief = ChiefOrbit(get_body(r.central_body), **r.chief_elements)
    phi = cw_stm(chief.mean_motion_rad_s, tca_s - r.epochs.t_s[k])
    np.testing.assert_allclose(cdm.relative_state_m, phi @ r.epochs.x[k], atol=POSITION_ATOL_M)
    assert cdm.miss_distance_m == pytest.approx(np.linalg.norm((phi @ r.epochs.x[k])[:3]))
    np.testing.assert_allclose(cdm.chaser.cov_rtn, phi @ r.epochs.P[k] @ phi.T, rtol=1e-9)
    assert not cdm.target.cov_rtn.any()


def test_a_hifi_pass_carries_its_estimate_to_tca_through_j2(synth, tmp_path):
    # The TCA state of a hifi pass comes from the nonlinear two-body + J2 dynamics, checked
    # against an independent propagation of the mean (orbit.propagate_relative) and the
    # covariance through a finite-difference state transition of the same integrator; the
    # CW transition misses the J2 and eccentricity terms by decimetres over 3000 s.
    e = dataclasses.replace(synth.epochs, pc_max_time_s=synth.epochs.t_s + 3000.0)
    run = dataclasses.replace(synth, model="hifi", epochs=e)
    rrd, _, _ = analyze.write_outputs(run, tmp_path / "hifi.rrd")
    cdm = read_cdm(export.export_run(rrd, tmp_path / "ccsds").cdms[0])
    first, last = export.episodes(run.epochs.state)[0]
    k = first + int(np.argmax(run.epochs.pc_max[first : last + 1]))
    t0, x, P = run.epochs.t_s[k], run.epochs.x[k], run.epochs.P[k]
    chief = ChiefOrbit(get_body(run.central_body), **run.chief_elements)
    times = t0 + np.array([0.0, 3000.0])
    step = np.diag([1e-3, 1e-3, 1e-3, 1e-6, 1e-6, 1e-6])
    probes = np.concatenate([x[None], x + step, x - step])
    out = propagate_relative(chief, probes, times, j2=True, t0_s=t0)[:, -1]
    phi = (out[1:7] - out[7:13]).T / (2 * np.diag(step))
    np.testing.assert_allclose(cdm.relative_state_m, out[0], atol=1e-3)
    np.testing.assert_allclose(cdm.chaser.cov_rtn, phi @ P @ phi.T, rtol=1e-3, atol=1e-12)
    cw = cw_stm(chief.mean_motion_rad_s, 3000.0) @ x
    assert np.linalg.norm(cw[:3] - out[0, :3]) > 0.05


def test_the_cdm_objects_states_agree_with_its_relative_state(analysed, tmp_path):
    # An independent check of the message: OBJECT2 - OBJECT1 in OBJECT1's RTN frame is the
    # relative state the CDM states (to the metre digits KVN keeps of km).
    rrd, _ = analysed
    cdm = read_cdm(export.export_run(rrd, tmp_path / "ccsds").cdms[0])
    rel = inertial_delta_to_ric(cdm.target.state_m, cdm.chaser.state_m - cdm.target.state_m)
    np.testing.assert_allclose(rel[:3], cdm.relative_state_m[:3], atol=1e-3)


def test_export_from_the_summary_or_the_table_is_the_same(analysed, tmp_path):
    rrd, _ = analysed
    a = export.export_run(rrd, tmp_path / "a")
    b = export.export_run(rrd.with_name("synth.summary.json"), tmp_path / "b")
    assert [p.name for p in a.cdms] == [p.name for p in b.cdms]
    assert (
        read_cdm(a.cdms[0]).relative_state_m.tolist()
        == read_cdm(b.cdms[0]).relative_state_m.tolist()
    )


def test_export_cli_writes_the_messages_and_says_so(analysed, tmp_path, capsys):
    rrd, _ = analysed
    with pytest.raises(SystemExit) as exc:
        cli_main(["export", str(rrd), "-o", str(tmp_path / "out")])
    assert exc.value.code in (0, None)
    assert "1 CDM(s)" in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "synth.episode1.cdm",
        "synth.oem",
    ]


def test_export_of_a_run_without_its_outputs_is_one_line(tmp_path):
    lone = tmp_path / "lone.rrd"
    lone.write_bytes(b"RRF2")
    with pytest.raises(InputError, match=r"lone.rrd: lone.epochs.parquet is missing beside it"):
        export.export_run(lone, tmp_path)
    with pytest.raises(InputError, match=r"expected an .mcap, .rrd"):
        export.export_run(tmp_path / "x.txt", tmp_path)


def _flip_middle_byte(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


def _edit_summary(path, key, value):
    doc = json.loads(path.read_text())
    doc[key] = value
    path.write_text(json.dumps(doc))


@pytest.mark.parametrize(
    "damage, match",
    [
        # a byte changed inside the table's data: read as given, a number in the OEM was wrong
        (lambda rrd: _flip_middle_byte(rrd.with_name("synth.epochs.parquet")),
         r"synth.summary.json: its epoch_table synth.epochs.parquet is not the file it was "
         r"written with"),
        # an epoch no longer ISO-8601: a ValueError traceback
        (lambda rrd: _edit_summary(rrd.with_name("synth.summary.json"), "epoch_utc", "x"),
         r"synth.summary.json: does not match the summary schema \(epoch_utc"),
        # a negative hard-body radius went into the CDMs
        (lambda rrd: _edit_summary(rrd.with_name("synth.summary.json"), "hardbody_radius_m", -1),
         r"synth.summary.json: does not match the summary schema \(hardbody_radius_m"),
    ],
)  # fmt: skip
def test_a_damaged_or_edited_output_set_is_not_exported(analysed, tmp_path, damage, match):
    rrd, _ = analysed
    damage(rrd)
    with pytest.raises(InputError, match=match):
        export.export_run(rrd, tmp_path / "out")
    assert not (tmp_path / "out").exists()
