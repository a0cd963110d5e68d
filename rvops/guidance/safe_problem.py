"""The Breger-How planning problem: scenario geometry and parameters, read from PLAN.toml.

Everything is in RIC (= Breger's LVLH of eq. 2) and SI units. See docs/planning.md for the
file format and the choice of the Table 1 initial condition (the paper does not print it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from rvops.errors import ConfigError
from rvops.guidance.safe_discretize import THRUST_MODELS

AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class Box:
    """Axis-aligned box in RIC position space: centre (3,) and half extents (3,), metres."""

    center_m: np.ndarray
    half_extents_m: np.ndarray

    def inflated(self, margin_m: float) -> Box:
        return Box(self.center_m, self.half_extents_m + margin_m)

    def contains(self, r) -> np.ndarray:
        """True where the (..., 3) positions are strictly inside the box."""
        d = np.abs(np.asarray(r, float) - self.center_m)
        return np.all(d < self.half_extents_m, axis=-1)

    def faces(self) -> tuple[np.ndarray, np.ndarray]:
        """Outward normals a (6, 3) and offsets b (6,): outside face f  <=>  a_f . r >= b_f."""
        a = np.concatenate([np.eye(3), -np.eye(3)])
        b = np.concatenate(
            [self.center_m + self.half_extents_m, -(self.center_m - self.half_extents_m)]
        )
        return a, b


@dataclass(frozen=True)
class PlanProblem:
    """All inputs of eq. 19 and of the safety extensions (eq. 13-16, 23, sec. V.A)."""

    name: str
    n_rad_s: float
    steps: int  # N, steps in the nominal plan
    steps_per_orbit: int  # N_o
    thrust_model: str
    mass_kg: float
    max_accel_mps2: np.ndarray  # (N,) per-step bound, eq. 11
    x0: np.ndarray  # (6,) initial RIC state
    target: Box  # the target's occupied region T_k (eq. 14)
    keepout_margin_m: float  # added to the target box in the MILP (between-sample clearance)
    terminal: Box  # eq. 18, position part
    terminal_max_speed_mps: float  # eq. 18, |v_i| per axis at docking
    los_apex_m: np.ndarray  # eq. 17: pyramid approximation of the LOS cone
    los_axis: np.ndarray  # unit vector along the cone
    los_half_angle_rad: float
    los_first_step: int
    failure_steps: tuple[int, ...]  # F
    horizon_steps: int  # S
    failure_probability: float  # f, eq. 21
    check_substeps: int  # samples per step when checking abort trajectories between steps
    big_m_m: float  # M of eq. 9
    apriori_dv_mps: np.ndarray  # (N_s, 3) a-priori safe sequence, per-step delta-v
    optimized_steps: int  # N_s for eq. 15 / eq. 23
    safe_max_accel_mps2: float
    safety_cost_weight: float
    thruster_directions: tuple[str, ...]
    robust_velocity_half_width_mps: np.ndarray  # (3,), sec. V.A initial-velocity uncertainty
    time_limit_s: float
    mip_rel_gap: float
    iteration_time_limit_s: float  # per MILP solve, strategy milp_incumbent (robust mode)
    export: dict = field(default_factory=dict)
    strategy: str = "auto"  # [solver].strategy, see rvops.guidance.safe_lp.plan

    @property
    def dt_s(self) -> float:
        return 2.0 * math.pi / self.n_rad_s / self.steps_per_orbit

    def with_(self, **changes) -> PlanProblem:
        return replace(self, **changes)


def _get(table: dict, key: str, where: str, default=None, required: bool = False):
    if key not in table:
        if required:
            raise ConfigError(f"{where}: missing required key '{key}'")
        return default
    return table[key]


def _vec(value, size: int, where: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: expected {size} finite numbers, got {value!r}")
    return arr


def _positive(value, where: str) -> float:
    if not isinstance(value, int | float) or not value > 0 or not math.isfinite(value):
        raise ConfigError(f"{where}: expected a positive number, got {value!r}")
    return float(value)


def safety_circle_state(rho_m: float, phase_rad: float, n: float) -> np.ndarray:
    """The drift-free HCW safety circle (Breger sec. IV.A, after Naasz 2004), as defined in
    docs/scenario-format.md: with th = n t + phase,

    x = -rho cos th, y = 2 rho sin th, z = rho sin th (and their time derivatives),

    so x^2 + z^2 = rho^2: the chaser stays rho away from the V-bar and never drifts (vy = -2 n x).
    """
    c, s = math.cos(phase_rad), math.sin(phase_rad)
    return np.array(
        [-rho_m * c, 2 * rho_m * s, rho_m * s, rho_m * n * s, 2 * rho_m * n * c, rho_m * n * c]
    )


def _initial_state(table: dict, n: float, where: str) -> np.ndarray:
    if "state_ric" in table:
        return _vec(table["state_ric"], 6, f"{where}.state_ric")
    rho = _positive(_get(table, "safety_circle_rho_m", where, required=True), where + ".rho")
    phase = math.radians(float(_get(table, "safety_circle_phase_deg", where, 90.0)))
    return safety_circle_state(rho, phase, n)


def _accel_schedule(table: dict, steps: int, where: str) -> np.ndarray:
    values = _get(table, "max_accel_mps2", where, required=True)
    counts = _get(table, "max_accel_steps", where, [steps])
    values = np.atleast_1d(np.asarray(values, float))
    counts = np.atleast_1d(np.asarray(counts, int))
    if values.shape != counts.shape or counts.sum() != steps or np.any(values <= 0):
        raise ConfigError(
            f"{where}: max_accel_mps2 {values.tolist()} and max_accel_steps {counts.tolist()} "
            f"must have equal lengths, positive values and steps summing to {steps}"
        )
    return np.repeat(values, counts)


STRATEGIES = ("auto", "milp", "milp_incumbent", "fixed_faces")


def _strategy(value, where: str) -> str:
    if value not in STRATEGIES:
        raise ConfigError(f"{where}: expected one of {', '.join(STRATEGIES)}, got {value!r}")
    return value


def _failure_steps(value, steps: int, where: str) -> tuple[int, ...]:
    if isinstance(value, dict):
        value = list(range(int(value["first"]), int(value["last"]) + 1))
    out = tuple(int(v) for v in value)
    if any(not 0 <= v < steps for v in out):
        raise ConfigError(f"{where}.failure_steps: every step must lie in 0..{steps - 1}")
    return tuple(sorted(set(out)))


def problem_from_dict(doc: dict, source: str = "PLAN.toml") -> PlanProblem:
    """Build a PlanProblem from a parsed PLAN.toml; ConfigError names the file and key."""
    plan = _get(doc, "plan", source, required=True)
    w = f"{source} [plan]"
    n = _positive(_get(plan, "mean_motion_rad_s", w, required=True), w + ".mean_motion_rad_s")
    steps = int(_get(plan, "steps", w, 20))
    per_orbit = int(_get(plan, "steps_per_orbit", w, 20))
    model = _get(plan, "thrust_model", w, "zoh")
    if model not in THRUST_MODELS:
        raise ConfigError(f"{w}.thrust_model: expected one of {THRUST_MODELS}, got {model!r}")
    tgt = _get(doc, "target", source, {})
    dock = _get(doc, "docking", source, required=True)
    los = _get(doc, "los", source, required=True)
    saf = _get(doc, "safety", source, {})
    act = _get(doc, "active", source, {})
    rob = _get(doc, "robust", source, {})
    sol = _get(doc, "solver", source, {})
    axis = _vec(_get(los, "axis", f"{source} [los]", required=True), 3, f"{source} [los].axis")
    apriori_accel = _vec(act.get("apriori_accel_mps2", [-1e-6, 0, 0]), 3, f"{source} [active]")
    apriori_steps = int(act.get("apriori_steps", per_orbit))
    dt = 2 * math.pi / n / per_orbit
    directions = tuple(act.get("thruster_directions", ["x", "y"]))
    if any(d not in AXES for d in directions):
        raise ConfigError(f"{source} [active].thruster_directions: use 'x', 'y', 'z'")
    return PlanProblem(
        name=str(_get(plan, "name", w, "plan")),
        n_rad_s=n,
        steps=steps,
        steps_per_orbit=per_orbit,
        thrust_model=model,
        mass_kg=_positive(_get(plan, "mass_kg", w, 45.0), w + ".mass_kg"),
        max_accel_mps2=_accel_schedule(plan, steps, w),
        x0=_initial_state(_get(doc, "initial", source, required=True), n, f"{source} [initial]"),
        target=Box(
            _vec(tgt.get("center_m", [0, 0, 0]), 3, f"{source} [target].center_m"),
            _vec(tgt.get("half_extents_m", [1, 1, 1]), 3, f"{source} [target].half_extents_m"),
        ),
        keepout_margin_m=float(tgt.get("keepout_margin_m", 0.1)),
        terminal=Box(
            _vec(_get(dock, "center_m", "[docking]", required=True), 3, "[docking].center_m"),
            _vec(_get(dock, "half_extents_m", "[docking]", required=True), 3, "[docking]"),
        ),
        terminal_max_speed_mps=_positive(dock.get("max_speed_per_axis_mps", 1e-3), "[docking]"),
        los_apex_m=_vec(_get(los, "apex_m", "[los]", required=True), 3, f"{source} [los]"),
        los_axis=axis / np.linalg.norm(axis),
        los_half_angle_rad=math.radians(_positive(los.get("half_angle_deg", 30.0), "[los]")),
        los_first_step=int(los.get("first_step", 1)),
        failure_steps=_failure_steps(saf.get("failure_steps", []), steps, f"{source} [safety]"),
        horizon_steps=int(saf.get("horizon_steps", per_orbit)),
        failure_probability=float(saf.get("failure_probability", 1e-3)),
        check_substeps=int(saf.get("check_substeps", 20)),
        big_m_m=_positive(saf.get("big_m_m", 1000.0), f"{source} [safety].big_m_m"),
        apriori_dv_mps=np.tile(apriori_accel * dt, (apriori_steps, 1)),
        optimized_steps=int(act.get("optimized_steps", 4)),
        safe_max_accel_mps2=_positive(act.get("max_accel_mps2", 1e-3), "[active]"),
        safety_cost_weight=float(act.get("safety_cost_weight", 1.0)),
        thruster_directions=directions,
        robust_velocity_half_width_mps=_vec(
            rob.get("velocity_half_width_mps", [0, 0, 0]), 3, f"{source} [robust]"
        ),
        time_limit_s=_positive(sol.get("time_limit_s", 60.0), f"{source} [solver]"),
        mip_rel_gap=float(sol.get("mip_rel_gap", 1e-6)),
        iteration_time_limit_s=_positive(
            sol.get("iteration_time_limit_s", sol.get("time_limit_s", 60.0)),
            f"{source} [solver].iteration_time_limit_s",
        ),
        export=dict(_get(doc, "export", source, {})),
        strategy=_strategy(sol.get("strategy", "auto"), f"{source} [solver].strategy"),
    )


def load_problem(path) -> PlanProblem:
    """Read PLAN.toml; ConfigError names the file for unreadable or invalid content."""
    import tomllib
    from pathlib import Path

    path = Path(path)
    try:
        doc = tomllib.loads(path.read_text())
    except FileNotFoundError as exc:
        raise ConfigError(f"{path}: no such plan file") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from exc
    return problem_from_dict(doc, source=path.name)
