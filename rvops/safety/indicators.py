"""Goggin's closest-approach indicators and the epoch's instantaneous collision probability.

Over a predicted arc (means rho(tau), position covariances C(tau), arrays (B, G, 3) and
(B, G, 3, 3)) three indicators point at the instant of maximum collision probability
(Goggin & Spencer 2018, "Closest approach indicators"):

- projection distance (eq. 1). The paper prints D_p = |rho| / (r^T C r); that ratio has units
  of 1/m and changes its minimiser when the covariance is rescaled. rvops uses the 1-sigma
  projection D_p = |rho| / sqrt(r^T C r) (range in standard deviations along the line of
  sight), which is what "scales the range by the projection of the pdf" describes;
- Mahalanobis distance (eq. 2). The paper prints |rho| |r^T C^-1 r| (no square root, mixed
  units); rvops uses the true Mahalanobis distance M = sqrt(rho^T C^-1 rho);
- Chan's MAD approximation of Pc (eq. 3-9) in the covariance's principal axes (``mad_pc``,
  numerically the same as ``probability.pc_mad`` without its eigendecomposition).

The epoch's Pc is the accurate ``pc_sphere`` maximised over the indicator instants and their
grid neighbours; a whole-grid check then evaluates ``pc_sphere`` only where a cheap rigorous
upper bound (``pc_upper_bound``) exceeds the running maximum, so the check is exact down to
``PC_FLOOR`` at a small fraction of the cost of evaluating every grid point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import erfc, ndtr

from rvops.safety.probability import pc_sphere

INDICATOR_NAMES = ("projection", "mahalanobis", "mad", "grid_check")
PROJECTION, MAHALANOBIS, MAD, GRID_CHECK = range(4)
# Below this the grid check does not refine: pc_sphere's own absolute accuracy is 1e-15.
PC_FLOOR = 1e-15
_BOUND_INFLATION = 1.0 + 1e-9  # guards the bounds against rounding in ndtr/exp


def sym3_det_adj(C) -> tuple[np.ndarray, np.ndarray]:
    """Determinant (...) and adjugate (..., 3, 3) of symmetric 3x3 matrices (C^-1 = adj / det).

    Closed form: one pass of elementwise products, far cheaper than batched LAPACK for
    millions of tiny matrices.
    """
    a, b, c = C[..., 0, 0], C[..., 0, 1], C[..., 0, 2]
    d, e, f = C[..., 1, 1], C[..., 1, 2], C[..., 2, 2]
    A00 = d * f - e * e
    A01 = c * e - b * f
    A02 = b * e - c * d
    A11 = a * f - c * c
    A12 = b * c - a * e
    A22 = a * d - b * b
    det = a * A00 + b * A01 + c * A02
    adj = np.stack(
        [
            np.stack([A00, A01, A02], -1),
            np.stack([A01, A11, A12], -1),
            np.stack([A02, A12, A22], -1),
        ],
        -2,
    )
    return det, adj


def projection_distance(mean, cov) -> np.ndarray:
    """D_p = |rho| / sqrt(r^T C r), r = rho / |rho| (Goggin eq. 1, 1-sigma form; see module)."""
    mean = np.asarray(mean, dtype=float)
    rho2 = np.einsum("...i,...i->...", mean, mean)
    quad = np.einsum("...i,...ij,...j->...", mean, cov, mean)  # rho^T C rho = |rho|^2 r^T C r
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(rho2 > 0, rho2 / np.sqrt(quad), 0.0)


def mahalanobis_distance(mean, cov) -> np.ndarray:
    """M = sqrt(rho^T C^-1 rho) (Goggin eq. 2 with the square root the paper drops)."""
    det, adj = sym3_det_adj(np.asarray(cov, dtype=float))
    q = np.einsum("...i,...ij,...j->...", mean, adj, mean) / det
    return np.sqrt(np.clip(q, 0.0, None))


def mad_pc(mean, cov, radius_m: float) -> np.ndarray:
    """Chan's MAD Pc (Goggin eq. 3-9) in the principal axes, without an eigendecomposition.

    In the principal frame sum sigma_j^2 = tr C, sum sigma_j^4 = tr C^2, sum sigma_j^6 =
    tr C^3, sum sigma_j^2 rho_j^2 = rho^T C rho and sum sigma_j^4 rho_j^2 = rho^T C^2 rho, so
    eq. 3-5 are evaluated from traces and quadratic forms: the same numbers as
    ``probability.pc_mad`` (tested), at a fraction of the cost of a batched ``eigh``.
    """
    mean = np.asarray(mean, dtype=float)
    cov = np.asarray(cov, dtype=float)
    C2 = cov @ cov
    Cr = np.einsum("...ij,...j->...i", cov, mean)
    tr1 = np.trace(cov, axis1=-2, axis2=-1)
    tr2 = np.trace(C2, axis1=-2, axis2=-1)
    tr3 = np.einsum("...ij,...ji->...", C2, cov)
    rr = np.einsum("...i,...i->...", mean, mean)
    rCr = np.einsum("...i,...i->...", mean, Cr)
    rC2r = np.einsum("...i,...i->...", Cr, Cr)
    mu = tr1 + rr  # eq. 3
    mu2 = 2.0 * (tr2 + 2.0 * rCr)  # eq. 4
    mu3 = 8.0 * (tr3 + 3.0 * rC2r)  # eq. 5
    with np.errstate(divide="ignore", invalid="ignore"):
        n_dof = 8.0 * mu2**3 / (mu3 * mu3)  # eq. 6
        chi2 = n_dof + np.sqrt(2.0 * n_dof / mu2) * (radius_m * radius_m - mu)  # eq. 7
        t = (np.cbrt(chi2 / n_dof) - (1.0 - 2.0 / (9.0 * n_dof))) / np.sqrt(2.0 / (9.0 * n_dof))
    return np.nan_to_num(0.5 * erfc(-t / np.sqrt(2.0)), nan=0.0)  # eq. 8-9


def _slab_probability(center, sigma, radius_m) -> np.ndarray:
    """P(|c + sigma z| <= R), z ~ N(0, 1), computed in the accurate tail (no cancellation)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        lo = (-radius_m - center) / sigma
        hi = (radius_m - center) / sigma
    upper_tail = lo > 0  # both limits above 0: use the mirrored lower tail
    return np.where(upper_tail, ndtr(-lo) - ndtr(-hi), ndtr(hi) - ndtr(lo))


def fisher_slab_bound(mean, cov, radius_m: float) -> np.ndarray:
    """The slab bound along u = C^-1 rho alone (cheap first stage of ``pc_upper_bound``)."""
    det, adj = sym3_det_adj(np.asarray(cov, dtype=float))
    w = np.einsum("...ij,...j->...i", adj, mean) / det[..., None]  # C^-1 rho
    M2 = np.clip(np.einsum("...i,...i->...", mean, w), 0.0, None)
    wn = np.sqrt(np.einsum("...i,...i->...", w, w))
    with np.errstate(divide="ignore", invalid="ignore"):
        b = _slab_probability(M2 / wn, np.sqrt(M2) / wn, float(radius_m))
    b = np.where((M2 > 0) & np.isfinite(b), b, 1.0)
    return np.clip(b * _BOUND_INFLATION + 1e-300, 0.0, 1.0)


def pc_upper_bound(mean, cov, radius_m: float) -> np.ndarray:
    """A rigorous upper bound on P(|r| <= R), r ~ N(mean, cov), from cheap closed forms.

    The sphere lies in every slab |u . r| <= R, so P(slab along u) bounds Pc for any unit u;
    we take u along rho, along the three axes and along C^-1 rho (Fisher's direction, where
    the slab reduces to Phi(R |C^-1 rho| / M - M) - Phi(-R |C^-1 rho| / M - M)). A fifth bound
    is volume x peak density: (4/3 pi R^3) (2 pi)^-3/2 det(C)^-1/2 exp(-m^2 / 2) with
    m <= Mahalanobis distance from the mean to the sphere, m >= max(|rho| - R, 0) / sqrt(tr C)
    and m >= M - R / sqrt(lambda_min), lambda_min >= det(C) / tr(adj C). Last, products of
    slab probabilities along C-orthogonal directions (``_conjugate_slab_product``).
    """
    mean = np.asarray(mean, dtype=float)
    cov = np.asarray(cov, dtype=float)
    R = float(radius_m)
    rho = np.sqrt(np.einsum("...i,...i->...", mean, mean))
    det, adj = sym3_det_adj(cov)
    w = np.einsum("...ij,...j->...i", adj, mean) / det[..., None]  # C^-1 rho
    M2 = np.clip(np.einsum("...i,...i->...", mean, w), 0.0, None)
    M = np.sqrt(M2)
    wn = np.sqrt(np.einsum("...i,...i->...", w, w))
    bound = np.ones(rho.shape)
    for k in range(3):
        bound = np.minimum(bound, _slab_probability(mean[..., k], np.sqrt(cov[..., k, k]), R))
    quad = np.einsum("...i,...ij,...j->...", mean, cov, mean)
    with np.errstate(divide="ignore", invalid="ignore"):
        along_rho = _slab_probability(rho, np.sqrt(quad) / rho, R)
        fisher = _slab_probability(M2 / wn, M / wn, R)  # u = C^-1 rho / |C^-1 rho|
    bound = np.minimum(bound, np.where(rho > 0, along_rho, 1.0))
    bound = np.minimum(bound, np.where(M > 0, fisher, 1.0))
    tr = np.trace(cov, axis1=-2, axis2=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam_min = np.clip(np.nan_to_num(det / np.trace(adj, axis1=-2, axis2=-1)), 1e-300, None)
    m = np.maximum(np.clip(rho - R, 0.0, None) / np.sqrt(tr), M - R / np.sqrt(lam_min))
    with np.errstate(divide="ignore", over="ignore"):
        density = (
            (4.0 / 3.0) * np.pi * R**3 * (2.0 * np.pi) ** -1.5 / np.sqrt(det) * np.exp(-0.5 * m**2)
        )
    bound = np.minimum(bound, np.where(det > 0, density, 1.0))
    for order in ((0, 2, 1), (1, 0, 2)):
        bound = np.minimum(bound, _conjugate_slab_product(mean, cov, R, order))
    return np.clip(bound * _BOUND_INFLATION + 1e-300, 0.0, 1.0)


def _conjugate_slab_product(mean, cov, R: float, order) -> np.ndarray:
    """prod_i P(|u_i . r| <= R) over unit u_i that are C-orthogonal (u_i^T C u_j = 0).

    The sphere lies in the parallelepiped |u_i . r| <= R, and the u_i . r are uncorrelated,
    hence independent (jointly Gaussian): the box probability is the product. The u_i come
    from Gram-Schmidt of the axes in ``order`` under the inner product of C.
    """
    basis = np.eye(3)[list(order)]
    vs = []
    for b in basis:
        v = np.broadcast_to(b, mean.shape).copy()
        for w in vs:
            Cw = np.einsum("...ij,...j->...i", cov, w)
            with np.errstate(divide="ignore", invalid="ignore"):
                coef = np.einsum("...i,...i->...", v, Cw) / np.einsum("...i,...i->...", w, Cw)
            v = v - np.nan_to_num(coef)[..., None] * w
        vs.append(v)
    prod = np.ones(mean.shape[:-1])
    for v in vs:
        u = v / np.linalg.norm(v, axis=-1, keepdims=True)
        s = np.sqrt(np.clip(np.einsum("...i,...ij,...j->...", u, cov, u), 0.0, None))
        prod = prod * _slab_probability(np.einsum("...i,...i->...", u, mean), s, R)
    return np.where(np.isfinite(prod), prod, 1.0)


@dataclass
class IndicatorResult:
    """Indicator extrema and the instantaneous Pc of B epochs over a G-point arc.

    Indices are grid indices (B,); ``max_pc_indicator`` is a code into INDICATOR_NAMES
    (GRID_CHECK when the whole-grid check found a larger Pc than every indicator instant).
    """

    projection_min: np.ndarray
    projection_idx: np.ndarray
    mahalanobis_min: np.ndarray
    mahalanobis_idx: np.ndarray
    mad_max: np.ndarray
    mad_idx: np.ndarray
    indicator_max_pc: np.ndarray
    indicator_max_idx: np.ndarray
    grid_max_pc: np.ndarray
    grid_max_idx: np.ndarray
    max_pc: np.ndarray
    max_pc_idx: np.ndarray
    max_pc_indicator: np.ndarray
    mahalanobis: np.ndarray  # (B, G), kept for the ellipsoid screening
    pc_evaluations: int


def _candidate_indices(idx, G: int, neighbours: int) -> np.ndarray:
    """Indices (B, 3, 2 nb + 1) of the indicator instants and their neighbours, clipped."""
    offsets = np.arange(-neighbours, neighbours + 1)
    return np.clip(idx[:, :, None] + offsets, 0, G - 1)


def _pc_at_unique(means, covs, radius_m, idx):
    """pc_sphere at grid indices idx (B, K), evaluating each distinct (epoch, index) once."""
    B, K = idx.shape
    order = np.argsort(idx, axis=1, kind="stable")
    sorted_idx = np.take_along_axis(idx, order, 1)
    first = np.ones((B, K), bool)
    first[:, 1:] = sorted_idx[:, 1:] != sorted_idx[:, :-1]
    bi, kj = np.nonzero(first)
    pc_sorted = np.empty((B, K))
    pc_sorted[bi, kj] = pc_sphere(
        means[bi, sorted_idx[bi, kj]], covs[bi, sorted_idx[bi, kj]], radius_m
    )
    # fill duplicates from the first of their run
    run_start = np.maximum.accumulate(np.where(first, np.arange(K), 0), axis=1)
    pc_sorted = np.take_along_axis(pc_sorted, run_start, 1)
    pc = np.empty((B, K))
    np.put_along_axis(pc, order, pc_sorted, 1)
    return pc, int(bi.size)


def evaluate_indicators(means, covs, radius_m: float, neighbours: int = 1, grid_check=True):
    """Indicators and Pc for means (B, G, 3) m and covs (B, G, 3, 3) m^2 -> IndicatorResult."""
    means = np.asarray(means, dtype=float)
    covs = np.asarray(covs, dtype=float)
    B, G = means.shape[:2]
    dp = projection_distance(means, covs)
    mah = mahalanobis_distance(means, covs)
    mad = mad_pc(means, covs, radius_m)
    idx = np.stack([dp.argmin(1), mah.argmin(1), mad.argmax(1)], 1)  # (B, 3)
    cand = _candidate_indices(idx, G, neighbours)  # (B, 3, C)
    pc_cand, evaluations = _pc_at_unique(means, covs, radius_m, cand.reshape(B, -1))
    pc_cand = pc_cand.reshape(cand.shape)
    flat = pc_cand.reshape(B, -1).argmax(1)
    ind_code = flat // cand.shape[2]
    ind_idx = cand.reshape(B, -1)[np.arange(B), flat]
    ind_pc = pc_cand.reshape(B, -1)[np.arange(B), flat]
    grid_pc, grid_idx = ind_pc.copy(), ind_idx.copy()
    if grid_check:
        grid_pc, grid_idx, n = _grid_check(means, covs, radius_m, ind_pc, ind_idx)
        evaluations += n
    found_by_grid = grid_pc > ind_pc
    b = np.arange(B)
    return IndicatorResult(
        projection_min=dp[b, idx[:, 0]],
        projection_idx=idx[:, 0],
        mahalanobis_min=mah[b, idx[:, 1]],
        mahalanobis_idx=idx[:, 1],
        mad_max=mad[b, idx[:, 2]],
        mad_idx=idx[:, 2],
        indicator_max_pc=ind_pc,
        indicator_max_idx=ind_idx,
        grid_max_pc=grid_pc,
        grid_max_idx=grid_idx,
        max_pc=np.maximum(grid_pc, ind_pc),
        max_pc_idx=np.where(found_by_grid, grid_idx, ind_idx),
        max_pc_indicator=np.where(found_by_grid, GRID_CHECK, ind_code),
        mahalanobis=mah,
        pc_evaluations=evaluations,
    )


def _grid_check(means, covs, radius_m, pc0, idx0, per_round: int = 4):
    """Max of pc_sphere over the whole grid, evaluating only where the bound can beat pc0.

    Branch and bound: points whose rigorous upper bound is <= max(running max, PC_FLOOR)
    cannot hold a larger Pc and are dropped; the rest are evaluated in rounds, the
    ``per_round`` highest bounds of every epoch at a time (one batched pc_sphere call per
    round), so the running maximum rises fast. The result equals the brute-force maximum
    wherever it exceeds PC_FLOOR.
    """
    best_pc, best_idx = pc0.copy(), idx0.copy()
    # cascade: the cheap Fisher-slab bound first, the full bound only where it is not enough
    bound = fisher_slab_bound(means, covs, radius_m)
    open_ = bound > np.maximum(pc0, PC_FLOOR)[:, None]
    bi, gi = np.nonzero(open_)
    bound[bi, gi] = pc_upper_bound(means[bi, gi], covs[bi, gi], radius_m)
    rows = np.arange(means.shape[0])
    bound[rows, idx0] = 0.0  # already evaluated
    evaluations = 0
    while True:
        bound = np.where(bound > np.maximum(best_pc, PC_FLOOR)[:, None], bound, 0.0)
        live = np.nonzero(bound.max(1) > 0)[0]
        if live.size == 0:
            return best_pc, best_idx, evaluations
        k = min(per_round, bound.shape[1])
        top = np.argpartition(-bound[live], k - 1, axis=1)[:, :k]  # (L, k)
        top_b = np.take_along_axis(bound[live], top, 1)
        bi = np.repeat(live, k)[top_b.ravel() > 0]
        gi = top.ravel()[top_b.ravel() > 0]
        pc = pc_sphere(means[bi, gi], covs[bi, gi], radius_m)
        evaluations += bi.size
        bound[bi, gi] = 0.0
        order = np.lexsort((pc, bi))  # per-epoch argmax: each epoch's last after sorting
        last = np.r_[bi[order][1:] != bi[order][:-1], True]
        sel = order[last]
        better = pc[sel] > best_pc[bi[sel]]
        best_pc[bi[sel][better]] = pc[sel][better]
        best_idx[bi[sel][better]] = gi[sel][better]
