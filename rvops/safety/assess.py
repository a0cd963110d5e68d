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

import numpy as np

from rvops.bodies import ChiefOrbit
from rvops.errors import ConfigError, CovarianceError, InputError
from rvops.safety import horizon as horizon_mod
from rvops.safety.ellipsoid import ellipsoid_distance
from rvops.safety.indicators import INDICATOR_NAMES, evaluate_indicators, sym3_det_adj
from rvops.safety.predictor import MODELS, predict, prediction_grid, unscented_positions
from rvops.safety.probability import pc_box, pc_sphere

DEFAULT_K_3SIGMA = 14.157  # Posch sec. 4.2.1 (Maybeck 1979): P(inside) = 99.7 % in 3D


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
    model: str = "cw"
    hardbody_radius_m: float = 2.0
    box_half_extents_m: tuple[float, float, float] | None = None
    ellipsoid_k: float = DEFAULT_K_3SIGMA
    warning_threshold: float = 1e-5
    consecutive_warnings: int = 3
    horizon_mc_samples: int = 0
    ut_reevaluation: bool = False
    ut_j2: bool = True
    arc_log_points: int = 100
    arc_ellipsoids: int = 5
    seed: int = 0
    batch_points: int = 100_000
    neighbours: int = 1
    grid_check: bool = True

    def __post_init__(self):
        if self.model not in MODELS:
            raise ConfigError(f"assessment: model must be one of {MODELS}, got {self.model!r}")
        positive = {
            "horizon_revs": self.horizon_revs,
            "hardbody_radius_m": self.hardbody_radius_m,
            "ellipsoid_k": self.ellipsoid_k,
            "warning_threshold": self.warning_threshold,
        }
        for name, value in positive.items():
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"assessment: {name} must be a finite number > 0, got {value!r}")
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
        if self.box_half_extents_m is not None:
            box = np.asarray(self.box_half_extents_m, dtype=float)
            if box.shape != (3,) or not np.all(np.isfinite(box) & (box > 0)):
                raise ConfigError(
                    f"assessment: box_half_extents_m must be 3 numbers > 0, got {self.box_half_extents_m!r}"
                )

    @classmethod
    def for_model(cls, name: str, **settings) -> AssessmentConfig:
        """Config for the CLI's ``--model``: "simplified" (CW scan) or "hifi" (CW scan + UT)."""
        if name == "simplified":
            return cls(**settings)
        if name == "hifi":
            return cls(ut_reevaluation=True, **settings)
        raise ConfigError(f"assessment: --model must be 'simplified' or 'hifi', got {name!r}")

    @property
    def box(self) -> np.ndarray:
        if self.box_half_extents_m is None:
            return np.full(3, self.hardbody_radius_m)
        return np.asarray(self.box_half_extents_m, dtype=float)


@dataclass
class EpochAssessment:
    """Arrays over N epochs (times tau are relative to the epoch, s; distances m).

    - ``max_pc``: the reported instantaneous Pc (Goggin): max of pc_sphere over the indicator
      instants (+ neighbours) and the whole-grid check; with ``ut_reevaluation`` the UT value
      replaces it (``linear_max_pc`` keeps the scan's value). ``max_pc_indicator`` codes index
      ``indicator_names``; code 3 ("grid_check") means no indicator instant reached it.
    - ``ellipsoid_min_distance_m``: min over the grid of the signed distance from the target
      (origin) to the 3-sigma ellipsoid surface, negative inside; ``ellipsoid_hit`` = the
      target is inside the ellipsoid somewhere on the arc (Posch sec. 4.2.5).
    - ``box_pc``: Posch's box integral at the max-Pc instant, evaluated only where
      ``ellipsoid_hit`` (as Posch does); NaN elsewhere.
    - ``horizon_pc`` / ``horizon_pc_stderr``: any-time-in-horizon entry probability by Monte
      Carlo; NaN when ``horizon_mc_samples`` = 0.
    - ``pc_evaluations``: pc_sphere calls per epoch (mean over the epoch's batch).
    - Recording: ``arc_means`` (N, A, 3) float32 at ``arc_tau_s`` (A,); ``max_pc_mean`` (N, 3)
      and ``max_pc_cov`` (N, 3, 3) at the max-Pc instant; ``ellipsoid_means`` (N, E, 3) and
      ``ellipsoid_covs`` (N, E, 3, 3) at ``ellipsoid_tau_s`` (E,).
    """

    t_s: np.ndarray
    max_pc: np.ndarray
    max_pc_tau_s: np.ndarray
    max_pc_indicator: np.ndarray
    indicator_max_pc: np.ndarray
    grid_max_pc: np.ndarray
    linear_max_pc: np.ndarray
    projection_min: np.ndarray
    projection_tau_s: np.ndarray
    mahalanobis_min: np.ndarray
    mahalanobis_tau_s: np.ndarray
    mad_max: np.ndarray
    mad_tau_s: np.ndarray
    min_range_m: np.ndarray
    min_range_tau_s: np.ndarray
    ellipsoid_min_distance_m: np.ndarray
    ellipsoid_min_tau_s: np.ndarray
    ellipsoid_hit: np.ndarray
    box_pc: np.ndarray
    horizon_pc: np.ndarray
    horizon_pc_stderr: np.ndarray
    arc_tau_s: np.ndarray
    arc_means: np.ndarray
    max_pc_mean: np.ndarray
    max_pc_cov: np.ndarray
    ellipsoid_tau_s: np.ndarray
    ellipsoid_means: np.ndarray
    ellipsoid_covs: np.ndarray
    pc_evaluations: np.ndarray
    indicator_names: tuple[str, ...] = field(default=INDICATOR_NAMES)

    @property
    def max_pc_indicator_name(self) -> np.ndarray:
        return np.asarray(self.indicator_names)[self.max_pc_indicator]


def _check_inputs(t_s, x, P):
    t_s = np.atleast_1d(np.asarray(t_s, dtype=float))
    x = np.asarray(x, dtype=float)
    P = np.asarray(P, dtype=float)
    N = t_s.size
    if x.shape != (N, 6) or P.shape != (N, 6, 6):
        raise InputError(
            f"assess_epochs: expected t_s (N,), x (N, 6), P (N, 6, 6); got {t_s.shape}, {x.shape}, {P.shape}"
        )
    bad = ~(np.all(np.isfinite(x), 1) & np.all(np.isfinite(P), (1, 2)))
    if bad.any():
        raise InputError(
            f"assess_epochs: non-finite state or covariance at epoch t = {t_s[bad][0]} s"
        )
    asym = np.abs(P - np.swapaxes(P, 1, 2)).max((1, 2)) > 1e-9 * np.abs(P).max((1, 2))
    if asym.any():
        raise CovarianceError(
            f"assess_epochs: covariance not symmetric at epoch t = {t_s[asym][0]} s"
        )
    return t_s, x, P


def _allocate(N: int, A: int, E: int) -> dict:
    nan = lambda *s: np.full((N, *s), np.nan)  # noqa: E731
    return {
        "max_pc": nan(), "max_pc_tau_s": nan(), "max_pc_indicator": np.zeros(N, np.int8),
        "indicator_max_pc": nan(), "grid_max_pc": nan(), "linear_max_pc": nan(),
        "projection_min": nan(), "projection_tau_s": nan(), "mahalanobis_min": nan(),
        "mahalanobis_tau_s": nan(), "mad_max": nan(), "mad_tau_s": nan(),
        "min_range_m": nan(), "min_range_tau_s": nan(), "ellipsoid_min_distance_m": nan(),
        "ellipsoid_min_tau_s": nan(), "ellipsoid_hit": np.zeros(N, bool), "box_pc": nan(),
        "horizon_pc": nan(), "horizon_pc_stderr": nan(),
        "arc_means": np.zeros((N, A, 3), np.float32), "max_pc_mean": nan(3),
        "max_pc_cov": nan(3, 3), "ellipsoid_means": nan(E, 3), "ellipsoid_covs": nan(E, 3, 3),
        "pc_evaluations": np.zeros(N, np.int64),
    }  # fmt: skip


def ellipsoid_distance_bounds(mean, cov, k: float):
    """Cheap rigorous bounds (lower, upper) on the signed target-to-ellipsoid-surface distance.

    With M the Mahalanobis distance of the origin and lambda_min >= det / tr(adj C) (since
    lambda_mid lambda_max <= the sum of principal 2x2 minors), lambda_max <= tr: outside (M > sqrt k) the surface point on the
    segment mean->origin gives d <= |rho| (1 - sqrt(k) / M) and whitening gives
    d >= (M - sqrt k) sqrt(lambda_min), and supporting planes normal to rho and to C^-1 rho
    give d >= u . rho - sqrt(k u^T C u); inside, d >= |rho| (1 - sqrt(k) / M) (ray through the
    origin), d >= -sqrt(k min_i C_ii) (minor semi-axis, Rayleigh) and
    d <= -(sqrt k - M) sqrt(lambda_min); always d >= |rho| - sqrt(k lambda_max).
    """
    rho = np.sqrt(np.einsum("...i,...i->...", mean, mean))
    det, adj = sym3_det_adj(cov)
    M = np.sqrt(np.clip(np.einsum("...i,...ij,...j->...", mean, adj, mean) / det, 0.0, None))
    tr = np.trace(cov, axis1=-2, axis2=-1)
    sk = np.sqrt(k)
    adj_tr = np.trace(adj, axis1=-2, axis2=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        sl = np.sqrt(np.clip(np.nan_to_num(det / adj_tr), 0.0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        ray = np.where(M > 0, rho * (1.0 - sk / M), -np.inf)
    outside = sk < M
    # inside, the nearest surface point is at most the minor semi-axis away:
    # d >= -sqrt(k lambda_min) >= -sqrt(k min_i C_ii) (Rayleigh quotient)
    min_diag = np.min(np.diagonal(cov, axis1=-2, axis2=-1), axis=-1)
    inside_lower = np.maximum(ray, -np.sqrt(k * min_diag))
    # outside, every supporting plane u . r = u . rho - sqrt(k u^T C u) separates: d >= that,
    # for u along rho and along C^-1 rho (where it is M (M - sqrt k) / |C^-1 rho|)
    quad = np.einsum("...i,...ij,...j->...", mean, cov, mean)
    wn = np.linalg.norm(np.einsum("...ij,...j->...i", adj, mean), axis=-1) / np.abs(det)
    with np.errstate(divide="ignore", invalid="ignore"):
        planes = np.maximum(rho - np.sqrt(k * quad) / rho, M * (M - sk) / wn)
    out_lower = np.maximum((M - sk) * sl, np.nan_to_num(planes, nan=-np.inf))
    lower = np.maximum(rho - np.sqrt(k * tr), np.where(outside, out_lower, inside_lower))
    upper = np.where(outside, ray, -(sk - M) * sl)
    return lower, upper, M


def _min_ellipsoid_distance(means, covs, k: float):
    """Exact min over the grid of the signed ellipsoid distance, evaluating few points.

    Eberly's distance is computed only where the lower bound can beat the best upper bound.
    """
    lower, upper, M = ellipsoid_distance_bounds(means, covs, k)
    best_upper = upper.min(1)
    bi, gi = np.nonzero(lower <= best_upper[:, None] * (1 + 1e-12) + 1e-12)
    d = ellipsoid_distance(np.zeros(3), means[bi, gi], covs[bi, gi], k)
    B = means.shape[0]
    dmin = np.full(B, np.inf)
    np.minimum.at(dmin, bi, d)
    at_min = d <= dmin[bi]
    idx = np.zeros(B, np.int64)
    idx[bi[at_min]] = gi[at_min]
    hit = (k >= M**2).any(1)
    return dmin, idx, hit


def _downsample_indices(G: int, count: int) -> np.ndarray:
    return np.unique(np.linspace(0, G - 1, min(count, G)).round().astype(np.int64))


def _assess_batch(out, sl, t0, x, P, chief, grid, cfg, arc_idx, ell_idx, rng):
    R = cfg.hardbody_radius_m
    means6, covs = predict(t0, x, P, chief, grid, cfg.model)
    means = means6[..., :3]
    ind = evaluate_indicators(means, covs, R, cfg.neighbours, cfg.grid_check)
    tau = grid.tau_s
    b = np.arange(x.shape[0])
    rng_m = np.sqrt(np.einsum("bgi,bgi->bg", means, means))
    dmin, didx, hit = _min_ellipsoid_distance(means, covs, cfg.ellipsoid_k)
    best = ind.max_pc_idx
    values = {
        "max_pc": ind.max_pc, "max_pc_tau_s": tau[best], "max_pc_indicator": ind.max_pc_indicator,
        "indicator_max_pc": ind.indicator_max_pc, "grid_max_pc": ind.grid_max_pc,
        "linear_max_pc": ind.max_pc, "projection_min": ind.projection_min,
        "projection_tau_s": tau[ind.projection_idx], "mahalanobis_min": ind.mahalanobis_min,
        "mahalanobis_tau_s": tau[ind.mahalanobis_idx], "mad_max": ind.mad_max,
        "mad_tau_s": tau[ind.mad_idx], "min_range_m": rng_m.min(1),
        "min_range_tau_s": tau[rng_m.argmin(1)], "ellipsoid_min_distance_m": dmin,
        "ellipsoid_min_tau_s": tau[didx], "ellipsoid_hit": hit,
        "arc_means": means[:, arc_idx].astype(np.float32), "max_pc_mean": means[b, best],
        "max_pc_cov": covs[b, best], "ellipsoid_means": means[:, ell_idx],
        "ellipsoid_covs": covs[:, ell_idx],
    }  # fmt: skip
    for key, value in values.items():
        out[key][sl] = value
    out["pc_evaluations"][sl] = ind.pc_evaluations // max(x.shape[0], 1)
    if cfg.ut_reevaluation:
        _ut_reevaluate(out, sl, t0, x, P, chief, tau, ind, cfg)
    if hit.any():
        i = np.nonzero(hit)[0]
        out["box_pc"][sl][i] = pc_box(out["max_pc_mean"][sl][i], out["max_pc_cov"][sl][i], cfg.box)
    if cfg.horizon_mc_samples > 0:
        p, se = horizon_mod.horizon_probability(x, P, grid, R, cfg.horizon_mc_samples, rng)
        out["horizon_pc"][sl] = p
        out["horizon_pc_stderr"][sl] = se


def _ut_reevaluate(out, sl, t0, x, P, chief, tau, ind, cfg):
    """Goggin: re-evaluate Pc by the unscented transform at the indicator instants."""
    R = cfg.hardbody_radius_m
    for j in range(x.shape[0]):
        idx = np.unique(
            [ind.projection_idx[j], ind.mahalanobis_idx[j], ind.mad_idx[j], ind.max_pc_idx[j]]
        )
        m, c = unscented_positions(t0[j], x[j], P[j], chief, tau[idx], j2=cfg.ut_j2)
        pc = pc_sphere(m, c, R)
        k = int(pc.argmax())
        e = sl.start + j
        out["max_pc"][e] = pc[k]
        out["max_pc_tau_s"][e] = tau[idx[k]]
        out["max_pc_mean"][e] = m[k]
        out["max_pc_cov"][e] = c[k]


def assess_epochs(t_s, x, P, chief: ChiefOrbit, cfg: AssessmentConfig | None = None):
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
    for start in range(0, N, batch):
        sl = slice(start, min(N, start + batch))
        _assess_batch(out, sl, t_s[sl], x[sl], P[sl], chief, grid, cfg, arc_idx, ell_idx, rng)
    return EpochAssessment(
        t_s=t_s, arc_tau_s=grid.tau_s[arc_idx], ellipsoid_tau_s=grid.tau_s[ell_idx], **out
    )
