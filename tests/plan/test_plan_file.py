"""PLAN.toml: every bad value, unknown key or oversized setting is one ConfigError naming the
file, the table and the key; the shipped plans load unchanged."""

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest

from rvops.errors import ConfigError
from rvops.plan.plan_file import load_plan, plan_from_dict

PLANS = Path(__file__).parents[2] / "pipelines" / "plans"
TABLE1 = tomllib.loads((PLANS / "breger_table1.toml").read_text())


def _with(changes: dict) -> dict:
    doc = copy.deepcopy(TABLE1)
    for dotted, value in changes.items():
        table, _, key = dotted.partition(".")
        if key:
            doc.setdefault(table, {})[key] = value
        else:
            doc[table] = value
    return doc


def test_shipped_plans_load_with_their_export_options():
    table1 = load_plan(PLANS / "breger_table1.toml")
    p = table1.problem
    assert (p.steps, p.steps_per_orbit, p.failure_steps) == (20, 20, tuple(range(4, 20)))
    np.testing.assert_allclose(p.max_accel_mps2, [1e-3] * 17 + [1e-5] * 3)
    np.testing.assert_allclose(p.x0[:3], [-4.0, 8 * 2 * np.sin(np.pi / 3), 8 * np.sin(np.pi / 3)])
    assert table1.export.zoh_subimpulses == 10
    assert table1.export.hardbody_radius_m == 1.0
    assert load_plan(PLANS / "breger_active.toml").problem.safety_cost_weight == 0.01


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"plan.steps_per_orbit": 0}, r"\[plan\] steps_per_orbit: expected an integer from 1 to 1000, got 0"),
        ({"plan.steps": 10**9}, r"\[plan\] steps: expected an integer from 1 to 1000, got 1000000000"),
        ({"plan.stpes": 20}, r"\[plan\] stpes: unknown key; did you mean 'steps'\?"),
        ({"solvr": {"time_limit_s": 1.0}}, r"\[solvr\]: unknown table; did you mean 'solver'\?"),
        ({"export.zoh_subimpulses": 0}, r"\[export\] zoh_subimpulses: expected an integer from 1 to 1000"),
        ({"export.sensor_rate": 1.0}, r"\[export\] sensor_rate: unknown key; did you mean 'sensor_rate_hz'\?"),
        ({"safety.check_substeps": 1000, "plan.steps": 1000, "plan.max_accel_mps2": 1e-3,
          "plan.max_accel_steps": 1000, "safety.failure_steps": []},
         r"\[safety\] check_substeps: the abort check grid would hold \d+ samples"),
        ({"safety.failure_steps": [3, 25]}, r"\[safety\] failure_steps: expected an integer from 0 to 19, got 25"),
        ({"safety.failure_steps": {"first": 4}}, r"\[safety.failure_steps\] last: required key is missing"),
        ({"safety.failure_probability": 2.0}, r"\[safety\] failure_probability: expected a number in \[0, 1\]"),
        ({"plan.mean_motion_rad_s": "fast"}, r'\[plan\] mean_motion_rad_s: expected a number > 0, got "fast"'),
        ({"plan.max_accel_mps2": [1e-3, -1.0]}, r"\[plan\] max_accel_mps2: expected a number > 0, got -1\.0"),
        ({"initial.state_ric": [0, 1, 2]}, r"\[initial\]: give exactly one of state_ric, safety_circle_rho_m"),
        ({"los.axis": [0, 0, 0]}, r"\[los\] axis: expected a non-zero direction"),
        ({"los.half_angle_deg": 120.0}, r"\[los\] half_angle_deg: expected a number in \(0, 90\]"),
        ({"active.thruster_directions": ["x", "w"]}, r'\[active\] thruster_directions: expected "x", "y" or "z", got "w"'),
        ({"active.thruster_directions": ["x", {}]}, r'\[active\] thruster_directions: expected "x", "y" or "z", got \{\}'),
        ({"docking": 3}, r"\[docking\]: expected a table, got 3"),
        # a chaser starting inside the target: the solver returned an "optimal" plan
        ({"initial.safety_circle_rho_m": 1e-6},
         r"\[initial\] safety_circle_rho_m: the initial position \[-5e-07, 1\.73205e-06, "
         r"8\.66025e-07\] m is inside the target box \(centre \[0\.0, 0\.0, 0\.0\] m, half extents "
         r"\[1\.0, 1\.0, 1\.0\] m\): the chaser would start in collision"),
    ],
)  # fmt: skip
def test_bad_plan_files_name_file_table_and_key(changes, match):
    with pytest.raises(ConfigError, match=rf"^P\.toml: {match}"):
        plan_from_dict(_with(changes), source="P.toml")


def test_missing_required_table():
    doc = copy.deepcopy(TABLE1)
    del doc["los"]
    with pytest.raises(ConfigError, match=r"^P\.toml: \[los\]: required table is missing$"):
        plan_from_dict(doc, source="P.toml")
