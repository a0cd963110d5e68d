"""Rigorous upper bounds on the instantaneous Pc from cheap closed forms: the sphere lies in
every slab |u . r| <= R, so slab probabilities (and products of them along C-orthogonal
directions) bound P(|r| <= R); where those are not tight enough, the cell bound
(``cell_bound``) is. They screen the whole-grid check and the abort search."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rvops.safety.invariants import COV_PAIRS, ArcInvariants
from rvops.safety.pc.kernels import cell_sum
from rvops.safety.pc.quadrature import principal, standard_normal_mass

BOUND_INFLATION = 1.0 + 1e-9  # guards the bounds against rounding in ndtr/exp
# Position in COV_PAIRS of the entry (i, j), either order.
_PAIR_INDEX = {(i, j): p for p, (i, j) in enumerate(COV_PAIRS)}
# Cell bound: cells per axis over +-CELL_WINDOW_SIGMAS (one sigma wide; the mass beyond the
# window, < 1.3e-15 per axis, is counted whole). 16 cells keep the bound within ~1-3 % of
# Pc on the risky grid points that the slab bounds leave (benchmarks/assessment.py epochs).
CELLS_PER_AXIS = 16
CELL_WINDOW_SIGMAS = 8.0
# Cells lighter than CELL_SLACK x level / CELLS_PER_AXIS^2 are counted whole (D <= 1): the
# bound grows by at most CELL_SLACK x level, and only the ~8 x 8 cells of the bulk cost a D.
CELL_SLACK = 1e-3
_PAIR_INDEX.update({(j, i): p for (i, j), p in list(_PAIR_INDEX.items())})


def _slab_probability(center: np.ndarray, sigma: np.ndarray, radius_m: float) -> np.ndarray:
    """P(|c + sigma z| <= R), z ~ N(0, 1), computed in the accurate tail (no cancellation)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        lo = (-radius_m - center) / sigma
        hi = (radius_m - center) / sigma
    return standard_normal_mass(lo, hi)


def fisher_from(invariants: ArcInvariants, radius_m: float) -> np.ndarray:
    """The slab bound along u = C^-1 rho (see ``pc_upper_bound``) from the invariants."""
    wn = invariants.wn
    with np.errstate(divide="ignore", invalid="ignore"):
        b = _slab_probability(invariants.M2 / wn, np.sqrt(invariants.M2) / wn, float(radius_m))
    fac = invariants.pc_factor()
    usable = np.isfinite(fac)
    b = np.where((invariants.M2 > 0) & np.isfinite(b) & usable, b * np.where(usable, fac, 1.0), 1.0)
    return np.clip(b * BOUND_INFLATION + 1e-300, 0.0, 1.0)


def fisher_slab_bound(mean: ArrayLike, cov: ArrayLike, radius_m: float) -> np.ndarray:
    """The slab bound along u = C^-1 rho alone (cheap first stage of ``pc_upper_bound``)."""
    return fisher_from(ArcInvariants.of(mean, cov), radius_m)


def pc_upper_bound(mean: ArrayLike, cov: ArrayLike, radius_m: float) -> np.ndarray:
    """A rigorous upper bound on P(|r| <= R), r ~ N(mean, cov), from cheap closed forms.

    The sphere lies in every slab |u . r| <= R, so P(slab along u) bounds Pc for any unit u;
    we take u along rho, along the three axes and along C^-1 rho (Fisher's direction, where
    the slab reduces to Phi(R |C^-1 rho| / M - M) - Phi(-R |C^-1 rho| / M - M)). A fifth bound
    is volume x peak density: (4/3 pi R^3) (2 pi)^-3/2 det(C)^-1/2 exp(-m^2 / 2) with
    m <= Mahalanobis distance from the mean to the sphere, m >= max(|rho| - R, 0) / sqrt(tr C)
    and m >= M - R / sqrt(lambda_min), lambda_min >= det(C) / tr(adj C). Last, products of
    slab probabilities along C-orthogonal directions (``_conjugate_slab_product``).

    The bounds that need det, adj(C) or rho^T C rho are inflated by the invariants' rounding
    error (``ArcInvariants.pc_factor``) and dropped where it is not small
    (``ArcInvariants.trusted``: a needle-shaped C whose det even double-double does not get
    right); the axis slabs need neither and always apply.
    """
    mean = np.asarray(mean, dtype=float)
    cov = np.asarray(cov, dtype=float)
    invariants = ArcInvariants.of(mean, cov)
    R = float(radius_m)
    rho = np.sqrt(invariants.rho2)
    M = np.sqrt(invariants.M2)
    bound = fisher_from(invariants, R) / BOUND_INFLATION
    for k, ck in zip(range(3), (invariants.c[0], invariants.c[3], invariants.c[5])):
        bound = np.minimum(bound, _slab_probability(invariants.m[k], np.sqrt(ck), R))
    with np.errstate(divide="ignore", invalid="ignore"):
        along_rho = _slab_probability(rho, np.sqrt(invariants.quad) / rho, R)
    fac = invariants.pc_factor()
    usable = np.isfinite(fac)

    def inflated(x: np.ndarray) -> np.ndarray:
        return np.where(usable, x * np.where(usable, fac, 1.0), 1.0)

    bound = np.minimum(bound, inflated(np.where(rho > 0, along_rho, 1.0)))
    det = invariants.det
    with np.errstate(divide="ignore", invalid="ignore"):
        lam_min = np.clip(np.nan_to_num(det / invariants.tr_adj), 1e-300, None)
    m = np.maximum(np.clip(rho - R, 0.0, None) / np.sqrt(invariants.tr), M - R / np.sqrt(lam_min))
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        density = (
            (4.0 / 3.0) * np.pi * R**3 * (2.0 * np.pi) ** -1.5 / np.sqrt(det) * np.exp(-0.5 * m**2)
        )
    bound = np.minimum(bound, inflated(np.where(det > 0, density, 1.0)))
    for order in ((0, 2, 1), (1, 0, 2)):
        bound = np.minimum(bound, inflated(_conjugate_slab_product(invariants, R, order)))
    return np.clip(bound * BOUND_INFLATION + 1e-300, 0.0, 1.0)


def _conjugate_slab_product(
    invariants: ArcInvariants, R: float, order: tuple[int, int, int]
) -> np.ndarray:
    """prod_i P(|u_i . r| <= R) over unit u_i that are C-orthogonal (u_i^T C u_j = 0).

    The sphere lies in the parallelepiped |u_i . r| <= R, and the u_i . r are uncorrelated,
    hence independent (jointly Gaussian): the box probability is the product. The u_i are
    Gram-Schmidt of the axes (i, j, l) = ``order`` under the inner product of C, in closed
    form: u_1 = e_i; u_2 ∝ e_j - (C_ij / C_ii) e_i; u_3 ∝ C^-1 e_l (the adjugate's column l,
    C-orthogonal to e_i and e_j since e_i^T C C^-1 e_l = 0).
    """
    i, j, l = order
    c = invariants.c
    Cii, Cij, Cjj = c[_PAIR_INDEX[i, i]], c[_PAIR_INDEX[i, j]], c[_PAIR_INDEX[j, j]]
    m = invariants.m
    with np.errstate(divide="ignore", invalid="ignore"):
        r = Cij / Cii
        n2 = np.sqrt(1.0 + r * r)
        s2 = np.sqrt(np.clip(Cjj - Cij * r, 0.0, None)) / n2
        a_l = [invariants.adj[_PAIR_INDEX[q, l]] for q in range(3)]
        n3 = np.sqrt(a_l[0] * a_l[0] + a_l[1] * a_l[1] + a_l[2] * a_l[2])
        s3 = np.sqrt(np.clip(invariants.det * invariants.adj[_PAIR_INDEX[l, l]], 0.0, None)) / n3
        prod = (
            _slab_probability(m[i], np.sqrt(Cii), R)
            * _slab_probability((m[j] - r * m[i]) / n2, s2, R)
            * _slab_probability(invariants.v[l] / n3, s3, R)
        )
    return np.where(np.isfinite(prod), prod, 1.0)


def cell_bound(
    mean: ArrayLike, cov: ArrayLike, radius_m: float, level: ArrayLike = 0.0
) -> np.ndarray:
    """A rigorous upper bound on P(|r| <= R) tight to ~1 % where the slab bounds are not.

    In the principal frame (``quadrature.principal``, the frame ``pc_sphere`` integrates in)
    the axes are independent: with the longest axis x2 in closed form, P = E[D(h(x0, x1))],
    h = sqrt(R^2 - x0^2 - x1^2), D(h) = P(|x2| <= h) increasing in h. Cut [-R, R] on x0 and x1
    into cells (``CELLS_PER_AXIS`` over +-``CELL_WINDOW_SIGMAS``); on a cell h is at most its
    value at the cell's least |x0|, |x1|, so P <= sum P(cell) D(h_max(cell)) + the mass of
    [-R, R] outside the window on either axis (D <= 1 there); D is evaluated at the next of
    ``kernels.CELL_D_LEVELS`` levels of h^2 above h_max^2 (D increasing: still a bound, one
    D per level used). ``level`` (broadcast to the
    points): the value the bound is compared with; cells too light to matter against it
    (``CELL_SLACK``) are counted with D <= 1. 1 where a cell axis is degenerate (sigma 0).
    Compiled (``kernels.cell_sum``)."""
    m, lam = principal(np.asarray(mean, dtype=float), np.asarray(cov, dtype=float))
    r = np.full(m.shape[:-1], float(radius_m))
    slack = np.broadcast_to(CELL_SLACK / CELLS_PER_AXIS**2 * np.asarray(level, float), r.shape)
    b = cell_sum(m.reshape(-1, 3), np.sqrt(lam).reshape(-1, 3), r.reshape(-1),
                 slack.reshape(-1), CELLS_PER_AXIS, CELL_WINDOW_SIGMAS).reshape(r.shape)  # fmt: skip
    return np.clip(np.nan_to_num(b, nan=1.0) * BOUND_INFLATION + 1e-300, 0.0, 1.0)
