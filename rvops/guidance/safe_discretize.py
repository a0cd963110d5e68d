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

from rvops.dynamics.cw import cw_stm

THRUST_MODELS = ("zoh", "impulsive")


def _one_minus_cos(x: np.ndarray) -> np.ndarray:
    return 2.0 * np.sin(0.5 * x) ** 2  # no cancellation for small x


def _x_minus_sin(x: np.ndarray) -> np.ndarray:
    """x - sin(x) without cancellation: its Taylor series for |x| < 0.2, else directly."""
    x2 = x * x
    series = x * x2 / 6.0 * (1 - x2 / 20 * (1 - x2 / 42 * (1 - x2 / 72 * (1 - x2 / 110))))
    return np.where(np.abs(x) < 0.2, series, x - np.sin(x))


def zoh_input_matrix(mean_motion_rad_s: float, tau: ArrayLike) -> np.ndarray:
    """Response (..., 6, 3) at time tau (s) to a unit acceleration (m/s^2) held over [0, tau].

    B(tau) = integral_0^tau Phi(s) ds [:, 3:], the closed-form integral of the velocity columns
    of ``cw_stm`` (Breger eq. 1's B_d is B(dt)).
    """
    n = mean_motion_rad_s
    tau = np.asarray(tau, dtype=float)
    nt = n * tau
    s, omc, xms = np.sin(nt), _one_minus_cos(nt), _x_minus_sin(nt)
    B = np.zeros(tau.shape + (6, 3))
    n2 = n * n
    B[..., 0, 0] = omc / n2
    B[..., 0, 1] = 2.0 * xms / n2
    B[..., 1, 0] = -2.0 * xms / n2
    B[..., 1, 1] = (4.0 * omc - 1.5 * nt * nt) / n2
    B[..., 2, 2] = omc / n2
    B[..., 3, 0] = s / n
    B[..., 3, 1] = 2.0 * omc / n
    B[..., 4, 0] = -2.0 * omc / n
    B[..., 4, 1] = (4.0 * s - 3.0 * nt) / n
    B[..., 5, 2] = s / n
    return B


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
        burn = zoh_input_matrix(n, np.clip(tau, 0.0, dt)) / dt
        R = cw_stm(n, np.maximum(tau - dt, 0.0)) @ burn
    return np.where((tau > 0.0)[..., None, None], R, 0.0)


def discrete_system(
    mean_motion_rad_s: float, dt: float, model: str
) -> tuple[np.ndarray, np.ndarray]:
    """(A_d, B_d) of eq. 1, x_{k+1} = A_d x_k + B_d dv_k, with dv_k the step delta-v (m/s)."""
    return cw_stm(mean_motion_rad_s, dt), input_response(mean_motion_rad_s, dt, dt, model)


def convolution_matrix(mean_motion_rad_s: float, dt: float, k: int, model: str) -> np.ndarray:
    """Gamma_k of eq. 4-5, (6, 3k): [A^{k-1} B, ..., A B, B] acting on [dv_0; ...; dv_{k-1}]."""
    i = np.arange(k)
    blocks = input_response(mean_motion_rad_s, dt, (k - i) * dt, model)  # block i = A^{k-1-i} B_d
    return np.concatenate(list(blocks), axis=1) if k else np.zeros((6, 0))
