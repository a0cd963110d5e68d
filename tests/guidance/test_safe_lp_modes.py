"""Breger & How Table 1 scenario (pipelines/plans/breger_table1.toml): every formulation mode,
checked by propagating each failure / abort trajectory independently of the MILP's matrices:
coast arcs with cw_stm, thrust arcs by integrating the HCW ODE (cw_matrix) with solve_ivp, on
a grid twice as fine as the planner's check grid, for the whole safety horizon (safe_lp_truth).

The thruster-failure mode (eq. 23) is tested on breger_active.toml (test_safe_lp_active.py):
here passive safety is almost free and its safe sequences come out zero."""

from pathlib import Path

import numpy as np
import pytest

from rvops.dynamics.cw import cw_stm
from rvops.guidance.safe_lp import plan
from rvops.guidance.safe_modes import MODES, horizon_steps, initial_state_samples
from rvops.plan.plan_file import load_problem
from tests._support.safe_lp_truth import collides, truth_abort, truth_nominal_steps

pytestmark = pytest.mark.slow  # the module's shared fixture alone takes seconds

PLAN = Path(__file__).parents[2] / "pipelines" / "plans" / "breger_table1.toml"
MIP_GAP_MMPS = 1e-3  # mip_rel_gap 1e-6 of ~15 mm/s is 1.5e-5 mm/s; costs compared to 1e-3
INVARIANCE_TOL_M = 1e-5  # eq. 16 posed as 2x + vy/n = 0 to HiGHS feasibility 1e-7 m; x ~1e4 s
TABLE_MODES = [m for m in MODES if m != "thruster_failure"]  # eq. 23: test_safe_lp_active.py
SAFE_MODES = [m for m in TABLE_MODES if m != "none"]


@pytest.fixture(scope="module")
def problem():
    return load_problem(PLAN)


@pytest.fixture(scope="module")
def results(problem):
    return {name: plan(problem, name) for name in TABLE_MODES}


def test_no_safety_plan_collides_after_some_failures(problem, results):
    r = results["none"]
    hits = [
        T
        for T in range(problem.steps)
        if collides(
            problem,
            truth_abort(problem, problem.x0, r.dv_mps, T, np.zeros((0, 3)), problem.horizon_steps)[
                0
            ],
        )
    ]
    assert r.p_col > 0
    assert hits, "the fuel-optimal plan should have a failure trajectory through the target"
    # eq. 20-21 from the independently found colliding steps: sum (1 - f)^T f
    f = problem.failure_probability
    assert r.p_col == pytest.approx(sum((1 - f) ** T * f for T in hits), rel=1e-12)
    assert set(r.colliding_failure_steps["passive"]) == set(hits)


@pytest.mark.parametrize("mode", SAFE_MODES)
def test_safe_modes_never_enter_the_target(problem, results, mode):
    r = results[mode]
    assert r.p_col == 0.0
    for seq in r.sequences:
        H = horizon_steps(problem, r.mode_spec, seq)
        for x0 in initial_state_samples(problem, r.mode_spec):
            for T in problem.failure_steps:
                pos, _ = truth_abort(problem, x0, r.dv_mps, T, r.safe_dv_mps[seq.name], H)
                assert not collides(problem, pos), f"{mode} [{seq.name}] failure at step {T}"


def test_nominal_plan_meets_docking_and_los(problem, results):
    for r in results.values():
        xs = truth_nominal_steps(problem, r.dv_mps)
        x_end = xs[-1]
        # eq. 17: inside the LOS cone at every step (the planner's pyramid is inscribed in it)
        d = xs[1:, :3] - problem.los_apex_m
        cos_angle = d @ problem.los_axis / np.linalg.norm(d, axis=1)
        assert np.all(cos_angle >= np.cos(problem.los_half_angle_rad) - 1e-9), r.mode
        assert np.all(
            np.abs(x_end[:3] - problem.terminal.center_m) <= problem.terminal.half_extents_m + 1e-6
        )
        assert np.all(np.abs(x_end[3:]) <= problem.terminal_max_speed_mps + 1e-9)
        limits = np.repeat(problem.max_accel_mps2[:, None], 3, axis=1) * problem.dt_s
        assert np.all(np.abs(r.dv_mps) <= limits * (1 + 1e-9))


def test_fuel_trends_of_table1(results):
    none, passive, optimized = results["none"], results["passive"], results["active_optimized"]
    assert passive.nominal_cost_mmps > none.nominal_cost_mmps
    assert optimized.nominal_cost_mmps <= passive.nominal_cost_mmps + MIP_GAP_MMPS
    assert optimized.nominal_cost_mmps >= none.nominal_cost_mmps - MIP_GAP_MMPS
    assert sum(optimized.safety_cost_mmps.values()) < 0.25 * optimized.nominal_cost_mmps
    inv_opt, inv_pas = results["active_optimized_invariant"], results["passive_invariant"]
    assert inv_opt.nominal_cost_mmps <= inv_pas.nominal_cost_mmps + MIP_GAP_MMPS
    assert inv_pas.nominal_cost_mmps > passive.nominal_cost_mmps
    # Table 1: the a-priori sequence is one orbit of -x thrust at 1e-6 m/s^2, 6.28 mm/s
    assert results["active_apriori"].safety_cost_mmps["apriori"] == pytest.approx(
        6.283185, rel=1e-6
    )


@pytest.mark.parametrize(
    "mode", ["passive_invariant", "active_apriori_invariant", "active_optimized_invariant"]
)
def test_invariant_aborts_end_on_closed_orbits(problem, results, mode):
    r = results[mode]
    seq = r.sequences[0]
    for T in problem.failure_steps:
        _, x_end = truth_abort(
            problem, problem.x0, r.dv_mps, T, r.safe_dv_mps[seq.name], seq.length
        )
        one_rev = cw_stm(problem.n_rad_s, 2 * np.pi / problem.n_rad_s) @ x_end  # eq. 16
        np.testing.assert_allclose(one_rev[:3], x_end[:3], atol=INVARIANCE_TOL_M)


def test_p_col_overbound_eq22(problem, results):
    # F = {4..19}: the unprotected steps are 0..3, sum (1-f)^T f = 1 - (1-f)^4
    f = problem.failure_probability
    assert results["passive"].p_col_overbound == pytest.approx(1 - (1 - f) ** 4, rel=1e-12)


def test_robust_mode_samples_the_velocity_box(problem, results):
    samples = initial_state_samples(problem, results["active_optimized_robust"].mode_spec)
    assert len(samples) == 5  # nominal + 4 corners of the (vx, vy) box
    np.testing.assert_allclose(
        np.ptp(samples[:, 3:], axis=0), 2 * problem.robust_velocity_half_width_mps
    )
