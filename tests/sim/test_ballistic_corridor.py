"""The capture corridor ``rvops simulate`` writes for a ballistic approach (a radial hop to the
target, Goggin case 1): a tube about the planned HCW arc whose radius is 3 sigma of the burn's
execution dispersion, checked against the closed-form arc and a Monte Carlo of executed burns."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rvops.dynamics import cw
from rvops.dynamics.maneuvers import sample_executed_dv
from rvops.guidance import approach
from rvops.safety.corridor import corridor_from_mapping
from rvops.sim.scenario import load_scenario
from rvops.sim.schedule import ARC_TUBE_SIGMA, build_schedule

SCENARIO = Path(__file__).resolve().parents[2] / "pipelines" / "scenarios" / "msr_ballistic.toml"


def test_the_radial_hop_to_the_target_gets_a_tube_about_its_planned_arc():
    scn = load_scenario(SCENARIO)
    schedule = build_schedule(scn)
    corridor = corridor_from_mapping(schedule.capture_corridor)
    n = scn.mean_motion_rad_s
    T = approach.half_revolution_s(n)
    hop = next(p.t_s for p in schedule.phase_starts if p.name == "hop")
    arc = np.asarray(corridor.planned_arc)
    start, end = corridor.window_s()
    assert start == arc[0, 0] == hop
    np.testing.assert_allclose(end - hop, 1.05 * T, rtol=1e-9)
    # HCW radial hop from +50 m at rest (closed form): x = (y0/4) sin(n t),
    # y = y0/2 (1 + cos(n t)), arriving at the centre after half a revolution
    tau = arc[:, 0] - hop
    np.testing.assert_allclose(arc[:, 1], 12.5 * np.sin(n * tau), atol=1e-5)
    np.testing.assert_allclose(arc[:, 2], 25.0 * (1.0 + np.cos(n * tau)), atol=1e-5)
    np.testing.assert_array_equal(arc[-1, 1:4], [0.0, 0.0, 0.0])
    # the tube: 3 sigma of the position spread of executed burns (Monte Carlo, 20,000 draws)
    x0 = np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0])
    dv = approach.cw_targeting_dv(x0, np.zeros(3), n, T)
    ex = scn.execution
    draws = sample_executed_dv(dv, ex.magnitude_sigma_frac, ex.pointing_sigma_rad, 7, 20_000)
    states = np.tile(x0, (draws.shape[0], 1))
    states[:, 3:] = draws
    r = cw.propagate_state(states[:, None, :], n, tau[None, :])[..., :3]  # (draws, rows, 3)
    spread = np.array([np.linalg.eigvalsh(np.cov(r[:, k].T))[-1] for k in range(1, tau.size)])
    np.testing.assert_allclose(arc[1:, 4], ARC_TUBE_SIGMA * np.sqrt(spread), rtol=0.03)
    assert arc[0, 4] == 0.0  # at the burn: no dispersion yet


def test_a_straight_line_approach_keeps_its_cone():
    path = SCENARIO.parent / "msr_four_hops_straight_line.toml"
    corridor = build_schedule(load_scenario(path)).capture_corridor
    assert "planned_arc" not in corridor
    assert corridor["axis_ric"] == [0.0, 1.0, 0.0]
