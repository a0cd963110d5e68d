"""Eberly's signed distance from the target to the k-ellipsoid at chosen points of an arc,
compiled (numba): the exact stage of ``assess._min_ellipsoid_distance`` after the rigorous
bounds of ``arc_scan`` have pruned the grid. ``ellipsoid.ellipsoid_distance`` is the numpy
reference (tests/safety/test_arc_scan.py checks the two agree).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from rvops.safety.ellipsoid import BISECTION_STEPS, NEWTON_STEPS, ZERO_FRACTION
from rvops.safety.jit import compiled_on_first_call, helper

_ARC = "float64[:, :, :], float64[:, :, :]"  # layout-free means and cov6, as in arc_scan


def ellipsoid_distance_at(
    means: np.ndarray, cov6: np.ndarray, bi: ArrayLike, gi: ArrayLike, k: float
) -> np.ndarray:
    """``ellipsoid.ellipsoid_distance`` from the origin (the target) at the points (bi, gi) of
    an arc, read in place: the signed distance to the k-ellipsoid surface (Posch eq. 5-10,
    Eberly's method with the degenerate cases; see ``ellipsoid`` for the departures from the
    printed text), negative inside. Compiled: per point an eigendecomposition and 12 + 12
    bisection/Newton steps, without numpy's per-step array overhead."""
    bi, gi = np.asarray(bi, np.int64), np.asarray(gi, np.int64)
    out = np.empty(bi.size)
    if bi.size:
        _eberly(means, cov6, bi, gi, float(k), BISECTION_STEPS, NEWTON_STEPS, ZERO_FRACTION, out)
    return out


@compiled_on_first_call(
    f"void({_ARC}, int64[:], int64[:], float64, int64, int64, float64, float64[:])"
)
def _eberly(
    means: np.ndarray,
    cov6: np.ndarray,
    bi: np.ndarray,
    gi: np.ndarray,
    k: float,
    n_bisect: int,
    n_newton: int,
    zero: float,
    out: np.ndarray,
) -> None:
    C, vec, lam = np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    e, y, d, ey, xp = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    for n in range(bi.size):
        i, j = bi[n], gi[n]
        C[0, 0], C[0, 1], C[0, 2] = cov6[i, 0, j], cov6[i, 1, j], cov6[i, 2, j]
        C[1, 1], C[1, 2], C[2, 2] = cov6[i, 3, j], cov6[i, 4, j], cov6[i, 5, j]
        C[1, 0], C[2, 0], C[2, 1] = C[0, 1], C[0, 2], C[1, 2]
        _eigh3(C, lam, vec)  # ascending; used largest first below (as error_ellipsoid)
        for a in range(3):
            col = 2 - a
            e[a] = np.sqrt(k * max(lam[col], 0.0))
            proj = vec[0, col] * means[i, j, 0] + vec[1, col] * means[i, j, 1]
            y[a] = abs(proj + vec[2, col] * means[i, j, 2])
        # Posch eq. 5-10 in u = tau + e_min^2 (ellipsoid._distance_in_axes)
        s = e[2]
        scale = max(e[0], e[1], e[2], y[0], y[1], y[2])
        pole = False
        g = 0.0
        for a in range(3):
            if y[a] <= zero * scale:
                y[a] = 0.0
            d[a] = e[a] * e[a] - s * s
            if d[a] <= zero * scale * scale:
                d[a] = 0.0
            ey[a] = e[a] * y[a]
            if d[a] == 0.0 and y[a] > 0.0:
                pole = True
            xp[a] = e[a] * e[a] * y[a] / d[a] if d[a] > 0.0 else 0.0
            if d[a] > 0.0:
                q = xp[a] / e[a]
                g += q * q
        active = (pole and s > 0.0) or g > 1.0
        dist2 = 0.0
        if active:
            u = _secular_root(ey, d, n_bisect, n_newton)
            for a in range(3):
                q = e[a] * e[a] * y[a] / (u + d[a]) - y[a]
                dist2 += q * q
        else:
            for a in range(3):
                q = xp[a] - y[a]
                dist2 += q * q
            free = s * np.sqrt(max(1.0 - g, 0.0))
            dist2 += free * free
        level = 0.0
        for a in range(3):
            if e[a] > 0.0:
                q = y[a] / e[a]
                level += q * q
            elif y[a] > 0.0:
                level = math.inf
        out[n] = -np.sqrt(dist2) if level < 1.0 else np.sqrt(dist2)


@helper
def _eigh3(A: np.ndarray, lam: np.ndarray, vec: np.ndarray) -> None:
    """Eigenvalues (ascending) into lam and eigenvectors (columns) into vec of the symmetric
    3x3 A (overwritten): cyclic Jacobi rotations to machine precision (Golub & Van Loan,
    alg. 8.5.3). Lighter to compile than np.linalg.eigh (LAPACK), as accurate for 3x3."""
    for i in range(3):
        for j in range(3):
            vec[i, j] = 1.0 if i == j else 0.0
    for _ in range(32):
        off = A[0, 1] * A[0, 1] + A[0, 2] * A[0, 2] + A[1, 2] * A[1, 2]
        diag = A[0, 0] * A[0, 0] + A[1, 1] * A[1, 1] + A[2, 2] * A[2, 2]
        if not off > 1e-36 * diag:
            break
        for r in range(3):  # the pairs (0, 1), (0, 2), (1, 2)
            p, q = (0 if r < 2 else 1), (1 if r == 0 else 2)
            apq = A[p, q]
            if apq == 0.0:
                continue
            theta = (A[q, q] - A[p, p]) / (2.0 * apq)
            t = (1.0 if theta >= 0.0 else -1.0) / (abs(theta) + np.sqrt(theta * theta + 1.0))
            c = 1.0 / np.sqrt(t * t + 1.0)
            s = t * c
            for k in range(3):  # A <- A J (columns p, q)
                akp, akq = A[k, p], A[k, q]
                A[k, p], A[k, q] = c * akp - s * akq, s * akp + c * akq
            for k in range(3):  # A <- J^T A (rows p, q)
                apk, aqk = A[p, k], A[q, k]
                A[p, k], A[q, k] = c * apk - s * aqk, s * apk + c * aqk
            for k in range(3):
                vkp, vkq = vec[k, p], vec[k, q]
                vec[k, p], vec[k, q] = c * vkp - s * vkq, s * vkp + c * vkq
    for i in range(3):
        lam[i] = A[i, i]
    for i in range(1, 3):  # ascending, vectors alongside
        j = i
        while j > 0 and lam[j - 1] > lam[j]:
            lam[j - 1], lam[j] = lam[j], lam[j - 1]
            for k in range(3):
                vec[k, j - 1], vec[k, j] = vec[k, j], vec[k, j - 1]
            j -= 1


@helper
def _secular_root(ey: np.ndarray, d: np.ndarray, n_bisect: int, n_newton: int) -> float:
    """Root u > 0 of F(u) = sum (e_i y_i / (u + d_i))^2 - 1: geometric bisection, then Newton
    from the left (``ellipsoid._root``)."""
    hi = max(np.sqrt(ey[0] * ey[0] + ey[1] * ey[1] + ey[2] * ey[2]), 1e-300)
    lo = min(max(max(ey[0] - d[0], ey[1] - d[1], ey[2] - d[2]), hi * 1e-300), hi)
    for _ in range(n_bisect):
        mid = np.sqrt(lo * hi)
        f = -1.0
        for a in range(3):
            q = ey[a] / (mid + d[a])
            f += q * q
        if f > 0.0:
            lo = mid
        else:
            hi = mid
    u = lo
    for _ in range(n_newton):
        f, df = -1.0, 0.0
        for a in range(3):
            q = ey[a] / (u + d[a])
            f += q * q
            df -= 2.0 * q * q / (u + d[a])
        step = -f / df if df < 0.0 else 0.0
        u = min(max(u + max(step, 0.0), u), hi)
    return u
