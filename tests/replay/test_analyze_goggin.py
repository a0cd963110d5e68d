"""End to end on Goggin & Spencer's simulated case studies (Exhibits 4-9).

``rvops simulate`` writes the passes from pipelines/scenarios/msr_*.toml (their parameters are
Goggin's Exhibit 4; the unstated ones — 0.1 Hz fixes, hard-body radius, P_F — are documented
in the scenario files); ``rvops analyze --model simplified`` (CW KF + CW prediction) replays
them. Checks: the recording verifies and reads back to the parquet table; the summary's total
equals risk.py applied to the table; Exhibit 6 (ballistic hop: Pc ~ 1 from shortly after the
hop until capture), Exhibit 9 (four hops: Pc ~ 0 during the hops, ~ 1 after the transition
to the straight line) and the 1.5 % vs 0.08 % ratio of the totals (> 10x).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from rvops.cli import main as cli_main
from rvops.replay import rerun_log
from rvops.safety.risk import total_collision_probability
from tests._support import rrd_read

pytestmark = pytest.mark.slow  # the module's shared fixture alone takes seconds

SCENARIOS = Path(__file__).resolve().parents[2] / "pipelines" / "scenarios"
# Exhibit 6: "within 0.05 revs ... the filter converges sufficiently to predict a 100 percent
# probability of collision". We allow 0.1 rev for the execution-error covariance of the burn
# to be observed away, then require Pc >= 0.9 ("~1") until the estimated range is below R.
CONVERGE_REVS = 0.1
PC_ON_COLLISION = 0.9
# Exhibit 9: "essentially zero" during the hops.
PC_NEAR_ZERO = 1e-3
# Goggin: 1.5 % (ballistic) vs 0.08 % (four hops + straight line) -> ratio 19; we require > 10.
MIN_TOTAL_RATIO = 10.0
# Read-back: Rerun stores f64 scalars; exact equality up to float64 round-trip.
PC_RTOL = 1e-12
# One-rev horizon as Goggin; 200 grid points (37 s steps, ~0.5 m of hop motion against a 2 m
# sphere) instead of 1,000 to keep the test within its runtime budget (pc_sphere dominates).
ANALYSIS_CONFIG = "[prediction]\nhorizon_revs = 1.0\ngrid_points = 200\n"
# The simulation stops at capture (true range < R); the estimate may end just outside R.
END_RANGE_FACTOR = 1.5


def _run(args):
    code = 0
    try:
        cli_main(args)
    except SystemExit as exc:
        code = exc.code or 0
    assert code == 0, f"rvops {' '.join(args)} exited {code}"


@pytest.fixture(scope="module")
def analysed(tmp_path_factory):
    out = {}
    folder = tmp_path_factory.mktemp("goggin")
    cfg = folder / "goggin.toml"
    cfg.write_text(ANALYSIS_CONFIG)
    for name in ("msr_ballistic", "msr_four_hops_straight_line"):
        mcap = folder / f"{name}.mcap"
        # The scenario's own seed (the ballistic one is chosen so that the hop hits).
        _run(["simulate", str(SCENARIOS / f"{name}.toml"), "-o", str(mcap), "--quiet"])
        _run(["analyze", str(mcap), "--model", "simplified", "--config", str(cfg), "--quiet"])
        out[name] = {
            "rrd": folder / f"{name}.rrd",
            "df": pl.read_parquet(folder / f"{name}.epochs.parquet"),
            "summary": json.loads((folder / f"{name}.summary.json").read_text()),
        }
    return out


@pytest.mark.parametrize("name", ["msr_ballistic", "msr_four_hops_straight_line"])
def test_recording_verifies_and_matches_the_table(analysed, name):
    r = analysed[name]
    proc = rrd_read.verify(r["rrd"])
    assert proc.returncode == 0, proc.stderr
    df, s = r["df"], r["summary"]
    met, pc = rrd_read.scalar_series(r["rrd"], "/metrics/pc/max")
    assert pc.size == df.height == s["epochs"]
    np.testing.assert_allclose(pc, df["pc_max"].to_numpy(), rtol=PC_RTOL, atol=0)
    np.testing.assert_allclose(met, df["t_s"].to_numpy(), atol=1e-9)
    t_change, states = rrd_read.state_changes(r["rrd"])
    table_states = np.array(df["state"].to_list(), dtype=object)
    idx = rerun_log.state_changes(table_states)
    assert states == list(table_states[idx])
    np.testing.assert_allclose(t_change, df["t_s"].to_numpy()[idx], atol=1e-9)


@pytest.mark.parametrize("name", ["msr_ballistic", "msr_four_hops_straight_line"])
def test_summary_total_is_risk_py_on_the_table(analysed, name):
    df, s = analysed[name]["df"], analysed[name]["summary"]
    risk = total_collision_probability(
        df["pc_max"].to_numpy(), df["p_fault"].to_numpy(), mask=df["in_risk_window"].to_numpy()
    )
    assert s["total_collision_probability"] == pytest.approx(risk.goggin_total, rel=1e-12)
    formulas = s["total_collision_probability_formulas"]
    assert formulas["breger_eq21_exact"] == pytest.approx(risk.breger_exact, rel=1e-12)
    assert formulas["breger_eq22_overbound"] == pytest.approx(risk.breger_overbound, rel=1e-12)


def _phase_times(df: pl.DataFrame):
    t = df["t_s"].to_numpy()
    man = df["maneuver"].to_numpy()
    return t, man, t[np.argmax(man)]


def test_ballistic_hop_is_a_collision_trajectory_until_capture(analysed):
    """Exhibit 6: Pc ~ 1 from shortly after the hop until capture, ~ 0 during the hold."""
    df, s = analysed["msr_ballistic"]["df"], analysed["msr_ballistic"]["summary"]
    t, _, t_hop = _phase_times(df)
    pc = df["pc_max"].to_numpy()
    r = df["range_m"].to_numpy()
    assert r[-1] < END_RANGE_FACTOR * s["hardbody_radius_m"], "the pass does not end at capture"
    end = s["captured_time_s"] if s["captured_time_s"] is not None else np.inf
    on = (t >= t_hop + CONVERGE_REVS * s["period_s"]) & (t < end)
    assert on.sum() > 10
    assert pc[on].min() >= PC_ON_COLLISION, f"min Pc on the hop {pc[on].min():.3g}"
    # The hold once the filter has converged (its second half): passively safe.
    hold = (t > 0.5 * t_hop) & (t < t_hop)
    assert pc[hold].max() < PC_NEAR_ZERO


def test_four_hops_near_zero_then_jump_at_the_transition(analysed):
    """Exhibit 9: Pc essentially zero during the V-bar hops, jumping to ~1 at the transition."""
    df, s = (
        analysed["msr_four_hops_straight_line"]["df"],
        analysed["msr_four_hops_straight_line"]["summary"],
    )
    t, man, t_first = _phase_times(df)
    pc = df["pc_max"].to_numpy()
    # The straight line is a burn every 10 s: its start is the first of two burns < 60 s apart.
    t_burns = t[man]
    close = np.flatnonzero(np.diff(t_burns) < 60.0)
    assert close.size, "no straight-line phase found"
    t_transition = t_burns[close[0]]
    hops = (t >= t_first) & (t < t_transition)
    assert pc[hops].max() < PC_NEAR_ZERO, f"max Pc during the hops {pc[hops].max():.3g}"
    end = s["captured_time_s"] if s["captured_time_s"] is not None else np.inf
    after = (t >= t_transition) & (t < end)
    assert pc[after].max() >= PC_ON_COLLISION


def test_four_hops_total_is_more_than_ten_times_lower(analysed):
    """Goggin: 1.5 % ballistic vs 0.08 % two-phase; the same P_F for both passes."""
    b = analysed["msr_ballistic"]["summary"]
    f = analysed["msr_four_hops_straight_line"]["summary"]
    assert b["p_fault_per_observation"] == f["p_fault_per_observation"]
    assert b["total_collision_probability"] > MIN_TOTAL_RATIO * f["total_collision_probability"]
