"""Goggin's "high-fidelity model": an unscented Kalman filter on nonlinear two-body + J2 relative
dynamics (Julier & Uhlmann 1997; scaled sigma points after Julier 2002 / Wan & van der Merwe 2000).

Scaled unscented transform for an n = 6 state (``rvops.linalg.sigma_weights`` /
``sigma_points``, Wan & van der Merwe 2000, eq. 15):

    lambda = alpha^2 (n + kappa) - n
    X_0 = x,  X_i = x + [sqrt((n + lambda) P)]_i,  X_{n+i} = x - [sqrt((n + lambda) P)]_i
    Wm_0 = lambda / (n + lambda),  Wc_0 = Wm_0 + 1 - alpha^2 + beta,  Wm_i = Wc_i = 1 / (2 (n + lambda))

Defaults alpha = 1, beta = 2, kappa = 0: the points sit at +-sqrt(6) sigma, i.e. where the
state actually is (a tiny alpha such as 1e-3 probes the dynamics only 2e-3 sigma from the
mean and differences nearly equal numbers); every covariance weight is >= 0 (Wc_0 = 2), so the
propagated covariance is positive semi-definite by construction; beta = 2 is optimal for a
Gaussian prior. The matrix square root is the lower Cholesky factor (``rvops.linalg.psd_sqrt``).

Time update: every sigma point is propagated through ``relative_dynamics`` (all 13 in one
vectorised RK4 call together with the chief) and the additive process noise Q of the
white-acceleration model is added (its CW form, rvops.estimation.process_noise, evaluated at
the chief's mean motion: q is a tuning knob for unmodelled accelerations and the CW Q is an
accurate enough shape for it). With Gauss-Markov model compensation the time update runs 19
sigma points of [r, v, a_u] (rvops.estimation.gauss_markov): a_u is added to each point's
dynamics (decaying exactly as exp(-t / tau), turning with the RIC frame), and the additive
noise is the augmented CW system's Q9. Measurement update: sigma points redrawn from the predicted
(x, P) are pushed through the measurement model; angles use wrapped residuals.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rvops.bodies import ChiefOrbit
from rvops.errors import ConfigError
from rvops.estimation.acceleration_budget import Dynamics
from rvops.estimation.base import (
    DEFAULT_GATE_PROBABILITY,
    DEFAULT_Q_M2_S3,
    DEFAULT_VELOCITY_SIGMA_MPS,
    SequentialFilter,
)
from rvops.estimation.measurements import Measurement
from rvops.estimation.process_noise import ProcessNoise
from rvops.estimation.relative_dynamics import (
    DEFAULT_MAX_STEP_S,
    DecayingAcceleration,
    propagate_relative_states,
)
from rvops.estimation.world_dynamics import WorldPropagation
from rvops.linalg import sigma_points, sigma_weights, unscented_moments

DEFAULT_ALPHA = 1.0
DEFAULT_BETA = 2.0
DEFAULT_KAPPA = 0.0


class J2UnscentedFilter(SequentialFilter):
    """UKF on the nonlinear relative motion about ``chief`` (two-body + J2 if ``j2``).

    Same interface as CWKalmanFilter (rvops.estimation.base). ``alpha``, ``beta``, ``kappa``:
    sigma-point scaling (module doc); ``max_step_s``: RK4 step bound of the time update;
    ``world``: propagate the sigma points through the pass's world dynamics
    (rvops.estimation.world_dynamics) instead of the filter's own two-body [+ J2].
    """

    def __init__(
        self,
        chief: ChiefOrbit,
        q_m2_s3: float = DEFAULT_Q_M2_S3,
        gate_probability: float | None = DEFAULT_GATE_PROBABILITY,
        initial_velocity_mps: ArrayLike = (0.0, 0.0, 0.0),
        initial_velocity_sigma_mps: float = DEFAULT_VELOCITY_SIGMA_MPS,
        alpha: float = DEFAULT_ALPHA,
        beta: float = DEFAULT_BETA,
        kappa: float = DEFAULT_KAPPA,
        j2: bool = True,
        max_step_s: float = DEFAULT_MAX_STEP_S,
        process_noise: ProcessNoise | None = None,
        world: WorldPropagation | None = None,
    ) -> None:
        super().__init__(
            q_m2_s3,
            gate_probability,
            initial_velocity_mps,
            initial_velocity_sigma_mps,
            process_noise,
        )
        self.chief = chief
        self.mean_motion_rad_s = chief.mean_motion_rad_s
        self.j2 = bool(j2)
        self.max_step_s = float(max_step_s)
        self.lam, self.Wm, self.Wc = sigma_weights(6, alpha, beta, kappa)
        # the time update of the augmented [r, v, a_u] state (model compensation) has 19 points
        self.lam9, self.Wm9, self.Wc9 = sigma_weights(9, alpha, beta, kappa)
        if world is not None and self.gauss_markov is not None:
            raise ConfigError(
                "UKF: the world time update cannot be combined with Gauss-Markov model compensation"
            )
        self.world = world
        # the dynamics the sigma points are propagated with: the world's, or the filter's own
        self.propagation = world or WorldPropagation(
            chief, Dynamics("nonlinear", self.j2), max_step_s
        )
        self.chief_state = np.full(6, np.nan)

    def expect_epochs(self, t_s: np.ndarray) -> None:
        self.propagation.expect(t_s)

    def _on_initialize(self) -> None:
        self.chief_state = self.propagation.chief_state(self.t_s)

    def _propagate(self, t_new_s: float) -> None:
        if self.gauss_markov is not None:
            self._propagate_augmented(t_new_s)
            return
        dt = t_new_s - self.t_s
        Q = self.process_q(dt)  # from the state at the start of the step
        X = sigma_points(self.x, self.P, self.lam, f"UKF at t={self.t_s} s")
        chief_new = self.propagation.chief_state(t_new_s)
        Y = self.propagation.propagate(X, dt, self.chief_state, chief_new)
        x, P = unscented_moments(Y, self.Wm, self.Wc)
        P = P + Q  # additive process noise
        self.x, self.P = x, 0.5 * (P + P.T)
        self.chief_state = chief_new

    def _propagate_augmented(self, t_new_s: float) -> None:
        """Time update of [r, v, a_u] (rvops.estimation.gauss_markov): each sigma point's a_u
        is added to its J2 dynamics with its exact Gauss-Markov mean decay; Q9 additive, from
        the augmented CW system like the white-noise Q (module doc)."""
        gm = self.gauss_markov
        assert gm is not None
        dt = t_new_s - self.t_s
        Q9 = self.with_sequence_q(gm.step(self.mean_motion_rad_s, dt, self.x)[1], dt)
        X9, P9 = gm.joint(self.x, self.P)
        X = sigma_points(X9, P9, self.lam9, f"UKF at t={self.t_s} s")
        chief_new = self.propagation.chief_state(t_new_s)  # the filter's own (no world here)
        extra = DecayingAcceleration(X[:, 6:], gm.tau_s)
        Y = np.empty_like(X)
        Y[:, :6] = propagate_relative_states(
            self.chief.body, self.chief_state, chief_new, X[:, :6], dt, self.j2,
            self.max_step_s, extra,
        )  # fmt: skip
        Y[:, 6:] = X[:, 6:] * gm.decay(dt)
        x9, P = unscented_moments(Y, self.Wm9, self.Wc9)
        self.x, self.P = gm.split(x9, P + Q9)
        self.chief_state = chief_new

    def _innovation(self, measurement: Measurement) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        X = sigma_points(self.x, self.P, self.lam, f"UKF at t={self.t_s} s")
        Z = measurement.predict(X)
        # mean of residuals about the first point, so wrapped angles average correctly
        z_hat = Z[0] + self.Wm @ measurement.residual(Z, Z[0])
        dZ = measurement.residual(Z, z_hat)
        dX = X - self.x
        S = (self.Wc[:, None] * dZ).T @ dZ + measurement.R
        Pxz = (self.Wc[:, None] * dX).T @ dZ
        return measurement.residual(measurement.z, z_hat), S, Pxz
