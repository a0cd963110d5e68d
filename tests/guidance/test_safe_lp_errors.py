"""Bad plans and solver failures raise the specific rvops errors with a useful message."""

import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from rvops.errors import ConfigError, InfeasibleError, SolverError
from rvops.guidance.safe_lp import _diagnose, plan
from rvops.guidance.safe_modes import get_mode
from rvops.plan.plan_file import load_problem, problem_from_dict

PLAN = Path(__file__).parents[2] / "pipelines" / "plans" / "breger_table1.toml"


@pytest.fixture(scope="module")
def problem():
    return load_problem(PLAN)


def test_unreachable_docking_names_the_input_bounds(problem):
    # 1e-7 m/s^2 cannot cancel the safety circle's mm/s velocities within one orbit
    weak = problem.with_(max_accel_mps2=np.full(problem.steps, 1e-7))
    with pytest.raises(InfeasibleError, match="feasible only without: input_bounds"):
        plan(weak, "none")


def test_time_out_is_a_solver_error(problem):
    with pytest.raises(SolverError, match=r"time limit 0\.001 s"):
        plan(problem.with_(time_limit_s=1e-3), "passive")


def test_unknown_mode():
    with pytest.raises(ConfigError, match="unknown plan mode 'safest'"):
        get_mode("safest")


def _doc(**plan_changes):
    doc = tomllib.loads(PLAN.read_text())
    doc["plan"].update(plan_changes)
    return doc


def test_bad_thrust_model_names_file_and_key():
    with pytest.raises(
        ConfigError,
        match=r'x\.toml: \[plan\] thrust_model: expected one of "zoh", "impulsive", got "ion"',
    ):
        problem_from_dict(_doc(thrust_model="ion"), source="x.toml")


def test_accel_schedule_must_cover_the_plan():
    with pytest.raises(
        ConfigError,
        match=r"\[plan\] max_accel_steps: expected as many entries .* summing to steps = 20",
    ):
        problem_from_dict(_doc(max_accel_steps=[17, 2]), source="x.toml")


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match=r"absent\.toml: plan file not found"):
        load_problem(tmp_path / "absent.toml")


def test_the_infeasibility_diagnosis_keeps_within_the_time_limit(problem):
    # Each trial solve took the whole time_limit_s again: a 10 s plan over a 1e6 m keep-out
    # margin ran 38 s, and trials stopped by the limit were read as "not at fault".
    weak = problem.with_(max_accel_mps2=np.full(problem.steps, 1e-7))
    mode = get_mode("none")
    families = ("input_bounds", "terminal")
    with pytest.raises(InfeasibleError) as exc:
        plan(weak, mode, families=families)
    assert str(exc.value).endswith("feasible only without: input_bounds, terminal")
    spent = _diagnose(weak, mode, families, "milp", deadline=time.perf_counter() - 1.0)
    assert spent.endswith(
        "infeasible; which constraint family is at fault: not decided within time_limit_s = "
        f"{weak.time_limit_s:g} s: input_bounds, terminal"
    )
