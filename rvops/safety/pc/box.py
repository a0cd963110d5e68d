"""Posch's box integral (Posch §4.3): the Gaussian mass of the axis-aligned client box, by Genz's
separation of variables with a fixed Gauss-Legendre product rule over the whole batch."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import ndtr, ndtri

from rvops.errors import InputError
from rvops.safety.pc.inputs import check_inputs
from rvops.safety.pc.quadrature import standard_normal_mass

# scipy's Genz integration for singular covariances: absolute error target, max evaluations.
BOX_ABSEPS = 1e-8
BOX_MAXPTS = 300_000

# Gauss-Legendre nodes per level of the 2D rule (24: <= 2e-6 abs, 2e-5 rel against
# adaptive dblquad on the correlated test cases, the same as 64 within the reference's own
# accuracy, at 1/7 of the cost), and cases per vectorised chunk.
BOX_NODES = 24
BOX_CHUNK = 512
_BOX_GL = np.polynomial.legendre.leggauss(BOX_NODES)


def pc_box(mean: ArrayLike, cov: ArrayLike, half_extents_m: ArrayLike) -> np.ndarray:
    """P(|r_i| <= a_i for i = R, I, C): Gaussian mass of the axis-aligned box at the origin
    (Posch §4.3). mean (..., 3) m, cov (..., 3, 3) m^2, half_extents_m (..., 3) m.

    Genz's separation of variables (Genz 1992, J. Comput. Graph. Stat. 1(2), sec. 2): with
    r = m + L z (Cholesky), the box becomes nested intervals for z1, z2 | z1, z3 | z1, z2 and
    P = d1 * int_0^1 d2(w1) int_0^1 d3(w1, w2) dw2 dw1, d_i the Gaussian mass of each interval,
    the innermost in closed form. The transformed integrand is smooth, so a fixed
    Gauss-Legendre product rule is vectorised over the whole batch. Axes are reordered per
    case, most constraining first (Genz's heuristic), which keeps the integrand flattest.
    Interval masses use tail-accurate differences, so tiny probabilities keep their relative
    accuracy. Singular covariances fall back to scipy's Genz integration.
    """
    mean, cov, _ = check_inputs(mean, cov, 0.0, "pc_box")
    a = np.asarray(half_extents_m, dtype=float)
    if a.shape[-1:] != (3,) or np.any(~(a >= 0)):
        raise InputError(f"pc_box: half_extents_m must be (..., 3) and >= 0, got {a!r}")
    shape = np.broadcast_shapes(mean.shape[:-1], cov.shape[:-2], a.shape[:-1])
    mean = np.broadcast_to(mean, shape + (3,)).reshape(-1, 3)
    cov = np.broadcast_to(cov, shape + (3, 3)).reshape(-1, 3, 3)
    a = np.broadcast_to(a, shape + (3,)).reshape(-1, 3)
    out = np.empty(len(mean))
    for lo in range(0, len(mean), BOX_CHUNK):
        rows = slice(lo, lo + BOX_CHUNK)
        out[rows] = _box_genz(mean[rows], cov[rows], a[rows])
    return np.clip(out, 0.0, 1.0).reshape(shape)


def _inverse_in(lo: np.ndarray, hi: np.ndarray, w: np.ndarray) -> np.ndarray:
    """z in [lo, hi] with Phi(z) = (1 - w) Phi(lo) + w Phi(hi).

    u = Phi(z) and 1 - u are both sums of positive terms; the inverse is taken on the smaller
    one, so neither tail rounds u to 0 or 1 (z stays finite and accurate to a few ulp).
    """
    u = (1.0 - w) * ndtr(lo) + w * ndtr(hi)
    v = (1.0 - w) * ndtr(-lo) + w * ndtr(-hi)
    with np.errstate(invalid="ignore", divide="ignore"):
        z = np.where(u < 0.5, ndtri(u), -ndtri(v))
    return np.where(np.isfinite(z), z, 0.0)  # only where the interval has no mass (weight 0)


def _box_genz(mean: np.ndarray, cov: np.ndarray, a: np.ndarray) -> np.ndarray:
    sd = np.sqrt(np.diagonal(cov, axis1=-2, axis2=-1))
    with np.errstate(divide="ignore", invalid="ignore"):
        marginal = standard_normal_mass((-a - mean) / sd, (a - mean) / sd)
    order = np.argsort(marginal, axis=-1)  # most constraining axis first
    idx = np.arange(len(mean))[:, None]
    m = mean[idx, order]
    h = a[idx, order]
    c = cov[idx[:, :, None], order[:, :, None], order[:, None, :]]
    try:
        L = np.linalg.cholesky(c)
    except np.linalg.LinAlgError:
        return _box_scipy(mean, cov, a)
    if np.any(np.diagonal(L, axis1=-2, axis2=-1) <= 0.0):
        return _box_scipy(mean, cov, a)
    x, wq = _BOX_GL
    w = 0.5 * (x + 1.0)
    wq = 0.5 * wq
    # level 1: scalar interval per case
    lo1 = (-h[:, 0] - m[:, 0]) / L[:, 0, 0]
    hi1 = (h[:, 0] - m[:, 0]) / L[:, 0, 0]
    d1 = standard_normal_mass(lo1, hi1)
    z1 = _inverse_in(lo1[:, None], hi1[:, None], w[None, :])  # (B, Q)
    # level 2: interval depends on z1
    s2 = m[:, 1, None] + L[:, 1, 0, None] * z1
    lo2 = (-h[:, 1, None] - s2) / L[:, 1, 1, None]
    hi2 = (h[:, 1, None] - s2) / L[:, 1, 1, None]
    d2 = standard_normal_mass(lo2, hi2)  # (B, Q)
    z2 = _inverse_in(lo2[:, :, None], hi2[:, :, None], w[None, None, :])  # (B, Q, Q)
    # level 3 in closed form
    s3 = m[:, 2, None, None] + L[:, 2, 0, None, None] * z1[:, :, None] + L[:, 2, 1, None, None] * z2
    lo3 = (-h[:, 2, None, None] - s3) / L[:, 2, 2, None, None]
    hi3 = (h[:, 2, None, None] - s3) / L[:, 2, 2, None, None]
    d3 = standard_normal_mass(lo3, hi3)
    inner = d3 @ wq  # (B, Q)
    return d1 * ((d2 * inner) @ wq)


def _box_scipy(mean: np.ndarray, cov: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Reference path for singular covariances: scipy's Genz integration, one case at a time."""
    from scipy.stats import multivariate_normal

    out = np.empty(len(mean))
    for i in range(len(mean)):
        out[i] = multivariate_normal.cdf(
            a[i],
            mean=mean[i],
            cov=cov[i],
            lower_limit=-a[i],
            abseps=BOX_ABSEPS,
            releps=1e-8,
            maxpts=BOX_MAXPTS,
            allow_singular=True,
        )
    return out
