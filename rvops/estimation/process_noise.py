"""Process noise on CW dynamics: white acceleration per RIC axis, its PSD fixed or derived each
time update from an unmodelled-acceleration budget (rvops.estimation.acceleration_budget).

Model: x_dot = A x + G w with A the HCW matrix (rvops.dynamics.cw.cw_matrix), G = [0; I3] and
w(t) white acceleration noise with power spectral density diag(q) (q in m^2/s^3, i.e.
(m/s^2)^2 per Hz, per RIC axis). The discrete process-noise covariance over a step dt is

    Q(dt) = integral_0^dt Phi(s) G diag(q) G^T Phi(s)^T ds = sum_i q_i Q_i(dt)   (Bar-Shalom 2001, eq. 4.2.2-12)

with Q_i the unit-PSD covariance of axis i, computed exactly by Van Loan's method (Van Loan
1978, "Computing integrals involving the matrix exponential", Theorem 1): with
M = [[-A, G e_i e_i^T G^T], [0, A^T]] dt and E = expm(M), Q_i = E22^T E12. This holds for any
dt in one step (a 10-minute gap needs no sub-stepping); Q_i are cached per (n, dt).

The unmodelled accelerations of a filter are not white: they follow the orbit (a period is
longer than the filter's memory) and are the same on every pass through the same geometry.
The white-noise PSD that keeps the filter consistent under such a slowly varying acceleration
of RMS sigma_a follows from the steady-state filter of one axis (position fixes of variance
sigma_m^2 every T, i.e. measurement PSD r = sigma_m^2 T; a double integrator on the filter's
time scale, valid while its bandwidth (q / r)^(1/4) exceeds the mean motion). Its steady-state
covariance (Kalman-Bucy, algebraic Riccati equation) is

    P = r [[sqrt2 u, u^2], [u^2, sqrt2 u^3]],   u = (q / r)^(1/4),   gains K = (sqrt2 u, u^2)

so measurement noise alone fills 1 of the axis's 2 NEES degrees of freedom and the white
noise the model assumes the other 1. A constant acceleration a leaves the steady-state lag
b = (a / u^2, sqrt2 a / u) (the error dynamics' equilibrium), whose NEES is
b^T P^-1 b = sqrt2 a^2 / (r u^5). Setting it to the 1 degree of freedom it must fill,

    q = 2^(2/5) sigma_a^(8/5) r^(1/5)                                                 (PSD)

(for sigma_a = 1.2e-7 m/s^2, sigma_m = 0.1 m, T = 10 s: q = 7e-12 m^2/s^3). Over a long gap
the unmodelled acceleration acts as a constant, not as white noise: every step also adds the
covariance of an unknown constant acceleration of RMS sigma_a over the step,
sum_i sigma_i^2 g_i g_i^T with g_i = integral_0^dt Phi(s) G e_i ds (1/50 of the white term
at a 10-s fix interval, dominant beyond the filter's memory).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike
from scipy.linalg import expm

from rvops.dynamics.cw import constant_acceleration_response, cw_matrix, cw_stm
from rvops.errors import ConfigError
from rvops.estimation.acceleration_budget import AccelerationBudget

_EMPTY = np.zeros((6, 6))
_EMPTY.setflags(write=False)


def van_loan(
    A: np.ndarray, W: np.ndarray, dt_s: float, orders: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Transition Phi = expm(A dt) and process-noise covariance
    Q = integral_0^dt Phi(s) W Phi(s)^T ds of x_dot = A x + w, E[w w^T] = W delta (both (n, n)),
    exact for any dt (Van Loan 1978, Theorem 1: E = expm([[-A, W], [0, A^T]] dt),
    Phi = E22^T, Q = E22^T E12). ``orders`` (n,): each state's time-derivative order
    (0 position, 1 velocity, 2 acceleration); the states are then scaled by dt^order before
    the exponential, and W to unit size, so that position (~dt^5 W) and acceleration (~dt W)
    variances keep their relative precision (unscaled, expm loses ~1e-5 of the position
    block of the Gauss-Markov system at dt = 3000 s). Without ``orders`` nothing is scaled
    (the white-noise Q_i below: 3e-12 relative at 600 s, 1.5e-9 at 3000 s against quadrature)."""
    n = A.shape[0]
    d, w = np.ones(n), 1.0
    Ws = W
    if orders is not None:
        d = float(dt_s) ** np.asarray(orders, dtype=float)
        Ws = d[:, None] * W * d[None, :]
        w = float(np.abs(Ws).max()) * dt_s or 1.0  # Q is linear in W: scale it to O(1) too
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -(d[:, None] * A / d[None, :])
    M[:n, n:] = Ws / w
    M[n:, n:] = -M[:n, :n].T
    E = expm(M * dt_s)
    Phi = E[n:, n:].T
    Q = (Phi @ E[:n, n:]) * (w / d[:, None] / d[None, :])
    Phi = Phi * d[None, :] / d[:, None]
    return Phi, 0.5 * (Q + Q.T)


@lru_cache(maxsize=256)
def _unit_axis_q(mean_motion_rad_s: float, dt_s: float) -> np.ndarray:
    """(3, 6, 6): Q_i(dt) of unit PSD on RIC axis i (module doc)."""
    A = cw_matrix(mean_motion_rad_s)
    out = np.empty((3, 6, 6))
    for i in range(3):
        W = np.zeros((6, 6))
        W[3 + i, 3 + i] = 1.0  # G e_i e_i^T G^T
        out[i] = van_loan(A, W, dt_s)[1]
    out.setflags(write=False)
    return out


@lru_cache(maxsize=256)
def _constant_acceleration_response(mean_motion_rad_s: float, dt_s: float) -> np.ndarray:
    """(3, 6): g_i = integral_0^dt Phi(s) G e_i ds, the state change from a unit constant
    acceleration on axis i over dt (``dynamics.cw.constant_acceleration_response``, transposed;
    read-only, cached per (mean motion, dt))."""
    g = constant_acceleration_response(mean_motion_rad_s, dt_s).T.copy()
    g.setflags(write=False)
    return g


def white_acceleration_q(mean_motion_rad_s: float, dt_s: float, q_m2_s3: ArrayLike) -> np.ndarray:
    """Discrete process-noise covariance Q(dt) (6, 6) for CW + white acceleration of PSD
    ``q_m2_s3`` (a number for every axis, or 3 per RIC axis) (module doc).

    Units: position block m^2, velocity block (m/s)^2; dt_s >= 0.
    """
    q = np.asarray(q_m2_s3, dtype=float)
    if q.shape != (3,):
        q = np.broadcast_to(q, (3,))
    if dt_s == 0.0 or not q.any():
        return _EMPTY
    Q = _unit_axis_q(float(mean_motion_rad_s), float(dt_s))
    q0, q1, q2 = q.tolist()
    return q0 * Q[0] + q1 * Q[1] + q2 * Q[2]


def constant_acceleration_q(
    mean_motion_rad_s: float, dt_s: float, sigma_mps2: ArrayLike
) -> np.ndarray:
    """(6, 6) covariance of an unknown constant acceleration of RMS ``sigma_mps2`` (3,) per
    RIC axis held over the step: sum_i sigma_i^2 g_i g_i^T (module doc)."""
    s2 = np.asarray(sigma_mps2, dtype=float) ** 2
    if dt_s == 0.0 or not s2.any():
        return _EMPTY
    g = _constant_acceleration_response(float(mean_motion_rad_s), float(dt_s))
    return (g.T * s2) @ g


def equivalent_psd(
    sigma_mps2: ArrayLike, fix_variance_m2: ArrayLike, fix_interval_s: float
) -> np.ndarray:
    """White-acceleration PSD (3,) m^2/s^3 that keeps a filter consistent under a slowly
    varying acceleration of RMS ``sigma_mps2`` (3,), with position fixes of variance
    ``fix_variance_m2`` (3,) every ``fix_interval_s``: q = 2^(2/5) sigma^(8/5) r^(1/5) with
    r = variance x interval (module doc, eq. PSD)."""
    r = np.asarray(fix_variance_m2, dtype=float) * float(fix_interval_s)
    return 2.0**0.4 * np.asarray(sigma_mps2, dtype=float) ** 1.6 * r**0.2


ModelCompensation = Literal["white", "gauss_markov"]
MODEL_COMPENSATIONS: tuple[ModelCompensation, ...] = ("white", "gauss_markov")


@dataclass(frozen=True, eq=False)
class ProcessNoise:
    """A filter's process noise: a fixed white-acceleration PSD per RIC axis, or, with a
    ``budget``, the PSD derived at every time update from the budget at the current state and
    the latest fix's variance and interval (module doc). ``compensation = "gauss_markov"``
    (with a budget) models the budget's acceleration as three first-order Gauss-Markov
    states of the filter instead (rvops.estimation.gauss_markov; the fixed PSD, if any, stays
    white)."""

    psd_m2_s3: np.ndarray | float = 0.0
    budget: AccelerationBudget | None = None
    compensation: ModelCompensation = "white"

    def __post_init__(self) -> None:
        if self.compensation not in MODEL_COMPENSATIONS:
            raise ConfigError(
                f"process noise: model_compensation must be one of {MODEL_COMPENSATIONS}, "
                f"got {self.compensation!r}"
            )
        if self.compensation == "gauss_markov" and self.budget is None:
            raise ConfigError(
                "process noise: model_compensation 'gauss_markov' needs the acceleration "
                "budget (leave q_m2_s3 unset)"
            )
        psd = np.broadcast_to(np.asarray(self.psd_m2_s3, dtype=float), (3,)).copy()
        if not np.all(np.isfinite(psd) & (psd >= 0.0)):
            raise ConfigError(f"process noise: PSD must be >= 0 per axis, got {self.psd_m2_s3!r}")
        object.__setattr__(self, "psd_m2_s3", psd)

    def covariance(
        self,
        mean_motion_rad_s: float,
        dt_s: float,
        x: np.ndarray,
        t_s: float,
        fix_variance_m2: np.ndarray,
        fix_interval_s: float,
    ) -> np.ndarray:
        """Q (6, 6) over a step of ``dt_s`` from the state ``x`` (6,) at time ``t_s``."""
        if self.budget is None:
            return white_acceleration_q(mean_motion_rad_s, dt_s, self.psd_m2_s3)
        interval = fix_interval_s if np.isfinite(fix_interval_s) else dt_s
        sigma = self.budget_sigma(x, t_s, fix_variance_m2, interval)
        if not sigma.any():  # nothing unmodelled (e.g. the world's budget against itself)
            return white_acceleration_q(mean_motion_rad_s, dt_s, self.psd_m2_s3)
        q = self.psd_m2_s3 + equivalent_psd(sigma, fix_variance_m2, interval)
        return white_acceleration_q(mean_motion_rad_s, dt_s, q) + constant_acceleration_q(
            mean_motion_rad_s, dt_s, sigma
        )

    def budget_sigma(
        self, x: np.ndarray, t_s: float, fix_variance_m2: np.ndarray, fix_interval_s: float
    ) -> np.ndarray:
        """The budget's RMS acceleration (3,) over the filter's memory: the window of orbit phase
        ending at ``t_s`` as long as the time constant sqrt2 / u of the steady-state filter that
        the orbit-averaged budget gives (module doc; the filter's error now reflects the
        unmodelled acceleration over that window, not over the whole orbit)."""
        budget = self.budget
        if budget is None:
            return np.zeros(3)
        if budget.state_independent:  # no memory window to find
            return budget.sigma_mps2(x)
        sigma_orbit = budget.sigma_mps2(x)
        r = np.asarray(fix_variance_m2, dtype=float) * float(fix_interval_s)
        q = equivalent_psd(sigma_orbit, fix_variance_m2, fix_interval_s)
        with np.errstate(divide="ignore"):
            memory_s = np.sqrt(2.0) * (r / q) ** 0.25  # sqrt2 / u, u = (q / r)^(1/4)
        return budget.sigma_mps2(x, t_s, memory_s)


@lru_cache(maxsize=256)
def _cached_stm(mean_motion_rad_s: float, dt_s: float) -> np.ndarray:
    Phi = cw_stm(mean_motion_rad_s, dt_s)
    Phi.setflags(write=False)
    return Phi


def cw_transition(mean_motion_rad_s: float, dt_s: float) -> np.ndarray:
    """The HCW state-transition matrix Phi(dt) (6, 6) from rvops.dynamics.cw, cached per dt."""
    return _cached_stm(float(mean_motion_rad_s), float(dt_s))
