"""The closed-form 3x3 invariants of a predicted mean and position covariance (rho, C) that every
indicator, Pc bound and ellipsoid screen uses, and the six-entry layout of symmetric 3x3
covariances (``cov6`` arrays)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

# The six distinct entries of a symmetric 3x3 matrix, in the order used by ``cov6`` arrays,
# and the map back to the full matrix (row-major).
COV_PAIRS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
_FULL_FROM_PAIRS = (0, 1, 2, 1, 3, 4, 2, 4, 5)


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
    ``quad = rho^T C rho``, ``M2 = rho^T C^-1 rho`` (clipped >= 0) and ``tr = tr C``. Computed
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
        with np.errstate(divide="ignore", invalid="ignore"):
            M2 = np.clip((m0 * v[0] + m1 * v[1] + m2 * v[2]) / det, 0.0, None)
        return cls(
            m=(m0, m1, m2), c=(a, b, c, d, e, f), adj=(A00, A01, A02, A11, A12, A22), det=det,
            v=v, u=u, rho2=m0 * m0 + m1 * m1 + m2 * m2, quad=m0 * u[0] + m1 * u[1] + m2 * u[2],
            M2=M2, tr=a + d + f,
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
