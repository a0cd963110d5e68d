"""Planned capture on Goggin & Spencer's four hops + straight line (case study 2), over 10
seeds: inside the planned capture corridor the state is FINAL_APPROACH (a
collision course is expected), so there is no ABORT and no abort recommendation there, and
every seed that docks ends CAPTURED (the estimate with its uncertainty, not a last fix at
2.03 m against a 2 m sphere)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rvops.replay.analyze import analyze_records
from rvops.replay.config import AnalysisConfig
from rvops.replay.options import AnalysisOptions
from rvops.sim.scenario import load_scenario
from rvops.sim.simulate import simulate

SCENARIO = (
    Path(__file__).resolve().parents[2]
    / "pipelines"
    / "scenarios"
    / "msr_four_hops_straight_line.toml"
)
SEEDS = range(1, 11)
# One-rev horizon as Goggin; 200 grid points (37 s steps) to keep 10 passes within budget.
OPTIONS = AnalysisOptions(config=AnalysisConfig(grid_points=200))


@pytest.mark.slow
@pytest.mark.parametrize("seed", SEEDS)
def test_final_approach_has_no_abort_and_a_docking_ends_captured(seed):
    sim = simulate(load_scenario(SCENARIO), seed=seed)
    result = analyze_records(sim.metadata, sim.records, OPTIONS)
    e = result.epochs
    state = e.state.astype(str)
    corridor = e.in_corridor
    assert corridor.any()
    assert not np.any(np.isin(state, ["WARNING", "ABORT"])), np.unique(state)
    assert result.aborts == []
    assert set(state[corridor]) <= {"FINAL_APPROACH", "CAPTURED", "NAV_DEGRADED"}
    docked = any(ev.kind == "capture" for ev in sim.events)
    if docked:
        assert state[-1] == "CAPTURED", (seed, e.range_m[-1])
    # the total collision probability still counts the corridor epochs (Goggin), up to
    # the capture and not beyond, even where the last estimate stays outside the sphere
    assert e.in_risk_window[corridor & (state == "FINAL_APPROACH")].all()
    assert not e.in_risk_window[state == "CAPTURED"].any()
    assert e.p_ct[corridor].sum() > 0.0


BALLISTIC = SCENARIO.parent / "msr_ballistic.toml"


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 2, 3])  # 0 misses the 2 m sphere, 2 and 3 dock
def test_a_planned_ballistic_approach_is_final_approach_without_abort(seed):
    sim = simulate(load_scenario(BALLISTIC), seed=seed)
    result = analyze_records(sim.metadata, sim.records, OPTIONS)
    e = result.epochs
    state = e.state.astype(str)
    start, end = (
        sim.metadata.capture_corridor["planned_arc"][0][0],
        sim.metadata.capture_corridor["end_s"],
    )
    planned = (e.t_s >= start) & (e.t_s <= end) & (state != "CAPTURED")
    assert planned.any()
    assert e.in_corridor[planned].all()  # the estimate follows the plan: the tube holds it
    assert set(state[planned]) <= {"FINAL_APPROACH", "NAV_DEGRADED"}, np.unique(state[planned])
    assert not np.any(np.isin(state[e.t_s <= end], ["WARNING", "ABORT"]))
    assert result.aborts == []
    if any(ev.kind == "capture" for ev in sim.events):
        assert state[-1] == "CAPTURED", (seed, e.range_m[-1])
    assert e.p_ct[planned].sum() > 0.0  # Goggin's total still counts the approach
