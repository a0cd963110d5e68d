"""PLAN.toml (docs/planning.md) → a validated :class:`PlanProblem` and the scenario-export
options; every problem is one ConfigError naming the file, the table and the key."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rvops.config.limits import (
    MAX_CHECK_SAMPLES,
    MAX_CHECK_SUBSTEPS,
    MAX_PLAN_STEPS,
    MAX_SEED,
    MAX_ZOH_SUBIMPULSES,
)
from rvops.config.table import REQUIRED, Problem, TableReader, expect_integer, expect_number, show
from rvops.config.toml_file import read_toml
from rvops.guidance.safe_discretize import THRUST_MODELS
from rvops.guidance.safe_problem import AXES, STRATEGIES, Box, PlanProblem, safety_circle_state


@dataclass(frozen=True)
class ScenarioExport:
    """[export]: how ``--scenario-out`` flies the plan in ``rvops simulate``."""

    seed: int = 1
    sensor_sigma_m: float = 0.05
    sensor_rate_hz: float = 0.1
    hardbody_radius_m: float | None = None  # None: the largest half extent of the target box
    zoh_subimpulses: int = 10  # impulses per ZOH step


@dataclass(frozen=True)
class PlanFile:
    problem: PlanProblem
    export: ScenarioExport


def load_plan(path: str | Path) -> PlanFile:
    """Read and validate PLAN.toml."""
    return plan_from_dict(read_toml(path, "plan"), source=str(path))


def load_problem(path: str | Path) -> PlanProblem:
    """The planning problem of PLAN.toml (its [export] options validated and dropped)."""
    return load_plan(path).problem


def problem_from_dict(doc: dict, source: str = "PLAN.toml") -> PlanProblem:
    return plan_from_dict(doc, source).problem


def plan_from_dict(doc: dict, source: str = "PLAN.toml") -> PlanFile:
    """Validate a parsed PLAN.toml; unknown tables and keys are errors (with a did-you-mean)."""
    top = TableReader(doc, source)
    r: dict[str, TableReader] = {}

    def table(name: str) -> TableReader:
        r[name] = top.child(name, {} if name in _OPTIONAL else REQUIRED)
        return r[name]

    base = _plan(table("plan"))
    n, steps, per_orbit = base["n_rad_s"], base["steps"], base["steps_per_orbit"]
    values = base | _initial(table("initial"), n) | _target(table("target"))
    values |= _docking(table("docking")) | _los(table("los"), steps)
    values |= _safety(table("safety"), steps, per_orbit)
    values |= _active(table("active"), per_orbit, 2 * math.pi / n / per_orbit)
    values |= _robust(table("robust")) | _solver(table("solver"))
    export = _export(top.child("export", {}))
    for reader in r.values():
        reader.finish()
    top.finish()
    problem = PlanProblem(**values)
    _check_grid_size(problem, r["safety"])
    _check_start_outside_target(problem, r["initial"])
    return PlanFile(problem, export)


_OPTIONAL = ("target", "safety", "active", "robust", "solver")


def _plan(r: TableReader) -> dict:
    steps = r.integer("steps", 20, min_value=1, max_value=MAX_PLAN_STEPS)
    return {
        "name": r.string("name", "plan"),
        "n_rad_s": r.number("mean_motion_rad_s", positive=True),
        "steps": steps,
        "steps_per_orbit": r.integer("steps_per_orbit", 20, min_value=1, max_value=MAX_PLAN_STEPS),
        "thrust_model": r.string("thrust_model", "zoh", THRUST_MODELS),
        "mass_kg": r.number("mass_kg", 45.0, positive=True),
        "max_accel_mps2": _accel_schedule(r, steps),
    }


def _accel_schedule(r: TableReader, steps: int) -> np.ndarray:
    """Per-step bounds (N,) from max_accel_mps2 (values > 0) held for max_accel_steps steps."""
    values = r.get("max_accel_mps2", _list_of(expect_number, low=0.0, low_open=True))
    counts = r.get("max_accel_steps", _list_of(expect_integer, low=1), [steps])
    if len(values) != len(counts) or sum(counts) != steps:
        r.fail(
            "max_accel_steps",
            f"expected as many entries as max_accel_mps2 ({len(values)}) summing to steps = "
            f"{steps}, got {show(list(counts))}",
        )
    return np.repeat(np.array(values, float), counts)


def _list_of(check, **bounds):
    """A check of one value or a list of values, each with ``check(v, **bounds)``."""

    def checked(value):
        items = value if isinstance(value, list) else [value]
        if not items:
            raise Problem("expected a value or a non-empty list, got []")
        try:
            return [check(v, **bounds) for v in items]
        except Problem as exc:
            raise Problem(f"{exc} (in {show(value)})") from None

    return checked


def _initial(r: TableReader, n: float) -> dict:
    if r.one_of(("state_ric", "safety_circle_rho_m")) == "state_ric":
        return {"x0": r.vector("state_ric", 6)}
    rho = r.number("safety_circle_rho_m", positive=True)
    phase = math.radians(r.number("safety_circle_phase_deg", 90.0))
    return {"x0": safety_circle_state(rho, phase, n)}


def _target(r: TableReader) -> dict:
    return {
        "target": Box(
            r.vector("center_m", 3, [0.0, 0.0, 0.0]),
            r.vector("half_extents_m", 3, [1.0, 1.0, 1.0], positive=True),
        ),
        "keepout_margin_m": r.number("keepout_margin_m", 0.1, min_value=0.0),
    }


def _docking(r: TableReader) -> dict:
    return {
        "terminal": Box(r.vector("center_m", 3), r.vector("half_extents_m", 3, positive=True)),
        "terminal_max_speed_mps": r.number("max_speed_per_axis_mps", 1e-3, positive=True),
    }


def _los(r: TableReader, steps: int) -> dict:
    axis = r.vector("axis", 3)
    if not np.linalg.norm(axis) > 0:
        r.fail("axis", f"expected a non-zero direction, got {show(axis.tolist())}")
    half_angle = r.number("half_angle_deg", 30.0, positive=True, max_value=90.0)
    return {
        "los_apex_m": r.vector("apex_m", 3),
        "los_axis": axis / np.linalg.norm(axis),
        "los_half_angle_rad": math.radians(half_angle),
        "los_first_step": r.integer("first_step", 1, min_value=0, max_value=steps),
    }


def _safety(r: TableReader, steps: int, per_orbit: int) -> dict:
    return {
        "failure_steps": _failure_steps(r, steps),
        "horizon_steps": r.integer(
            "horizon_steps", per_orbit, min_value=1, max_value=MAX_PLAN_STEPS
        ),
        "failure_probability": r.number("failure_probability", 1e-3, min_value=0.0, max_value=1.0),
        "check_substeps": r.integer(
            "check_substeps", 20, min_value=1, max_value=MAX_CHECK_SUBSTEPS
        ),
        "big_m_m": r.number("big_m_m", 1000.0, positive=True),
    }


def _failure_steps(r: TableReader, steps: int) -> tuple[int, ...]:
    """A list of steps, or {first, last} (both included), each in 0..steps-1."""
    value = r.raw("failure_steps", [])
    if isinstance(value, dict):
        span = TableReader(value, r.file, f"{r.path}.failure_steps")
        first = span.integer("first", min_value=0, max_value=steps - 1)
        last = span.integer("last", min_value=first, max_value=steps - 1)
        span.finish()
        return tuple(range(first, last + 1))
    if not isinstance(value, list):
        r.fail("failure_steps", f"expected a list of steps or {{first, last}}, got {show(value)}")
    check = _list_of(expect_integer, low=0, high=steps - 1)
    return tuple(sorted(set(r.get("failure_steps", check)))) if value else ()


def _active(r: TableReader, per_orbit: int, dt_s: float) -> dict:
    accel = r.vector("apriori_accel_mps2", 3, [-1e-6, 0.0, 0.0])
    apriori_steps = r.integer("apriori_steps", per_orbit, min_value=1, max_value=MAX_PLAN_STEPS)
    directions = r.get("thruster_directions", _list_of(_axis), ["x", "y"])
    return {
        "apriori_dv_mps": np.tile(accel * dt_s, (apriori_steps, 1)),
        "optimized_steps": r.integer("optimized_steps", 4, min_value=1, max_value=MAX_PLAN_STEPS),
        "safe_max_accel_mps2": r.number("max_accel_mps2", 1e-3, positive=True),
        "safety_cost_weight": r.number("safety_cost_weight", 1.0, min_value=0.0),
        "thruster_directions": tuple(directions),
    }


def _axis(value) -> str:
    if not isinstance(value, str) or value not in AXES:  # a TOML table is unhashable
        raise Problem(f'expected "x", "y" or "z", got {show(value)}')
    return value


def _robust(r: TableReader) -> dict:
    half_width = r.vector("velocity_half_width_mps", 3, [0.0, 0.0, 0.0], min_value=0.0)
    return {"robust_velocity_half_width_mps": half_width}


def _solver(r: TableReader) -> dict:
    time_limit = r.number("time_limit_s", 60.0, positive=True)
    return {
        "time_limit_s": time_limit,
        "mip_rel_gap": r.number("mip_rel_gap", 1e-6, min_value=0.0),
        "iteration_time_limit_s": r.number("iteration_time_limit_s", time_limit, positive=True),
        "strategy": r.string("strategy", "auto", STRATEGIES),
    }


def _export(r: TableReader) -> ScenarioExport:
    out = ScenarioExport(
        seed=r.integer("seed", 1, min_value=0, max_value=MAX_SEED),
        sensor_sigma_m=r.number("sensor_sigma_m", 0.05, positive=True),
        sensor_rate_hz=r.number("sensor_rate_hz", 0.1, positive=True),
        hardbody_radius_m=r.number("hardbody_radius_m", None, positive=True),
        zoh_subimpulses=r.integer(
            "zoh_subimpulses", 10, min_value=1, max_value=MAX_ZOH_SUBIMPULSES
        ),
    )
    r.finish()
    return out


def _check_start_outside_target(p: PlanProblem, initial: TableReader) -> None:
    """A chaser starting inside the target's box is in collision before any plan: the solver
    still returns one (the keep-out constrains the aborts, not the start)."""
    offset = np.abs(p.x0[:3] - p.target.center_m)
    if np.all(offset <= p.target.half_extents_m):
        key = "state_ric" if initial.has("state_ric") else "safety_circle_rho_m"
        initial.fail(
            key,
            f"the initial position [{', '.join(f'{v:.6g}' for v in p.x0[:3])}] m is inside the "
            f"target box (centre {p.target.center_m.tolist()} m, half extents "
            f"{p.target.half_extents_m.tolist()} m): the chaser would start in collision",
        )


def _check_grid_size(p: PlanProblem, safety: TableReader) -> None:
    """The abort check grid (every failure step x the longest abort horizon x substeps)."""
    longest = max(
        p.horizon_steps, max(len(p.apriori_dv_mps), p.optimized_steps) + p.steps_per_orbit
    )
    samples = p.steps * longest * p.check_substeps
    if samples > MAX_CHECK_SAMPLES:
        safety.fail(
            "check_substeps",
            f"the abort check grid would hold {samples} samples (steps {p.steps} x horizon "
            f"{longest} x check_substeps {p.check_substeps}), more than the limit of "
            f"{MAX_CHECK_SAMPLES}",
        )
