"""The Breger-How planning problem: scenario geometry and parameters (PLAN.toml is read by
``rvops.plan.plan_file``).

Everything is in RIC (= Breger's LVLH of eq. 2) and SI units. See docs/planning.md for the
file format and the choice of the Table 1 initial condition (the paper does not print it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True)
class Box:
    """Axis-aligned box in RIC position space: centre (3,) and half extents (3,), metres."""

    center_m: np.ndarray
    half_extents_m: np.ndarray

    def inflated(self, margin_m: float) -> Box:
        return Box(self.center_m, self.half_extents_m + margin_m)

    def contains(self, r: ArrayLike) -> np.ndarray:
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
    strategy: str = "auto"  # [solver].strategy, see rvops.guidance.safe_lp.plan

    @property
    def dt_s(self) -> float:
        return 2.0 * math.pi / self.n_rad_s / self.steps_per_orbit

    def with_(self, **changes: Any) -> PlanProblem:
        return replace(self, **changes)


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


STRATEGIES = ("auto", "milp", "milp_incumbent", "fixed_faces")
