"""``rvops conjunction``'s numbers: one conjunction assessed with every method, and which to
trust (``conjunction.py`` for the methods' definitions).

Window: TCA +- ``window_s``; by default +- half the shorter orbital period, the bound CARA's
``Pc3D_Hall.m`` falls back to. Relative motion: the two-body STM about object 1
(``rvops.dynamics.kepler``), valid at any eccentricity.

Which one to trust (``recommend``): the 2D Pc only when none of CARA's usage violations fires
(then the encounter is short and rectilinear, and it agrees with the others); otherwise the
horizon Pc, because it integrates the curvilinear motion over time. Of the two horizon
estimates the deterministic one (Hall's Nc) unless the Monte Carlo contradicts it: where the
Monte Carlo's mean number of entries exceeds its probability of >= 1 entry (trajectories that
enter twice: Nc over-counts) or the two differ by more than 4 standard errors (plus the Nc's
0.2 % quadrature allowance), the Monte Carlo's P(>= 1 entry) is the answer. So it is where the
Nc's own error estimate exceeds NC_ERR_LIMIT of its value (above NC_ERR_FLOOR: a covariance
far thinner than the hard-body radius, whose rate the sphere rules clip); without a Monte Carlo
the reasons say that the Nc is uncertain.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from rvops.dynamics.kepler import kepler_relative_stm
from rvops.safety.between_points import chord_candidates, closest_instants
from rvops.safety.conjunction import (
    UsageViolations2D,
    check_states,
    not_positive_definite,
    pc_2d_foster,
    relative_ric,
    usage_violations_2d,
)
from rvops.safety.horizon import EntryMonteCarlo, entries_monte_carlo
from rvops.safety.horizon_nc import Stm, expected_entries, shared_stm
from rvops.safety.horizon_pass import NC_ERR_LIMIT
from rvops.safety.invariants import cov_to_pairs
from rvops.safety.probability import pc_sphere

N_SE = 4.0  # Monte Carlo vs Nc: standard errors allowed
NC_QUADRATURE_REL = 2e-3
INSTANT_GRID = 2001  # points over the window for the instantaneous maximum
MC_GRID = 2000  # Monte Carlo track points over the window (chords between them)
NC_GRID = 17
NC_ERR_FLOOR = 1e-10  # an Nc error estimate below this says nothing against it


@dataclass(frozen=True)
class ConjunctionAssessment:
    """Every estimate of one conjunction, in SI units, and the recommendation."""

    window_s: tuple[float, float]
    miss_distance_m: float
    relative_speed_mps: float
    pc_2d: float
    usage_2d: UsageViolations2D
    pc_instant_max: float
    pc_instant_max_time_s: float
    nc_entries: float
    nc_entries_err: float  # the Nc's absolute error estimate (``HorizonNc.nc_err``)
    pc_inside_start: float
    pc_horizon_nc: float
    peak_rate_time_s: float
    mc: EntryMonteCarlo | None
    recommended: str
    recommended_pc: float
    reasons: tuple[str, ...] = field(default=())

    def as_dict(self) -> dict:
        out = asdict(self)
        out["usage_2d"]["violations"] = list(self.usage_2d.violations)
        if self.mc is not None:
            out["mc"] = {k: float(np.ravel(v)[0]) for k, v in asdict(self.mc).items()}
        return out


def default_window_s(mu: float, state1: ArrayLike, state2: ArrayLike) -> float:
    """Half the shorter orbital period (s)."""
    periods = []
    for s in (state1, state2):
        s = np.asarray(s, dtype=float)
        a = 1.0 / (2.0 / np.linalg.norm(s[:3]) - np.dot(s[3:], s[3:]) / mu)
        periods.append(2 * np.pi * np.sqrt(a**3 / mu))
    return 0.5 * min(periods)


def _instant_max(
    x: np.ndarray, P: np.ndarray, stm: Stm, tau: np.ndarray, radius_m: float
) -> tuple[float, float]:
    phi = stm(np.zeros(tau.size, np.int64), tau)
    means = phi @ x
    covs = phi[:, :3] @ P @ np.swapaxes(phi[:, :3], -1, -2)
    pc = pc_sphere(means[:, :3], covs, radius_m)
    # and where the drift passes the target between two grid instants (``between_points``)
    _, tau_c = chord_candidates(
        means[None, :, :3], np.moveaxis(cov_to_pairs(covs), -1, 0)[None], tau, radius_m
    )
    if tau_c.size:
        refined = closest_instants(lambda t: stm(np.zeros(t.size, np.int64), t) @ x, tau_c, tau)
        tau_c = np.concatenate([tau_c, refined])
        phi_c = stm(np.zeros(tau_c.size, np.int64), tau_c)
        covs_c = phi_c[:, :3] @ P @ np.swapaxes(phi_c[:, :3], -1, -2)
        tau = np.concatenate([tau, tau_c])
        pc = np.concatenate([pc, pc_sphere((phi_c @ x)[:, :3], covs_c, radius_m)])
    k = int(np.argmax(pc))
    return float(pc[k]), float(tau[k])


def assess_conjunction(
    mu: float,
    state1: ArrayLike,
    state2: ArrayLike,
    cov1_inertial: ArrayLike,
    cov2_inertial: ArrayLike,
    radius_m: float,
    window_s: float | None = None,
    mc_samples: int = 10_000,
    seed: int = 0,
    where: str = "conjunction",
) -> ConjunctionAssessment:
    """Assess a conjunction from both objects' inertial states (6,) and covariances (6, 6) at
    TCA. ``mc_samples = 0`` skips the Monte Carlo."""
    check_states(state1, state2, radius_m, where)
    s1, s2 = np.asarray(state1, dtype=float), np.asarray(state2, dtype=float)
    half = float(window_s) if window_s else default_window_s(mu, s1, s2)
    x, P = relative_ric(s1, s2, cov1_inertial, cov2_inertial)
    stm = shared_stm(lambda tau: kepler_relative_stm(mu, s1, tau))
    cov_in = np.asarray(cov1_inertial, dtype=float) + np.asarray(cov2_inertial, dtype=float)
    r, v = s2[:3] - s1[:3], s2[3:] - s1[3:]
    periods = [2 * default_window_s(mu, s, s) for s in (s1, s2)]
    usage = usage_violations_2d(
        x, P, min(periods), lambda tau: stm(np.zeros(tau.size, np.int64), tau),
        not_positive_definite(cov1_inertial, cov2_inertial, cov_in),
    )  # fmt: skip
    pc2d = pc_2d_foster(r, v, cov_in[:3, :3], radius_m)
    inst, inst_t = _instant_max(x, P, stm, np.linspace(-half, half, INSTANT_GRID), radius_m)
    nc = expected_entries(x, P, stm, np.linspace(-half, half, NC_GRID), radius_m)
    mc = None
    if mc_samples:
        phi = kepler_relative_stm(mu, s1, np.linspace(-half, half, MC_GRID))[:, :3]
        mc = entries_monte_carlo(x, P, phi, radius_m, mc_samples, seed)
    choice, pc, reasons = recommend(
        pc2d, usage, inst, nc.nc[0], nc.p_inside_start[0], mc, float(nc.nc_err[0])
    )
    return ConjunctionAssessment(
        (-half, half), float(np.linalg.norm(r)), float(np.linalg.norm(v)), pc2d, usage, inst,
        inst_t, float(nc.nc[0]), float(nc.nc_err[0]), float(nc.p_inside_start[0]),
        float(nc.pc_horizon[0]),
        float(nc.peak_rate_tau_s[0]), mc, choice, pc, reasons,
    )  # fmt: skip


def recommend(
    pc2d: float, usage: UsageViolations2D, inst: float, nc: float, p0: float,
    mc: EntryMonteCarlo | None, nc_err: float = 0.0,
) -> tuple[str, float, tuple[str, ...]]:  # fmt: skip
    """(method, its Pc, the reasons) as the module docstring says."""
    reasons = []
    uncertain = nc_err > max(NC_ERR_LIMIT * nc, NC_ERR_FLOOR)
    if usage.violations:
        off = (
            ""
            if not np.isfinite(pc2d)
            else f"; here it is {pc2d / max(nc, 1e-300):.2f} x the horizon Nc"
        )
        reasons.append(
            f"2D Pc not trusted: usage violation(s) {', '.join(usage.violations)} (the encounter "
            f"is not short and rectilinear: duration {usage.duration_s:.0f} s){off}"
        )
    elif np.isfinite(pc2d):
        reasons.append("2D Pc valid: no usage violation (short, rectilinear encounter)")
    if inst < 0.9 * nc:
        reasons.append(
            f"the instantaneous 3D maximum is {inst / nc:.2f} x the horizon Nc: the risk is spread "
            f"over time (an extended encounter)"
        )
    if p0 > 0.01 * nc:
        reasons.append(
            f"P(inside at the window start) = {p0:.3g} is not an entry (CARA's semantics) and is "
            f"reported apart; P(inside at some time) <= {min(1.0, p0 + nc):.3g}"
        )
    choice, value = (
        ("2d", pc2d) if not usage.violations and np.isfinite(pc2d) else ("horizon_nc", nc)
    )
    if mc is not None:
        # the spread a correct Nc would show in this Monte Carlo (not the sample's own, which
        # is 0 when no sample hits)
        spread = np.sqrt(min(nc, 1.0) * (1.0 - min(nc, 1.0)) / max(mc.n_samples, 1))
        tol = N_SE * max(float(mc.mean_entries_se[0]), spread) + NC_QUADRATURE_REL * nc
        reentries = float(mc.mean_entries[0] - mc.p_entered[0]) > N_SE * float(mc.p_entered_se[0])
        if reentries or uncertain or abs(nc - float(mc.mean_entries[0])) > tol:
            if reentries:
                why = "trajectories enter more than once (Nc counts each entry)"
            elif uncertain:
                why = f"the horizon Nc's error estimate is {nc_err:.2g}, {_share(nc_err, nc)}"
            else:
                why = "the Monte Carlo and the deterministic Nc disagree beyond 4 standard errors"
            reasons.append(f"Monte Carlo preferred: {why}")
            return "monte_carlo", float(mc.p_entered[0]), tuple(reasons)
        reasons.append(
            f"Monte Carlo agrees with the horizon Nc ({float(mc.p_entered[0]):.4g} +- "
            f"{float(mc.p_entered_se[0]):.2g})"
        )
    if choice == "horizon_nc":
        reasons.append(
            "horizon Nc used: it integrates the curvilinear two-body motion over the window"
        )
        if uncertain:
            reasons.append(
                f"horizon Nc uncertain: its error estimate is {nc_err:.2g}, "
                f"{_share(nc_err, nc)}; a Monte Carlo (--mc-samples) checks it"
            )
    return choice, float(value), tuple(reasons)


def _share(err: float, value: float) -> str:
    share = f"{err / value:.2g} of its value" if value > 0 else "with a value of 0"
    return f"{share} (above {NC_ERR_LIMIT:g})"
