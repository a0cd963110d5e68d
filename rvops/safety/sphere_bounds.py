"""Cheap rigorous bounds for the sphere-entry rate's screen (``entry_rate``), for N cases at once.

``surface_dual``: the Mahalanobis distance^2 from a Gaussian's mean m (principal frame, variances
lam) to the sphere |x| = R is bounded below by the Lagrange dual of

    min (x - m)^T diag(lam)^-1 (x - m)  subject to  |x|^2 = R^2,

g(t) = t (sum_i m_i^2 / (1 + t lam_i) - R^2) for t > -1 / lam_max (weak duality: g(t) <= the
minimum for every such t; minimiser x_i(t) = m_i / (1 + t lam_i)). g is concave on that domain,
with g'(t) = |x(t)|^2 - R^2 strictly decreasing, so its maximum is the root of the secular
equation |x(t)| = R (the trust-region subproblem's, More & Sorensen 1983). It is found by Newton
on phi(t) = 1/|x(t)| - 1/R, safeguarded by bisection of a bracket on which g' changes sign;
whatever t the iteration stops at, g(t) is a valid lower bound. Each case iterates on its own
(a compiled loop over the cases: the screen calls it on batches of a dozen as often as on
thousands, and on a dozen a vectorised iteration would be all per-call overhead).

``max_eig_sym3``: an upper bound on the largest eigenvalue of symmetric 3x3 matrices from the
trigonometric closed form (Smith, "Eigenvalues of a symmetric 3x3 matrix", CACM 4(4) 1961):
lambda_max = q + 2 p cos(arccos(r) / 3), q = tr/3, p^2 = |M - qI|_F^2 / 6, r = det((M - qI)/p)/2,
plus a margin covering the rounding of r (see the function).

``inward_speed_bound``: an upper bound on E[(-X)^+] for X ~ N(mean, var) (Coppola 2012a eq. 37),
through Gordon's inequality on the Mills ratio where the closed form cancels.

``slab_area``: the area of the sphere |x| = R inside a slab lo <= x_i <= hi, 2 pi R (hi - lo)
clipped to [-R, R] (Archimedes' hat-box theorem). ``box_area_bound``: an upper bound on the
sphere's area inside a box, the least of its three slabs' areas and of its projections onto
the three coordinate planes. ``ellipsoid_areas``: that of the boxes bounding ellipsoids;
``surface_gaussian_integral``: the integral of a Gaussian-shaped exp(-s / 2) over the sphere,
by shells of s. ``dual_value``: g(t) of the dual above, with which (x - m)^T diag(lam)^-1
(x - m) = g(t) + (x - x_t)^T (diag(lam)^-1 + t I) (x - x_t) on the sphere exactly.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy.special import erfc

from rvops.safety.jit import contiguous, helper, nan_max, nan_min

_DUAL_ITERATIONS = 60  # bisection alone halves the bracket 60 times; Newton ends in ~5-8
_EDGE = 2.0**-40  # closest approach to the dual domain's edge t = -1 / lam_max, relative
_DUAL_MARGIN = 1e-12  # relative, for the rounding of g
_SLOPE_TOL = 1e-12  # |x(t)|^2 within this of R^2 (relative): g is then within ~1e-24 of its max


def _g_and_slope(
    t: np.ndarray, m2: np.ndarray, lam: np.ndarray, r2: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """g(t), g'(t) = |x(t)|^2 - R^2, and d|x|^2/dt (N,)."""
    inv = 1.0 / (1.0 + t[:, None] * lam)
    x2 = m2 * inv * inv
    norm2 = x2.sum(1)
    return t * ((m2 * inv).sum(1) - r2), norm2 - r2, -2.0 * (x2 * lam * inv).sum(1)


def surface_dual(
    m: np.ndarray, lam: np.ndarray, radius_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(a lower bound >= 0 on min over |x| = R of (x - m)^T diag(lam)^-1 (x - m), the dual
    multiplier t at which it is attained) for N cases: m (N, 3), lam (N, 3) > 0, R (N,)."""
    r2 = np.broadcast_to(np.asarray(radius_m, dtype=float) ** 2, m.shape[:1])
    g, t = np.empty(m.shape[0]), np.empty(m.shape[0])
    _dual(contiguous(m * m), contiguous(lam), contiguous(r2), g, t)
    g = np.where(np.isfinite(g), g, 0.0)
    return np.maximum(g, 0.0) * (1.0 - _DUAL_MARGIN), t


@numba.njit(cache=True, error_model="numpy")
def _dual(m2: np.ndarray, lam: np.ndarray, r2: np.ndarray, g: np.ndarray, t: np.ndarray) -> None:
    """g (N,) and t (N,) of ``surface_dual`` before its clip, case by case (``_g_and_slope``
    of one case: the same operations in the same order)."""
    for c in range(r2.size):
        R2 = r2[c]
        l0, l1, l2 = lam[c, 0], lam[c, 1], lam[c, 2]
        q0, q1, q2 = m2[c, 0], m2[c, 1], m2[c, 2]
        # g'(0) = |m|^2 - R^2 fixes the root's side. Outside: g'(t) <= |m|^2 / (1 + t
        # lam_min)^2 - R^2, <= 0 at t = (|m|/R - 1) / lam_min. Inside: the root lies in (edge,
        # 0), unless g' <= 0 already at the edge (the mean has ~no component on the long axis):
        # g is then largest at the edge.
        norm2 = q0 + q1 + q2
        outside = norm2 > R2
        edge = -(1.0 - _EDGE) / max(l0, l1, l2)
        far = (math.sqrt(norm2 / R2) - 1.0) / min(l0, l1, l2)
        lo = 0.0 if outside else edge
        hi = (far if math.isfinite(far) else 0.0) if outside else 0.0
        tc = hi if outside else edge  # Newton from the right end
        for step in range(_DUAL_ITERATIONS + 1):
            i0, i1, i2 = 1.0 / (1.0 + tc * l0), 1.0 / (1.0 + tc * l1), 1.0 / (1.0 + tc * l2)
            x0, x1, x2 = q0 * i0 * i0, q1 * i1 * i1, q2 * i2 * i2
            g[c] = tc * (q0 * i0 + q1 * i1 + q2 * i2 - R2)
            slope = x0 + x1 + x2 - R2
            d_norm2 = -2.0 * (x0 * l0 * i0 + x1 * l1 * i1 + x2 * l2 * i2)
            if step == 0:
                if not ((outside and hi > 0.0) or (not outside and slope > 0.0)):
                    break
            else:
                lo, hi = (tc, hi) if slope > 0.0 else (lo, tc)
                if abs(slope) <= _SLOPE_TOL * R2 or hi - lo <= 1e-15 * max(abs(tc), 1e-300):
                    break
                if step == _DUAL_ITERATIONS:
                    break
            # Newton on phi(t) = 1/|x(t)| - 1/R, bisecting (lo, hi) where it leaves it
            s = slope + R2
            norm = math.sqrt(s if not s < 1e-300 else 1e-300)
            new = tc - (1.0 / norm - 1.0 / math.sqrt(R2)) * (-2.0 * math.pow(norm, 3.0) / d_norm2)
            tc = new if math.isfinite(new) and lo < new < hi else 0.5 * (lo + hi)
        t[c] = tc


def dual_value(t: np.ndarray, m: np.ndarray, lam: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
    """(N,) the dual function g(t) of ``surface_dual`` at t (> -1 / lam_max): on the sphere,
    (x - m)^T diag(lam)^-1 (x - m) = g(t) + (x - x_t)^T (diag(lam)^-1 + t I) (x - x_t),
    x_t = m / (1 + t lam), exactly."""
    r2 = np.broadcast_to(np.asarray(radius_m, dtype=float) ** 2, m.shape[:1])
    return _g_and_slope(t, m * m, lam, r2)[0]


def max_eig_sym3(M: np.ndarray) -> np.ndarray:
    """An upper bound on the largest eigenvalue of each symmetric M (N, 3, 3), within ~1e-6 of
    the exact value relative to the spread of the eigenvalues.

    With B = (M - qI) / p its eigenvalues b satisfy sum b = 0 and sum b^2 = 6, so r = det(B)/2
    lies in [-1, 1] and b_max = 2 cos(arccos(r) / 3) (Smith 1961). r carries a rounding error
    eps_r <~ 1e-14; d cos(arccos(r)/3) / dr is largest at r -> -1 (a double largest
    eigenvalue), where the change is <= 0.41 sqrt(eps_r) < 1e-7: a margin of 1e-6 p covers it,
    and 1e-12 (|q| + p) covers the rounding of q and p. b_max <= 2 always (sum b = 0, sum b^2 = 6).
    A compiled loop, the formula's operations in the order of its numpy form (the tests check
    they agree to the ulps by which numpy's SIMD cos and arccos differ from the C library's):
    as whole-array numpy its ~30 temporaries cost ~5x the arithmetic.
    """
    out = np.empty(M.shape[0])
    if out.size:
        _max_eig(contiguous(M), out)
    return out


@numba.njit(cache=True, error_model="numpy")
def _max_eig(M: np.ndarray, out: np.ndarray) -> None:
    for n in range(M.shape[0]):
        a00, a01, a02 = M[n, 0, 0], M[n, 0, 1], M[n, 0, 2]
        a10, a11, a12 = M[n, 1, 0], M[n, 1, 1], M[n, 1, 2]
        a20, a21, a22 = M[n, 2, 0], M[n, 2, 1], M[n, 2, 2]
        q = (a00 + a11 + a22) / 3.0
        d0, d1, d2 = a00 - q, a11 - q, a22 - q
        p = math.sqrt(
            (d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * (a01 * a01 + a02 * a02 + a12 * a12)) / 6.0
        )
        safe = p if p > 0 else 1.0
        z = q * 0.0  # what M - q I subtracts off the diagonal: NaN where q is not finite
        b00, b11, b22 = d0 / safe, d1 / safe, d2 / safe
        b01, b02, b10 = (a01 - z) / safe, (a02 - z) / safe, (a10 - z) / safe
        b12, b20, b21 = (a12 - z) / safe, (a20 - z) / safe, (a21 - z) / safe
        det = (b00 * (b11 * b22 - b12 * b21) - b01 * (b10 * b22 - b12 * b20)
               + b02 * (b10 * b21 - b11 * b20))  # fmt: skip
        b_max = 2.0 * math.cos(math.acos(_clip(0.5 * det, -1.0, 1.0)) / 3.0) + 1e-6
        out[n] = q + p * nan_min(b_max, 2.0) + 1e-12 * (abs(q) + p)


def inward_speed_bound(mean: np.ndarray, var: np.ndarray) -> np.ndarray:
    """An upper bound on E[(-X)^+] = s [phi(k) - k Phi(-k)], k = mean / s, X ~ N(mean, s^2).

    For k > 0 the bracket cancels; Gordon's inequality Phi(-k) / phi(k) >= k / (k^2 + 1)
    (Gordon, Ann. Math. Stat. 12, 1941) bounds it by phi(k) / (k^2 + 1), tight as k grows; the
    closed form with a rounding margin of 1e-12 phi(k) is used where it is smaller. s = 0 gives
    max(-mean, 0) (Coppola eq. 39).
    """
    s = np.sqrt(np.maximum(var, 0.0))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        k = np.where(s > 0, mean / np.where(s > 0, s, 1.0), 0.0)
        phi = np.exp(-0.5 * k * k) / np.sqrt(2.0 * np.pi)
        closed = phi - 0.5 * k * erfc(k / np.sqrt(2.0)) + 1e-12 * phi
        bracket = np.where(k > 0, np.minimum(closed, phi / (k * k + 1.0)), closed)
    return np.where(s > 0, s * bracket * (1.0 + 1e-12), np.maximum(-mean, 0.0))


def slab_area(lo: np.ndarray, hi: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
    """The area of the sphere |x| = R between the planes x_i = lo and x_i = hi (any axis i)."""
    width = np.clip(hi, -radius_m, radius_m) - np.clip(lo, -radius_m, radius_m)
    return 2.0 * np.pi * radius_m * np.maximum(width, 0.0)


def box_area_bound(lo: np.ndarray, hi: np.ndarray, radius_m: np.ndarray) -> np.ndarray:
    """An upper bound on the area of |x| = R inside the box lo <= x <= hi (..., 3).

    Per axis i: the slab's area (``slab_area``), and, where the box's range along i excludes
    0 (|x_i| >= h > 0 on it, so the part of the sphere inside lies on one hemisphere), its
    projection onto the other two axes' plane: the hemisphere's area element is
    R / |x_i| dx_j dx_l <= (R / h) dx_j dx_l over the box's (clipped) rectangle.
    """
    r = np.asarray(radius_m, dtype=float)[..., None]
    slabs = slab_area(lo, hi, r)  # (..., 3)
    width = slabs / (2.0 * np.pi * np.where(r > 0, r, 1.0))
    h = np.where(lo > 0, lo, np.where(hi < 0, -hi, 0.0))
    rect = np.stack([width[..., 1] * width[..., 2], width[..., 0] * width[..., 2],
                     width[..., 0] * width[..., 1]], -1)  # fmt: skip
    with np.errstate(divide="ignore", invalid="ignore"):
        proj = np.where(h > 0, r * rect / np.where(h > 0, h, 1.0), np.inf)
    return np.min(np.minimum(slabs, proj), -1)


# Mahalanobis^2 levels of the shells of ``ellipsoid_areas`` / ``surface_gaussian_integral``
SHELLS = 0.5 * np.arange(1.0, 15.0) ** 2


def ellipsoid_areas(
    centre: np.ndarray, D: np.ndarray, radius_m: np.ndarray, levels: np.ndarray
) -> np.ndarray:
    """(N, K) upper bounds on the area of |x| = R inside each ellipsoid (x - c)^T diag(D)
    (x - c) <= levels[:, k] (D > 0, N x 3): the sphere inside the ellipsoid's bounding box
    (``box_area_bound``), at most the whole sphere. A compiled loop with ``box_area_bound``'s
    operations in its order (tests/safety/test_sphere_bounds.py checks the bits agree): in
    numpy the (N, K, 3) temporaries cost ~5x the arithmetic."""
    c = contiguous
    out = np.empty(np.shape(levels))
    if out.size:
        _areas(c(centre), c(D), c(radius_m), c(levels), out)
    return out


_TWO_PI, _FOUR_PI = 2.0 * np.pi, 4.0 * np.pi


@helper
def _clip(x: float, lo: float, hi: float) -> float:
    """np.clip for scalars (numpy's order: the lower limit first, NaN kept)."""
    y = x if (x != x or x > lo) else lo
    return y if (y != y or y < hi) else hi


@numba.njit(cache=True, error_model="numpy")
def _areas(
    centre: np.ndarray, D: np.ndarray, R: np.ndarray, levels: np.ndarray, out: np.ndarray
) -> None:
    slab, width, h = np.empty(3), np.empty(3), np.empty(3)
    for n in range(R.size):
        r = R[n]
        r_safe = r if r > 0 else 1.0
        sphere = _FOUR_PI * (r * r)
        for k in range(levels.shape[1]):
            sqrt_level = math.sqrt(levels[n, k])
            for i in range(3):  # box_area_bound's slabs (slab_area) and heights
                half = sqrt_level / math.sqrt(D[n, i])
                lo, hi = centre[n, i] - half, centre[n, i] + half
                slab[i] = (_TWO_PI * r) * nan_max(_clip(hi, -r, r) - _clip(lo, -r, r), 0.0)
                width[i] = slab[i] / (_TWO_PI * r_safe)
                h[i] = lo if lo > 0 else (-hi if hi < 0 else 0.0)
            area = 0.0
            for i in range(3):  # the least of each axis' slab and projection
                j, l = (1, 2) if i == 0 else ((0, 2) if i == 1 else (0, 1))
                proj = r * (width[j] * width[l]) / h[i] if h[i] > 0 else math.inf
                least = nan_min(slab[i], proj)
                area = least if i == 0 else nan_min(area, least)
            out[n, k] = nan_min(area, sphere)


def surface_gaussian_integral(
    centre: np.ndarray, D: np.ndarray, radius_m: np.ndarray
) -> np.ndarray:
    """(N,) an upper bound on the integral over |x| = R of exp(-s / 2), s = (x - c)^T diag(D)
    (x - c) (D > 0): the shells K_(k-1) < s <= K_k (SHELLS, K_0 = 0) each at most
    exp(-K_(k-1) / 2) times their ellipsoid's area (``ellipsoid_areas``), the rest of the
    sphere exp(-K_last / 2) times its area."""
    levels = np.broadcast_to(SHELLS, (radius_m.size, SHELLS.size))
    areas = ellipsoid_areas(centre, D, radius_m, levels)
    inner = (np.exp(-0.5 * np.r_[0.0, SHELLS[:-1]]) * areas).sum(1)
    return (inner + np.exp(-0.5 * SHELLS[-1]) * 4.0 * np.pi * radius_m**2) * (1.0 + 1e-9)
