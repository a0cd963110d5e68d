"""Discrete HCW dynamics for the Breger-How planner (Breger & How, eq. 1-5), in RIC.

Breger's LVLH axes (eq. 2: x radial, y in-track, z cross-track, origin at the target) are
exactly rvops' RIC axes, so no frame conversion is needed anywhere in the planner.

Two input models, both with one input per step of length dt:
- ``"zoh"``: a constant acceleration held over the whole step (zero-order hold, the usual
  digital-control B_d of Breger's ref. 22); the paper's acceleration bounds and its a-priori
  "constant thrusting at 1e-6 m/s^2 for an orbit" (cost 6.28 mm/s, Table 1) fit this model.
- ``"impulsive"``: a velocity impulse at the start of the step.

Inputs are expressed as the step's delta-v (m/s): acceleration = delta-v / dt for ZOH, so the
fuel cost of eq. 6 is the same number (sum of |delta-v| components) for both models.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rvops.dynamics.cw import constant_acceleration_response, cw_stm

THRUST_MODELS = ("zoh", "impulsive")


def input_response(mean_motion_rad_s: float, dt: float, tau: ArrayLike, model: str) -> np.ndarray:
    """State response (..., 6, 3) at time tau after the start of a step, per m/s of step delta-v.

    Zero for tau <= 0 (the input has not started). ZOH: B(tau)/dt while the burn lasts and
    Phi(tau - dt) B(dt)/dt after it; impulsive: Phi(tau)[:, 3:] for tau > 0.
    """
    n = mean_motion_rad_s
    tau = np.asarray(tau, dtype=float)
    if model == "impulsive":
        R = cw_stm(n, np.maximum(tau, 0.0))[..., :, 3:]
    else:
        burn = constant_acceleration_response(n, np.clip(tau, 0.0, dt)) / dt
        R = cw_stm(n, np.maximum(tau - dt, 0.0)) @ burn
    return np.where((tau > 0.0)[..., None, None], R, 0.0)
