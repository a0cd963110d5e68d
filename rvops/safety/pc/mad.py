"""Chan's method of approximated distributions (Goggin eq. 3-9): an indicator, not a Pc."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import erfc

from rvops.safety.pc.inputs import check_inputs
from rvops.safety.pc.quadrature import principal


def pc_mad(mean: ArrayLike, cov: ArrayLike, radius_m: ArrayLike) -> np.ndarray:
    """Chan's method of approximated distributions (Goggin eq. 3-9): an indicator, not a Pc.

    Evaluated in the covariance's principal axes: sigma_j^2 = eigenvalues, rho_j = the mean in
    that frame (Goggin's text says "diagonal element of C_r"; that is only right in the
    principal frame). |r|^2 = sum sigma_j^2 (z_j + rho_j/sigma_j)^2 is replaced by a scaled
    chi-square with n' degrees of freedom matching three moments, then by Wilson-Hilferty.
    Breaks for elongated covariances (see tests). mean (..., 3) m, cov (..., 3, 3) m^2,
    radius_m (...) m.
    """
    mean, cov, r = check_inputs(mean, cov, radius_m, "pc_mad")
    rho, lam = principal(mean, cov)
    rho2 = rho * rho
    mu = np.sum(lam + rho2, axis=-1)  # eq. 3
    mu2 = 2.0 * np.sum(lam**2 + 2.0 * lam * rho2, axis=-1)  # eq. 4
    # eq. 5 (printed sum index i is a typo for j): third central moment
    mu3 = 8.0 * np.sum(lam**3 + 3.0 * lam**2 * rho2, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        n_dof = 8.0 * mu2**3 / (mu3 * mu3)  # eq. 6
        chi2 = n_dof + np.sqrt(2.0 * n_dof / mu2) * (r * r - mu)  # eq. 7
        # eq. 8 (Wilson-Hilferty); cbrt keeps the sign when chi2 < 0 (then P ~ 0)
        t = (np.cbrt(chi2 / n_dof) - (1.0 - 2.0 / (9.0 * n_dof))) / np.sqrt(2.0 / (9.0 * n_dof))
    p = 0.5 * erfc(-t / np.sqrt(2.0))  # eq. 9: 1/2 [1 + erf(T / sqrt 2)], tail-accurate form
    return np.where(np.isinf(r), 1.0, np.nan_to_num(p, nan=0.0))
