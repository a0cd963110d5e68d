"""Optimised active safety (Breger & How eq. 15) and thruster-failure safety (eq. 23) on
pipelines/plans/breger_active.toml, a geometry in which passive safety costs fuel, so the safe
sequences must be non-zero for the plan to be both fuel-optimal and safe (in the Table 1
scenario passive safety is almost free and the optimised sequences come out zero).

Every abort is propagated independently of the planner's matrices (safe_lp_truth: cw_stm and
solve_ivp on the HCW ODE) over the whole safety horizon. The paper's trend (Table 1, eq. 24):
passive safety costs more than none; the optimised active plans have the fuel-optimal nominal
cost and a small, non-zero safety cost."""

from pathlib import Path

import numpy as np
import pytest

from rvops.guidance.safe_lp import plan
from rvops.plan.plan_file import load_problem
from tests._support.safe_lp_truth import colliding_steps

pytestmark = pytest.mark.slow  # the module's shared fixture alone takes seconds

PLAN = Path(__file__).parents[2] / "pipelines" / "plans" / "breger_active.toml"
MIP_GAP_MMPS = 1e-3  # mip_rel_gap 1e-6 of ~35 mm/s is 3.5e-5 mm/s; costs compared to 1e-3
# passive must cost measurably more than no safety: the scan found +0.22 mm/s here (Table 1:
# +0.54); 0.1 mm/s is 100 times the cost tolerance
PASSIVE_EXCESS_MIN_MMPS = 0.1
# a safe sequence counts as non-zero above this cost: 10 times the cost tolerance, and far above
# HiGHS's 1e-7 feasibility noise on the mm/s variables
NONZERO_MMPS = 0.01
SMALL_SAFETY_FRACTION = 0.1  # "very small compared to the nominal" (Table 1: 0.76 / 13.67)
MODES = ("none", "passive", "active_optimized", "thruster_failure")
NO_BURN = np.zeros((0, 3))


@pytest.fixture(scope="module")
def problem():
    return load_problem(PLAN)


@pytest.fixture(scope="module")
def results(problem):
    return {name: plan(problem, name) for name in MODES}


def test_passive_safety_costs_fuel_here(problem, results):
    none, passive = results["none"], results["passive"]
    hits = colliding_steps(problem, none, NO_BURN, problem.horizon_steps, problem.failure_steps)
    assert none.p_col > 0
    assert hits, "the fuel-optimal plan should collide after some failure"
    assert passive.nominal_cost_mmps > none.nominal_cost_mmps + PASSIVE_EXCESS_MIN_MMPS
    assert not colliding_steps(
        problem, passive, NO_BURN, problem.horizon_steps, problem.failure_steps
    )


@pytest.mark.parametrize("mode", ["active_optimized", "thruster_failure"])
def test_optimised_plans_keep_the_fuel_optimal_nominal_cost(results, mode):
    # Table 1 / sec. V: the optimised active plans cost what the unsafe fuel-optimal one does,
    # so strictly less than passive safety here, at a small but non-zero safety cost
    r, none, passive = results[mode], results["none"], results["passive"]
    assert r.nominal_cost_mmps == pytest.approx(none.nominal_cost_mmps, abs=MIP_GAP_MMPS)
    assert r.nominal_cost_mmps < passive.nominal_cost_mmps - PASSIVE_EXCESS_MIN_MMPS
    total = sum(r.safety_cost_mmps.values())
    assert NONZERO_MMPS < total < SMALL_SAFETY_FRACTION * r.nominal_cost_mmps
    assert r.p_col == 0.0


@pytest.mark.parametrize("mode", ["active_optimized", "thruster_failure"])
def test_every_safe_sequence_keeps_its_aborts_out_and_is_needed(problem, results, mode):
    r = results[mode]
    F, S = problem.failure_steps, problem.horizon_steps
    for name, dv in r.safe_dv_mps.items():
        assert colliding_steps(problem, r, dv, S, F) == [], f"{mode} [{name}]"
    # the same nominal plan with thrusters off after a failure collides: the sequences matter
    assert colliding_steps(problem, r, NO_BURN, S, F)


def test_thruster_sequences_use_only_their_direction_and_are_not_all_zero(problem, results):
    r = results["thruster_failure"]
    assert set(r.safe_dv_mps) == {"x-thruster", "y-thruster"}
    for name, axis in (("x-thruster", 0), ("y-thruster", 1)):
        dv = r.safe_dv_mps[name]
        assert dv.shape == (problem.optimized_steps, 3)
        assert np.all(np.delete(dv, axis, axis=1) == 0.0), name  # eq. 23's H_x / H_y
        assert r.safety_cost_mmps[name] == pytest.approx(np.abs(dv[:, axis]).sum() * 1e3)
    assert max(r.safety_cost_mmps.values()) > NONZERO_MMPS
