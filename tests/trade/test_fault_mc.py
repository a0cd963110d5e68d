"""Fault Monte Carlo validation at CI size, and its building blocks.

The ground truth of the method: with a loss of manoeuvring drawn from the fault model, the
free-drifting truth collides with some empirical rate; the predicted Pc_j (instantaneous
maximum over the one-rev horizon) averaged over the same fault draws must fall inside that
rate's 95 % Clopper-Pearson interval for the ballistic case (Goggin case 1, CW truth, so
the prediction model is exact and only the Pc approximation and the filter are tested).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from rvops.safety.risk import first_fault_probabilities
from rvops.sim.simulate import simulate
from rvops.trade.fault_predict import pass_estimates, predicted_pc
from rvops.trade.inmemory import analysis_options, analyze_simulated
from rvops.trade.runner import run_trade
from rvops.trade.spec import build_scenario, trade_from_dict
from rvops.trade.validation import Z95, compare, validation_table

SCENARIOS = Path(__file__).parents[2] / "pipelines" / "scenarios"
# CI size: 40 independent runs (one fault draw per seed) per fault model. The 95 % CP interval
# half-width is then ~0.1-0.15 for rates between 0.3 and 0.9: it catches a gross bias only.
CI_RUNS = 40
PC_MATCH_ABS = 1e-12  # fast path vs full analysis: the same arithmetic, so to rounding
BALLISTIC_SET = {
    "run.model": "cw",  # truth = the analysis' prediction model
    "phase.hold.duration_revs": 0.1,  # the filter converges in far less than Goggin's half rev
    "sensor.rate_hz": 0.05,
}


def _spec(seeds, extra_set=None, analysis=None, sweep=None):
    return trade_from_dict(
        {
            "trade": {"name": "fault_ci", "mode": "fault_validation",
                      "base": str(SCENARIOS / "msr_ballistic.toml"), "seeds": seeds},
            "set": BALLISTIC_SET | (extra_set or {}),
            "sweep": sweep or {},
            "analysis": analysis or {"grid_points": 200},
        },
        source="fault_ci.toml",
    )  # fmt: skip


def test_first_fault_probabilities_closed_form():
    # Constant P_F over a window [3, 10): P(first fault at j) = P_F (1 - P_F)^(j - 3).
    pf = np.full(12, 0.2)
    counted = np.zeros(12, bool)
    counted[3:10] = True
    w = first_fault_probabilities(pf, counted)
    expected = np.zeros(12)
    expected[3:10] = 0.2 * 0.8 ** np.arange(7)
    np.testing.assert_allclose(w, expected, rtol=1e-15)
    assert w.sum() == pytest.approx(1 - 0.8**7, rel=1e-14)  # P(a fault in the window)


def test_fast_prediction_path_matches_the_full_analysis():
    spec = _spec(1, {"sensor.rate_hz": 0.02}, {"grid_points": 100, "warning_threshold": 0.99})
    scn = build_scenario(spec, {})
    options = analysis_options(spec.analysis_model, spec.analysis)
    sim = simulate(scn, seed=3)
    full = analyze_simulated(sim, options).epochs
    est = pass_estimates(sim, options)
    np.testing.assert_array_equal(est.t_s, full.t_s)
    np.testing.assert_array_equal(est.in_risk_window, full.in_risk_window)
    np.testing.assert_array_equal(est.p_fault, full.p_fault)
    assert est.maneuver.sum() == 1  # the hop burn
    some = np.flatnonzero(full.in_risk_window)[[0, 5, -1]]
    np.testing.assert_allclose(
        predicted_pc(sim, est, some, options), full.pc_max[some], atol=PC_MATCH_ABS
    )


@pytest.mark.slow
def test_ballistic_predicted_pc_against_the_empirical_interval(tmp_path, local_client):
    # Two fault models over the same seeds: P_F at the hop burn = the per-observation 1e-4
    # (faults spread over the whole hop), and P_F = 1 at the burn (every fault right after it).
    spec = _spec(CI_RUNS, sweep={"safety.p_fault_per_maneuver": [1e-4, 1.0]})
    result = run_trade(spec, tmp_path / "fault.parquet", client=local_client)
    rows = result.tasks
    assert (rows["status"] == "ok").all()
    assert rows.height == 2 * CI_RUNS
    spread = rows.filter(pl.col("safety.p_fault_per_maneuver") == 1e-4)
    at_burn = rows.filter(pl.col("safety.p_fault_per_maneuver") == 1.0)
    assert (at_burn["fault_at_maneuver"] == 1.0).all()
    c = compare(spread["collided"].to_numpy() > 0.5, spread["pc_at_fault"].to_numpy())
    table = validation_table(rows, spec.parameter_keys)
    overall = table.filter(
        (pl.col("pc_bin") == "all") & (pl.col("safety.p_fault_per_maneuver") == 1e-4)
    )
    assert overall["collisions"].item() == c.collisions
    assert 0 < c.collisions < CI_RUNS  # not a degenerate experiment: both outcomes occur
    # Goggin case 1 with faults anywhere in the hop: predicted mean inside the 95 % CI.
    assert c.ci_low <= c.predicted_mean <= c.ci_high, (
        f"predicted {c.predicted_mean:.3f} outside [{c.ci_low:.3f}, {c.ci_high:.3f}] "
        f"({c.collisions}/{c.runs} collisions)"
    )
    # Scaled back to the unconditional total (each run weighted by its P(fault in window)):
    # predicted and empirical totals agree within 1.96 paired standard errors.
    w = spread["p_fault_in_window"].to_numpy()
    diff = w * (spread["collided"].to_numpy() - spread["pc_at_fault"].to_numpy())
    assert abs(diff.mean()) <= Z95 * diff.std(ddof=1) / np.sqrt(diff.size)
    assert overall["total_verdict"].item() == "consistent"
    # Faults right after the burn: the instantaneous maximum UNDERSTATES the true rate. The
    # uncertainty is then the execution error (a velocity error spread along the path): the
    # truth crosses the sphere at an uncertain time and no single instant holds the whole
    # probability. With no burn after the hop the outcome of a seed does not depend on j, so the
    # 150-seed rate 111/150 = 0.74 [0.66, 0.81] is also the burn-epoch rate: predicted 0.60.
    b = compare(at_burn["collided"].to_numpy() > 0.5, at_burn["pc_at_fault"].to_numpy())
    assert b.collisions == c.collisions  # same seeds, no burn after the hop: same outcomes
    assert b.verdict == "understates", (b.predicted_mean, b.ci_low, b.ci_high)
