"""The time update through the pass's world: relative states propagated with the world's own
deterministic dynamics (docs/filters.md, "World time update").

A simulated pass states its truth model (``rvops.run``: HCW, or nonlinear two-body [+ J2]
[+ drag]) and a real pass is taken as two-body + J2 of its body (rvops.telemetry.world).
A filter that propagates its mean with that model has nothing deterministic left unmodelled;
its process noise is the budget of the world against itself (zero) plus the configured
``unmodelled_accel_mps2`` (rvops.estimation.acceleration_budget).

- ``cw`` world: the closed-form HCW transition (rvops.dynamics.cw.cw_stm).
- ``nonlinear`` world: the deputies and the chief as one Encke system with the world's
  gravity (two-body [+ J2]) and drag, fixed-step RK4 (rvops.estimation.relative_dynamics),
  the chief on its reference trajectory ``orbit.chief_state_at`` with the same forces.

``world_transition`` gives the extended Kalman filter's time update: the mean through the
nonlinear model and its Jacobian (the state-transition matrix of the linearised world
dynamics along the mean) by forward differences, all 7 states in one vectorised propagation.
The steps (1 m, 1 mm/s) keep the truncation error (the second-order gravity term,
~ (n^2 / a) step dt^2) and the rounding of the Encke differences below 1e-10 of the matrix
entries; tests/estimation/test_world_dynamics.py checks both against DOP853 integrations.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rvops.bodies import ChiefOrbit
from rvops.dynamics.orbit import chief_state_at
from rvops.estimation.acceleration_budget import Dynamics
from rvops.estimation.process_noise import cw_transition
from rvops.estimation.relative_dynamics import DEFAULT_MAX_STEP_S, propagate_relative_states

# forward-difference steps of the Jacobian: position m, velocity m/s (module doc)
JACOBIAN_STEPS = np.array([1.0, 1.0, 1.0, 1e-3, 1e-3, 1e-3])
_JACOBIAN_OFFSETS = np.vstack([np.zeros(6), np.diag(JACOBIAN_STEPS)])  # x, then x + step_i e_i


@dataclass(frozen=True, eq=False)
class WorldPropagation:
    """The world a filter's time update propagates in: its chief and its dynamics."""

    chief: ChiefOrbit
    world: Dynamics
    max_step_s: float = DEFAULT_MAX_STEP_S
    # chief states of the epochs announced by ``expect``: time s -> (6,)
    _expected: dict = field(default_factory=dict, init=False, repr=False)

    def expect(self, t_s: np.ndarray) -> None:
        """Compute the chief's states at the epochs ``t_s`` (N,) the next time updates will
        reach, in one vectorised call (replacing the previous ones)."""
        t = np.unique(np.asarray(t_s, dtype=float))
        self._expected.clear()
        if self.world.kind != "cw" and t.size:
            states = chief_state_at(self.chief, t, self.world.j2, self.world.drag)
            self._expected.update(zip(t.tolist(), states, strict=True))

    def chief_state(self, t_s: float) -> np.ndarray:
        """The chief's inertial state (6,) at ``t_s`` under the world's forces."""
        state = self._expected.get(float(t_s))
        if state is not None:
            return state
        return chief_state_at(self.chief, float(t_s), self.world.j2, self.world.drag)

    def propagate(
        self, states: np.ndarray, dt_s: float, chief_t0: np.ndarray, chief_t1: np.ndarray
    ) -> np.ndarray:
        """Relative RIC states (K, 6) after ``dt_s`` of ``states`` (K, 6); the chief's states at
        both ends (``chief_state``) define the RIC frames (unused in an HCW world)."""
        states = np.asarray(states, dtype=float)
        if self.world.kind == "cw":
            return states @ cw_transition(self.chief.mean_motion_rad_s, dt_s).T
        return propagate_relative_states(
            self.chief.body, chief_t0, chief_t1, states, dt_s, self.world.j2,
            self.max_step_s, drag=self.world.drag,
        )  # fmt: skip

    def transition(
        self, x: np.ndarray, dt_s: float, chief_t0: np.ndarray, chief_t1: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The mean x (6,) after ``dt_s`` and the Jacobian Phi (6, 6) of the map at x (module
        doc): exact in an HCW world, forward differences otherwise."""
        if self.world.kind == "cw":
            Phi = cw_transition(self.chief.mean_motion_rad_s, dt_s)
            return Phi @ x, Phi
        X = np.asarray(x, dtype=float) + _JACOBIAN_OFFSETS
        Y = self.propagate(X, dt_s, chief_t0, chief_t1)
        Phi = ((Y[1:] - Y[0]) / JACOBIAN_STEPS[:, None]).T
        return Y[0], Phi
