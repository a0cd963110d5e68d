"""The closed-form 3x3 invariants of a predicted mean and position covariance (rho, C) that every
indicator, Pc bound and ellipsoid screen uses, and the six-entry layout of symmetric 3x3
covariances (``cov6`` arrays)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike

# The six distinct entries of a symmetric 3x3 matrix, in the order used by ``cov6`` arrays,
# and the map back to the full matrix (row-major).
COV_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
_FULL_FROM_PAIRS = (0, 1, 2, 1, 3, 4, 2, 4, 5)
# scalars or arrays of the same shape (the reference arithmetic works on either)
Values = TypeVar("Values", np.ndarray, float)

_EPS = float(np.finfo(float).eps)
# Rounding-error coefficients of the cofactor expansion (error <= coefficient x the sum of the
# absolute values of its products; Higham, Accuracy and Stability, 2nd ed., sec. 3.1: gamma_n
# for depth n <= 8, doubled) and of the same expansion in double-double (Ogita, Rump & Oishi
# 2005, sec. 4: twice the working precision, squared coefficient, generously rounded up).
INVARIANT_ERR_PLAIN = 64.0 * _EPS
INVARIANT_ERR_DD = 256.0 * _EPS * _EPS
# Cofactor part of the relative error bound of the plain invariants above which they are recomputed in
# double-double; below it they are used as they are (ordinary covariances stay bit-identical).
INVARIANT_SWITCH = 1e-10
# Relative error bound above which the invariants are not trusted at all: the Pc and
# ellipsoid bounds fall back to the ones that need no det (axis slabs, trace, diagonal).
INVARIANT_TRUST = 1e-3
# Below this the Pc bounds' own inflation (pc_bounds.BOUND_INFLATION) covers the error.
PC_ERR_COVERED = 1e-10


def cov_to_pairs(cov: ArrayLike) -> np.ndarray:
    """(..., 3, 3) symmetric -> (..., 6) distinct entries in COV_PAIRS order."""
    cov = np.asarray(cov, dtype=float)
    return cov[..., [p[0] for p in COV_PAIRS], [p[1] for p in COV_PAIRS]]


def pairs_to_cov(c6: ArrayLike) -> np.ndarray:
    """(..., 6) distinct entries -> (..., 3, 3) symmetric matrices."""
    c6 = np.asarray(c6, dtype=float)
    return c6[..., _FULL_FROM_PAIRS].reshape(c6.shape[:-1] + (3, 3))


@dataclass
class ArcInvariants:
    """Closed-form invariants of (rho, C) shared by every indicator, bound and screen.

    Each field is an array over the points (struct of arrays, e.g. (B, G)): the mean
    components ``m``, the distinct covariance entries ``c`` (COV_PAIRS order), the adjugate
    ``adj`` (same order), ``det``, ``v = adj rho``, ``u = C rho``, ``rho2 = |rho|^2``,
    ``quad = rho^T C rho``, ``M2 = rho^T C^-1 rho`` (clipped >= 0), ``tr = tr C`` and ``err``,
    a bound on the relative rounding error of det, adj, v and M^2 (``relative_error``): the
    cofactor expansion cancels for needle-shaped C (error ~ eps (s1^2 / (s2 s3))^2), so where
    ``err`` > ``INVARIANT_SWITCH`` they are recomputed in double-double. Computed
    once per arc, so projection, Mahalanobis, MAD, the Pc bounds and the ellipsoid screens do
    not repeat the 3x3 algebra (and never call LAPACK).
    """

    m: tuple
    c: tuple
    adj: tuple
    det: np.ndarray
    v: tuple
    u: tuple
    rho2: np.ndarray
    quad: np.ndarray
    M2: np.ndarray
    tr: np.ndarray
    err: np.ndarray

    @property
    def trusted(self) -> np.ndarray:
        """Where the invariants' relative error bound ``err`` is small enough to bound with
        (NaN inputs count as trusted: they keep their NaN conventions)."""
        return ~(self.err > INVARIANT_TRUST)

    def pc_factor(self) -> np.ndarray:
        """Inflation of a Pc bound for the invariants' error: a relative error r in M^2, det
        and the adjugate moves a Gaussian exponent of at most M^2 / 2 by ~2 r M^2 (every slab
        and density exponent is <= the Mahalanobis distance of the origin), 1 where
        ``PC_ERR_COVERED``, inf (no bound) where not ``trusted`` or where it overflows."""
        x = 4.0 * self.err * (self.M2 + 1.0)
        with np.errstate(over="ignore", invalid="ignore"):
            fac = np.where(x > PC_ERR_COVERED, np.exp(x), 1.0)
        return np.where(self.trusted, fac, np.inf)

    def distance_margin(self, k: float) -> np.ndarray:
        """Absolute error bound of the ellipsoid-distance bounds for the invariants' error
        (every term is <= |rho| + sqrt(k tr C) in size and has relative error <= ~2 r); 0
        where that is not positive (NaN kept out)."""
        with np.errstate(invalid="ignore"):
            margin = 8.0 * self.err * (np.sqrt(self.rho2) + np.sqrt(k * self.tr))
        return np.where(margin > 0, margin, 0.0)

    @classmethod
    def build(
        cls,
        mean: np.ndarray,
        a: np.ndarray,
        b: np.ndarray,
        c: np.ndarray,
        d: np.ndarray,
        e: np.ndarray,
        f: np.ndarray,
    ) -> ArcInvariants:
        """mean (..., 3); a..f = C00, C01, C02, C11, C12, C22 (arrays of the same shape)."""
        m0, m1, m2 = mean[..., 0], mean[..., 1], mean[..., 2]
        A00 = d * f - e * e
        A01 = c * e - b * f
        A02 = b * e - c * d
        A11 = a * f - c * c
        A12 = b * c - a * e
        A22 = a * d - b * b
        det = a * A00 + b * A01 + c * A02
        v = (A00 * m0 + A01 * m1 + A02 * m2, A01 * m0 + A11 * m1 + A12 * m2,
             A02 * m0 + A12 * m1 + A22 * m2)  # fmt: skip
        u = (a * m0 + b * m1 + c * m2, b * m0 + d * m1 + e * m2, c * m0 + e * m1 + f * m2)
        q = m0 * v[0] + m1 * v[1] + m2 * v[2]
        quad = m0 * u[0] + m1 * u[1] + m2 * u[2]
        sums = error_sums(m0, m1, m2, a, b, c, d, e, f)

        def error(A00, A11, A22, det, v, q, coeff: float) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
            v_norm = np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
            with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
                return relative_error(sums, det, q, v_norm, A00, A11, A22, quad, a + d + f,
                                      A00 + A11 + A22, coeff)  # fmt: skip

        cofactor, err = error(A00, A11, A22, det, v, q, INVARIANT_ERR_PLAIN)
        redo = cofactor > INVARIANT_SWITCH
        if np.any(redo):
            dd = dd_invariants(m0, m1, m2, a, b, c, d, e, f)
            _, err_dd = error(dd[0], dd[3], dd[5], dd[6], dd[7:10], dd[10], INVARIANT_ERR_DD)
            A00, A01, A02, A11, A12, A22, det = (np.where(redo, x, y) for x, y in zip(
                dd[:7], (A00, A01, A02, A11, A12, A22, det)))  # fmt: skip
            v = (
                np.where(redo, dd[7], v[0]),
                np.where(redo, dd[8], v[1]),
                np.where(redo, dd[9], v[2]),
            )
            q = np.where(redo, dd[10], q)
            err = np.where(redo, err_dd, err)
        with np.errstate(divide="ignore", invalid="ignore"):
            M2 = np.clip(q / det, 0.0, None)
        return cls(
            m=(m0, m1, m2), c=(a, b, c, d, e, f), adj=(A00, A01, A02, A11, A12, A22), det=det,
            v=v, u=u, rho2=m0 * m0 + m1 * m1 + m2 * m2, quad=quad,
            M2=M2, tr=a + d + f, err=err,
        )  # fmt: skip

    @classmethod
    def of(cls, mean: ArrayLike, cov: ArrayLike) -> ArcInvariants:
        """From mean (..., 3) m and cov (..., 3, 3) m^2."""
        mean = np.asarray(mean, dtype=float)
        cov = np.asarray(cov, dtype=float)
        shape = np.broadcast_shapes(mean.shape[:-1], cov.shape[:-2])
        mean = np.broadcast_to(mean, shape + (3,))
        cov = np.broadcast_to(cov, shape + (3, 3))
        return cls.build(mean, *(cov[..., i, j] for i, j in COV_PAIRS))

    @property
    def wn(self) -> np.ndarray:
        """|C^-1 rho| = |adj rho| / |det|."""
        v0, v1, v2 = self.v
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.sqrt(v0 * v0 + v1 * v1 + v2 * v2) / np.abs(self.det)

    @property
    def tr_adj(self) -> np.ndarray:
        """Sum of the principal 2x2 minors (= sum of pairwise eigenvalue products)."""
        return self.adj[0] + self.adj[3] + self.adj[5]

    @property
    def min_diag(self) -> np.ndarray:
        return np.minimum(np.minimum(self.c[0], self.c[3]), self.c[5])


def error_sums(
    m0: Values, m1: Values, m2: Values, a: Values, b: Values, c: Values, d: Values, e: Values,
    f: Values,
) -> tuple[Values, ...]:  # fmt: skip
    """Sums of the absolute values of the products in the cofactor expansions (their rounding
    errors are <= a few eps times these; scalars or arrays): of det C, rho^T adj(C) rho, each
    entry of adj(C) rho (as a norm), the principal 2x2 minors, and rho^T C rho."""
    P00, P11, P22 = abs(d * f) + e * e, abs(a * f) + c * c, abs(a * d) + b * b
    P01, P02, P12 = abs(c * e) + abs(b * f), abs(b * e) + abs(c * d), abs(b * c) + abs(a * e)
    s_det = abs(a) * P00 + abs(b) * P01 + abs(c) * P02
    n0, n1, n2 = abs(m0), abs(m1), abs(m2)
    w0, w1, w2 = (
        P00 * n0 + P01 * n1 + P02 * n2,
        P01 * n0 + P11 * n1 + P12 * n2,
        P02 * n0 + P12 * n1 + P22 * n2,
    )
    s_quad = (n0 * (abs(a) * n0 + abs(b) * n1 + abs(c) * n2) + n1 * (abs(b) * n0 + abs(d) * n1
              + abs(e) * n2) + n2 * (abs(c) * n0 + abs(e) * n1 + abs(f) * n2))  # fmt: skip
    s_v = np.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    return s_det, n0 * w0 + n1 * w1 + n2 * w2, s_v, P00, P11, P22, s_quad


def _ratio(s: np.ndarray, x: np.ndarray) -> np.ndarray:
    return np.where(s > 0, s / abs(x), 0.0)


def relative_error(
    sums: tuple[np.ndarray, ...], det: np.ndarray, q: np.ndarray, v_norm: np.ndarray,
    A00: np.ndarray, A11: np.ndarray, A22: np.ndarray, quad: np.ndarray, tr: np.ndarray,
    tr_adj: np.ndarray, coeff: float,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(bound on the relative rounding error of det, adj, v, M^2 from the cofactor expansion,
    in plain (``coeff`` INVARIANT_ERR_PLAIN) or double-double arithmetic; the same plus that of
    the sums the consumers form from the entries: rho^T C rho (a posteriori) and u^T C u,
    Schur complements (a priori, <= eps sqrt(lambda_max / lambda_min), lambda_max /
    lambda_min <= tr tr_adj / det)) from the ``error_sums``; NaN for NaN inputs (arrays;
    arc_scan._relative_error is the scalar twin)."""
    s_det, s_q, s_v, P00, P11, P22, s_quad = sums
    minors = np.maximum(np.maximum(_ratio(P00, A00), _ratio(P11, A11)), _ratio(P22, A22))
    cofactor = coeff * (s_det / abs(det) + _ratio(s_q, q) + _ratio(s_v, v_norm) + minors)
    entries = INVARIANT_ERR_PLAIN * (_ratio(s_quad, quad) + np.sqrt(tr * tr_adj / abs(det)))
    return cofactor, cofactor + entries + 4.0 * _EPS


def two_prod(x: Values, y: Values) -> tuple[Values, Values]:
    """x y = p + e exactly (Dekker's product, no FMA; scalars or arrays)."""
    p = x * y
    t = 134217729.0 * x
    xh = t - (t - x)
    xl = x - xh
    t = 134217729.0 * y
    yh = t - (t - y)
    yl = y - yh
    return p, ((xh * yh - p) + xh * yl + xl * yh) + xl * yl


def two_sum(x: Values, y: Values) -> tuple[Values, Values]:
    """x + y = s + e exactly (Knuth's branch-free sum)."""
    s = x + y
    bb = s - x
    return s, (x - (s - bb)) + (y - bb)


def dd_minor(x: Values, y: Values, z: Values, w: Values) -> tuple[Values, Values]:
    """x y - z w in double-double (hi, lo) from two exact products."""
    p1, e1 = two_prod(x, y)
    p2, e2 = two_prod(z, w)
    sh, sl = two_sum(p1, -p2)
    return two_sum(sh, sl + (e1 - e2))


def dd_dot(
    x0: Values, x1: Values, x2: Values, y0h: Values, y0l: Values, y1h: Values, y1l: Values,
    y2h: Values, y2l: Values,
) -> tuple[Values, Values]:  # fmt: skip
    """x . y for doubles x and double-doubles y, compensated (Ogita, Rump & Oishi 2005,
    Dot2), as (hi, lo)."""
    sh, sl = two_prod(y0h, x0)
    sl = sl + y0l * x0
    p, pe = two_prod(y1h, x1)
    sh, se = two_sum(sh, p)
    sl = sl + (se + (pe + y1l * x1))
    p, pe = two_prod(y2h, x2)
    sh, se = two_sum(sh, p)
    sl = sl + (se + (pe + y2l * x2))
    return two_sum(sh, sl)


def dd_invariants(
    m0: Values, m1: Values, m2: Values, a: Values, b: Values, c: Values, d: Values, e: Values,
    f: Values,
) -> tuple[Values, ...]:  # fmt: skip
    """(A00, A01, A02, A11, A12, A22, det, v0, v1, v2, q = rho^T adj rho) in double-double,
    rounded to double (arc_scan.dd_invariants is the compiled twin)."""
    A00h, A00l = dd_minor(d, f, e, e)
    A01h, A01l = dd_minor(c, e, b, f)
    A02h, A02l = dd_minor(b, e, c, d)
    A11h, A11l = dd_minor(a, f, c, c)
    A12h, A12l = dd_minor(b, c, a, e)
    A22h, A22l = dd_minor(a, d, b, b)
    det, _ = dd_dot(a, b, c, A00h, A00l, A01h, A01l, A02h, A02l)
    v0h, v0l = dd_dot(m0, m1, m2, A00h, A00l, A01h, A01l, A02h, A02l)
    v1h, v1l = dd_dot(m0, m1, m2, A01h, A01l, A11h, A11l, A12h, A12l)
    v2h, v2l = dd_dot(m0, m1, m2, A02h, A02l, A12h, A12l, A22h, A22l)
    q, _ = dd_dot(m0, m1, m2, v0h, v0l, v1h, v1l, v2h, v2l)
    return A00h, A01h, A02h, A11h, A12h, A22h, det, v0h, v1h, v2h, q
