"""Dynamic model compensation: the unmodelled acceleration as three first-order Gauss-Markov
states of the filter (Tapley, Schutz & Born 2004, "Statistical Orbit Determination", sec. 4.9).

Augmented state X = [r, v, a_u] (9,) in RIC, a_u in m/s^2:

    [r, v]' = A [r, v] + G a_u,   a_u' = -a_u / tau + w,   E[w(t) w(s)^T] = diag(q_w) delta(t - s)

with A the filter's HCW matrix, G = [0; I3] (Tapley, Schutz & Born 2004, sec. 4.9). The
stationary variance of a first-order Gauss-Markov process is q_w tau / 2, so
q_w = 2 sigma^2 / tau gives a_u the steady-state RMS sigma per axis. The discrete transition and
process noise over a step dt are exact for the augmented linear system, by Van Loan's method
(Van Loan 1978, Theorem 1; ``process_noise.van_loan``):

    Phi9 = expm(A9 dt),  A9 = [[A, G], [0, -I3 / tau]],  Q9 = sum_i q_w,i Q9_i(dt)

(Q9_i: unit PSD on the i-th acceleration state; cached per mean motion, tau and dt).

Both numbers come from the filter's acceleration budget (rvops.estimation.acceleration_budget),
the same object the white-noise model is built from:

- sigma_i: the budget's RMS over the chief's orbit at the current relative state (its eq. 2,
  ``AccelerationBudget.sigma_mps2(x)``), re-evaluated at every time update (the RMS along the
  state's HCW past over the last revolution instead, ``sigma_mps2(x, t, period)``, measured
  worse on the consistency study: docs/filters.md);
- tau = 1 / n = period / (2 pi): the budget's mismatch D(t) x(t) along an HCW trajectory and
  its drag term are periodic in the orbit, made of harmonics of the orbit rate n; a first-order
  Gauss-Markov process of time constant 1 / n has its corner frequency at the first harmonic.

The filters keep [r, v] and their 6 x 6 covariance as ``x`` and ``P`` (the marginal of the
9 x 9: what the replay, the integrity monitor and the safety assessment see) and the
acceleration part (a_u, the cross-covariance P_xa (6, 3), P_aa (3, 3)) in a
``GaussMarkovAcceleration`` beside them (rvops.estimation.base). A change made to x or P from
outside (a manoeuvre, an inflation) keeps the cross-covariance; a re-initialisation resets a_u
to 0 with its steady-state covariance.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from rvops.dynamics.cw import cw_matrix
from rvops.errors import ConfigError
from rvops.estimation.acceleration_budget import AccelerationBudget
from rvops.estimation.process_noise import ProcessNoise, van_loan, white_acceleration_q

_ORDERS = np.repeat([0.0, 1.0, 2.0], 3)  # r, v, a_u: scaling of van_loan


def time_constant_s(budget: AccelerationBudget) -> float:
    """tau = 1 / n of the budget's chief orbit (module doc)."""
    return budget.period_s / (2.0 * math.pi)


def augmented_matrix(mean_motion_rad_s: float, tau_s: float) -> np.ndarray:
    """A9 (9, 9) of the augmented system (module doc)."""
    A9 = np.zeros((9, 9))
    A9[:6, :6] = cw_matrix(mean_motion_rad_s)
    A9[3:6, 6:] = np.eye(3)
    A9[6:, 6:] = -np.eye(3) / tau_s
    return A9


@lru_cache(maxsize=256)
def _augmented_step(mean_motion_rad_s: float, tau_s: float, dt_s: float) -> tuple:
    """(Phi9 (9, 9), Q9_i (3, 9, 9)) over dt, read-only (module doc)."""
    A9 = augmented_matrix(mean_motion_rad_s, tau_s)
    units = np.empty((3, 9, 9))
    Phi = np.eye(9)
    for i in range(3):
        W = np.zeros((9, 9))
        W[6 + i, 6 + i] = 1.0
        Phi, units[i] = van_loan(A9, W, dt_s, _ORDERS)
    for a in (Phi, units):
        a.setflags(write=False)
    return Phi, units


def augmented_transition(mean_motion_rad_s: float, tau_s: float, dt_s: float) -> np.ndarray:
    """Phi9 (9, 9) over ``dt_s`` (module doc)."""
    return _augmented_step(float(mean_motion_rad_s), float(tau_s), float(dt_s))[0]


def augmented_q(
    mean_motion_rad_s: float, tau_s: float, dt_s: float, sigma_mps2: np.ndarray
) -> np.ndarray:
    """Q9 (9, 9) over ``dt_s`` for steady-state RMS ``sigma_mps2`` (3,) per RIC axis:
    q_w = 2 sigma^2 / tau (module doc)."""
    units = _augmented_step(float(mean_motion_rad_s), float(tau_s), float(dt_s))[1]
    q_w = 2.0 * np.square(sigma_mps2) / tau_s
    return np.tensordot(q_w, units, axes=1)


class GaussMarkovAcceleration:
    """The acceleration states of a filter with dynamic model compensation: a_u (3,),
    P_xa (6, 3), P_aa (3, 3) next to the filter's x (6,) and P (6, 6) (module doc)."""

    def __init__(self, noise: ProcessNoise) -> None:
        if noise.budget is None:  # ProcessNoise refuses it; kept for the type checker
            raise ConfigError("Gauss-Markov compensation needs an acceleration budget")
        self.noise = noise
        self.budget = noise.budget
        self.tau_s = time_constant_s(noise.budget)
        self.a_mps2 = np.zeros(3)
        self.P_xa = np.zeros((6, 3))
        self.P_aa = np.zeros((3, 3))

    def sigma_mps2(self, x: np.ndarray) -> np.ndarray:
        """Steady-state RMS (3,) of a_u at the relative state x (module doc)."""
        return self.budget.sigma_mps2(x)

    def reset(self, x: np.ndarray) -> None:
        """a_u = 0 with its steady-state covariance, uncorrelated with x."""
        self.a_mps2 = np.zeros(3)
        self.P_xa = np.zeros((6, 3))
        self.P_aa = np.diag(np.square(self.sigma_mps2(x)))

    def joint(self, x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The augmented (X (9,), P9 (9, 9)) with the filter's x and P."""
        P9 = np.empty((9, 9))
        P9[:6, :6], P9[:6, 6:], P9[6:, :6], P9[6:, 6:] = P, self.P_xa, self.P_xa.T, self.P_aa
        return np.concatenate([x, self.a_mps2]), P9

    def split(self, X: np.ndarray, P9: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Keep the acceleration part of (X, P9); return the filter's (x, P) part."""
        P9 = 0.5 * (P9 + P9.T)
        self.a_mps2 = X[6:].copy()
        self.P_xa = P9[:6, 6:].copy()
        self.P_aa = P9[6:, 6:].copy()
        return X[:6].copy(), P9[:6, :6].copy()

    def step(
        self, mean_motion_rad_s: float, dt_s: float, x: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(Phi9, Q9) of a time update over ``dt_s`` from the state x; a fixed white PSD of
        the process noise, if any, adds its CW covariance to the [r, v] block."""
        n = mean_motion_rad_s
        Q9 = augmented_q(n, self.tau_s, dt_s, self.sigma_mps2(x))
        white = white_acceleration_q(n, dt_s, self.noise.psd_m2_s3)
        if white.any():
            Q9 = Q9.copy()
            Q9[:6, :6] += white
        return augmented_transition(n, self.tau_s, dt_s), Q9

    def decay(self, dt_s: float) -> float:
        """exp(-dt / tau): the mean of a_u after dt relative to its start."""
        return math.exp(-dt_s / self.tau_s)

    def correct(self, K: np.ndarray, S: np.ndarray, nu: np.ndarray, H: np.ndarray) -> None:
        """The measurement update of the acceleration part, given the [r, v] gain K (6, m),
        innovation covariance S (m, m), innovation nu (m,) and the measurement's Jacobian
        H (m, 6) at the prior (the measurement depends on [r, v] only, so P_az = P_xa^T H^T):
        a += K_a nu, P_xa -= K S K_a^T, P_aa -= K_a S K_a^T with K_a = P_az S^-1."""
        K_a = np.linalg.solve(S, H @ self.P_xa).T  # S symmetric: (S^-1 H P_xa)^T = P_az S^-1
        self.a_mps2 = self.a_mps2 + K_a @ nu
        KaS = K_a @ S
        self.P_xa = self.P_xa - K @ KaS.T
        P_aa = self.P_aa - KaS @ K_a.T
        self.P_aa = 0.5 * (P_aa + P_aa.T)
