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
upper bound (``pc_bounds``) exceeds the running maximum, so the check is exact down to
``PC_FLOOR`` at a small fraction of the cost of evaluating every grid point.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import erfc

from rvops.safety.arc_scan import ArcScan, bound_cascade_at, mad_pc_from_t, scan_arc
from rvops.safety.ellipsoid import K_3SIGMA_3D
from rvops.safety.invariants import ArcInvariants, cov_to_pairs, pairs_to_cov
from rvops.safety.pc_bounds import BOUND_INFLATION, cell_bound, fisher_from, pc_upper_bound
from rvops.safety.probability import pc_sphere

# "between_points": the mean's closest approach between two grid points (``between_points``)
INDICATOR_NAMES = ("projection", "mahalanobis", "mad", "grid_check", "between_points")
PROJECTION, MAHALANOBIS, MAD, GRID_CHECK = range(4)
# Below this the grid check does not refine: pc_sphere's own absolute accuracy is 1e-15.
PC_FLOOR = 1e-15
# The grid check does not refine a maximum by less than this fraction: pc_sphere's specified
# relative accuracy (1e-6), so a point whose rigorous bound is <= best (1 + rtol)
# cannot change the maximum by more than the error of the values compared. It matters where
# Pc ~ 1 (a collision course): there every bound is 1 and the plateau would otherwise be
# evaluated point by point for digits pc_sphere does not deliver.
GRID_CHECK_RTOL = 1e-6


def projection_from(invariants: ArcInvariants) -> np.ndarray:
    """D_p = |rho|^2 / sqrt(rho^T C rho) = |rho| / sqrt(r^T C r) (Goggin eq. 1, 1-sigma form)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(invariants.rho2 > 0, invariants.rho2 / np.sqrt(invariants.quad), 0.0)


def projection_distance(mean: ArrayLike, cov: ArrayLike) -> np.ndarray:
    """D_p = |rho| / sqrt(r^T C r), r = rho / |rho| (Goggin eq. 1, 1-sigma form; see module)."""
    return projection_from(ArcInvariants.of(mean, cov))


def mahalanobis_distance(mean: ArrayLike, cov: ArrayLike) -> np.ndarray:
    """M = sqrt(rho^T C^-1 rho) (Goggin eq. 2 with the square root the paper drops)."""
    return np.sqrt(ArcInvariants.of(mean, cov).M2)


def mad_from(invariants: ArcInvariants, radius_m: float) -> np.ndarray:
    """Chan's MAD Pc (Goggin eq. 3-9) from the invariants; see ``mad_pc``."""
    a, b, c, d, e, f = invariants.c
    # C^2 entries (symmetric): tr C^2 and tr C^3 = sum_ij C_ij (C^2)_ij
    s00, s11, s22 = a * a + b * b + c * c, b * b + d * d + e * e, c * c + e * e + f * f
    s01, s02, s12 = a * b + b * d + c * e, a * c + b * e + c * f, b * c + d * e + e * f
    tr2 = s00 + s11 + s22
    tr3 = a * s00 + d * s11 + f * s22 + 2.0 * (b * s01 + c * s02 + e * s12)
    u0, u1, u2 = invariants.u
    rC2r = u0 * u0 + u1 * u1 + u2 * u2  # |C rho|^2 = rho^T C^2 rho
    mu = invariants.tr + invariants.rho2  # eq. 3
    mu2 = 2.0 * (tr2 + 2.0 * invariants.quad)  # eq. 4
    mu3 = 8.0 * (tr3 + 3.0 * rC2r)  # eq. 5
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        n_dof = 8.0 * mu2**3 / (mu3 * mu3)  # eq. 6
        chi2 = n_dof + np.sqrt(2.0 * n_dof / mu2) * (radius_m * radius_m - mu)  # eq. 7
        t = (np.cbrt(chi2 / n_dof) - (1.0 - 2.0 / (9.0 * n_dof))) / np.sqrt(2.0 / (9.0 * n_dof))
    return np.nan_to_num(0.5 * erfc(-t / np.sqrt(2.0)), nan=0.0)  # eq. 8-9


def mad_pc(mean: ArrayLike, cov: ArrayLike, radius_m: float) -> np.ndarray:
    """Chan's MAD Pc (Goggin eq. 3-9) in the principal axes, without an eigendecomposition.

    In the principal frame sum sigma_j^2 = tr C, sum sigma_j^4 = tr C^2, sum sigma_j^6 =
    tr C^3, sum sigma_j^2 rho_j^2 = rho^T C rho and sum sigma_j^4 rho_j^2 = rho^T C^2 rho, so
    eq. 3-5 are evaluated from traces and quadratic forms: the same numbers as
    ``probability.pc_mad`` (tested), at a fraction of the cost of a batched ``eigh``.
    """
    return mad_from(ArcInvariants.of(mean, cov), radius_m)


@dataclass
class Arc:
    """A predicted arc of B epochs x G points: means (B, G, 3) m and the distinct position
    covariance entries cov6 (B, 6, G) m^2 (COV_PAIRS order; what ``predictor.predict`` returns
    with ``arc_layout``). ``invariants`` are computed once, on first use."""

    means: np.ndarray
    cov6: np.ndarray
    _inv: ArcInvariants | None = None
    _scan: ArcScan | None = None

    @classmethod
    def from_covs(cls, means: ArrayLike, covs: ArrayLike) -> Arc:
        """From means (B, G, 3) and full covariances (B, G, 3, 3)."""
        return cls(np.asarray(means, dtype=float), np.moveaxis(cov_to_pairs(covs), -1, 1))

    @property
    def shape(self) -> tuple[int, int]:
        return self.means.shape[:2]

    @property
    def invariants(self) -> ArcInvariants:
        if self._inv is None:
            c = self.cov6
            self._inv = ArcInvariants.build(self.means, *(c[:, k] for k in range(6)))
        return self._inv

    def scan(self, radius_m: float, k: float | None = None, with_bound: bool = False) -> ArcScan:
        """The fused per-point scan (``arc_scan``) for this hard-body radius; ``k`` (the
        ellipsoid scale, default 3-sigma) matters only for the ellipsoid bounds, ``with_bound``
        (the grid check's first Pc bound) only for the grid check. Cached."""
        s = self._scan
        if (
            s is None
            or s.radius_m != radius_m
            or (k is not None and s.k != k)
            or (with_bound and s.pc_bound is None)
        ):
            k = (K_3SIGMA_3D if s is None else s.k) if k is None else k
            s = scan_arc(self.means, self.cov6, radius_m, k, BOUND_INFLATION, with_bound)
            self._scan = s
        return s

    def mean_at(self, bi: np.ndarray, gi: np.ndarray) -> np.ndarray:
        return self.means[bi, gi]

    def cov_at(self, bi: np.ndarray, gi: np.ndarray) -> np.ndarray:
        """Full covariances (n, 3, 3) at (epoch, grid) index pairs."""
        return pairs_to_cov(self.cov6[bi, :, gi])

    def covs(self) -> np.ndarray:
        """All full covariances (B, G, 3, 3) (allocates; for callers that need them)."""
        return pairs_to_cov(np.moveaxis(self.cov6, 1, -1))


@dataclass
class IndicatorResult:
    """Indicator extrema and the instantaneous Pc of B epochs over a G-point arc.

    Indices are grid indices (B,); ``pc_max_indicator`` is a code into INDICATOR_NAMES
    (GRID_CHECK when the whole-grid check found a larger Pc than every indicator instant).
    ``pc_max_upper`` is a rigorous upper bound on the whole-grid maximum: equal to ``pc_max``
    wherever that is >= the check's floor, and <= the floor elsewhere.
    """

    projection_distance_sigma: np.ndarray
    projection_distance_idx: np.ndarray
    mahalanobis_distance: np.ndarray
    mahalanobis_distance_idx: np.ndarray
    pc_mad: np.ndarray
    pc_mad_idx: np.ndarray
    indicator_pc_max: np.ndarray
    indicator_pc_max_idx: np.ndarray
    grid_pc_max: np.ndarray
    grid_pc_max_idx: np.ndarray
    pc_max: np.ndarray
    pc_max_idx: np.ndarray
    pc_max_indicator: np.ndarray
    pc_max_upper: np.ndarray
    pc_evaluations: int


def _candidate_indices(idx: np.ndarray, G: int, neighbours: int) -> np.ndarray:
    """Indices (B, 3, 2 nb + 1) of the indicator instants and their neighbours, clipped."""
    offsets = np.arange(-neighbours, neighbours + 1)
    return np.clip(idx[:, :, None] + offsets, 0, G - 1)


def _pc_at_unique(arc: Arc, radius_m: float, idx: np.ndarray) -> tuple[np.ndarray, int]:
    """pc_sphere at grid indices idx (B, K), evaluating each distinct (epoch, index) once,
    all epochs in ONE pc_sphere call."""
    B, K = idx.shape
    order = np.argsort(idx, axis=1, kind="stable")
    sorted_idx = np.take_along_axis(idx, order, 1)
    first = np.ones((B, K), bool)
    first[:, 1:] = sorted_idx[:, 1:] != sorted_idx[:, :-1]
    bi, kj = np.nonzero(first)
    gi = sorted_idx[bi, kj]
    pc_sorted = np.empty((B, K))
    pc_sorted[bi, kj] = pc_sphere(arc.mean_at(bi, gi), arc.cov_at(bi, gi), radius_m)
    # fill duplicates from the first of their run
    run_start = np.maximum.accumulate(np.where(first, np.arange(K), 0), axis=1)
    pc_sorted = np.take_along_axis(pc_sorted, run_start, 1)
    pc = np.empty((B, K))
    np.put_along_axis(pc, order, pc_sorted, 1)
    return pc, int(bi.size)


def evaluate_indicators(
    means: ArrayLike,
    covs: ArrayLike,
    radius_m: float,
    neighbours: int = 1,
    grid_check: bool = True,
    floor: float = PC_FLOOR,
) -> IndicatorResult:
    """Indicators and Pc for means (B, G, 3) m and covs (B, G, 3, 3) m^2 -> IndicatorResult."""
    return evaluate_arc(Arc.from_covs(means, covs), radius_m, neighbours, grid_check, floor)


def evaluate_arc(
    arc: Arc, radius_m: float, neighbours: int = 1, grid_check: bool = True, floor: float = PC_FLOOR
) -> IndicatorResult:
    """Indicators and Pc of an ``Arc`` -> IndicatorResult (see ``grid_max_pc`` for ``floor``)."""
    B, G = arc.shape
    scan = arc.scan(radius_m)
    dp, mah, mad_t = scan.projection, np.sqrt(scan.mahalanobis2), scan.mad_t
    idx = np.stack([dp.argmin(1), mah.argmin(1), mad_t.argmax(1)], 1)  # (B, 3)
    cand = _candidate_indices(idx, G, neighbours)  # (B, 3, C)
    pc_cand, evaluations = _pc_at_unique(arc, radius_m, cand.reshape(B, -1))
    pc_cand = pc_cand.reshape(cand.shape)
    flat = pc_cand.reshape(B, -1).argmax(1)
    b = np.arange(B)
    ind_code = flat // cand.shape[2]
    ind_idx = cand.reshape(B, -1)[b, flat]
    ind_pc = pc_cand.reshape(B, -1)[b, flat]
    grid_pc, grid_idx, upper = ind_pc.copy(), ind_idx.copy(), np.full(B, np.nan)
    if grid_check:
        grid_pc, grid_idx, upper, n = grid_max_pc(
            arc, radius_m, ind_pc, ind_idx, floor, evaluated=cand.reshape(B, -1)
        )
        evaluations += n
    found_by_grid = grid_pc > ind_pc
    return IndicatorResult(
        projection_distance_sigma=dp[b, idx[:, 0]],
        projection_distance_idx=idx[:, 0],
        mahalanobis_distance=mah[b, idx[:, 1]],
        mahalanobis_distance_idx=idx[:, 1],
        pc_mad=mad_pc_from_t(mad_t[b, idx[:, 2]]),
        pc_mad_idx=idx[:, 2],
        indicator_pc_max=ind_pc,
        indicator_pc_max_idx=ind_idx,
        grid_pc_max=grid_pc,
        grid_pc_max_idx=grid_idx,
        pc_max=np.maximum(grid_pc, ind_pc),
        pc_max_idx=np.where(found_by_grid, grid_idx, ind_idx),
        pc_max_indicator=np.where(found_by_grid, GRID_CHECK, ind_code),
        pc_max_upper=upper,
        pc_evaluations=evaluations,
    )


def grid_bounds(arc: Arc, radius_m: float, above: np.ndarray) -> np.ndarray:
    """Rigorous Pc upper bounds (B, G) in a cascade: a one-exp tail bound of the Fisher slab
    everywhere, the slab itself where that exceeds ``above`` (B,), the full
    ``pc_upper_bound`` where the slab still does, the cell bound (``pc_bounds.cell_bound``,
    ~1 % from Pc) where that still does."""
    # stage 0: Phi(-z) <= exp(-z^2 / 2) / 2 (z >= 0) for the Fisher slab's near edge
    # z = M - R |C^-1 rho| / M: one exp instead of two ndtr where the point is far
    bound = cast(np.ndarray, arc.scan(radius_m, with_bound=True).pc_bound).copy()  # with_bound: set
    bi, gi = np.nonzero(bound > above[:, None])
    if bi.size:  # stages 1 and 2 in one compiled pass (arc_scan.bound_cascade_at)
        bound[bi, gi] = bound_cascade_at(
            arc.means, arc.cov6, bi, gi, radius_m, bound[bi, gi], above[bi], BOUND_INFLATION
        )
    return _cell_stage(arc, radius_m, above, bound)


def _cell_stage(arc: Arc, radius_m: float, above: np.ndarray, bound: np.ndarray) -> np.ndarray:
    """The cascade's last stage, in place: the cell bound where ``bound`` still exceeds ``above``."""
    bi, gi = np.nonzero(bound > above[:, None])
    if bi.size:
        cells = cell_bound(arc.mean_at(bi, gi), arc.cov_at(bi, gi), radius_m, above[bi])
        bound[bi, gi] = np.minimum(bound[bi, gi], cells)
    return bound


def grid_bounds_reference(arc: Arc, radius_m: float, above: np.ndarray) -> np.ndarray:
    """``grid_bounds`` in numpy (``pc_bounds.fisher_from``, ``pc_bounds.pc_upper_bound``): the
    reference the compiled cascade is tested against."""
    bound = cast(np.ndarray, arc.scan(radius_m, with_bound=True).pc_bound).copy()
    bi, gi = np.nonzero(bound > above[:, None])
    if bi.size:
        sub = ArcInvariants.of(arc.mean_at(bi, gi), arc.cov_at(bi, gi))
        bound[bi, gi] = np.minimum(bound[bi, gi], fisher_from(sub, radius_m))
    bi, gi = np.nonzero(bound > above[:, None])
    if bi.size:
        bound[bi, gi] = pc_upper_bound(arc.mean_at(bi, gi), arc.cov_at(bi, gi), radius_m)
    return _cell_stage(arc, radius_m, above, bound)


def grid_max_pc(
    arc: Arc,
    radius_m: float,
    pc0: ArrayLike,
    idx0: ArrayLike,
    floor: float = PC_FLOOR,
    stop: ArrayLike | None = None,
    bound: ArrayLike | None = None,
    evaluated: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Max of pc_sphere over the whole grid by branch and bound -> (pc, idx, upper, evaluations).

    A point whose rigorous upper bound is <= max(running max (1 + GRID_CHECK_RTOL), floor)
    cannot change the result above ``floor`` by more than pc_sphere's accuracy and is
    dropped; the rest are evaluated in rounds (the highest bounds of every epoch first, 4, 8,
    16, ... per epoch, one batched pc_sphere call per round) so the running maximum rises
    fast. Epochs whose running max reaches ``stop`` (B,) are finished early (used for
    decisions "is Pc >= threshold anywhere"; their ``upper`` is NaN). ``evaluated`` (B, K):
    grid indices already evaluated (their Pc <= pc0), skipped. Guarantee, for every epoch not
    stopped: pc = the brute-force grid maximum within a factor (1 + GRID_CHECK_RTOL) (and
    upper = pc (1 + GRID_CHECK_RTOL)) wherever that is > floor; otherwise
    pc <= brute-force max <= upper <= floor (``upper`` is a rigorous upper bound always:
    every dropped point had bound <= max(pc (1 + rtol), floor), and every bound <= max(bound)).
    """
    floor = max(float(floor), PC_FLOOR)
    best_pc = np.asarray(pc0, dtype=float).copy()
    best_idx = np.asarray(idx0).copy()
    B, G = arc.shape
    stop = np.full(B, np.inf) if stop is None else np.asarray(stop, dtype=float)
    if bound is None:
        bound = grid_bounds(arc, radius_m, np.maximum(best_pc, floor))
    else:
        bound = np.array(bound, dtype=float)
    upper = np.maximum(best_pc, np.minimum(bound.max(1), floor))
    rows = np.arange(B)
    bound[rows, best_idx] = 0.0  # already evaluated
    if evaluated is not None:  # (B, K) grid indices whose Pc is already in pc0's maximum
        bound[rows[:, None], evaluated] = 0.0
    evaluations = 0
    k = 4
    while True:
        keep = bound > np.maximum(best_pc * (1.0 + GRID_CHECK_RTOL), floor)[:, None]
        keep &= (best_pc < stop)[:, None]
        np.copyto(bound, 0.0, where=~keep)
        live = np.nonzero(keep.any(1))[0]
        if live.size == 0:
            exact = np.minimum(best_pc * (1.0 + GRID_CHECK_RTOL), 1.0)
            upper = np.where(best_pc > floor, exact, np.maximum(upper, best_pc))
            upper = np.where(best_pc >= stop, np.nan, upper)  # stopped early: not known
            return best_pc, best_idx, upper, evaluations
        evaluations += _evaluate_highest(arc, radius_m, bound, live, min(k, G), best_pc, best_idx)
        k *= 2


def _evaluate_highest(
    arc: Arc,
    radius_m: float,
    bound: np.ndarray,
    live: np.ndarray,
    kk: int,
    best_pc: np.ndarray,
    best_idx: np.ndarray,
) -> int:
    """One round of ``grid_max_pc``: pc_sphere at the ``kk`` highest bounds of every live
    epoch (one batched call); those bounds are zeroed and the running maxima ``best_pc`` /
    ``best_idx`` raised, in place. Returns the number of evaluations."""
    live_bound = bound[live]
    top = np.argpartition(-live_bound, kk - 1, axis=1)[:, :kk]  # (L, kk)
    top_b = np.take_along_axis(live_bound, top, 1)
    sel_mask = top_b.ravel() > 0
    bi = np.repeat(live, kk)[sel_mask]
    gi = top.ravel()[sel_mask]
    pc = pc_sphere(arc.mean_at(bi, gi), arc.cov_at(bi, gi), radius_m)
    bound[bi, gi] = 0.0
    order = np.lexsort((pc, bi))  # per-epoch argmax: each epoch's last after sorting
    last = np.r_[bi[order][1:] != bi[order][:-1], True]
    sel = order[last]
    better = pc[sel] > best_pc[bi[sel]]
    best_pc[bi[sel][better]] = pc[sel][better]
    best_idx[bi[sel][better]] = gi[sel][better]
    return int(bi.size)
