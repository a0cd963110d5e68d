"""The 3-sigma error ellipsoid and the signed distance from a point to its surface (Posch §4.2).

Posch's eq. 5-10 follow Eberly (2011). Departures from the printed text, all to the standard
form: the gradient is 2 x_i / e_i^2 (printed 2 x_i^2 / e_i^2), the pole of F is at tau -> -e_2^2
(printed e_2^2), and the first bracket end is tau_right = -e_2^2 + |(e_i y_i)| (printed without
the "+"). We solve in u = tau + e_2^2 > 0, where the smallest-axis term is (e_2 y_2 / u)^2, and
bisect u geometrically (the root can sit many decades below the bracket when y_2 is tiny), then
run Newton from the bisection's left end, where F > 0 (Posch §4.2.4: convex F, monotone
convergence). Degenerate cases Posch leaves out (Eberly's reduction): when every component on
the smallest axis (or axes, if coincident) is 0 and F stays <= 0 at the pole, the nearest point
leaves the plane y_2 = 0: tau = -e_2^2, x_i = e_i^2 y_i / (e_i^2 - e_2^2) for the other axes and
the free component e_2 sqrt(1 - sum (x_i/e_i)^2); the point at the centre is the case y = 0.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import InputError
from rvops.linalg import check_covariance

# k of the "3-sigma" ellipsoid in 3D: the chi-square(3) quantile at 99.73 % (Posch §4.2.1, from
# Maybeck 1979). The one definition of the default everywhere (assessment, config, report).
K_3SIGMA_3D = 14.157
MAX_ELLIPSOID_K = 1e4  # a 100-sigma ellipsoid: the largest k a config may ask for
# Geometric bisection steps on u (each halves log(u_hi/u_lo); 12 steps cover 1e300 -> 1.2x),
# then Newton steps (quadratic from a start within a factor 1.2 of the root).
BISECTION_STEPS = 12
NEWTON_STEPS = 12
# Components below this fraction of the scale are exact zeros (degenerate-case detection);
# extents closer than this fraction of e_max^2 are coincident axes.
ZERO_FRACTION = 1e-14


def error_ellipsoid(cov: ArrayLike, k: float = K_3SIGMA_3D) -> tuple[np.ndarray, np.ndarray]:
    """Half sizes (..., 3) in m and proper rotation (..., 3, 3) of the k-ellipsoid of cov (m^2).

    half_sizes[..., i] = sqrt(k lambda_i) (Posch §4.2.1), largest first, paired with the column
    rotation[..., :, i]; det(rotation) = +1.
    """
    cov = np.asarray(cov, dtype=float)
    check_covariance(cov, "ellipsoid", batched=True, require="semidefinite")
    if not k > 0:
        raise InputError(f"error_ellipsoid: k must be > 0, got {k!r}")
    lam, vec = np.linalg.eigh(cov)
    lam, vec = np.maximum(lam[..., ::-1], 0.0), vec[..., ::-1]
    # Make the frame right-handed: flip the last axis where det = -1.
    sign = np.sign(np.linalg.det(vec))
    vec = vec * np.concatenate([np.ones(sign.shape + (2,)), sign[..., None]], axis=-1)[..., None, :]
    return np.sqrt(k * lam), vec


def _secular(u: np.ndarray, ey: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """F(u) = sum (e_i y_i / (u + d_i))^2 - 1 and dF/du, d_i = e_i^2 - e_min^2 (Posch eq. 8, 9)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        q = ey / (u[..., None] + d)
    return np.sum(q * q, axis=-1) - 1.0, -2.0 * np.sum(q * q / (u[..., None] + d), axis=-1)


def _root(ey: np.ndarray, d: np.ndarray, active: np.ndarray) -> np.ndarray:
    """Root u > 0 of F where ``active`` (F -> +inf or F(0+) > 0); modified bisection + Newton."""
    norm = np.sqrt(np.sum(ey * ey, axis=-1))
    # F(u_hi) <= 0 at u_hi = |e*y| (each term <= (e_i y_i / |e*y|)^2); F(u_lo) >= 0 at
    # u_lo = max_i(e_i y_i - d_i) when positive (that term alone is >= 1).
    hi = np.maximum(norm, 1e-300)
    lo = np.clip(np.max(ey - d, axis=-1), hi * 1e-300, hi)
    for _ in range(BISECTION_STEPS):
        mid = np.sqrt(lo * hi)
        f, _ = _secular(mid, ey, d)
        lo, hi = np.where(f > 0, mid, lo), np.where(f > 0, hi, mid)
    u = lo  # F(u) >= 0: left of the root, Newton converges monotonically (convex F)
    for _ in range(NEWTON_STEPS):
        f, df = _secular(u, ey, d)
        step = np.where(df < 0, -f / np.where(df < 0, df, -1.0), 0.0)
        u = np.clip(u + np.maximum(step, 0.0), u, hi)
    return np.where(active, u, 0.0)


def _distance_in_axes(y: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Unsigned distance from |y| (first octant) to the ellipsoid with extents e (descending)."""
    s = e[..., -1:]
    scale = np.maximum(np.max(e, axis=-1, keepdims=True), np.max(y, axis=-1, keepdims=True))
    y = np.where(y <= ZERO_FRACTION * scale, 0.0, y)
    d = e * e - s * s
    d = np.where(d <= ZERO_FRACTION * scale * scale, 0.0, d)
    ey = e * y
    # Pole at u = 0 (tau = -e_min^2): F -> +inf if a smallest-axis component is non-zero.
    pole = np.any((d == 0) & (y > 0), axis=-1) & (s[..., 0] > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_pole = np.where(d > 0, e * e * y / np.where(d > 0, d, 1.0), 0.0)
        g = np.sum(np.where(d > 0, (x_pole / e) ** 2, 0.0), axis=-1)
    active = pole | (g > 1.0)
    u = _root(ey, d, active)
    # Eq. 7 in u: x_i = e_i^2 y_i / (u + d_i); where u = 0 only the d_i > 0 axes are used.
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(active[..., None], e * e * y / (u[..., None] + d), x_pole)
    free = np.where(active, 0.0, s[..., 0] * np.sqrt(np.maximum(1.0 - g, 0.0)))
    # Eq. 10, plus the off-plane component of the degenerate case.
    return np.sqrt(np.sum((x - y) ** 2, axis=-1) + free * free)


def ellipsoid_distance(
    point: ArrayLike, center: ArrayLike, cov: ArrayLike, k: float = K_3SIGMA_3D
) -> np.ndarray:
    """Signed distance in m from point (..., 3) to the surface of the k-ellipsoid of cov
    (..., 3, 3) centred at center (..., 3): negative inside, positive outside (Posch §4.2)."""
    point = np.asarray(point, dtype=float)
    center = np.asarray(center, dtype=float)
    if point.shape[-1:] != (3,) or center.shape[-1:] != (3,):
        raise InputError(
            f"ellipsoid_distance: point and center must be (..., 3), got {point.shape}, {center.shape}"
        )
    if not (np.all(np.isfinite(point)) and np.all(np.isfinite(center))):
        raise InputError("ellipsoid_distance: point or center has non-finite entries")
    e, rot = error_ellipsoid(cov, k)
    # Eq. 5: the point in the ellipsoid's axes (sign dropped: symmetric in each axis).
    y = np.abs(np.einsum("...ji,...j->...i", rot, point - center))
    e, y = np.broadcast_arrays(e, y)
    dist = _distance_in_axes(y, e)
    with np.errstate(divide="ignore", invalid="ignore"):
        level = np.sum(np.where(e > 0, (y / e) ** 2, np.where(y > 0, np.inf, 0.0)), axis=-1)
    return np.where(level < 1.0, -dist, dist)
