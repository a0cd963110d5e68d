"""Argument checks shared by the collision-probability functions."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import InputError
from rvops.linalg import check_covariance, semidefinite_eigh


def check_inputs(
    mean: ArrayLike, cov: ArrayLike, radius_m: ArrayLike, what: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean, cov, radius) as float arrays: mean (..., 3) finite, cov (..., 3, 3) a covariance
    (positive semi-definite), radius >= 0 (inf allowed); else InputError / CovarianceError
    naming ``what``."""
    mean = _checked_mean(mean, what)
    cov = np.asarray(cov, dtype=float)
    check_covariance(cov, what, batched=True, require="semidefinite")
    return mean, cov, _checked_radius(radius_m, what)


def check_principal_inputs(
    mean: ArrayLike, cov: ArrayLike, radius_m: ArrayLike, what: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``check_inputs`` for a caller working in the principal frame: (mean, eigenvalues
    (..., 3) ascending, eigenvectors (..., 3, 3) of cov, radius), the decomposition the
    semi-definiteness test computes (``linalg.semidefinite_eigh``)."""
    mean = _checked_mean(mean, what)
    lam, vec = semidefinite_eigh(cov, what)
    return mean, lam, vec, _checked_radius(radius_m, what)


def _checked_mean(mean: ArrayLike, what: str) -> np.ndarray:
    mean = np.asarray(mean, dtype=float)
    if mean.shape[-1:] != (3,):
        raise InputError(f"{what}: mean must have shape (..., 3), got {mean.shape}")
    if not np.all(np.isfinite(mean)):
        raise InputError(f"{what}: mean has non-finite entries")
    return mean


def _checked_radius(radius_m: ArrayLike, what: str) -> np.ndarray:
    r = np.asarray(radius_m, dtype=float)
    if np.any(np.isnan(r)) or np.any(r < 0):
        raise InputError(f"{what}: radius_m must be >= 0 (inf allowed), got {radius_m!r}")
    return r
