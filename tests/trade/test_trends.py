"""Trend checks: the trades reproduce the SHAPES of Goggin & Spencer 2018's exhibits (not their
numbers: the paper does not state its measurement rate, hard-body radius or fault
probabilities). CI size: CW truth + simplified model, one to three seeds per point, sparse
fixes (transition: 0.01 Hz; hops: the trade's 0.02 Hz). The shapes were also checked with more
seeds and at 0.05 Hz (docs/trade.md, "Reference runs").
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from rvops.trade.inmemory import analysis_options, simulate_and_analyze
from rvops.trade.plots import minimum_point
from rvops.trade.runner import run_trade
from rvops.trade.spec import build_scenario, load_trade, trade_from_dict

SCENARIOS = Path(__file__).parents[2] / "pipelines" / "scenarios"
CHEAP = {
    "run.model": "cw",
    "sensor.rate_hz": 0.01,  # 10x sparser than the scenarios: the test-time budget
    "phase.hold.duration_revs": 0.1,  # the filter converges long before Goggin's half rev
}
ANALYSIS = {"grid_points": 200, "warning_threshold": 0.99}
# Exhibit 10: "relatively constant for the transition occurring at a range greater than 10 m".
# At 0.01 Hz the totals at 10, 20 and 40 m agree to 15 %; 35 % leaves room for noise.
FLAT_REL = 0.35
# "If the transition occurs at less than 10 m, the total probability increases": at 3 m the
# last hop ends next to the CHR and the total is ~10x the plateau at 0.01 Hz (and at 0.05 Hz).
RISE_FACTOR = 3.0


def _run(tmp_path, client, base: str, sweep: dict) -> pl.DataFrame:
    spec = trade_from_dict(
        {"trade": {"name": "trend", "base": str(SCENARIOS / base), "seeds": 1, "batch_size": 1,
                   "metrics": ["total_collision_probability"]},
         "set": CHEAP, "sweep": sweep, "analysis": ANALYSIS},
        source="trend.toml",
    )  # fmt: skip
    out = run_trade(spec, tmp_path / "trend.parquet", client=client)
    assert (out.tasks["status"] == "ok").all()
    return out.points


def test_transition_trade_flat_above_10_m_rising_below(tmp_path, local_client):
    points = _run(
        tmp_path, local_client, "msr_four_hops_straight_line.toml",
        {"phase.hops.to_m": [3.0, 10.0, 30.0]},
    )  # fmt: skip
    total = dict(zip(points["phase.hops.to_m"], points["total_collision_probability_mean"]))
    assert total[3.0] > RISE_FACTOR * total[10.0]
    assert abs(total[30.0] / total[10.0] - 1.0) < FLAT_REL
    # The minimum is reported (Exhibit 11 finds it near 8 m; on this coarse grid: 10 m).
    x_min, y_min = minimum_point(points, "phase.hops.to_m", "total_collision_probability")
    assert x_min == 10.0
    assert y_min == min(total.values())


# ---------------------------------------------------------------- Exhibit 7: number of hops
# The pipeline's own trade file (pipelines/trades/goggin_hops.toml: 0.02 Hz, CW truth + simplified
# model, equal half-rev hops of 50/n m), run through the task's functions (build_scenario ->
# simulate_and_analyze) so each epoch's p_ct can be attributed to a hop. CI size: hold 0.1 rev
# (the filter converges long before Goggin's half rev; the hold is outside the risk window),
# 1x manoeuvre fault probability, three seeds.
#
# Measured (docs/trade.md, "The hop-count trade"; full pipeline, half-rev hold, 20 seeds, mean
# P_T): n = 4: 5.7e-3; 10: 4.1e-3; 16: 3.2e-3; 19: 3.15e-3 (minimum, flat over 16-20);
# 21...25: 3.4-3.8e-3. With a 0.1-rev hold and 10 seeds: 5.2e-3 (n = 6), 3.0e-3 (18),
# 3.8e-3 (24).
# FALLING branch (Goggin: the CHR sphere takes a larger share of the shorter final hop): n = 16
# is 64 % of n = 6 on average, at most 77 % seed by seed. That is robust and checked below.
# RISING branch (Goggin: whole hops near the OS while the covariance grows): the total rises
# only ~15-20 % beyond the minimum: ~2.5-3 standard errors of 20-seed means but less than the
# per-run seed spread (sigma ~ 4e-4 ... 1.3e-3), so it is checked on 20-seed means
# (``test_hops_trade_total_rises_again_beyond_the_minimum``), and its mechanism on 3 seeds:
# the hops before the final one carry no Pc while they end far from the 2 m sphere (n = 6:
# share ~1e-11) and a large share once the next-to-last hop ends within about one predicted
# along-track sigma (~0.75 m half a rev after a fix) of the sphere (n = 20: 2.5 m hops, share
# 24-69 % per seed, mean 46 %).
HOPS_TRADE = Path(__file__).parents[2] / "pipelines" / "trades" / "goggin_hops.toml"
HOPS_CI = {"phase.hold.duration_revs": 0.1, "safety.p_fault_per_maneuver": 1e-4}
HOPS_SEEDS = (0, 1, 2)
FALL_FACTOR = 0.85  # P_T(16) < 85 % of P_T(6): CI seeds 55 % (worst seed 61 %); 10 seeds 64 %
FAR_HOPS_SHARE_MAX = 1e-6  # n = 6: non-final hops' share of P_T (measured ~1e-11, i.e. none)
NEAR_HOPS_SHARE_MIN = 0.10  # n = 20, mean share: CI seeds 58/36/70 %


def _hops_pass(n_hops: int, seed: int) -> tuple[float, float]:
    """(P_T, part of P_T from epochs before the last burn of the risk window) for one pass."""
    spec = load_trade(HOPS_TRADE)
    scn = build_scenario(spec, {**HOPS_CI, "phase.hops.n": n_hops})
    options = analysis_options(spec.analysis_model, spec.analysis)
    _, result = simulate_and_analyze(scn, seed, options)
    e = result.epochs
    burns = np.flatnonzero(e.maneuver & e.in_risk_window)
    # Goggin eq. 12 from the per-epoch eq. 11 terms; the last burn starts the hop that captures.
    total = 1.0 - float(np.prod(1.0 - e.p_ct))
    before_last = 1.0 - float(np.prod(1.0 - e.p_ct[: burns[-1]]))
    return total, before_last


@pytest.fixture(scope="module")
def hops_passes() -> dict[int, list[tuple[float, float]]]:
    return {n: [_hops_pass(n, s) for s in HOPS_SEEDS] for n in (6, 16, 20)}


@pytest.mark.slow
def test_hops_trade_total_falls_from_6_to_16_hops(hops_passes):
    mean = {n: float(np.mean([t for t, _ in runs])) for n, runs in hops_passes.items()}
    assert mean[16] < FALL_FACTOR * mean[6]
    assert mean[16] > 0.0


@pytest.mark.slow
def test_hops_near_the_os_carry_pc_only_when_small(hops_passes):
    """The rising branch's mechanism: non-final hops matter only once they end near the CHR."""
    share = {n: [part / total for total, part in runs] for n, runs in hops_passes.items()}
    assert max(share[6]) < FAR_HOPS_SHARE_MAX
    assert float(np.mean(share[20])) > NEAR_HOPS_SHARE_MIN


# RISING branch of the total itself, as a statistical statement: over the same 20 seeds, the
# mean total at n = 24 exceeds the mean at n = 18 (the flat minimum is n = 16-20) by more than
# RISE_SIGMAS standard errors of the difference. Measured: 3.16e-3 -> 3.67e-3 (+16 %),
# 2.5 standard errors; the full pipeline (half-rev hold, 20 seeds) gives 3.15e-3 at n = 19 and
# 3.7-3.8e-3 at n = 21-25. Deterministic for these seeds (the simulation is seeded); ~30 s.
RISE_SEEDS = tuple(range(20))
RISE_SIGMAS = 2.0


@pytest.mark.slow
def test_hops_trade_total_rises_again_beyond_the_minimum():
    low = np.array([_hops_pass(18, s)[0] for s in RISE_SEEDS])
    high = np.array([_hops_pass(24, s)[0] for s in RISE_SEEDS])
    stderr = np.sqrt(low.var(ddof=1) / low.size + high.var(ddof=1) / high.size)
    assert high.mean() - low.mean() > RISE_SIGMAS * stderr, (
        f"mean P_T {low.mean():.3e} (n = 18) -> {high.mean():.3e} (n = 24), stderr {stderr:.2e}"
    )
