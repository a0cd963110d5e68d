"""Per-epoch collision-risk assessment: the stage ``rvops analyze`` calls after the filter.

For every epoch (x, P) the chaser's free drift is predicted over the horizon on a fixed grid
(``predictor``), Goggin's indicators select candidate instants and the accurate Pc is their
maximum, with a rigorous whole-grid check (``indicators``); Posch's 3-sigma ellipsoid test
gives the signed distance from the target to the ellipsoid surface and whether the target is
inside it somewhere on the arc; where it is, Posch's box integral is evaluated; optionally
the any-time horizon probability (``horizon``) and Goggin's unscented re-evaluation through
the nonlinear dynamics are added. Epochs are processed in batches so that memory stays
bounded (10,000 epochs x 1,000 grid points never allocate more than ``batch_points`` grid
points at a time).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rvops.bodies import ChiefOrbit
from rvops.errors import ConfigError, InputError
from rvops.linalg import check_covariance
from rvops.safety import horizon as horizon_mod
from rvops.safety.arc_scan import ellipsoid_distance_at, supporting_planes_at
from rvops.safety.corridor import DEFAULT_CAPTURE_SIGMA, CaptureCorridor
from rvops.safety.ellipsoid import K_3SIGMA_3D
from rvops.safety.indicators import (
    INDICATOR_NAMES,
    PC_FLOOR,
    Arc,
    IndicatorResult,
    evaluate_arc,
)
from rvops.safety.invariants import ArcInvariants
from rvops.safety.predictor import (
    PREDICTION_MODELS,
    PredictionGrid,
    PredictionModel,
    predict_arc,
    prediction_grid,
    single_threaded_blas,
    unscented_positions_epochs,
)
from rvops.safety.probability import pc_box, pc_sphere


@dataclass(frozen=True)
class AssessmentConfig:
    """Settings of the per-epoch assessment (SI units).

    ``hardbody_radius_m`` is Goggin's combined hard-body radius (CHR); ``box_half_extents_m``
    Posch's client box (default: the cube circumscribing the CHR sphere, R on each axis).
    ``horizon_mc_samples`` = 0 switches the horizon Monte Carlo off. ``ut_reevaluation``
    turns on Goggin's unscented re-evaluation (``model`` still selects the scan).
    """

    horizon_revs: float = 1.0
    grid_points: int = 1000
    model: PredictionModel = "cw"
    hardbody_radius_m: float = 2.0
    box_half_extents_m: tuple[float, float, float] | None = None
    ellipsoid_k: float = K_3SIGMA_3D
    warning_threshold: float = 1e-5
    consecutive_warnings: int = 3
    arm_after_s: float = 0.0
    horizon_mc_samples: int = 0
    ut_reevaluation: bool = False
    ut_j2: bool = True
    arc_log_points: int = 100
    arc_ellipsoids: int = 5
    seed: int = 0
    batch_points: int = 100_000
    neighbours: int = 1
    grid_check: bool = True
    grid_check_floor: float | None = None
    corridor: CaptureCorridor | None = None  # planned capture corridor (safety/corridor.py)
    capture_sigma: float = DEFAULT_CAPTURE_SIGMA  # sigmas of the capture test

    def __post_init__(self) -> None:
        if self.model not in PREDICTION_MODELS:
            raise ConfigError(
                f"assessment: model must be one of {PREDICTION_MODELS}, got {self.model!r}"
            )
        positive = {
            "horizon_revs": self.horizon_revs,
            "hardbody_radius_m": self.hardbody_radius_m,
            "ellipsoid_k": self.ellipsoid_k,
            "warning_threshold": self.warning_threshold,
        }
        for name, value in positive.items():
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"assessment: {name} must be a finite number > 0, got {value!r}")
        if not (np.isfinite(self.arm_after_s) and self.arm_after_s >= 0):
            raise ConfigError(
                f"assessment: arm_after_s must be finite and >= 0, got {self.arm_after_s!r}"
            )
        if self.warning_threshold >= 1:
            raise ConfigError(
                f"assessment: warning_threshold must be < 1, got {self.warning_threshold}"
            )
        integers = {
            "grid_points": (self.grid_points, 2),
            "consecutive_warnings": (self.consecutive_warnings, 1),
            "horizon_mc_samples": (self.horizon_mc_samples, 0),
            "arc_log_points": (self.arc_log_points, 2),
            "arc_ellipsoids": (self.arc_ellipsoids, 1),
            "batch_points": (self.batch_points, 1),
            "neighbours": (self.neighbours, 0),
        }
        for name, (value, low) in integers.items():
            if int(value) != value or value < low:
                raise ConfigError(f"assessment: {name} must be an integer >= {low}, got {value!r}")
        floor = self.grid_check_floor
        if floor is not None and not (np.isfinite(floor) and 0 <= floor < self.warning_threshold):
            raise ConfigError(
                f"assessment: grid_check_floor must be >= 0 and < warning_threshold, got {floor!r}"
            )
        if self.box_half_extents_m is not None:
            box = np.asarray(self.box_half_extents_m, dtype=float)
            if box.shape != (3,) or not np.all(np.isfinite(box) & (box > 0)):
                raise ConfigError(
                    f"assessment: box_half_extents_m must be 3 numbers > 0, got {self.box_half_extents_m!r}"
                )

    @property
    def check_floor(self) -> float:
        """Pc below which the whole-grid check does not refine (default 1e-3 x threshold).

        Why this cannot change a decision: the check only raises pc_max, and it skips a point
        only if the point's rigorous upper bound is <= max(running max, floor). If the
        reported pc_max is >= floor it is therefore the exact grid maximum; if it is below,
        the exact maximum is <= pc_max_upper <= floor < warning_threshold, so the epoch is
        below the threshold either way (WARNING / ABORT unchanged; CAUTION and CAPTURED do not
        use Pc). What can change is a sub-floor pc_max (reported with its bound
        ``pc_max_upper``) and the total risk, by at most sum_j P_F,j floor. grid_check_floor
        = 0 restores the check down to PC_FLOOR (pc_sphere's absolute accuracy).
        """
        if self.grid_check_floor is None:
            return 1e-3 * self.warning_threshold
        return max(float(self.grid_check_floor), PC_FLOOR)

    @property
    def box(self) -> np.ndarray:
        if self.box_half_extents_m is None:
            return np.full(3, self.hardbody_radius_m)
        return np.asarray(self.box_half_extents_m, dtype=float)


@dataclass
class EpochAssessment:
    """Arrays over N epochs (times tau are relative to the epoch, s; lengths m).

    - ``pc_max``: the reported instantaneous Pc (Goggin): max of pc_sphere over the indicator
      instants (+ neighbours) and the whole-grid check; with ``ut_reevaluation`` the UT value
      replaces it (``linear_pc_max`` keeps the scan's value). ``pc_max_indicator`` codes index
      ``indicator_names``; code 3 ("grid_check") means no indicator instant reached it.
    - Goggin's indicators over the grid, each with the instant ``*_tau_s`` where it is
      reached: ``projection_distance_sigma`` (eq. 1, the range in standard deviations along
      the line of sight: dimensionless) and ``mahalanobis_distance`` (eq. 2, dimensionless)
      minima, ``pc_mad`` (Chan's approximation, eq. 3-9) maximum.
    - ``ellipsoid_distance_m``: min over the grid of the signed distance from the target
      (origin) to the 3-sigma ellipsoid surface, negative inside; ``ellipsoid_hit`` = the
      target is inside the ellipsoid somewhere on the arc (Posch sec. 4.2.5).
    - ``pc_box``: Posch's box integral at the max-Pc instant, evaluated only where
      ``ellipsoid_hit`` (as Posch does); NaN elsewhere.
    - ``horizon_pc`` / ``horizon_pc_stderr``: any-time-in-horizon entry probability by Monte
      Carlo; NaN when ``horizon_mc_samples`` = 0.
    - ``pc_max_upper``: rigorous upper bound on the whole-grid max Pc: equal to the scan's
      max Pc where that is >= ``AssessmentConfig.check_floor``, <= the floor elsewhere (NaN
      with ``grid_check`` off).
    - ``pc_evaluations``: pc_sphere calls per epoch (mean over the epoch's batch).
    - Recording: ``arc_means`` (N, A, 3) float32 at ``arc_tau_s`` (A,); ``pc_max_mean`` (N, 3)
      and ``pc_max_cov`` (N, 3, 3) at the max-Pc instant; ``ellipsoid_means`` (N, E, 3) and
      ``ellipsoid_covs`` (N, E, 3, 3) at ``ellipsoid_tau_s`` (E,).
    """

    t_s: np.ndarray
    pc_max: np.ndarray
    pc_max_tau_s: np.ndarray
    pc_max_indicator: np.ndarray
    indicator_pc_max: np.ndarray
    grid_pc_max: np.ndarray
    linear_pc_max: np.ndarray
    projection_distance_sigma: np.ndarray
    projection_distance_tau_s: np.ndarray
    mahalanobis_distance: np.ndarray
    mahalanobis_distance_tau_s: np.ndarray
    pc_mad: np.ndarray
    pc_mad_tau_s: np.ndarray
    min_range_m: np.ndarray
    min_range_tau_s: np.ndarray
    ellipsoid_distance_m: np.ndarray
    ellipsoid_distance_tau_s: np.ndarray
    ellipsoid_hit: np.ndarray
    pc_box: np.ndarray
    horizon_pc: np.ndarray
    horizon_pc_stderr: np.ndarray
    arc_tau_s: np.ndarray
    arc_means: np.ndarray
    pc_max_mean: np.ndarray
    pc_max_cov: np.ndarray
    ellipsoid_tau_s: np.ndarray
    ellipsoid_means: np.ndarray
    ellipsoid_covs: np.ndarray
    pc_evaluations: np.ndarray
    pc_max_upper: np.ndarray
    indicator_names: tuple[str, ...] = field(default=INDICATOR_NAMES)

    @property
    def pc_max_indicator_name(self) -> np.ndarray:
        return np.asarray(self.indicator_names)[self.pc_max_indicator]


def _check_inputs(
    t_s: ArrayLike, x: ArrayLike, P: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t_s = np.atleast_1d(np.asarray(t_s, dtype=float))
    x = np.asarray(x, dtype=float)
    P = np.asarray(P, dtype=float)
    N = t_s.size
    if x.shape != (N, 6) or P.shape != (N, 6, 6):
        raise InputError(
            f"assess_epochs: expected t_s (N,), x (N, 6), P (N, 6, 6); got {t_s.shape}, {x.shape}, {P.shape}"
        )
    bad = ~np.all(np.isfinite(x), 1)
    if bad.any():
        raise InputError(f"assess_epochs: non-finite state at epoch t = {t_s[bad][0]} s")
    check_covariance(
        P, "assess_epochs", dim=6, batched=True, require="symmetric",
        element=lambda i: f"at epoch t = {t_s[i]} s",
    )  # fmt: skip
    return t_s, x, P


def _allocate(N: int, A: int, E: int) -> dict[str, Any]:
    nan = lambda *s: np.full((N, *s), np.nan)  # noqa: E731
    return {
        "pc_max": nan(), "pc_max_tau_s": nan(), "pc_max_indicator": np.zeros(N, np.int8),
        "indicator_pc_max": nan(), "grid_pc_max": nan(), "linear_pc_max": nan(),
        "projection_distance_sigma": nan(), "projection_distance_tau_s": nan(),
        "mahalanobis_distance": nan(), "mahalanobis_distance_tau_s": nan(), "pc_mad": nan(),
        "pc_mad_tau_s": nan(),
        "min_range_m": nan(), "min_range_tau_s": nan(), "ellipsoid_distance_m": nan(),
        "ellipsoid_distance_tau_s": nan(), "ellipsoid_hit": np.zeros(N, bool), "pc_box": nan(),
        "horizon_pc": nan(), "horizon_pc_stderr": nan(),
        "arc_means": np.zeros((N, A, 3), np.float32), "pc_max_mean": nan(3),
        "pc_max_cov": nan(3, 3), "ellipsoid_means": nan(E, 3), "ellipsoid_covs": nan(E, 3, 3),
        "pc_evaluations": np.zeros(N, np.int64), "pc_max_upper": nan(),
    }  # fmt: skip


def ellipsoid_distance_bounds(
    mean: ArrayLike, cov: ArrayLike, k: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cheap rigorous bounds (lower, upper, M) on the signed target-to-ellipsoid distance.

    mean (..., 3) m, cov (..., 3, 3) m^2; see ``ellipsoid_bounds_from`` and
    ``supporting_planes`` (both applied here).
    """
    invariants = ArcInvariants.of(mean, cov)
    lower, upper, M = ellipsoid_bounds_from(invariants, k)
    return np.maximum(lower, supporting_planes(invariants, k)), upper, M


def ellipsoid_bounds_from(
    invariants: ArcInvariants, k: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bounds (lower, upper) on the signed distance from the origin to the k-ellipsoid surface
    and the Mahalanobis distance M of the origin, from the shared invariants.

    lambda_min >= det / tr(adj C) (since lambda_mid lambda_max <= the sum of principal 2x2
    minors), lambda_max <= tr. Outside (M > sqrt k) the surface point on the segment
    mean->origin gives d <= |rho| (1 - sqrt(k) / M) and whitening gives
    d >= (M - sqrt k) sqrt(lambda_min), and supporting planes normal to rho and to C^-1 rho
    give d >= u . rho - sqrt(k u^T C u); inside, d >= |rho| (1 - sqrt(k) / M) (ray through the
    origin), d >= -sqrt(k min_i C_ii) (minor semi-axis, Rayleigh) and
    d <= -(sqrt k - M) sqrt(lambda_min); always |rho| - sqrt(k lambda_max) <= d <=
    |rho| - sqrt(k lambda_min) (the ellipsoid lies between the balls of radii sqrt(k lambda)).
    """
    rho = np.sqrt(invariants.rho2)
    M = np.sqrt(invariants.M2)
    sk = np.sqrt(k)
    with np.errstate(divide="ignore", invalid="ignore"):
        sqrt_lam_min = np.sqrt(
            np.clip(np.nan_to_num(invariants.det / invariants.tr_adj), 0.0, None)
        )
        ray = np.where(M > 0, rho * (1.0 - sk / M), -np.inf)
    outside = sk < M
    # inside: the chord through the origin along a unit u meets the surface within
    # (sqrt(b^2 + q (k - M^2)) - |b|) / q, q = u^T C^-1 u, b = u^T C^-1 rho; u = the axes
    inside_lower = np.maximum(ray, -np.sqrt(k * invariants.min_diag))
    with np.errstate(divide="ignore", invalid="ignore"):
        slack = np.clip(k - invariants.M2, 0.0, None)
        for A_ii, v_i in zip(
            (invariants.adj[0], invariants.adj[3], invariants.adj[5]), invariants.v
        ):
            q, b = A_ii / invariants.det, np.abs(v_i / invariants.det)
            chord = (np.sqrt(b * b + q * slack) - b) / q
            inside_lower = np.maximum(inside_lower, np.nan_to_num(-chord, nan=-np.inf))
    lower = np.maximum(
        rho - np.sqrt(k * invariants.tr), np.where(outside, (M - sk) * sqrt_lam_min, inside_lower)
    )
    upper = np.minimum(np.where(outside, ray, -(sk - M) * sqrt_lam_min), rho - sk * sqrt_lam_min)
    return lower, upper, M


def supporting_planes(invariants: ArcInvariants, k: float) -> np.ndarray:
    """max over a few unit u of u . rho - sqrt(k u^T C u) <= the signed distance.

    The ellipsoid lies in the half-space u . r >= u . rho - sqrt(k u^T C u) for every unit u,
    so the origin is at least that far from it (and, inside, at most that far from the
    surface). The maximum over u is the distance itself, attained at u ∝ (C + l I)^-1 rho for
    the Lagrange multiplier l of the nearest point; we try u = rho, u = C^-1 rho (l = 0, inf)
    and u = adj(C + l I) rho = adj(C) rho + l (tr C rho - C rho) + l^2 rho (3x3 identity) at
    two estimates of l (isotropic nearest point l = s |rho| / sqrt(k) - s^2 with s^2 the
    variance along rho, resp. |rho|^2 / M^2).
    """
    sk = np.sqrt(k)
    rho2, M2 = invariants.rho2, invariants.M2
    a, b, c, d, e, f = invariants.c
    best = np.full(rho2.shape, -np.inf)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        s_rho = invariants.quad / rho2
        s_fis = rho2 / M2
        lams = (0.0, None, np.sqrt(s_rho * rho2 / k) - s_rho, np.sqrt(s_fis * rho2 / k) - s_fis)
        for lam in lams:
            if lam is None:
                u = invariants.m
            else:
                lam = np.clip(np.nan_to_num(lam), 0.0, None)
                u = tuple(
                    v_i + lam * (invariants.tr * m_i - u_i) + lam * lam * m_i
                    for v_i, m_i, u_i in zip(invariants.v, invariants.m, invariants.u)
                )
            un = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
            uCu = (a * u[0] * u[0] + d * u[1] * u[1] + f * u[2] * u[2]
                   + 2.0 * (b * u[0] * u[1] + c * u[0] * u[2] + e * u[1] * u[2]))  # fmt: skip
            urho = u[0] * invariants.m[0] + u[1] * invariants.m[1] + u[2] * invariants.m[2]
            plane = (urho - sk * np.sqrt(np.clip(uCu, 0.0, None))) / un
            best = np.maximum(best, np.nan_to_num(plane, nan=-np.inf, posinf=-np.inf))
    return best


def _within(lower: np.ndarray, cutoff: np.ndarray) -> np.ndarray:
    """lower <= cutoff up to a rounding allowance (the bounds and Eberly's value are computed
    differently, so a point equal to the minimum must not be pruned by its last ulp)."""
    return lower <= cutoff + 1e-12 * (np.abs(cutoff) + 1.0)


def _min_ellipsoid_distance(
    arc: Arc, k: float, radius_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact min over the grid of the signed ellipsoid distance, evaluating few points.

    Branch and bound: Eberly's distance is evaluated at the points with the lowest rigorous
    lower bounds (2, 8, 32, ... per epoch and round, all epochs in one call); every exact
    value is an upper bound on the minimum, and a point whose lower bound exceeds the best
    value found (+ a rounding allowance) cannot hold the minimum and is dropped. The points
    that survive the first screen are kept as a list sorted by bound within each epoch, so a
    round touches only them (not the B x G grid).
    """
    scan = arc.scan(radius_m, k)
    B = arc.shape[0]
    cutoff = scan.ellipsoid_upper.min(1)  # rigorous: the minimum is <= every upper bound
    bi, gi = np.nonzero(_within(scan.ellipsoid_lower, cutoff[:, None]))
    # second stage: the supporting-plane bounds, only where the cheap bounds do not prune
    lower = np.maximum(
        scan.ellipsoid_lower[bi, gi], supporting_planes_at(arc.means, arc.cov6, bi, gi, k)
    )
    keep = _within(lower, cutoff[bi])
    order = np.lexsort((lower[keep], bi[keep]))  # by epoch, then by lower bound
    bi, gi, lower = bi[keep][order], gi[keep][order], lower[keep][order]
    rank = np.arange(bi.size) - np.searchsorted(bi, bi)  # position within its epoch
    best = np.full(B, np.inf)  # smallest Eberly value so far
    idx = np.zeros(B, np.int64)
    start, per_round = 0, 2
    while bi.size:
        sel = rank < start + per_round  # the next lowest bounds of every live epoch
        d = ellipsoid_distance_at(arc.means, arc.cov6, bi[sel], gi[sel], k)
        eb, eg = bi[sel], gi[sel]
        first = np.lexsort((d, eb))  # each epoch's smallest d comes first in its run
        first = first[np.r_[True, eb[first][1:] != eb[first][:-1]]]
        better = d[first] < best[eb[first]]
        best[eb[first][better]] = d[first][better]
        idx[eb[first][better]] = eg[first][better]
        cutoff = np.minimum(cutoff, best)
        rest = ~sel & _within(lower, cutoff[bi])
        bi, gi, lower, rank = bi[rest], gi[rest], lower[rest], rank[rest]
        start, per_round = start + per_round, per_round * 4
    hit = np.asarray((k >= scan.mahalanobis2).any(1))
    return best, idx, hit


def _downsample_indices(G: int, count: int) -> np.ndarray:
    return np.unique(np.linspace(0, G - 1, min(count, G)).round().astype(np.int64))


def _assess_batch(
    out: dict[str, np.ndarray],
    sl: slice,
    t0: np.ndarray,
    x: np.ndarray,
    P: np.ndarray,
    chief: ChiefOrbit,
    grid: PredictionGrid,
    cfg: AssessmentConfig,
    arc_idx: np.ndarray,
    ell_idx: np.ndarray,
    rng: np.random.Generator,
) -> None:
    R = cfg.hardbody_radius_m
    means6, cov6 = predict_arc(t0, x, P, chief, grid, cfg.model)
    arc = Arc(means6[..., :3], cov6)
    arc.scan(R, cfg.ellipsoid_k, with_bound=cfg.grid_check)  # one pass: indicators, ellipsoid
    ind = evaluate_arc(arc, R, cfg.neighbours, cfg.grid_check, cfg.check_floor)
    tau = grid.tau_s
    b = np.arange(x.shape[0])
    rng_m = arc.scan(R, cfg.ellipsoid_k).range_m
    dmin, didx, hit = _min_ellipsoid_distance(arc, cfg.ellipsoid_k, R)
    best = ind.pc_max_idx
    E = ell_idx.size
    values = {
        "pc_max": ind.pc_max, "pc_max_tau_s": tau[best], "pc_max_indicator": ind.pc_max_indicator,
        "indicator_pc_max": ind.indicator_pc_max, "grid_pc_max": ind.grid_pc_max,
        "linear_pc_max": ind.pc_max, "projection_distance_sigma": ind.projection_distance_sigma,
        "projection_distance_tau_s": tau[ind.projection_distance_idx],
        "mahalanobis_distance": ind.mahalanobis_distance,
        "mahalanobis_distance_tau_s": tau[ind.mahalanobis_distance_idx], "pc_mad": ind.pc_mad,
        "pc_mad_tau_s": tau[ind.pc_mad_idx], "min_range_m": rng_m.min(1),
        "min_range_tau_s": tau[rng_m.argmin(1)], "ellipsoid_distance_m": dmin,
        "ellipsoid_distance_tau_s": tau[didx], "ellipsoid_hit": hit,
        "arc_means": arc.means[:, arc_idx].astype(np.float32), "pc_max_mean": arc.mean_at(b, best),
        "pc_max_cov": arc.cov_at(b, best), "ellipsoid_means": arc.means[:, ell_idx],
        "ellipsoid_covs": arc.cov_at(np.repeat(b, E), np.tile(ell_idx, b.size)).reshape(-1, E, 3, 3),
        "pc_max_upper": ind.pc_max_upper,
    }  # fmt: skip
    for key, value in values.items():
        out[key][sl] = value
    out["pc_evaluations"][sl] = ind.pc_evaluations // max(x.shape[0], 1)
    if cfg.ut_reevaluation:
        _ut_reevaluate(out, sl, t0, x, P, chief, tau, ind, cfg)
    if hit.any():
        i = np.nonzero(hit)[0]
        out["pc_box"][sl][i] = pc_box(out["pc_max_mean"][sl][i], out["pc_max_cov"][sl][i], cfg.box)
    if cfg.horizon_mc_samples > 0:
        p, se = horizon_mod.horizon_probability(x, P, grid, R, cfg.horizon_mc_samples, rng)
        out["horizon_pc"][sl] = p
        out["horizon_pc_stderr"][sl] = se


# Epochs per stacked UT integration (memory: epochs x 13 sigma points x instants x 6).
UT_EPOCHS_PER_SOLVE = 32


def _ut_reevaluate(
    out: dict[str, np.ndarray],
    sl: slice,
    t0: np.ndarray,
    x: np.ndarray,
    P: np.ndarray,
    chief: ChiefOrbit,
    tau: np.ndarray,
    ind: IndicatorResult,
    cfg: AssessmentConfig,
) -> None:
    """Goggin: re-evaluate Pc by the unscented transform at the indicator instants (those of
    every epoch of a chunk integrated together, one pc_sphere call for the batch)."""
    picks = np.stack(
        [ind.projection_distance_idx, ind.mahalanobis_distance_idx, ind.pc_mad_idx, ind.pc_max_idx],
        1,
    )
    means, covs, owner, grid_idx = [], [], [], []
    for start in range(0, x.shape[0], UT_EPOCHS_PER_SOLVE):
        rows = np.arange(start, min(x.shape[0], start + UT_EPOCHS_PER_SOLVE))
        used = np.unique(picks[rows])  # the chunk's instants
        m, c = unscented_positions_epochs(
            t0[rows], x[rows], P[rows], chief, tau[used], j2=cfg.ut_j2
        )
        for j, e in enumerate(rows):
            idx = np.unique(picks[e])  # sorted, as the argmax's tie order
            k = np.searchsorted(used, idx)
            means.append(m[j, k])
            covs.append(c[j, k])
            owner.append(np.full(idx.size, e))
            grid_idx.append(idx)
    owner_a, gi = np.concatenate(owner), np.concatenate(grid_idx)
    mean_a, cov_a = np.concatenate(means), np.concatenate(covs)
    pc = pc_sphere(mean_a, cov_a, cfg.hardbody_radius_m)
    for e in range(x.shape[0]):
        mine = np.nonzero(owner_a == e)[0]
        k = mine[int(pc[mine].argmax())]
        out["pc_max"][sl.start + e] = pc[k]
        out["pc_max_tau_s"][sl.start + e] = tau[gi[k]]
        out["pc_max_mean"][sl.start + e] = mean_a[k]
        out["pc_max_cov"][sl.start + e] = cov_a[k]


def assess_epochs(
    t_s: ArrayLike,
    x: ArrayLike,
    P: ArrayLike,
    chief: ChiefOrbit,
    cfg: AssessmentConfig | None = None,
) -> EpochAssessment:
    """Assess N epochs: t_s (N,) s, x (N, 6) RIC m, m/s, P (N, 6, 6) -> EpochAssessment.

    See ``EpochAssessment`` for every output. Raises InputError / CovarianceError on bad
    input, ConfigError on a bad configuration.
    """
    cfg = cfg or AssessmentConfig()
    t_s, x, P = _check_inputs(t_s, x, P)
    grid = prediction_grid(chief, cfg.horizon_revs, cfg.grid_points)
    G = grid.tau_s.size
    arc_idx = _downsample_indices(G, cfg.arc_log_points)
    ell_idx = _downsample_indices(G, cfg.arc_ellipsoids)
    N = t_s.size
    out = _allocate(N, arc_idx.size, ell_idx.size)
    rng = np.random.default_rng(cfg.seed)
    batch = max(1, cfg.batch_points // G)
    with single_threaded_blas(min(N, batch), G):
        for start in range(0, N, batch):
            sl = slice(start, min(N, start + batch))
            _assess_batch(out, sl, t_s[sl], x[sl], P[sl], chief, grid, cfg, arc_idx, ell_idx, rng)
    return EpochAssessment(
        t_s=t_s, arc_tau_s=grid.tau_s[arc_idx], ellipsoid_tau_s=grid.tau_s[ell_idx], **out
    )
