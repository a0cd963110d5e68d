"""``pc_sphere``: P(|r| <= R) for r ~ N(mean, cov), the accurate instantaneous collision
probability, and the router that sends each case to one method.

Principal frame (eigenvalues l3 <= l2 <= l1), then: the rigorous fast exits (``exits``); the
transverse Gauss-Hermite rule where its embedded check accepts (``hermite``); else the polar
rule (sigma_2 >= POLAR_MIN_SIGMA R, ``polar``), the needle rule (``needle``) or the Cartesian
nested quadrature (round, far-tail or rank-deficient small blobs, ``cartesian``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rvops.safety.pc.cartesian import cartesian_pc
from rvops.safety.pc.exits import fast_exits, mahalanobis_gap_squared
from rvops.safety.pc.hermite import transverse_hermite
from rvops.safety.pc.inputs import check_principal_inputs
from rvops.safety.pc.needle import needle_pc
from rvops.safety.pc.polar import POLAR_MIN_SIGMA, polar_pc
from rvops.safety.pc.quadrature import chunked, principal_from

# Polar branch: cases whose middle principal sigma is >= POLAR_MIN_SIGMA R (``polar``).
# Needle branch: every other case with sigma_3 > 0, except small blobs (largest sigma below
# SMALL_BLOB_SIGMA R) whose Mahalanobis distance to the ball exceeds SMALL_BLOB_GAP: those
# far-tail cases stay with the Cartesian rule...
SMALL_BLOB_SIGMA = 0.2
SMALL_BLOB_GAP = 6.0
# ... and round small blobs (sigma_1 / sigma_3 below this): their principal axes say nothing
# about where the mass meets the sphere, the Cartesian frame does.
SMALL_BLOB_ANISOTROPY = 2.0


def pc_sphere(mean: ArrayLike, cov: ArrayLike, radius_m: ArrayLike) -> np.ndarray:
    """P(|r| <= radius_m) for r ~ N(mean, cov): the accurate instantaneous collision probability.

    mean: (..., 3) m, cov: (..., 3, 3) m^2 (positive semi-definite), radius_m: (...) m, >= 0,
    inf allowed. Returns (...) probability. Relative error <= 1e-6 where P >= 1e-12, absolute
    <= 1e-15 below (P < 1e-16 may be returned as 0). Method, routing and measured accuracy:
    docs/safety.md.
    """
    mean, lam, vec, r = check_principal_inputs(mean, cov, radius_m, "pc_sphere")
    shape = np.broadcast_shapes(mean.shape[:-1], lam.shape[:-1], r.shape)
    mean = np.broadcast_to(mean, shape + (3,))
    lam = np.broadcast_to(lam, shape + (3,))
    vec = np.broadcast_to(vec, shape + (3, 3))
    r = np.broadcast_to(r, shape)
    finite_r = np.where(np.isfinite(r), r, 0.0)
    m, lam = principal_from(mean.reshape(-1, 3), lam.reshape(-1, 3), vec.reshape(-1, 3, 3))
    flat_r = finite_r.reshape(-1)
    negligible, certain, certain_value = fast_exits(m, lam, flat_r)
    p = np.where(certain, certain_value, 0.0)
    rest = ~negligible & ~certain
    p[rest] = full_quadrature(m[rest], lam[rest], flat_r[rest])
    p = np.where(np.isinf(r), 1.0, p.reshape(shape))
    return np.clip(p, 0.0, 1.0)


def full_quadrature(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The branches after the fast exits (principal-frame m, lam; finite r): the transverse
    Gauss-Hermite rule where it is accepted, the adaptive-split quadratures elsewhere."""
    p, accepted = transverse_hermite(m, lam, r)
    rest = ~accepted
    p[rest] = _split_quadrature(m[rest], lam[rest], r[rest])
    return p


def _split_quadrature(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The polar, needle and Cartesian branches (principal-frame m, lam; finite r)."""
    polar = (np.sqrt(lam[..., 1]) >= POLAR_MIN_SIGMA * r) & (r > 0)
    needle = ~polar & (lam[..., 0] > 0) & (r > 0)
    # Small blobs (sigma_1 < 0.2 R) go to the needle rule near the surface only; far in the tail
    # the Cartesian rule, whose frame points at the Mahalanobis-nearest point, is the one that
    # keeps its nodes where the mass is.
    small = needle & (np.sqrt(lam[..., 2]) < SMALL_BLOB_SIGMA * r)
    if small.any():
        far = np.zeros(len(r), bool)
        far[small] = mahalanobis_gap_squared(m[small], lam[small], r[small]) > SMALL_BLOB_GAP**2
        round_ = lam[..., 2] < SMALL_BLOB_ANISOTROPY**2 * lam[..., 0]
        needle &= ~(small & (far | round_))
    p = np.empty(len(r))
    p[polar] = polar_pc(m[polar], lam[polar], r[polar])
    p[needle] = chunked(needle_pc, m[needle], lam[needle], r[needle])
    rest = ~polar & ~needle
    p[rest] = chunked(cartesian_pc, m[rest], lam[rest], r[rest])
    return p
