"""A chief and a deputy OEM (inertial, with covariance) as the observation source of
``rvops analyze DEPUTY.oem --chief-oem CHIEF.oem``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rvops.bodies import EARTH, ChiefOrbit
from rvops.cli import main as cli_main
from rvops.dynamics.orbit import chief_state_at
from rvops.errors import ConfigError, InputError
from rvops.frames import ric_basis, ric_to_inertial
from rvops.replay.config import AnalysisConfig
from rvops.replay.oem_pair import read_oem_pair
from rvops.replay.options import AnalysisOptions
from rvops.telemetry.ccsds import Ephemeris, write_oem

EPOCH_NS = 1_893_456_000_000_000_000
POSITION_ATOL_M = 2e-3  # KVN keeps ~16 digits of 7,000 km in km: ~1e-9 km = 1 um per state
CONFIG = """[target]
hardbody_radius_m = 2.0
[risk]
p_fault_per_observation = 1e-4
p_fault_per_maneuver = 1e-4
"""


def pair(tmp_path, n=120, step_s=10.0):
    chief_orbit = ChiefOrbit.circular(EARTH, 500e3, 0.9)
    t = np.arange(n) * step_s
    chief = chief_state_at(chief_orbit, t, j2=False)
    rel = np.zeros((n, 6))
    rel[:, 1] = 200.0 - 0.5 * t  # closing along V-bar at 0.5 m/s
    rel[:, 0] = 5.0
    rel[:, 4] = -0.5
    deputy = ric_to_inertial(chief, rel)
    ns = EPOCH_NS + np.round(t * 1e9).astype(np.int64)
    dep_cov = np.tile(np.diag([0.25, 1.0, 0.25, 1e-6, 1e-6, 1e-6]), (n, 1, 1))  # RTN
    chief_cov = np.tile(np.diag([0.04, 0.09, 0.01, 1e-8, 1e-8, 1e-8]), (n, 1, 1))  # inertial
    d, c = tmp_path / "deputy.oem", tmp_path / "chief.oem"
    write_oem(
        d,
        Ephemeris("DEPUTY", "D", "EARTH", "EME2000", ns, deputy, ns, dep_cov, ("RTN",) * n),
        "FD",
        EPOCH_NS,
    )
    write_oem(
        c,
        Ephemeris("CHIEF", "C", "EARTH", "EME2000", ns, chief, ns, chief_cov, ("EME2000",) * n),
        "FD",
        EPOCH_NS,
    )
    return d, c, rel, chief, deputy, dep_cov, chief_cov


def options(tmp_path) -> AnalysisOptions:
    from rvops.replay.config import load_config

    cfg = tmp_path / "cfg.toml"
    cfg.write_text(CONFIG)
    return AnalysisOptions(config=load_config(cfg))


def test_the_pair_gives_the_relative_fixes_and_their_combined_covariance(tmp_path):
    d, c, rel, chief, deputy, dep_cov, chief_cov = pair(tmp_path)
    p = read_oem_pair(d, c, options(tmp_path))
    fixes = p.telemetry.measurements
    assert len(fixes) == rel.shape[0]
    np.testing.assert_allclose([m.z for m in fixes], rel[:, :3], atol=POSITION_ATOL_M)
    Cc, _ = ric_basis(chief)
    Cd, _ = ric_basis(deputy)
    dep_inertial = np.einsum("nki,nkl,nlj->nij", Cd, dep_cov[:, :3, :3], Cd)
    expected = np.einsum("nik,nkl,njl->nij", Cc, dep_inertial + chief_cov[:, :3, :3], Cc)
    np.testing.assert_allclose([m.R for m in fixes], expected, rtol=1e-9, atol=1e-12)
    meta = p.metadata
    assert meta.central_body.upper() == "EARTH"
    assert meta.chief_elements["a_m"] == pytest.approx(EARTH.radius_m + 500e3, rel=1e-9)
    assert meta.epoch_ns == EPOCH_NS
    assert len(p.origin.sha256) == 64


def test_analyze_runs_on_an_oem_pair(tmp_path, capsys):
    d, c, *_ = pair(tmp_path)
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(CONFIG)
    out = tmp_path / "out" / "pair.rrd"
    with pytest.raises(SystemExit) as exc:
        cli_main(
            ["analyze", str(d), "--chief-oem", str(c), "--config", str(cfg), "-o", str(out), "-q"]
        )
    assert exc.value.code in (0, None), capsys.readouterr().err
    s = json.loads(out.with_name("pair.summary.json").read_text())
    assert s["measurements"] == 120
    assert s["central_body"].upper() == "EARTH"
    assert s["epoch_utc"] == "2030-01-01T00:00:00.000Z"


def test_an_oem_pair_needs_the_hard_body_radius_and_fault_probabilities(tmp_path):
    d, c, *_ = pair(tmp_path, n=5)
    with pytest.raises(ConfigError, match=r"carries no hardbody_radius_m, p_fault_per_observation"):
        read_oem_pair(d, c, AnalysisOptions(config=AnalysisConfig()))


def chief_oem(tmp_path, t_s, name="other_chief.oem"):
    """A two-body chief OEM on its own grid t_s (s after EPOCH_NS), inertial covariance."""
    n = t_s.size
    ns = EPOCH_NS + np.round(t_s * 1e9).astype(np.int64)
    states = chief_state_at(ChiefOrbit.circular(EARTH, 500e3, 0.9), t_s, j2=False)
    cov = np.tile(np.diag([0.04, 0.09, 0.01, 1e-8, 1e-8, 1e-8]), (n, 1, 1))
    path = tmp_path / name
    write_oem(
        path,
        Ephemeris("CHIEF", "C", "EARTH", "EME2000", ns, states, ns, cov, ("EME2000",) * n),
        "FD",
        EPOCH_NS,
    )
    return path


def test_a_chief_on_another_grid_is_interpolated_to_the_deputy_epochs(tmp_path):
    # The deputy every 10 s, the chief every 60 s from 5 s before: the chief's states at the
    # deputy epochs by degree-7 Lagrange interpolation, against the exact two-body states
    # (chief_state_at) the deputy was built from: the fixes agree to KVN's precision.
    d, _, rel, *_ = pair(tmp_path, n=60)
    c = chief_oem(tmp_path, np.arange(-5.0, 700.0, 60.0))
    fixes = read_oem_pair(d, c, options(tmp_path)).telemetry.measurements
    np.testing.assert_allclose([m.z for m in fixes], rel[:, :3], atol=POSITION_ATOL_M)


def test_a_chief_too_sparse_to_interpolate_is_refused(tmp_path):
    # 900 s between chief states (1/6 of an orbit): degree 7 and 5 disagree by metres.
    d, *_ = pair(tmp_path, n=60)
    c = chief_oem(tmp_path, np.arange(-4000.0, 4500.0, 900.0))
    with pytest.raises(InputError, match=r"other_chief.oem: too sparse to interpolate to the "):
        read_oem_pair(d, c, options(tmp_path))


def test_epochs_outside_the_chiefs_ephemeris_are_named(tmp_path):
    d, *_ = pair(tmp_path, n=6)  # deputy at 0, 10, ..., 50 s
    c = chief_oem(tmp_path, np.arange(8) * 5.0)  # chief 0 ... 35 s
    with pytest.raises(InputError, match=r"no segment holds the epoch of deputy state #5"):
        read_oem_pair(d, c, options(tmp_path))


def test_a_relative_frame_oem_is_not_an_observation_source(tmp_path):
    ns = EPOCH_NS + np.arange(3) * 10**10
    rel = tmp_path / "rel.oem"
    write_oem(
        rel,
        Ephemeris(
            "CHASER",
            "X",
            "TARGET",
            "RTN",
            ns,
            np.zeros((3, 6)),
            ns,
            np.tile(np.eye(6), (3, 1, 1)),
            ("RTN",) * 3,
        ),
        "FD",
        EPOCH_NS,
    )
    with pytest.raises(InputError, match=r"rel.oem: REF_FRAME RTN: expected an inertial frame"):
        read_oem_pair(rel, rel, options(tmp_path))


def _edit_state_line(path, k: int, column: int, value: str) -> None:
    """Set column ``column`` of the k-th state line (epoch, x, y, z, vx, vy, vz) of an OEM."""
    lines = path.read_text().splitlines()
    states = [i for i, line in enumerate(lines) if line[:4].isdigit() and len(line.split()) == 7]
    tokens = lines[states[k]].split()
    tokens[column] = value
    lines[states[k]] = " ".join(tokens)
    path.write_text("\n".join(lines) + "\n")


@pytest.mark.parametrize(
    "column, value, match",
    [
        (2, "1e400", r"chief\.oem segment 1 state #3: state position has a component of inf m"),
        (5, "1e300", r"chief\.oem segment 1 state #3: state velocity has a component of 1e\+303"),
    ],
)
def test_a_state_no_spacecraft_has_is_named_before_any_frame_arithmetic(
    tmp_path, column, value, match
):
    """Checked when read: an infinite state went through the RIC frames into NaN warnings and
    an error naming a derived fix instead of the state."""
    d, c, *_ = pair(tmp_path, n=6)
    _edit_state_line(c, 2, column, value)
    with pytest.raises(InputError, match=match):
        read_oem_pair(d, c, options(tmp_path))
