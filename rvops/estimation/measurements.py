"""Relative-navigation measurement models: 3-D relative position and range/azimuth/elevation.

Every model is a small frozen record that validates itself on construction and exposes the
same interface to the filters (all quantities in RIC, SI units):

- ``t_s`` time (s since the run epoch), ``record`` a human label for error messages;
- ``z`` (3,) the measured vector, ``R`` (3, 3) its covariance;
- ``predict(x)`` the noise-free measurement of states x (..., 6) -> (..., 3);
- ``jacobian(x)`` dh/dx (3, 6) at one state (used by the linear/extended KF update);
- ``residual(a, b)`` a - b with angles wrapped to (-pi, pi] (the UKF uses it on sigma points);
- ``position_estimate()`` a position fix (3,) and its covariance (3, 3) for initialisation.

Range/azimuth/elevation angles, defined in RIC for the relative position rho = (x_R, y_I, z_C)
of the chaser with respect to the target:

    range     r  = |rho|                                  (m, > 0)
    azimuth   az = atan2(x_R, y_I)   in (-pi, pi]          (rad; 0 on +V-bar, +pi/2 on +R-bar
                                                            (radially outward), in the orbit plane)
    elevation el = asin(z_C / r)     in [-pi/2, pi/2]       (rad; out of the orbit plane,
                                                            positive toward the orbit normal +C)

so a chaser holding on +V-bar sees az = el = 0, far from the model's singularity on the
cross-track axis (x_R = y_I = 0, where azimuth is undefined).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, SupportsFloat

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import MeasurementError
from rvops.frames import to_ric, to_ric_cov
from rvops.linalg import check_covariance

KNOWN_FRAMES = ("RIC", "LVLH")


class Measurement(Protocol):
    """The measurement-model interface the filters use (module docstring)."""

    @property
    def t_s(self) -> float: ...
    @property
    def record(self) -> str: ...
    @property
    def z(self) -> np.ndarray: ...
    @property
    def R(self) -> np.ndarray: ...
    @property
    def is_position(self) -> bool: ...
    def predict(self, x: ArrayLike) -> np.ndarray: ...
    def jacobian(self, x: np.ndarray) -> np.ndarray: ...
    def residual(self, a: ArrayLike, b: ArrayLike) -> np.ndarray: ...
    def position_estimate(self) -> tuple[np.ndarray, np.ndarray]: ...


def _label(record: str, t_s: object) -> str:
    return record if record else f"measurement at t={t_s} s"


def validate_vector(value: ArrayLike, shape: tuple[int, ...], what: str, label: str) -> np.ndarray:
    """``value`` as a float array of ``shape`` with finite entries, or a MeasurementError."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise MeasurementError(f"{label}: {what} is not numeric: {value!r}") from None
    if arr.shape != shape:
        raise MeasurementError(f"{label}: {what} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise MeasurementError(f"{label}: {what} has non-finite values {arr.tolist()}")
    return arr


def _validate_time(t_s: SupportsFloat, label: str) -> float:
    try:
        t = float(t_s)
    except (TypeError, ValueError):
        raise MeasurementError(f"{label}: time t_s is not a number: {t_s!r}") from None
    if not np.isfinite(t):
        raise MeasurementError(f"{label}: time t_s is not finite ({t})")
    return t


def wrap_angle(a: ArrayLike) -> np.ndarray:
    """Angles (rad) wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(a, dtype=float), 2.0 * np.pi)


@dataclass(frozen=True, eq=False)
class PositionMeasurement:
    """A 3-D relative position fix of the chaser w.r.t. the target.

    ``position_m`` (3,) and ``covariance_m2`` (3, 3) are given in ``frame`` ('RIC' or Posch's
    'LVLH') and converted once to RIC (``z``, ``R``). ``record`` labels error messages,
    e.g. "run.mcap /rel_nav/position #12".
    """

    t_s: float
    position_m: np.ndarray
    covariance_m2: np.ndarray
    frame: str = "RIC"
    sensor_id: str = ""
    record: str = ""
    z: np.ndarray = field(init=False, repr=False)
    R: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        label = _label(self.record, self.t_s)
        frame = str(self.frame).upper()
        if frame not in KNOWN_FRAMES:
            raise MeasurementError(f"{label}: unknown frame {self.frame!r}; expected RIC or LVLH")
        object.__setattr__(self, "t_s", _validate_time(self.t_s, label))
        pos = validate_vector(self.position_m, (3,), "position_m", label)
        cov = check_covariance(self.covariance_m2, label, "covariance_m2")
        object.__setattr__(self, "z", to_ric(pos, frame))
        object.__setattr__(self, "R", to_ric_cov(cov, frame))

    @classmethod
    def from_checked(
        cls, t_s: float, position_m: np.ndarray, covariance_m2: np.ndarray, frame: str,
        sensor_id: str, record: str,
    ) -> PositionMeasurement:  # fmt: skip
        """A measurement from values the telemetry reader has already validated (finite
        time and position, covariance symmetric positive definite: docs/mcap-schema.md), so
        each covariance is checked once, in the reader's batch; only the frame conversion."""
        frame_up = str(frame).upper()
        if frame_up not in KNOWN_FRAMES:
            raise MeasurementError(f"{record}: unknown frame {frame!r}; expected RIC or LVLH")
        m = object.__new__(cls)
        for name, value in (
            ("t_s", float(t_s)), ("position_m", position_m), ("covariance_m2", covariance_m2),
            ("frame", frame), ("sensor_id", sensor_id), ("record", record),
            ("z", to_ric(position_m, frame_up)), ("R", to_ric_cov(covariance_m2, frame_up)),
        ):  # fmt: skip
            object.__setattr__(m, name, value)
        return m

    dim = 3
    is_position = True  # h(x) = H x with H = [I 0]: filters may use slicing
    H = np.hstack([np.eye(3), np.zeros((3, 3))])  # z = H x (linear in the state)

    def predict(self, x: ArrayLike) -> np.ndarray:
        """Noise-free measurement (..., 3) m of states x (..., 6)."""
        return np.asarray(x)[..., :3]

    def jacobian(self, x: np.ndarray | None = None) -> np.ndarray:
        """dh/dx (3, 6): [I 0], independent of the state."""
        return self.H

    def residual(self, a: ArrayLike, b: ArrayLike) -> np.ndarray:
        return np.asarray(a) - np.asarray(b)

    def position_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """The fix itself: position (3,) m and covariance (3, 3) m^2 in RIC."""
        return self.z, self.R


def range_az_el(rho: ArrayLike) -> np.ndarray:
    """[range m, azimuth rad, elevation rad] (..., 3) of RIC positions rho (..., 3) (module doc)."""
    rho = np.asarray(rho, dtype=float)
    x, y, z = rho[..., 0], rho[..., 1], rho[..., 2]
    rxy = np.hypot(x, y)
    return np.stack([np.hypot(rxy, z), np.arctan2(x, y), np.arctan2(z, rxy)], axis=-1)


def range_az_el_to_position(rae: ArrayLike) -> np.ndarray:
    """RIC position (..., 3) m from [range, azimuth, elevation] (..., 3): the inverse of range_az_el."""
    rae = np.asarray(rae, dtype=float)
    r, az, el = rae[..., 0], rae[..., 1], rae[..., 2]
    ce = np.cos(el)
    return np.stack([r * ce * np.sin(az), r * ce * np.cos(az), r * np.sin(el)], axis=-1)


def range_az_el_jacobian(rho: ArrayLike) -> np.ndarray:
    """d[r, az, el]/d rho (3, 3) at one RIC position rho (3,)."""
    x, y, z = (float(v) for v in np.asarray(rho, dtype=float))
    rxy2 = x * x + y * y
    rxy = np.sqrt(rxy2)
    r2 = rxy2 + z * z
    r = np.sqrt(r2)
    return np.array(
        [
            [x / r, y / r, z / r],
            [y / rxy2, -x / rxy2, 0.0],  # d atan2(x, y)
            [-z * x / (r2 * rxy), -z * y / (r2 * rxy), rxy / r2],  # d atan2(z, rxy)
        ]
    )


@dataclass(frozen=True, eq=False)
class RangeAzElMeasurement:
    """A lidar/camera-like range, azimuth, elevation measurement of the chaser (angles in RIC,
    module docstring). ``covariance`` (3, 3) is in [m^2, rad^2, rad^2] order and units."""

    t_s: float
    range_m: float
    azimuth_rad: float
    elevation_rad: float
    covariance: np.ndarray
    sensor_id: str = ""
    record: str = ""
    z: np.ndarray = field(init=False, repr=False)
    R: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        label = _label(self.record, self.t_s)
        object.__setattr__(self, "t_s", _validate_time(self.t_s, label))
        z = validate_vector(
            [self.range_m, self.azimuth_rad, self.elevation_rad], (3,), "range/az/el", label
        )
        if z[0] <= 0.0:
            raise MeasurementError(f"{label}: range_m must be > 0, got {z[0]}")
        if abs(z[2]) > np.pi / 2:
            raise MeasurementError(f"{label}: elevation_rad {z[2]} outside [-pi/2, pi/2]")
        z[1] = wrap_angle(z[1])
        object.__setattr__(self, "z", z)
        object.__setattr__(self, "R", check_covariance(self.covariance, label, "covariance"))

    dim = 3
    is_position = False

    def predict(self, x: ArrayLike) -> np.ndarray:
        """Noise-free [range, az, el] (..., 3) of states x (..., 6)."""
        return range_az_el(np.asarray(x)[..., :3])

    def jacobian(self, x: ArrayLike) -> np.ndarray:
        """dh/dx (3, 6) at state x (6,): the range/az/el Jacobian, zero in velocity."""
        J = np.zeros((3, 6))
        J[:, :3] = range_az_el_jacobian(np.asarray(x)[:3])
        return J

    def residual(self, a: ArrayLike, b: ArrayLike) -> np.ndarray:
        d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
        d[..., 1] = wrap_angle(d[..., 1])
        return d

    def position_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) m in RIC and its first-order covariance J R J^T (3, 3) m^2."""
        if np.cos(self.z[2]) < 1e-9:
            raise MeasurementError(
                f"{_label(self.record, self.t_s)}: elevation +-90 deg: azimuth undefined, "
                "cannot initialise a position from it"
            )
        rho = range_az_el_to_position(self.z)
        J = np.linalg.inv(range_az_el_jacobian(rho))  # d rho / d(r, az, el)
        return rho, J @ self.R @ J.T
