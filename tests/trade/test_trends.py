"""Trend checks: the trades reproduce the SHAPES of Goggin & Spencer 2018's exhibits (not their
numbers: the paper does not state its measurement rate, hard-body radius or fault
probabilities). CI size: CW truth + simplified model, one seed per point, sparse fixes
(0.01 Hz); the shapes were also checked at 0.05 Hz (docs/trade.md, "Reference runs").
"""

from __future__ import annotations

from pathlib import Path

import polars as pl

from rvops.trade.plots import minimum_point
from rvops.trade.runner import run_trade
from rvops.trade.spec import trade_from_dict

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


# Exhibit 7 ("first falls, then rises"): the FALLING branch is reproduced — the shorter final
# hop is captured sooner. Measured (captured runs, CW, 3 seeds, 0.02 Hz): 6.4e-3 (1 hop),
# 6.3e-3 (2), 5.9e-3 (3), 5.4e-3 (5), 5.2e-3 (7), 4.3e-3 (10); at 0.01 Hz, seed 0: 3.2e-3 (2)
# -> 2.4e-3 (10). The RISING branch (whole hops near the OS while the covariance grows) does
# NOT appear up to 10 hops in this model: the CW filter's covariance with 0.1 m fixes stays at
# the centimetre level over a hop, so hops that are not aimed at the OS keep Pc ~ 0. This test
# checks the falling branch only; docs/trade.md records the missing rise.
FALL_FACTOR = 0.9  # 10 hops at most 90 % of 2 hops (measured: 75 % at 0.01 Hz, 67 % at 0.02 Hz)


def test_hops_trade_total_falls_from_2_to_10_hops(tmp_path, local_client):
    points = _run(tmp_path, local_client, "../trades/scenarios/goggin_vbar_hops.toml",
                  {"phase.hops.n": [2, 10]})  # fmt: skip
    total = dict(zip(points["phase.hops.n"], points["total_collision_probability_mean"]))
    assert total[10] < FALL_FACTOR * total[2]
    assert total[10] > 0.0
