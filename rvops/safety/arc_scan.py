"""One fused pass over a predicted arc: every per-point quantity the assessment scans.

The indicators (``indicators.projection_from``, the Mahalanobis distance, ``mad_from``), the
range, the cheap rigorous ellipsoid-distance bounds (``ellipsoid_bounds.ellipsoid_bounds_from``)
and the first-stage Pc upper bound of the whole-grid check (``indicators.grid_bounds``) all
derive from the same closed-form 3x3 invariants of (rho, C). In numpy each is a chain of ~150 whole-array
temporaries over B x G points, bound by memory traffic; here one compiled pass computes them
row by row, the arithmetic vectorised over the row's points and only the cube root and exp
point by point (the numpy functions stay the reference implementations, and
tests/safety/test_arc_scan.py checks the two agree). Same formulas, same NaN conventions:
the paper references are in those functions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import erfc

from rvops.safety.invariants import (
    INVARIANT_ERR_DD,
    INVARIANT_ERR_PLAIN,
    INVARIANT_SWITCH,
    INVARIANT_TRUST,
    PC_ERR_COVERED,
    error_sums,
    two_prod,
    two_sum,
)
from rvops.safety.jit import (
    EXP_ZERO_BELOW,
    compiled_on_first_call,
    helper,
    inlined_helper,
    nan_max,
    nan_min,
)

_MAX_FLOAT = float(np.finfo(float).max)
_INV_SQRT2 = 1.0 / math.sqrt(2.0)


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


@helper
def _nan_to_num(x: float, nan: float) -> float:
    """np.nan_to_num for a scalar with the given NaN replacement."""
    if x != x:
        return nan
    if x > _MAX_FLOAT:
        return _MAX_FLOAT
    if x < -_MAX_FLOAT:
        return -_MAX_FLOAT
    return x


@helper
def _chord_bound(A_ii: float, v_i: float, det: float, slack: float) -> float:
    """-(chord from the origin along axis i to the ellipsoid surface), NaN -> -inf."""
    qq, bb = A_ii / det, abs(v_i / det)
    return _nan_to_num(-(np.sqrt(bb * bb + qq * slack) - bb) / qq, -math.inf)


@helper
def _point(means: np.ndarray, cov6: np.ndarray, i: int, j: int) -> tuple[float, ...]:
    """Mean (3) and the six distinct covariance entries of arc point (i, j)."""
    return (
        means[i, j, 0], means[i, j, 1], means[i, j, 2], cov6[i, 0, j], cov6[i, 1, j],
        cov6[i, 2, j], cov6[i, 3, j], cov6[i, 4, j], cov6[i, 5, j],
    )  # fmt: skip


_two_prod, _two_sum, _error_sums = helper(two_prod), helper(two_sum), helper(error_sums)
_EPS4 = 4.0 * float(np.finfo(float).eps)


@helper
def _ratio(s: float, x: float) -> float:
    return s / abs(x) if s > 0 else 0.0


@helper
def _relative_error(
    s_det: float, s_q: float, s_v: float, P00: float, P11: float, P22: float, s_quad: float,
    det: float, q: float, v_norm: float, A00: float, A11: float, A22: float, quad: float,
    tr: float, coeff: float,
) -> tuple[float, float]:  # fmt: skip
    """invariants.relative_error for scalars."""
    minors = max(max(_ratio(P00, A00), _ratio(P11, A11)), _ratio(P22, A22))
    cofactor = coeff * (s_det / abs(det) + _ratio(s_q, q) + _ratio(s_v, v_norm) + minors)
    entries = INVARIANT_ERR_PLAIN * (
        _ratio(s_quad, quad) + np.sqrt(tr * (A00 + A11 + A22) / abs(det))
    )
    return cofactor, cofactor + entries + _EPS4


@helper
def _dd_minor(x: float, y: float, z: float, w: float) -> tuple[float, float]:
    """invariants.dd_minor."""
    p1, e1 = _two_prod(x, y)
    p2, e2 = _two_prod(z, w)
    sh, sl = _two_sum(p1, -p2)
    return _two_sum(sh, sl + (e1 - e2))


@helper
def _dd_dot(
    x0: float, x1: float, x2: float, y0h: float, y0l: float, y1h: float, y1l: float,
    y2h: float, y2l: float,
) -> tuple[float, float]:  # fmt: skip
    """invariants.dd_dot."""
    sh, sl = _two_prod(y0h, x0)
    sl = sl + y0l * x0
    p, pe = _two_prod(y1h, x1)
    sh, se = _two_sum(sh, p)
    sl = sl + (se + (pe + y1l * x1))
    p, pe = _two_prod(y2h, x2)
    sh, se = _two_sum(sh, p)
    sl = sl + (se + (pe + y2l * x2))
    return _two_sum(sh, sl)


@helper
def dd_invariants(
    m0: float, m1: float, m2: float, a: float, b: float, c: float, d: float, e: float, f: float
) -> tuple[float, ...]:
    """invariants.dd_invariants (the adjugate, det, adj rho and rho^T adj rho in
    double-double, rounded)."""
    A00h, A00l = _dd_minor(d, f, e, e)
    A01h, A01l = _dd_minor(c, e, b, f)
    A02h, A02l = _dd_minor(b, e, c, d)
    A11h, A11l = _dd_minor(a, f, c, c)
    A12h, A12l = _dd_minor(b, c, a, e)
    A22h, A22l = _dd_minor(a, d, b, b)
    det, _ = _dd_dot(a, b, c, A00h, A00l, A01h, A01l, A02h, A02l)
    v0h, v0l = _dd_dot(m0, m1, m2, A00h, A00l, A01h, A01l, A02h, A02l)
    v1h, v1l = _dd_dot(m0, m1, m2, A01h, A01l, A11h, A11l, A12h, A12l)
    v2h, v2l = _dd_dot(m0, m1, m2, A02h, A02l, A12h, A12l, A22h, A22l)
    q, _ = _dd_dot(m0, m1, m2, v0h, v0l, v1h, v1l, v2h, v2l)
    return A00h, A01h, A02h, A11h, A12h, A22h, det, v0h, v1h, v2h, q


@helper
def _invariants_plain(
    m0: float, m1: float, m2: float, a: float, b: float, c: float, d: float, e: float, f: float
) -> tuple[float, ...]:
    """The closed-form invariants of (rho, C) (invariants.ArcInvariants.build) by plain
    cofactor expansion: adjugate (COV_PAIRS order), det, v = adj rho, u = C rho, M^2 =
    rho^T C^-1 rho (clipped at 0, NaN kept), |rho|^2, rho^T C rho, the relative error bound
    ``err`` and its cofactor part (``invariants.relative_error``). Branch-free."""
    A00, A01, A02 = d * f - e * e, c * e - b * f, b * e - c * d
    A11, A12, A22 = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * A00 + b * A01 + c * A02
    v0 = A00 * m0 + A01 * m1 + A02 * m2
    v1 = A01 * m0 + A11 * m1 + A12 * m2
    v2 = A02 * m0 + A12 * m1 + A22 * m2
    u0, u1, u2 = a * m0 + b * m1 + c * m2, b * m0 + d * m1 + e * m2, c * m0 + e * m1 + f * m2
    qq = m0 * v0 + m1 * v1 + m2 * v2
    quad = m0 * u0 + m1 * u1 + m2 * u2
    s_det, s_q, s_v, P00, P11, P22, s_quad = _error_sums(m0, m1, m2, a, b, c, d, e, f)
    v_norm = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    cofactor, err = _relative_error(s_det, s_q, s_v, P00, P11, P22, s_quad, det, qq, v_norm, A00,
                                    A11, A22, quad, a + d + f, INVARIANT_ERR_PLAIN)  # fmt: skip
    q = qq / det
    M2 = q if not (q < 0.0) else 0.0
    rho2 = m0 * m0 + m1 * m1 + m2 * m2
    return (A00, A01, A02, A11, A12, A22, det, v0, v1, v2, u0, u1, u2, M2, rho2, quad, err,
            cofactor)  # fmt: skip


@helper
def _invariants(
    m0: float, m1: float, m2: float, a: float, b: float, c: float, d: float, e: float, f: float
) -> tuple[float, ...]:
    """``_invariants_plain`` without its last entry, recomputed in double-double where the
    cofactor part of the error bound exceeds ``INVARIANT_SWITCH`` (as ArcInvariants.build)."""
    inv = _invariants_plain(m0, m1, m2, a, b, c, d, e, f)
    if not inv[17] > INVARIANT_SWITCH:
        return inv[:17]
    A00, A01, A02, A11, A12, A22, det, v0, v1, v2, qq = dd_invariants(m0, m1, m2, a, b, c, d, e, f)
    u0, u1, u2, quad = inv[10], inv[11], inv[12], inv[15]
    s_det, s_q, s_v, P00, P11, P22, s_quad = _error_sums(m0, m1, m2, a, b, c, d, e, f)
    v_norm = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    _, err = _relative_error(s_det, s_q, s_v, P00, P11, P22, s_quad, det, qq, v_norm, A00, A11,
                             A22, quad, a + d + f, INVARIANT_ERR_DD)  # fmt: skip
    q = qq / det
    M2 = q if not (q < 0.0) else 0.0
    return (A00, A01, A02, A11, A12, A22, det, v0, v1, v2, u0, u1, u2, M2, inv[14], quad, err)


@helper
def _pc_factor(err: float, M2: float) -> float:
    """invariants.ArcInvariants.pc_factor for a point."""
    if err > INVARIANT_TRUST:
        return math.inf
    x = 4.0 * err * (M2 + 1.0)
    return math.exp(x) if x > PC_ERR_COVERED else 1.0


# Layout-free arrays (A): means may be a strided view (the positions of (B, G, 6) means from
# the roe and kepler models) or contiguous (cw).
_ARC = "float64[:, :, :], float64[:, :, :]"


@inlined_helper
def _row_point(
    gi: int, point: np.ndarray, inv: tuple, R: float, k: float, sk: float,
    projection: np.ndarray, mahalanobis2: np.ndarray, range_m: np.ndarray, lower: np.ndarray,
    upper: np.ndarray, cube: np.ndarray, dof: np.ndarray, z: np.ndarray, err_out: np.ndarray,
) -> None:  # fmt: skip
    """The outputs of ``_row_arithmetic`` at point ``gi`` from its invariants ``inv``."""
    a, d, f = point[3, gi], point[6, gi], point[8, gi]
    b, c, e = point[4, gi], point[5, gi], point[7, gi]
    A00, A11, A22, det, v0, v1, v2 = inv[0], inv[3], inv[5], inv[6], inv[7], inv[8], inv[9]
    u0, u1, u2, M2, rho2, quad, err = inv[10], inv[11], inv[12], inv[13], inv[14], inv[15], inv[16]
    tr = a + d + f
    tr_adj = A00 + A11 + A22
    rho = np.sqrt(rho2)
    M = np.sqrt(M2)
    # projection (indicators.projection_from)
    projection[gi] = rho2 / np.sqrt(quad) if rho2 > 0 else 0.0
    mahalanobis2[gi] = M2
    range_m[gi] = rho
    # MAD (indicators.mad_from; Goggin eq. 3-9) up to its cube root
    s00, s11, s22 = a * a + b * b + c * c, b * b + d * d + e * e, c * c + e * e + f * f
    s01, s02, s12 = a * b + b * d + c * e, a * c + b * e + c * f, b * c + d * e + e * f
    tr2 = s00 + s11 + s22
    tr3 = a * s00 + d * s11 + f * s22 + 2.0 * (b * s01 + c * s02 + e * s12)
    mu = tr + rho2
    mu2 = 2.0 * (tr2 + 2.0 * quad)
    mu3 = 8.0 * (tr3 + 3.0 * (u0 * u0 + u1 * u1 + u2 * u2))
    n_dof = 8.0 * mu2**3 / (mu3 * mu3)
    chi2 = n_dof + np.sqrt(2.0 * n_dof / mu2) * (R * R - mu)
    cube[gi] = chi2 / n_dof
    dof[gi] = n_dof
    # ellipsoid-distance bounds (ellipsoid_bounds.ellipsoid_bounds_from)
    sqrt_lam_min = np.sqrt(max(_nan_to_num(det / tr_adj, 0.0), 0.0))
    ray = rho * (1.0 - sk / M) if M > 0 else -math.inf
    inside_lower = nan_max(ray, -np.sqrt(k * nan_min(nan_min(a, d), f)))
    slack = k - M2
    slack = slack if not (slack < 0.0) else 0.0
    inside_lower = nan_max(inside_lower, _chord_bound(A00, v0, det, slack))
    inside_lower = nan_max(inside_lower, _chord_bound(A11, v1, det, slack))
    inside_lower = nan_max(inside_lower, _chord_bound(A22, v2, det, slack))
    outside = sk < M
    inner = (M - sk) * sqrt_lam_min if outside else inside_lower
    lo = nan_max(rho - np.sqrt(k * tr), inner)
    hi = nan_min(ray if outside else -(sk - M) * sqrt_lam_min, rho - sk * sqrt_lam_min)
    if err > INVARIANT_TRUST:  # only the bounds that need no det
        lo = nan_max(rho - np.sqrt(k * tr), -np.sqrt(k * nan_min(nan_min(a, d), f)))
        hi = math.inf
    margin = 8.0 * err * (rho + np.sqrt(k * tr))  # ArcInvariants.distance_margin
    if margin > 0.0:
        lo, hi = lo - margin, hi + margin
    lower[gi], upper[gi] = lo, hi
    # Pc bound (stage 0 of indicators.grid_bounds) up to its exp
    wn = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2) / abs(det)
    z[gi] = M - R * wn / M
    err_out[gi] = err


@helper
def _row_arithmetic(
    point: np.ndarray, R: float, k: float, sk: float, projection: np.ndarray,
    mahalanobis2: np.ndarray, range_m: np.ndarray, lower: np.ndarray, upper: np.ndarray,
    cube: np.ndarray, dof: np.ndarray, z: np.ndarray, err: np.ndarray, redo: np.ndarray,
) -> None:  # fmt: skip
    """Every output of one arc row that needs no libm call, from its unit-stride ``point``
    (9, G) (mean and ``COV_PAIRS`` entries per point), and the arguments of the ones that do:
    MAD's cube root (``cube``, with ``dof``) and the Pc bound's exp (``z``, and the
    invariants' error bound ``err`` its factor needs). Arithmetic and selects only, on
    unit-stride arrays: LLVM vectorises it (four points per AVX2 instruction, the same IEEE
    operations, so the same bits as point by point). The points whose cofactors cancel
    (``INVARIANT_SWITCH``) are redone after, with the double-double invariants."""
    for gi in range(point.shape[1]):
        inv = _invariants_plain(
            point[0, gi], point[1, gi], point[2, gi], point[3, gi], point[4, gi], point[5, gi],
            point[6, gi], point[7, gi], point[8, gi],
        )  # fmt: skip
        redo[gi] = inv[17] > INVARIANT_SWITCH
        _row_point(gi, point, inv, R, k, sk, projection, mahalanobis2, range_m, lower, upper,
                   cube, dof, z, err)  # fmt: skip
    for gi in range(point.shape[1]):
        if redo[gi]:
            inv = _invariants(
                point[0, gi], point[1, gi], point[2, gi], point[3, gi], point[4, gi],
                point[5, gi], point[6, gi], point[7, gi], point[8, gi],
            )  # fmt: skip
            _row_point(gi, point, inv, R, k, sk, projection, mahalanobis2, range_m, lower,
                       upper, cube, dof, z, err)  # fmt: skip


@compiled_on_first_call(f"void({_ARC}, float64, float64, float64, boolean, float64[:, :, ::1])")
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
    point = np.empty((9, G))
    cube, dof, z, err = np.empty(G), np.empty(G), np.empty(G), np.empty(G)
    redo = np.empty(G, np.bool_)
    for bi in range(B):
        for gi in range(G):  # the row at unit stride, whatever the layout of the inputs
            for q in range(3):
                point[q, gi] = means[bi, gi, q]
            for q in range(6):
                point[3 + q, gi] = cov6[bi, q, gi]
        _row_arithmetic(
            point, R, k, sk, out[0, bi], out[1, bi], out[3, bi], out[4, bi], out[5, bi], cube,
            dof, z, err, redo,
        )  # fmt: skip
        for gi in range(G):
            n_dof = dof[gi]
            t = (np.cbrt(cube[gi]) - (1.0 - 2.0 / (9.0 * n_dof))) / np.sqrt(2.0 / (9.0 * n_dof))
            out[2, bi, gi] = t if t == t else -math.inf
        if not with_bound:
            continue
        for gi in range(G):
            tail = -0.5 * z[gi] * z[gi]
            fac = _pc_factor(err[gi], out[1, bi, gi])
            if fac == math.inf:  # invariants not trusted: no bound
                bound = inflation + 1e-300
            elif z[gi] > 0 and tail < EXP_ZERO_BELOW:
                bound = 1e-300  # 0.5 exp(tail) = 0
            else:
                bound = (0.5 * np.exp(tail) if z[gi] > 0 else 1.0) * inflation * fac + 1e-300
            out[6, bi, gi] = bound if abs(bound) <= _MAX_FLOAT else 1.0


def mad_pc_from_t(t: np.ndarray) -> np.ndarray:
    """Chan's MAD Pc = Phi(t) (Goggin eq. 9) from ``ArcScan.mad_t``; 0 where t = -inf."""
    return 0.5 * erfc(-np.asarray(t, dtype=float) / np.sqrt(2.0))


def supporting_planes_at(
    means: np.ndarray, cov6: np.ndarray, bi: ArrayLike, gi: ArrayLike, k: float
) -> np.ndarray:
    """``ellipsoid_bounds.supporting_planes`` (a rigorous lower bound on the signed distance
    from the origin to the k-ellipsoid) at the points (bi, gi) of an arc, read in place."""
    bi, gi = np.asarray(bi, np.int64), np.asarray(gi, np.int64)
    out = np.empty(bi.size)
    if bi.size:
        _planes(means, cov6, bi, gi, float(k), out)
    return out


@helper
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
    slack: float,
) -> float:
    """(u . rho - sqrt(k u^T C u)) / |u|, NaN and +inf -> -inf; ``slack`` (0 or the rounding
    allowance where the invariants are not trusted) widens both sums by slack |u| (|rho| +
    tr C |u|), since |u|^T |C| |u| <= tr C |u|^2."""
    un = np.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    uCu = a * u0 * u0 + d * u1 * u1 + f * u2 * u2 + 2.0 * (b * u0 * u1 + c * u0 * u2 + e * u1 * u2)
    urho = u0 * m0 + u1 * m1 + u2 * m2
    if slack > 0.0:
        uCu = uCu + slack * (a + d + f) * un * un
        urho = urho - slack * np.sqrt(m0 * m0 + m1 * m1 + m2 * m2) * un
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
        inv = _invariants(m0, m1, m2, a, b, c, d, e, f)
        v0, v1, v2, u0, u1, u2, M2, rho2, quad, err = inv[7:]
        tr = a + d + f
        sl = INVARIANT_ERR_PLAIN if err > INVARIANT_TRUST else 0.0
        best = -math.inf
        # u along rho (lambda = inf)
        best = max(best, _plane(m0, m1, m2, m0, m1, m2, a, b, c, d, e, f, sk, sl))
        # u = adj(C + l I) rho at l = 0 and the two isotropic estimates of the multiplier
        s_rho, s_fis = quad / rho2, rho2 / M2
        for lam in (0.0, np.sqrt(s_rho * rho2 / k) - s_rho, np.sqrt(s_fis * rho2 / k) - s_fis):
            lam = max(_nan_to_num(lam, 0.0), 0.0)
            w0 = v0 + lam * (tr * m0 - u0) + lam * lam * m0
            w1 = v1 + lam * (tr * m1 - u1) + lam * lam * m1
            w2 = v2 + lam * (tr * m2 - u2) + lam * lam * m2
            best = max(best, _plane(w0, w1, w2, m0, m1, m2, a, b, c, d, e, f, sk, sl))
        margin = 8.0 * err * (np.sqrt(rho2) + np.sqrt(k * tr)) if sl == 0.0 else 0.0
        out[n] = best - margin if margin > 0.0 else best


def bound_cascade_at(
    means: np.ndarray, cov6: np.ndarray, bi: ArrayLike, gi: ArrayLike, radius_m: float,
    first: np.ndarray, above: np.ndarray, inflation: float,
) -> np.ndarray:  # fmt: skip
    """Stages 1 and 2 of ``indicators.grid_bounds`` at the points (bi, gi): min(``first``,
    the Fisher slab (``pc_bounds.fisher_from``)), and where that is still > ``above`` (per
    point) the full ``pc_bounds.pc_upper_bound`` instead. Same formulas, NaN conventions and
    ``inflation`` as those numpy references (tests/safety/test_arc_scan.py)."""
    bi, gi = np.asarray(bi, np.int64), np.asarray(gi, np.int64)
    out = np.empty(bi.size)
    if bi.size:
        _cascade(means, cov6, bi, gi, float(radius_m), first, above, float(inflation), out)
    return out


@helper
def _ndtr(a: float) -> float:
    """scipy.special.ndtr for a scalar (Cephes: erf near 0, erfc in the tails)."""
    x = a * _INV_SQRT2
    z = abs(x)
    if z < _INV_SQRT2:
        return 0.5 + 0.5 * math.erf(x)
    y = 0.5 * math.erfc(z)
    return 1.0 - y if x > 0.0 else y


@helper
def _clip0(x: float) -> float:
    """np.clip(x, 0, None) with +0.0 for x <= 0 (a -0.0 sigma would flip a slab), NaN kept."""
    return x if (x > 0.0 or x != x) else 0.0


@helper
def _slab(center: float, sigma: float, R: float) -> float:
    """pc_bounds._slab_probability: P(|c + sigma z| <= R) on the far-tail side."""
    lo, hi = (-R - center) / sigma, (R - center) / sigma
    s = -1.0 if lo > 0.0 else 1.0
    return s * (_ndtr(s * hi) - _ndtr(s * lo))


@helper
def _conjugate(mi: float, mj: float, Cii: float, Cij: float, Cjj: float, a0: float, a1: float,
               a2: float, a_ll: float, det: float, vl: float, R: float,
               slab_i: float) -> float:  # fmt: skip
    """pc_bounds._conjugate_slab_product for the axis order (i, j, l): the entries of m, C,
    column l of adj(C) (a0, a1, a2; a_ll its diagonal entry) and v = adj(C) m it reads;
    ``slab_i`` = _slab(mi, sqrt(Cii), R), the axis-i slab the caller already has."""
    r = Cij / Cii
    n2 = math.sqrt(1.0 + r * r)
    s2 = math.sqrt(_clip0(Cjj - Cij * r)) / n2
    n3 = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    s3 = math.sqrt(_clip0(det * a_ll)) / n3
    prod = slab_i * _slab((mj - r * mi) / n2, s2, R) * _slab(vl / n3, s3, R)
    return prod if abs(prod) <= _MAX_FLOAT else 1.0


@compiled_on_first_call(
    f"void({_ARC}, int64[:], int64[:], float64, float64[:], float64[:], float64, float64[:])"
)
def _cascade(
    means: np.ndarray, cov6: np.ndarray, bi: np.ndarray, gi: np.ndarray, R: float,
    first: np.ndarray, above: np.ndarray, infl: float, out: np.ndarray,
) -> None:  # fmt: skip
    for n in range(bi.size):
        m0, m1, m2, a, b, c, d, e, f = _point(means, cov6, bi[n], gi[n])
        A00, A01, A02, A11, A12, A22, det, v0, v1, v2, _, _, _, M2, rho2, quad, err = _invariants(
            m0, m1, m2, a, b, c, d, e, f
        )
        fac = _pc_factor(err, M2)
        trusted = fac < math.inf
        M = math.sqrt(M2)
        wn = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2) / abs(det)
        fisher = _slab(M2 / wn, M / wn, R)
        fisher = fisher if (M2 > 0.0 and abs(fisher) <= _MAX_FLOAT and trusted) else 1.0
        fisher = min(max(fisher * (fac if trusted else 1.0) * infl + 1e-300, 0.0), 1.0)
        bound = nan_min(first[n], fisher)
        if not bound > above[n]:
            out[n] = bound
            continue
        # pc_bounds.pc_upper_bound (the terms that need det only where trusted, inflated by fac)
        bound = fisher / infl
        slab0, slab1 = _slab(m0, math.sqrt(a), R), _slab(m1, math.sqrt(d), R)
        bound = nan_min(bound, slab0)
        bound = nan_min(bound, slab1)
        bound = nan_min(bound, _slab(m2, math.sqrt(f), R))
        if trusted:
            rho = math.sqrt(rho2)
            along = _slab(rho, math.sqrt(quad) / rho, R) * fac if rho > 0.0 else 1.0
            bound = nan_min(bound, along)
            lam_min = max(_nan_to_num(det / (A00 + A11 + A22), 0.0), 1e-300)
            mm = nan_max(_clip0(rho - R) / math.sqrt(a + d + f), M - R / math.sqrt(lam_min))
            density = (4.0 / 3.0) * math.pi * R**3 * (2.0 * math.pi) ** -1.5 / math.sqrt(det)
            density = density * math.exp(-0.5 * mm * mm) * fac
            bound = nan_min(bound, density if det > 0.0 else 1.0)
            # axis orders (0, 2, 1) and (1, 0, 2)
            conj = _conjugate(m0, m2, a, c, f, A01, A11, A12, A11, det, v1, R, slab0) * fac
            bound = nan_min(bound, conj)
            conj = _conjugate(m1, m0, d, b, a, A02, A12, A22, A22, det, v2, R, slab1) * fac
            bound = nan_min(bound, conj)
        bound = bound * infl + 1e-300
        out[n] = bound if bound != bound else min(max(bound, 0.0), 1.0)
