"""Hill-Clohessy-Wiltshire (HCW) relative motion about a circular chief, in RIC.

Closed-form state-transition matrix (Clohessy & Wiltshire 1960; Fehse 2003 eq. 3.25-3.28),
propagation of states and covariances to whole time grids in one call, the response to a held
constant acceleration, two-impulse targeting and the radial-impulse hop used for Goggin's V-bar
hops.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import InputError


def cw_stm(mean_motion_rad_s: ArrayLike, t: ArrayLike) -> np.ndarray:
    """HCW state-transition matrix Phi(t) of shape (..., 6, 6); the mean motion n (rad/s) and t
    (s) broadcast.

    x = [x, y, z, vx, vy, vz] in RIC (x radial, y in-track, z cross-track).
    """
    n, t = np.broadcast_arrays(
        np.asarray(mean_motion_rad_s, dtype=float), np.asarray(t, dtype=float)
    )
    if not np.all(n > 0):
        raise InputError("cw_stm: mean motion n must be > 0 rad/s (a bound chief orbit)")
    nt = n * t
    s, c = np.sin(nt), np.cos(nt)
    Phi = np.zeros(n.shape + (6, 6))
    Phi[..., 0, 0] = 4.0 - 3.0 * c
    Phi[..., 0, 3] = s / n
    Phi[..., 0, 4] = 2.0 * (1.0 - c) / n
    Phi[..., 1, 0] = 6.0 * (s - nt)
    Phi[..., 1, 1] = 1.0
    Phi[..., 1, 3] = -2.0 * (1.0 - c) / n
    Phi[..., 1, 4] = (4.0 * s - 3.0 * nt) / n
    Phi[..., 2, 2] = c
    Phi[..., 2, 5] = s / n
    Phi[..., 3, 0] = 3.0 * n * s
    Phi[..., 3, 3] = c
    Phi[..., 3, 4] = 2.0 * s
    Phi[..., 4, 0] = -6.0 * n * (1.0 - c)
    Phi[..., 4, 3] = -2.0 * s
    Phi[..., 4, 4] = 4.0 * c - 3.0
    Phi[..., 5, 2] = -n * s
    Phi[..., 5, 5] = c
    return Phi


def cw_matrix(mean_motion_rad_s: float) -> np.ndarray:
    """The HCW system matrix A (6, 6): x_dot = A x."""
    n = mean_motion_rad_s
    A = np.zeros((6, 6))
    A[0:3, 3:6] = np.eye(3)
    A[3, 0] = 3.0 * n * n
    A[3, 4] = 2.0 * n
    A[4, 3] = -2.0 * n
    A[5, 2] = -n * n
    return A


def _one_minus_cos(x: np.ndarray) -> np.ndarray:
    return 2.0 * np.sin(0.5 * x) ** 2  # no cancellation for small x


def _x_minus_sin(x: np.ndarray) -> np.ndarray:
    """x - sin(x) without cancellation: its Taylor series for |x| < 0.2, else directly."""
    x2 = x * x
    series = x * x2 / 6.0 * (1 - x2 / 20 * (1 - x2 / 42 * (1 - x2 / 72 * (1 - x2 / 110))))
    return np.where(np.abs(x) < 0.2, series, x - np.sin(x))


def constant_acceleration_response(mean_motion_rad_s: float, tau: ArrayLike) -> np.ndarray:
    """Response (..., 6, 3) at time tau (s) to a unit acceleration (m/s^2) held over [0, tau].

    B(tau) = integral_0^tau Phi(s) ds [:, 3:], the closed-form integral of the velocity columns
    of ``cw_stm``: the zero-order-hold input matrix (Breger eq. 1's B_d is B(dt)) and the
    state change from a constant acceleration.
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


def propagate_state(x0: ArrayLike, mean_motion_rad_s: ArrayLike, t: ArrayLike) -> np.ndarray:
    """States on a time grid: x(t) = Phi(t) x0. x0 (..., 6) broadcasts against t's shape.

    For one state and a grid t (T,), the result is (T, 6); for states (B, 6) use t (B, T)
    or x0[:, None, :] with t (T,) to get (B, T, 6).
    """
    return np.einsum("...ij,...j->...i", cw_stm(mean_motion_rad_s, t), np.asarray(x0, dtype=float))


def propagate_covariance(P0: ArrayLike, mean_motion_rad_s: ArrayLike, t: ArrayLike) -> np.ndarray:
    """Covariances on a time grid: P(t) = Phi(t) P0 Phi(t)^T, broadcast like propagate_state."""
    Phi = cw_stm(mean_motion_rad_s, t)
    return Phi @ np.asarray(P0, dtype=float) @ np.swapaxes(Phi, -1, -2)


def two_impulse_transfer(
    x0: ArrayLike, r1: ArrayLike, mean_motion_rad_s: float, T: float, v1: ArrayLike | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Delta-v pair to go from state x0 (6,) to position r1 (3,) in time T, arriving with v1.

    Returns (dv_start, dv_arrival), each (3,). v1 defaults to zero (stop at r1). Undefined
    where Phi_rv(T) is singular (T a multiple of the period for the in-plane block).
    """
    x0 = np.asarray(x0, dtype=float)
    Phi = cw_stm(mean_motion_rad_s, T)
    Prr, Prv = Phi[:3, :3], Phi[:3, 3:]
    Pvr, Pvv = Phi[3:, :3], Phi[3:, 3:]
    v0_needed = np.linalg.solve(Prv, np.asarray(r1, float) - Prr @ x0[:3])
    v_arrive = Pvr @ x0[:3] + Pvv @ v0_needed
    v1 = np.zeros(3) if v1 is None else np.asarray(v1, dtype=float)
    return v0_needed - x0[3:], v1 - v_arrive


def radial_hop_dv(dy_m: ArrayLike, mean_motion_rad_s: float) -> np.ndarray:
    """Radial impulse that moves a V-bar point by dy_m in-track in half a revolution.

    From Phi: y(pi/n) = y0 - 4 dvx / n, so dvx = -n dy / 4 (Fehse 2003, sec. 3.3.2).
    The same impulse, applied again on arrival, stops the motion (vx(pi/n) = -dvx, vy = 0).
    """
    return -np.asarray(mean_motion_rad_s * np.asarray(dy_m, float) / 4.0)
