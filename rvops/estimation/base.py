"""The stateful shell shared by the CW Kalman filter and the J2 unscented filter.

A filter holds the current epoch ``t_s``, state ``x`` (6,) and covariance ``P`` (6, 6) in RIC,
and offers the incremental API the replay loop and onboard guidance use:

    f.initialize(t_s, x0, P0)  or  f.initialize_from(first_measurement)
    f.predict(t_s)                    time update to t_s (any gap, one call)
    f.apply_maneuver(maneuver)        predict to the burn, add dv, add execution covariance
    accepted, nis = f.update(meas)    gated measurement update at the filter's epoch
    accepted, nis = f.step(meas)      predict to meas.t_s, then update

Subclasses supply ``_propagate(t_new_s)`` (the time update) and ``_innovation(meas)``
returning the innovation nu (3,), its covariance S (3, 3) and the state-measurement
cross-covariance Pxz (6, 3); the gate and the correction are common. The process noise of a
time update is ``self.process_q(dt)`` (rvops.estimation.process_noise.ProcessNoise: a fixed
PSD, or one derived from an acceleration budget at the current state, the latest fix's
position variance and the interval between fixes, which the shell keeps track of).
With ``model_compensation = "gauss_markov"`` the filter also estimates the unmodelled
acceleration as three Gauss-Markov states (``self.gauss_markov``,
rvops.estimation.gauss_markov); x and P stay the 6-state marginal, the measurement update
corrects both parts and a re-initialisation resets the acceleration states.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rvops.dynamics.maneuvers import ImpulsiveManeuver
from rvops.errors import ConfigError, MeasurementError, TimeOrderError
from rvops.estimation.chi_square import chi2_ppf
from rvops.estimation.gauss_markov import GaussMarkovAcceleration
from rvops.estimation.measurements import Measurement, validate_vector
from rvops.estimation.process_noise import ProcessNoise, white_acceleration_q
from rvops.linalg import check_covariance

DEFAULT_GATE_PROBABILITY = 0.999  # chi2(3) threshold 16.27: 1 false rejection in 1000
# Prior 1-sigma per axis on the velocity at the first fix: diffuse (a few times any relative
# velocity of proximity operations), so that the first fixes, not the prior, give the velocity.
DEFAULT_VELOCITY_SIGMA_MPS = 1.0
# Without a process-noise model the filter takes its dynamics as exact (q = 0); the pipelines
# pass one derived from the pass's acceleration budget (rvops.estimation.navigation).
DEFAULT_Q_M2_S3 = 0.0


def gate_threshold(gate_probability: float | None, dim: int = 3) -> float:
    """chi2(dim) quantile at ``gate_probability``; None disables the gate (threshold inf)."""
    if gate_probability is None:
        return np.inf
    if not 0.0 < gate_probability < 1.0:
        raise ConfigError(f"filter: gate_probability must be in (0, 1), got {gate_probability}")
    return float(chi2_ppf(gate_probability, dim))


def prior_from_position(
    position_m: ArrayLike,
    position_cov_m2: ArrayLike,
    velocity_mps: ArrayLike,
    velocity_sigma_mps: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Initial (x0 (6,), P0 (6, 6)): position fix with its covariance, velocity prior
    ``velocity_mps`` (3,) with an independent 1-sigma ``velocity_sigma_mps`` per axis."""
    x0 = np.concatenate([position_m, velocity_mps])
    P0 = np.zeros((6, 6))
    P0[:3, :3] = position_cov_m2
    P0[3:, 3:] = np.eye(3) * velocity_sigma_mps**2
    return x0, P0


def inv3(S: np.ndarray) -> np.ndarray:
    """Inverse of a 3x3 matrix by its adjugate over the determinant (Cramer's rule), in
    Python floats: ~3x cheaper than np.linalg.inv's LAPACK call at this size. For the SPD
    innovation covariances used here the determinant is > 0."""
    (a, b, c), (d, e, f), (g, h, i) = S.tolist()
    A, B, C = e * i - f * h, f * g - d * i, d * h - e * g
    det = a * A + b * B + c * C
    return (
        np.array(
            [
                [A, c * h - b * i, b * f - c * e],
                [B, a * i - c * g, c * d - a * f],
                [C, b * g - a * h, a * e - b * d],
            ]
        )
        / det
    )


class SequentialFilter:
    """Common state, time bookkeeping, initialisation, manoeuvres and gating (module doc)."""

    mean_motion_rad_s: float  # of the chief (subclasses set it; the CW parts of recovery use it)

    def __init__(
        self,
        q_m2_s3: float = DEFAULT_Q_M2_S3,
        gate_probability: float | None = DEFAULT_GATE_PROBABILITY,
        initial_velocity_mps: ArrayLike = (0.0, 0.0, 0.0),
        initial_velocity_sigma_mps: float = DEFAULT_VELOCITY_SIGMA_MPS,
        process_noise: ProcessNoise | None = None,
    ) -> None:
        if not (np.isfinite(q_m2_s3) and q_m2_s3 >= 0.0):
            raise ConfigError(f"filter: q_m2_s3 must be >= 0, got {q_m2_s3}")
        if not (np.isfinite(initial_velocity_sigma_mps) and initial_velocity_sigma_mps > 0.0):
            raise ConfigError(
                f"filter: initial_velocity_sigma_mps must be > 0, got {initial_velocity_sigma_mps}"
            )
        self.q_m2_s3 = float(q_m2_s3)
        self.process_noise = ProcessNoise(self.q_m2_s3) if process_noise is None else process_noise
        self.gauss_markov = (
            GaussMarkovAcceleration(self.process_noise)
            if self.process_noise.compensation == "gauss_markov"
            else None
        )
        self.mean_motion_rad_s = np.nan  # set by the subclass: the CW rate of the process noise
        # white-acceleration PSD (m^2/s^3) a burn sequence adds on top of the process noise
        # while it lasts (rvops.estimation.recovery); 0 otherwise
        self.sequence_q_m2_s3 = 0.0
        self.fix_variance_m2 = np.full(3, np.nan)  # latest fix's position variance per RIC axis
        self.fix_interval_s = np.nan  # time between the two latest fixes
        self._last_fix_s = np.nan
        self.gate_probability = gate_probability
        self.gate = gate_threshold(gate_probability, 3)
        self.initial_velocity_mps = np.asarray(initial_velocity_mps, dtype=float)
        self.initial_velocity_sigma_mps = float(initial_velocity_sigma_mps)
        self.t_s = np.nan
        self.x = np.full(6, np.nan)
        self.P = np.full((6, 6), np.nan)
        self.last_innovation = np.full(3, np.nan)
        self.last_nis = np.nan
        self.initialized = False

    # ---- initialisation ---------------------------------------------------------------

    def initialize(
        self, t_s: float, x0: ArrayLike, P0: ArrayLike, record: str = "initial state"
    ) -> None:
        """Start the filter at ``t_s`` with state x0 (6,) and covariance P0 (6, 6)."""
        self.x = validate_vector(x0, (6,), "initial state", record).copy()
        self.P = check_covariance(P0, record, "initial covariance", dim=6)
        self.t_s = float(t_s)
        self.initialized = True
        if self.gauss_markov is not None:
            self.gauss_markov.reset(self.x)
        self._on_initialize()

    def initialize_from(self, measurement: Measurement) -> None:
        """Start at a measurement's epoch: position from the fix with the fix's covariance,
        velocity from the prior ``initial_velocity_mps`` +- ``initial_velocity_sigma_mps``."""
        r, Pr = measurement.position_estimate()
        x0, P0 = prior_from_position(
            r, Pr, self.initial_velocity_mps, self.initial_velocity_sigma_mps
        )
        self.initialize(measurement.t_s, x0, P0, measurement.record)
        self._note_fix(measurement)

    def _note_fix(self, measurement: Measurement) -> None:
        """Keep the fix's position variance (3,) and the interval since the previous fix."""
        if measurement.is_position:
            R = measurement.R
        else:
            try:
                R = measurement.position_estimate()[1]
            except MeasurementError:  # at elevation +-90 deg: keep the previous variance
                R = np.diag(self.fix_variance_m2)
        self.fix_variance_m2 = np.diagonal(R).copy()
        if measurement.t_s > self._last_fix_s:
            self.fix_interval_s = measurement.t_s - self._last_fix_s
        self._last_fix_s = measurement.t_s

    def process_q(self, dt_s: float) -> np.ndarray:
        """Process-noise covariance Q (6, 6) of a time update over ``dt_s`` from the current
        state (rvops.estimation.process_noise.ProcessNoise.covariance), plus the burn
        sequence's (``sequence_q``)."""
        Q = self.process_noise.covariance(
            self.mean_motion_rad_s,
            dt_s,
            self.x,
            self.t_s,
            self.fix_variance_m2,
            self.fix_interval_s,
        )
        return Q + self.sequence_q(dt_s) if self.sequence_q_m2_s3 else Q

    def sequence_q(self, dt_s: float) -> np.ndarray:
        """(6, 6) white-acceleration covariance of ``sequence_q_m2_s3`` over ``dt_s``."""
        return white_acceleration_q(self.mean_motion_rad_s, dt_s, self.sequence_q_m2_s3)

    def with_sequence_q(self, Q9: np.ndarray, dt_s: float) -> np.ndarray:
        """The Gauss-Markov filters' (9, 9) Q with the burn sequence's added to its [r, v] block."""
        if not self.sequence_q_m2_s3:
            return Q9
        Q9 = Q9.copy()
        Q9[:6, :6] += self.sequence_q(dt_s)
        return Q9

    def _on_initialize(self) -> None:
        """Hook for subclasses (e.g. the UKF fetches the chief state)."""

    def expect_epochs(self, t_s: np.ndarray) -> None:
        """The epochs (N,) s the next time updates will reach (a batch of fixes): a filter
        that propagates about the chief's trajectory computes its states there at once."""

    # ---- time update and manoeuvres ---------------------------------------------------

    def _require_initialized(self, what: str) -> None:
        if not self.initialized:
            raise ConfigError(f"filter: {what} before initialize()")

    def predict(self, t_s: float, record: str = "") -> None:
        """Time update to ``t_s`` (>= the filter epoch) in one call, whatever the gap."""
        self._require_initialized("predict")
        t_s = float(t_s)
        if not t_s >= self.t_s:  # also catches NaN
            label = record or f"time update to t={t_s} s"
            raise TimeOrderError(
                f"{label}: t={t_s} s is before the filter epoch t={self.t_s} s (time went backwards)"
            )
        if t_s > self.t_s:
            self._propagate(t_s)
            self.t_s = t_s

    def apply_maneuver(self, maneuver: ImpulsiveManeuver, record: str = "") -> None:
        """Propagate to the burn time, add the commanded dv (RIC) to the velocity and the
        execution-error covariance (rvops.dynamics.maneuvers) to the velocity block."""
        self._require_initialized("apply_maneuver")
        self.predict(maneuver.t_s, record or f"manoeuvre at t={maneuver.t_s} s")
        self.x[3:] += maneuver.dv_ric_mps
        self.P += maneuver.covariance_6x6()

    # ---- measurement update -----------------------------------------------------------

    def update(self, measurement: Measurement) -> tuple[bool, float]:
        """Gated update with a measurement at the filter epoch; returns (accepted, nis).

        A measurement whose NIS exceeds the chi2(3) gate leaves x and P unchanged.
        """
        self._require_initialized("update")
        if measurement.t_s != self.t_s:
            raise TimeOrderError(
                f"{measurement.record or 'measurement'}: t={measurement.t_s} s differs from the "
                f"filter epoch {self.t_s} s; call predict() first"
            )
        self._note_fix(measurement)
        nu, S, Pxz = self._innovation(measurement)
        S_inv = inv3(S) if S.shape == (3, 3) else np.linalg.inv(S)
        nis = float(nu @ S_inv @ nu)  # NIS = nu^T S^-1 nu (Bar-Shalom 2001, eq. 5.4.2-6)
        self.last_innovation = nu
        self.last_nis = nis
        if not nis <= self.gate:
            return False, nis
        K = Pxz @ S_inv  # K = Pxz S^-1
        if self.gauss_markov is not None:
            self.gauss_markov.correct(K, S, nu, measurement.jacobian(self.x))
        self.x = self.x + K @ nu
        self._correct(K, S, measurement)
        return True, nis

    def step(self, measurement: Measurement) -> tuple[bool, float]:
        """predict(measurement.t_s) then update(measurement)."""
        self.predict(measurement.t_s, measurement.record)
        return self.update(measurement)

    def _correct(self, K: np.ndarray, S: np.ndarray, measurement: Measurement) -> None:
        # P+ = P - K S K^T (equal to (I - K H) P for the optimal gain)
        P = self.P - K @ S @ K.T
        self.P = 0.5 * (P + P.T)

    def _propagate(self, t_new_s: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _innovation(  # pragma: no cover - abstract
        self, measurement: Measurement
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        raise NotImplementedError
