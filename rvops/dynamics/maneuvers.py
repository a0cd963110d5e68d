"""Impulsive manoeuvres and their execution errors (Goggin & Spencer 2018, Exhibit 4, after
Chioma & Titus 2008).

Error model, applied to a commanded Delta-v ``dv`` (any frame; rvops uses RIC):

- magnitude error: a zero-mean Gaussian fraction of |dv| (1 sigma ``magnitude_sigma_frac``)
  along the burn direction u = dv / |dv|;
- pointing error: the burn direction tilts by a small zero-mean Gaussian angle with 1 sigma
  ``pointing_sigma_rad`` about each of the two axes perpendicular to u, so the lateral error
  is |dv| * pointing_sigma_rad (1 sigma) on each perpendicular axis (small-angle).

Goggin lists "pointing error 1.5 %"; we read it as 0.015 rad (0.86 deg) 1 sigma per lateral
axis, which under the small-angle model is the same as a lateral error of 1.5 % of |dv| per
axis. The covariance is then (Chioma & Titus 2008, eq. 13 in small-angle form)

    P = sigma_m^2 dv dv^T + sigma_p^2 (|dv|^2 I - dv dv^T).

Sampling draws from exactly this linear Gaussian model, so sample covariances converge to P.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import ConfigError

DEFAULT_MAGNITUDE_SIGMA_FRAC = 0.015
DEFAULT_POINTING_SIGMA_RAD = 0.015


@dataclass(frozen=True, eq=False)  # eq=False: an ndarray field has no truth value or hash
class ImpulsiveManeuver:
    """A commanded impulse ``dv_ric_mps`` (3,) in RIC at time ``t_s`` (s since run epoch)."""

    t_s: float
    dv_ric_mps: np.ndarray
    magnitude_sigma_frac: float = DEFAULT_MAGNITUDE_SIGMA_FRAC
    pointing_sigma_rad: float = DEFAULT_POINTING_SIGMA_RAD

    def __post_init__(self) -> None:
        dv = np.asarray(self.dv_ric_mps, dtype=float)
        if dv.shape != (3,) or not np.all(np.isfinite(dv)):
            raise ConfigError(
                f"manoeuvre at t={self.t_s} s: dv_ric_mps must be 3 finite numbers, got {dv!r}"
            )
        _check_sigmas(self.magnitude_sigma_frac, self.pointing_sigma_rad)
        object.__setattr__(self, "dv_ric_mps", dv)

    def covariance(self) -> np.ndarray:
        """Velocity-error covariance (3, 3) in (m/s)^2 of this manoeuvre."""
        return execution_covariance(
            self.dv_ric_mps, self.magnitude_sigma_frac, self.pointing_sigma_rad
        )

    def covariance_6x6(self) -> np.ndarray:
        """The (6, 6) state covariance added by this manoeuvre (velocity block only)."""
        return execution_covariance_6x6(
            self.dv_ric_mps, self.magnitude_sigma_frac, self.pointing_sigma_rad
        )


def _check_sigmas(magnitude_sigma_frac: float, pointing_sigma_rad: float) -> None:
    for name, value in (
        ("magnitude_sigma_frac", magnitude_sigma_frac),
        ("pointing_sigma_rad", pointing_sigma_rad),
    ):
        if not (np.isfinite(value) and value >= 0.0):
            raise ConfigError(f"manoeuvre execution error: {name} must be >= 0, got {value!r}")


def execution_covariance(
    dv: ArrayLike,
    magnitude_sigma_frac: float = DEFAULT_MAGNITUDE_SIGMA_FRAC,
    pointing_sigma_rad: float = DEFAULT_POINTING_SIGMA_RAD,
) -> np.ndarray:
    """Covariance (..., 3, 3) in (m/s)^2 of the executed Delta-v for commanded dv (..., 3) m/s."""
    _check_sigmas(magnitude_sigma_frac, pointing_sigma_rad)
    dv = np.asarray(dv, dtype=float)
    outer = dv[..., :, None] * dv[..., None, :]
    dv2 = np.sum(dv * dv, axis=-1)[..., None, None]
    # P = sm^2 dv dv^T + sp^2 (|dv|^2 I - dv dv^T)  (module docstring)
    return magnitude_sigma_frac**2 * outer + pointing_sigma_rad**2 * (dv2 * np.eye(3) - outer)


def execution_covariance_6x6(
    dv: np.ndarray,
    magnitude_sigma_frac: float = DEFAULT_MAGNITUDE_SIGMA_FRAC,
    pointing_sigma_rad: float = DEFAULT_POINTING_SIGMA_RAD,
) -> np.ndarray:
    """The (..., 6, 6) state covariance of an impulse: zero except the velocity block."""
    P3 = execution_covariance(dv, magnitude_sigma_frac, pointing_sigma_rad)
    P6 = np.zeros(P3.shape[:-2] + (6, 6))
    P6[..., 3:, 3:] = P3
    return P6


def sample_executed_dv(
    dv: ArrayLike,
    magnitude_sigma_frac: float = DEFAULT_MAGNITUDE_SIGMA_FRAC,
    pointing_sigma_rad: float = DEFAULT_POINTING_SIGMA_RAD,
    rng: np.random.Generator | int | None = None,
    size: int | tuple[int, ...] | None = None,
) -> np.ndarray:
    """Executed Delta-v samples for commanded dv (..., 3) m/s; shape ``size + dv.shape``.

    ``rng`` is a numpy Generator or a seed. The lateral error is an isotropic 3D Gaussian
    projected onto the plane perpendicular to dv, which has exactly the covariance
    sigma_p^2 |dv|^2 (I - u u^T) of the small-angle pointing model.
    """
    _check_sigmas(magnitude_sigma_frac, pointing_sigma_rad)
    rng = np.random.default_rng(rng)
    dv = np.asarray(dv, dtype=float)
    lead: tuple[int, ...] = (
        () if size is None else (int(size),) if isinstance(size, int | np.integer) else tuple(size)
    )
    shape = lead + dv.shape
    eps_mag = rng.standard_normal(shape[:-1] + (1,))
    w = rng.standard_normal(shape)
    dv2 = np.sum(dv * dv, axis=-1, keepdims=True)
    # (|dv|^2 I - dv dv^T) w / |dv| = |dv| (I - u u^T) w, written without dividing by |dv|.
    norm = np.sqrt(dv2)
    safe = np.where(norm > 0.0, norm, 1.0)
    lateral = (dv2 * w - dv * np.sum(dv * w, axis=-1, keepdims=True)) / safe
    return dv + magnitude_sigma_frac * eps_mag * dv + pointing_sigma_rad * lateral
