"""Process noise of the continuous white-acceleration model on CW dynamics.

Model: x_dot = A x + G w with A the HCW matrix (rvops.dynamics.cw.cw_matrix), G = [0; I3] and
w(t) white acceleration noise with power spectral density q I3 (q in m^2/s^3, i.e.
(m/s^2)^2 per Hz). The discrete process-noise covariance over a step dt is

    Q(dt) = integral_0^dt Phi(s) G q G^T Phi(s)^T ds                 (e.g. Bar-Shalom 2001, eq. 4.2.2-12)

computed exactly by Van Loan's method (Van Loan 1978, "Computing integrals involving the
matrix exponential", Theorem 1): with M = [[-A, q G G^T], [0, A^T]] dt and E = expm(M),
Q = E22^T E12. This holds for any dt in one step, so a 10-minute gap needs no sub-stepping.
Results are cached per (mean motion, dt, q): a filter running at a fixed rate computes Q once.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.linalg import expm

from rvops.dynamics.cw import cw_matrix, cw_stm


@lru_cache(maxsize=256)
def _van_loan(mean_motion_rad_s: float, dt_s: float, q_m2_s3: float) -> np.ndarray:
    A = cw_matrix(mean_motion_rad_s)
    GQG = np.zeros((6, 6))
    GQG[3:, 3:] = q_m2_s3 * np.eye(3)
    M = np.zeros((12, 12))
    M[:6, :6] = -A
    M[:6, 6:] = GQG
    M[6:, 6:] = A.T
    E = expm(M * dt_s)
    Q = E[6:, 6:].T @ E[:6, 6:]  # Van Loan 1978, Theorem 1: Q = F^T G with F = Phi^T
    Q = 0.5 * (Q + Q.T)
    Q.setflags(write=False)
    return Q


def white_acceleration_q(mean_motion_rad_s: float, dt_s: float, q_m2_s3: float) -> np.ndarray:
    """Discrete process-noise covariance Q(dt) (6, 6) for CW + white acceleration (module doc).

    Units: position block m^2, velocity block (m/s)^2. Read-only (cached) array; dt_s >= 0.
    """
    if q_m2_s3 == 0.0 or dt_s == 0.0:
        return np.zeros((6, 6))
    return _van_loan(float(mean_motion_rad_s), float(dt_s), float(q_m2_s3))


@lru_cache(maxsize=256)
def _cached_stm(mean_motion_rad_s: float, dt_s: float) -> np.ndarray:
    Phi = cw_stm(mean_motion_rad_s, dt_s)
    Phi.setflags(write=False)
    return Phi


def cw_transition(mean_motion_rad_s: float, dt_s: float) -> np.ndarray:
    """The HCW state-transition matrix Phi(dt) (6, 6) from rvops.dynamics.cw, cached per dt."""
    return _cached_stm(float(mean_motion_rad_s), float(dt_s))
