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
from rvops.safety.between_points import between_points
from rvops.safety.corridor import DEFAULT_CAPTURE_SIGMA, CaptureCorridor
from rvops.safety.eberly import ellipsoid_distance_at
from rvops.safety.ellipsoid import K_3SIGMA_3D
from rvops.safety.ellipsoid_bounds import min_ellipsoid_distance
from rvops.safety.indicators import (
    INDICATOR_NAMES,
    PC_FLOOR,
    Arc,
    IndicatorResult,
    evaluate_arc,
)
from rvops.safety.invariants import cov_to_pairs
from rvops.safety.predictor import (
    PREDICTION_MODELS,
    PredictionGrid,
    PredictionModel,
    predict,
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
    means, cov6 = predict(t0, x, P, chief, grid, cfg.model, arc_layout=True)
    arc = Arc(means, cov6)
    arc.scan(R, cfg.ellipsoid_k, with_bound=cfg.grid_check)  # one pass: indicators, ellipsoid
    ind = evaluate_arc(arc, R, cfg.neighbours, cfg.grid_check, cfg.check_floor)
    tau = grid.tau_s
    b = np.arange(x.shape[0])
    rng_m = arc.scan(R, cfg.ellipsoid_k).range_m
    dmin, didx, hit = min_ellipsoid_distance(arc, cfg.ellipsoid_k, R)
    best = ind.pc_max_idx
    E = ell_idx.size
    peak = _Peak(ind.pc_max.copy(), tau[best], ind.pc_max_indicator.copy(),
                 arc.mean_at(b, best), arc.cov_at(b, best), ind.pc_max_upper.copy(),
                 dmin.copy(), tau[didx], hit.copy())  # fmt: skip
    _between_points(peak, arc, tau, t0, x, P, chief, cfg)
    values = {
        "pc_max": peak.pc, "pc_max_tau_s": peak.tau_s, "pc_max_indicator": peak.indicator,
        "indicator_pc_max": ind.indicator_pc_max, "grid_pc_max": ind.grid_pc_max,
        "linear_pc_max": peak.pc, "projection_distance_sigma": ind.projection_distance_sigma,
        "projection_distance_tau_s": tau[ind.projection_distance_idx],
        "mahalanobis_distance": ind.mahalanobis_distance,
        "mahalanobis_distance_tau_s": tau[ind.mahalanobis_distance_idx], "pc_mad": ind.pc_mad,
        "pc_mad_tau_s": tau[ind.pc_mad_idx], "min_range_m": rng_m.min(1),
        "min_range_tau_s": tau[rng_m.argmin(1)], "ellipsoid_distance_m": peak.distance_m,
        "ellipsoid_distance_tau_s": peak.distance_tau_s, "ellipsoid_hit": peak.hit,
        "arc_means": arc.means[:, arc_idx].astype(np.float32), "pc_max_mean": peak.mean,
        "pc_max_cov": peak.cov, "ellipsoid_means": arc.means[:, ell_idx],
        "ellipsoid_covs": arc.cov_at(np.repeat(b, E), np.tile(ell_idx, b.size)).reshape(-1, E, 3, 3),
        "pc_max_upper": peak.upper,
    }  # fmt: skip
    if cfg.ut_reevaluation:
        ut = _ut_reevaluate(t0, x, P, chief, tau, ind, cfg)
        # the UT re-evaluates the grid's instants only: a crossing between grid points keeps
        # its (linear-model) maximum where that is higher
        keep = (peak.indicator == INDICATOR_NAMES.index("between_points")) & (
            peak.pc > ut["pc_max"]
        )
        for key in ut:
            ut[key][keep] = values[key][keep]
        values.update(ut)
    for key, value in values.items():
        out[key][sl] = value
    out["pc_evaluations"][sl] = ind.pc_evaluations // max(x.shape[0], 1)
    if hit.any():
        i = np.nonzero(hit)[0]
        out["pc_box"][sl][i] = pc_box(out["pc_max_mean"][sl][i], out["pc_max_cov"][sl][i], cfg.box)
    if cfg.horizon_mc_samples > 0:
        p, se = horizon_mod.horizon_probability(x, P, grid, R, cfg.horizon_mc_samples, rng)
        out["horizon_pc"][sl] = p
        out["horizon_pc_stderr"][sl] = se


@dataclass
class _Peak:
    """A batch's maximum Pc and minimum ellipsoid distance (B,) with where they are."""

    pc: np.ndarray
    tau_s: np.ndarray
    indicator: np.ndarray
    mean: np.ndarray  # (B, 3)
    cov: np.ndarray  # (B, 3, 3)
    upper: np.ndarray
    distance_m: np.ndarray
    distance_tau_s: np.ndarray
    hit: np.ndarray


def _between_points(
    peak: _Peak, arc: Arc, tau: np.ndarray, t0: np.ndarray, x: np.ndarray, P: np.ndarray,
    chief: ChiefOrbit, cfg: AssessmentConfig,
) -> None:  # fmt: skip
    """Count the chords' closest approaches between grid points (``between_points``) like
    grid points: the model evaluated there, their Pc and ellipsoid distance (in place)."""
    found = between_points(arc.means, arc.cov6, tau, t0, x, P, chief, cfg.model,
                           cfg.hardbody_radius_m)  # fmt: skip
    if found.owner.size == 0:
        return
    owner, tau_c, means, covs, pc = found.owner, found.tau_s, found.means, found.covs, found.pc
    cov6 = np.moveaxis(cov_to_pairs(covs), -1, 0)[None]  # one arc of C points: (1, 6, C)
    idx = np.arange(owner.size)
    dist = ellipsoid_distance_at(means[None], cov6, np.zeros_like(idx), idx, cfg.ellipsoid_k)
    c = _largest_per_owner(owner, pc)
    e = owner[c]
    c, e = c[pc[c] > peak.pc[e]], e[pc[c] > peak.pc[e]]
    peak.pc[e], peak.tau_s[e], peak.mean[e], peak.cov[e] = pc[c], tau_c[c], means[c], covs[c]
    peak.indicator[e] = INDICATOR_NAMES.index("between_points")
    peak.upper[e] = np.maximum(peak.upper[e], pc[c])
    c = _largest_per_owner(owner, -dist)
    e = owner[c]
    c, e = c[dist[c] < peak.distance_m[e]], e[dist[c] < peak.distance_m[e]]
    peak.distance_m[e], peak.distance_tau_s[e] = dist[c], tau_c[c]
    peak.hit[e] |= dist[c] <= 0.0


def _largest_per_owner(owner: np.ndarray, value: np.ndarray) -> np.ndarray:
    """The index of the largest ``value`` of each distinct ``owner``."""
    order = np.lexsort((-value, owner))
    return order[np.r_[True, owner[order][1:] != owner[order][:-1]]]


# Epochs per stacked UT integration (memory: epochs x 13 sigma points x instants x 6).
UT_EPOCHS_PER_SOLVE = 32
# Grid points either side of the linear maximum also re-evaluated: the nonlinear J2 drift
# can cross the sphere a grid step away from where the linear model does (a 2 km LEO
# collision course: 5.5 s later, where the linear instant alone gave Pc 7e-7 for 1).
UT_NEIGHBOURS = 2


def _ut_reevaluate(
    t0: np.ndarray,
    x: np.ndarray,
    P: np.ndarray,
    chief: ChiefOrbit,
    tau: np.ndarray,
    ind: IndicatorResult,
    cfg: AssessmentConfig,
) -> dict[str, np.ndarray]:
    """Goggin: re-evaluate Pc by the unscented transform at the indicator instants and the
    UT_NEIGHBOURS grid points either side of the linear maximum (those of every epoch of a
    chunk integrated together, one pc_sphere call for the batch). Returns the batch's
    ``pc_max`` (+ ``_tau_s``, ``_mean``, ``_cov``) at the UT maximum."""
    near = [
        np.clip(ind.pc_max_idx + d, 0, tau.size - 1)
        for d in range(-UT_NEIGHBOURS, UT_NEIGHBOURS + 1)
        if d
    ]
    picks = np.stack(
        [ind.projection_distance_idx, ind.mahalanobis_distance_idx, ind.pc_mad_idx, ind.pc_max_idx,
         *near],
        1,
    )  # fmt: skip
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
    best = np.empty(x.shape[0], np.int64)
    for e in range(x.shape[0]):
        mine = np.nonzero(owner_a == e)[0]
        best[e] = mine[int(pc[mine].argmax())]
    return {
        "pc_max": pc[best],
        "pc_max_tau_s": tau[gi[best]],
        "pc_max_mean": mean_a[best],
        "pc_max_cov": cov_a[best],
    }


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
