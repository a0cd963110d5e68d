"""Goggin's "simplified model": a linear Kalman filter on the discrete CW dynamics.

Time update with the closed-form HCW transition matrix (rvops.dynamics.cw.cw_stm) and the
Van Loan process noise of a continuous white-acceleration model (rvops.estimation.process_noise),
or, with Gauss-Markov model compensation, of the augmented [r, v, a_u] system
(rvops.estimation.gauss_markov);
measurement update in Joseph form. Position fixes are linear (H = [I 0]); range/azimuth/
elevation fixes are linearised about the prior (an extended-KF update).
Pure functions ``kf_predict`` / ``kf_innovation`` / ``kf_joseph_update`` are the core;
``CWKalmanFilter`` is the small stateful shell (see rvops.estimation.base).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import ConfigError
from rvops.estimation.base import (
    DEFAULT_GATE_PROBABILITY,
    DEFAULT_Q_M2_S3,
    DEFAULT_VELOCITY_SIGMA_MPS,
    SequentialFilter,
)
from rvops.estimation.measurements import Measurement, PositionMeasurement
from rvops.estimation.process_noise import ProcessNoise, cw_transition
from rvops.estimation.world_dynamics import WorldPropagation

_I6 = np.eye(6)
_POSITION_H = PositionMeasurement.H


def kf_predict(
    x: np.ndarray, P: np.ndarray, Phi: np.ndarray, Q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """x- = Phi x, P- = Phi P Phi^T + Q (Kalman 1960; Bar-Shalom 2001, eq. 5.2.3-4/5)."""
    return Phi @ x, Phi @ P @ Phi.T + Q


def kf_innovation(
    x: np.ndarray, P: np.ndarray, measurement: Measurement
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Innovation nu = z - h(x), its covariance S = H P H^T + R, P H^T and H for one measurement.

    Position fixes (H = [I 0]) take a slicing fast path with the same result.
    """
    if measurement.is_position:
        H = measurement.jacobian(x)  # PositionMeasurement.H itself (kf_joseph_update's fast path)
        return measurement.z - x[:3], P[:3, :3] + measurement.R, P[:, :3], H
    H = measurement.jacobian(x)
    PHt = P @ H.T
    nu = measurement.residual(measurement.z, measurement.predict(x))
    return nu, H @ PHt + measurement.R, PHt, H


def kf_joseph_update(P: np.ndarray, K: np.ndarray, H: np.ndarray, R: np.ndarray) -> np.ndarray:
    """P+ = (I - K H) P (I - K H)^T + K R K^T (Joseph form: symmetric PSD for any gain)."""
    if H is _POSITION_H:  # K H = [K 0]
        IKH = _I6.copy()
        IKH[:, :3] -= K
    else:
        IKH = _I6 - K @ H
    P = IKH @ P @ IKH.T + K @ R @ K.T
    return 0.5 * (P + P.T)


class CWKalmanFilter(SequentialFilter):
    """Linear KF on CW dynamics about a circular chief of mean motion ``mean_motion_rad_s``.

    ``q_m2_s3``: white-acceleration power spectral density per axis (tuning knob for
    unmodelled accelerations); ``gate_probability``: chi2(3) gate (None = no gate);
    ``initial_velocity_mps`` / ``initial_velocity_sigma_mps``: velocity prior at the first fix;
    ``world``: propagate the mean through the pass's world dynamics and the covariance through
    their Jacobian (an extended KF, rvops.estimation.world_dynamics) instead of through CW.
    """

    def __init__(
        self,
        mean_motion_rad_s: float,
        q_m2_s3: float = DEFAULT_Q_M2_S3,
        gate_probability: float | None = DEFAULT_GATE_PROBABILITY,
        initial_velocity_mps: ArrayLike = (0.0, 0.0, 0.0),
        initial_velocity_sigma_mps: float = DEFAULT_VELOCITY_SIGMA_MPS,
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
        if not (np.isfinite(mean_motion_rad_s) and mean_motion_rad_s > 0.0):
            raise ConfigError(f"CW filter: mean_motion_rad_s must be > 0, got {mean_motion_rad_s}")
        self.mean_motion_rad_s = float(mean_motion_rad_s)
        if world is not None and self.gauss_markov is not None:
            raise ConfigError(
                "CW filter: the world time update cannot be combined with Gauss-Markov "
                "model compensation"
            )
        self.world = world
        self.chief_state = np.full(6, np.nan)  # in the world's frame, with ``world``
        self._H = _POSITION_H  # H of the last innovation, used by its correction

    def expect_epochs(self, t_s: np.ndarray) -> None:
        if self.world is not None:
            self.world.expect(t_s)

    def _on_initialize(self) -> None:
        if self.world is not None:
            self.chief_state = self.world.chief_state(self.t_s)

    def _propagate(self, t_new_s: float) -> None:
        dt = t_new_s - self.t_s
        if self.world is not None:
            Q = self.process_q(dt)  # from the state at the start of the step
            chief_new = self.world.chief_state(t_new_s)
            x, Phi = self.world.transition(self.x, dt, self.chief_state, chief_new)
            P = Phi @ self.P @ Phi.T + Q
            self.x, self.P, self.chief_state = x, 0.5 * (P + P.T), chief_new
            return
        gm = self.gauss_markov
        if gm is not None:  # the augmented [r, v, a_u] system (rvops.estimation.gauss_markov)
            Phi9, Q9 = gm.step(self.mean_motion_rad_s, dt, self.x)
            Q9 = self.with_sequence_q(Q9, dt)
            self.x, self.P = gm.split(*kf_predict(*gm.joint(self.x, self.P), Phi9, Q9))
            return
        self.x, self.P = kf_predict(
            self.x,
            self.P,
            cw_transition(self.mean_motion_rad_s, dt),
            self.process_q(dt),
        )

    def _innovation(self, measurement: Measurement) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        nu, S, PHt, self._H = kf_innovation(self.x, self.P, measurement)
        return nu, S, PHt

    def _correct(self, K: np.ndarray, S: np.ndarray, measurement: Measurement) -> None:
        self.P = kf_joseph_update(self.P, K, self._H, measurement.R)
