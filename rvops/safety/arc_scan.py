"""One fused pass over a predicted arc: every per-point quantity the assessment scans.

The indicators (``indicators.projection_from``, the Mahalanobis distance, ``mad_from``), the
range, the cheap rigorous ellipsoid-distance bounds (``assess.ellipsoid_bounds_from``) and the
first-stage Pc upper bound of the whole-grid check (``indicators.grid_bounds``) all derive from
the same closed-form 3x3 invariants of (rho, C). In numpy each is a chain of ~150 whole-array
temporaries over B x G points, bound by memory traffic; here one compiled loop computes them
point by point in registers (the numpy functions stay the reference implementations, and
tests/safety/test_arc_scan.py checks the two agree). Same formulas, same NaN conventions:
the paper references are in those functions.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numba
import numpy as np
from numpy.typing import ArrayLike
from scipy.special import erfc

from rvops.safety.ellipsoid import BISECTION_STEPS, NEWTON_STEPS, ZERO_FRACTION

_MAX_FLOAT = float(np.finfo(float).max)


@dataclass(frozen=True)
class ArcScan:
    """Per-point arrays (B, G) of one arc for one hard-body radius and ellipsoid scale k.

    ``projection`` D_p (Goggin eq. 1, 1-sigma form), ``mahalanobis2`` M^2 = rho^T C^-1 rho
    (eq. 2), ``mad_t`` the Wilson-Hilferty variate t of Chan's MAD (eq. 8; MAD Pc =
    Phi(t), monotone in t, so the maximum is found on t and ``mad_pc`` evaluated only there;
    -inf where MAD is undefined), ``range_m`` |rho|, ``ellipsoid_lower`` /
    ``ellipsoid_upper`` rigorous bounds on the signed distance from the target to the
    k-ellipsoid, ``pc_bound`` a rigorous upper bound on Pc (Fisher slab's one-exp tail).
    """

    radius_m: float
    k: float
    projection: np.ndarray
    mahalanobis2: np.ndarray
    mad_t: np.ndarray
    range_m: np.ndarray
    ellipsoid_lower: np.ndarray
    ellipsoid_upper: np.ndarray
    pc_bound: np.ndarray | None


def scan_arc(
    means: np.ndarray, cov6: np.ndarray, radius_m: float, k: float, inflation: float,
    with_bound: bool = True,
) -> ArcScan:  # fmt: skip
    """ArcScan of means (B, G, 3) m and cov6 (B, 6, G) m^2 (``invariants.COV_PAIRS`` order).

    ``inflation`` multiplies the Pc bound (guards it against rounding, as in ``grid_bounds``);
    ``with_bound`` False skips it (``pc_bound`` is then None: only the grid check uses it).
    """
    B, G = means.shape[:2]
    out = np.empty((7 if with_bound else 6, B, G))
    if B and G:
        _scan(means, cov6, float(radius_m), float(k), float(inflation), with_bound, out)
    return ArcScan(
        float(radius_m), float(k), out[0], out[1], out[2], out[3], out[4], out[5],
        out[6] if with_bound else None,
    )  # fmt: skip


@numba.njit(inline="always")
def _nan_max(x: float, y: float) -> float:
    """np.maximum for scalars: NaN if either is NaN."""
    if x != x or y != y:
        return math.nan
    return x if x >= y else y


@numba.njit(inline="always")
def _nan_min(x: float, y: float) -> float:
    if x != x or y != y:
        return math.nan
    return x if x <= y else y


@numba.njit(inline="always")
def _nan_to_num(x: float, nan: float) -> float:
    """np.nan_to_num for a scalar with the given NaN replacement."""
    if x != x:
        return nan
    if x > _MAX_FLOAT:
        return _MAX_FLOAT
    if x < -_MAX_FLOAT:
        return -_MAX_FLOAT
    return x


@numba.njit(inline="always")
def _cbrt(x: float) -> float:
    return np.cbrt(x)


@numba.njit(inline="always", error_model="numpy")
def _chord_bound(A_ii: float, v_i: float, det: float, slack: float) -> float:
    """-(chord from the origin along axis i to the ellipsoid surface), NaN -> -inf."""
    qq, bb = A_ii / det, abs(v_i / det)
    return _nan_to_num(-(np.sqrt(bb * bb + qq * slack) - bb) / qq, -math.inf)


@numba.njit(inline="always")
def _point(means: np.ndarray, cov6: np.ndarray, i: int, j: int) -> tuple[float, ...]:
    """Mean (3) and the six distinct covariance entries of arc point (i, j)."""
    return (
        means[i, j, 0], means[i, j, 1], means[i, j, 2], cov6[i, 0, j], cov6[i, 1, j],
        cov6[i, 2, j], cov6[i, 3, j], cov6[i, 4, j], cov6[i, 5, j],
    )  # fmt: skip


@numba.njit(inline="always", error_model="numpy")
def _invariants(
    m0: float, m1: float, m2: float, a: float, b: float, c: float, d: float, e: float, f: float
) -> tuple[float, ...]:
    """The closed-form invariants of (rho, C) (invariants.ArcInvariants.build): adjugate
    diagonal, det, v = adj rho, u = C rho, M^2 = rho^T C^-1 rho (clipped at 0, NaN kept),
    |rho|^2 and rho^T C rho."""
    A00, A01, A02 = d * f - e * e, c * e - b * f, b * e - c * d
    A11, A12, A22 = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * A00 + b * A01 + c * A02
    v0 = A00 * m0 + A01 * m1 + A02 * m2
    v1 = A01 * m0 + A11 * m1 + A12 * m2
    v2 = A02 * m0 + A12 * m1 + A22 * m2
    u0, u1, u2 = a * m0 + b * m1 + c * m2, b * m0 + d * m1 + e * m2, c * m0 + e * m1 + f * m2
    q = (m0 * v0 + m1 * v1 + m2 * v2) / det
    M2 = q if not (q < 0.0) else 0.0
    rho2 = m0 * m0 + m1 * m1 + m2 * m2
    quad = m0 * u0 + m1 * u1 + m2 * u2
    return A00, A11, A22, det, v0, v1, v2, u0, u1, u2, M2, rho2, quad


def compiled_on_first_call(signature: str) -> Callable[[Callable[..., None]], Callable[..., None]]:
    """numba.njit(signature, cache=True, error_model="numpy"), compiled (or loaded from the
    disk cache) when first called rather than at import: ONE specialisation whatever the
    arrays' layouts (a strided view and a contiguous copy would otherwise compile twice), and
    only the kernels a run uses are compiled."""

    def wrap(py_func: Callable[..., None]) -> Callable[..., None]:
        compiled: Callable[..., None] | None = None

        def call(*args: object) -> None:
            nonlocal compiled
            if compiled is None:
                compiled = numba.njit(signature, cache=True, error_model="numpy")(py_func)
            compiled(*args)

        return call

    return wrap


# Layout-free arrays (A): means are a strided view of (B, G, 6) means in the pipeline,
# contiguous copies elsewhere.
_ARC = "float64[:, :, :], float64[:, :, :]"


@compiled_on_first_call(f"void({_ARC}, float64, float64, float64, boolean, float64[:, :, :])")
def _scan(
    means: np.ndarray,
    cov6: np.ndarray,
    R: float,
    k: float,
    inflation: float,
    with_bound: bool,
    out: np.ndarray,
) -> None:
    B, G = means.shape[0], means.shape[1]
    sk = np.sqrt(k)
    for bi in range(B):
        for gi in range(G):
            m0, m1, m2, a, b, c, d, e, f = _point(means, cov6, bi, gi)
            # invariants (invariants.ArcInvariants.build)
            A00, A11, A22, det, v0, v1, v2, u0, u1, u2, M2, rho2, quad = _invariants(
                m0, m1, m2, a, b, c, d, e, f
            )
            tr = a + d + f
            tr_adj = A00 + A11 + A22
            rho = np.sqrt(rho2)
            M = np.sqrt(M2)
            # projection (indicators.projection_from)
            out[0, bi, gi] = rho2 / np.sqrt(quad) if rho2 > 0 else 0.0
            out[1, bi, gi] = M2
            out[3, bi, gi] = rho
            # MAD (indicators.mad_from; Goggin eq. 3-9)
            s00, s11, s22 = a * a + b * b + c * c, b * b + d * d + e * e, c * c + e * e + f * f
            s01, s02, s12 = a * b + b * d + c * e, a * c + b * e + c * f, b * c + d * e + e * f
            tr2 = s00 + s11 + s22
            tr3 = a * s00 + d * s11 + f * s22 + 2.0 * (b * s01 + c * s02 + e * s12)
            mu = tr + rho2
            mu2 = 2.0 * (tr2 + 2.0 * quad)
            mu3 = 8.0 * (tr3 + 3.0 * (u0 * u0 + u1 * u1 + u2 * u2))
            n_dof = 8.0 * mu2**3 / (mu3 * mu3)
            chi2 = n_dof + np.sqrt(2.0 * n_dof / mu2) * (R * R - mu)
            t = (_cbrt(chi2 / n_dof) - (1.0 - 2.0 / (9.0 * n_dof))) / np.sqrt(2.0 / (9.0 * n_dof))
            out[2, bi, gi] = t if t == t else -math.inf
            # ellipsoid-distance bounds (assess.ellipsoid_bounds_from)
            sqrt_lam_min = np.sqrt(max(_nan_to_num(det / tr_adj, 0.0), 0.0))
            ray = rho * (1.0 - sk / M) if M > 0 else -math.inf
            inside_lower = _nan_max(ray, -np.sqrt(k * _nan_min(_nan_min(a, d), f)))
            slack = k - M2
            slack = slack if not (slack < 0.0) else 0.0
            inside_lower = _nan_max(inside_lower, _chord_bound(A00, v0, det, slack))
            inside_lower = _nan_max(inside_lower, _chord_bound(A11, v1, det, slack))
            inside_lower = _nan_max(inside_lower, _chord_bound(A22, v2, det, slack))
            outside = sk < M
            inner = (M - sk) * sqrt_lam_min if outside else inside_lower
            out[4, bi, gi] = _nan_max(rho - np.sqrt(k * tr), inner)
            out[5, bi, gi] = _nan_min(
                ray if outside else -(sk - M) * sqrt_lam_min, rho - sk * sqrt_lam_min
            )
            if not with_bound:
                continue
            # Pc bound, stage 0 of indicators.grid_bounds
            wn = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2) / abs(det)
            z = M - R * wn / M
            bound = (0.5 * np.exp(-0.5 * z * z) if z > 0 else 1.0) * inflation + 1e-300
            out[6, bi, gi] = bound if abs(bound) <= _MAX_FLOAT else 1.0


def mad_pc_from_t(t: np.ndarray) -> np.ndarray:
    """Chan's MAD Pc = Phi(t) (Goggin eq. 9) from ``ArcScan.mad_t``; 0 where t = -inf."""
    return 0.5 * erfc(-np.asarray(t, dtype=float) / np.sqrt(2.0))


def supporting_planes_at(
    means: np.ndarray, cov6: np.ndarray, bi: ArrayLike, gi: ArrayLike, k: float
) -> np.ndarray:
    """``assess.supporting_planes`` (a rigorous lower bound on the signed distance from the
    origin to the k-ellipsoid) at the points (bi, gi) of an arc, read in place."""
    bi, gi = np.asarray(bi, np.int64), np.asarray(gi, np.int64)
    out = np.empty(bi.size)
    if bi.size:
        _planes(means, cov6, bi, gi, float(k), out)
    return out


@numba.njit(inline="always", error_model="numpy")
def _plane(
    u0: float,
    u1: float,
    u2: float,
    m0: float,
    m1: float,
    m2: float,
    a: float,
    b: float,
    c: float,
    d: float,
    e: float,
    f: float,
    sk: float,
) -> float:
    """(u . rho - sqrt(k u^T C u)) / |u|, NaN and +inf -> -inf."""
    un = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    uCu = a * u0 * u0 + d * u1 * u1 + f * u2 * u2 + 2.0 * (b * u0 * u1 + c * u0 * u2 + e * u1 * u2)
    urho = u0 * m0 + u1 * m1 + u2 * m2
    plane = (urho - sk * np.sqrt(max(uCu, 0.0) if uCu == uCu else uCu)) / un
    if plane != plane or plane > _MAX_FLOAT:
        return -math.inf
    return plane if plane >= -_MAX_FLOAT else -_MAX_FLOAT


@compiled_on_first_call(f"void({_ARC}, int64[:], int64[:], float64, float64[:])")
def _planes(
    means: np.ndarray, cov6: np.ndarray, bi: np.ndarray, gi: np.ndarray, k: float, out: np.ndarray
) -> None:
    sk = np.sqrt(k)
    for n in range(bi.size):
        i, j = bi[n], gi[n]
        m0, m1, m2, a, b, c, d, e, f = _point(means, cov6, i, j)
        _, _, _, _, v0, v1, v2, u0, u1, u2, M2, rho2, quad = _invariants(
            m0, m1, m2, a, b, c, d, e, f
        )
        tr = a + d + f
        best = -math.inf
        # u along rho (lambda = inf)
        best = max(best, _plane(m0, m1, m2, m0, m1, m2, a, b, c, d, e, f, sk))
        # u = adj(C + l I) rho at l = 0 and the two isotropic estimates of the multiplier
        s_rho, s_fis = quad / rho2, rho2 / M2
        for lam in (0.0, np.sqrt(s_rho * rho2 / k) - s_rho, np.sqrt(s_fis * rho2 / k) - s_fis):
            lam = max(_nan_to_num(lam, 0.0), 0.0)
            w0 = v0 + lam * (tr * m0 - u0) + lam * lam * m0
            w1 = v1 + lam * (tr * m1 - u1) + lam * lam * m1
            w2 = v2 + lam * (tr * m2 - u2) + lam * lam * m2
            best = max(best, _plane(w0, w1, w2, m0, m1, m2, a, b, c, d, e, f, sk))
        out[n] = best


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
                g += (xp[a] / e[a]) ** 2
        active = (pole and s > 0.0) or g > 1.0
        dist2 = 0.0
        if active:
            u = _secular_root(ey, d, n_bisect, n_newton)
            for a in range(3):
                dist2 += (e[a] * e[a] * y[a] / (u + d[a]) - y[a]) ** 2
        else:
            for a in range(3):
                dist2 += (xp[a] - y[a]) ** 2
            free = s * np.sqrt(max(1.0 - g, 0.0))
            dist2 += free * free
        level = 0.0
        for a in range(3):
            if e[a] > 0.0:
                level += (y[a] / e[a]) ** 2
            elif y[a] > 0.0:
                level = math.inf
        out[n] = -np.sqrt(dist2) if level < 1.0 else np.sqrt(dist2)


@numba.njit(inline="always", error_model="numpy")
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


@numba.njit(inline="always", error_model="numpy")
def _secular_root(ey: np.ndarray, d: np.ndarray, n_bisect: int, n_newton: int) -> float:
    """Root u > 0 of F(u) = sum (e_i y_i / (u + d_i))^2 - 1: geometric bisection, then Newton
    from the left (``ellipsoid._root``)."""
    hi = max(np.sqrt(ey[0] ** 2 + ey[1] ** 2 + ey[2] ** 2), 1e-300)
    lo = min(max(max(ey[0] - d[0], ey[1] - d[1], ey[2] - d[2]), hi * 1e-300), hi)
    for _ in range(n_bisect):
        mid = np.sqrt(lo * hi)
        f = -1.0
        for a in range(3):
            f += (ey[a] / (mid + d[a])) ** 2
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
