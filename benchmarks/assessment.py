"""Benchmark: the full per-epoch assessment, vectorised vs naive, in the same run.

Vectorised = ``assess_epochs`` (CW prediction on a 1,000-point grid + three indicators +
accurate pc_sphere at the candidates + rigorous whole-grid check + Eberly ellipsoid
distance), timed per epoch amortised over a batch of epochs and for a single epoch.
Naive = the same chain as a Python loop over grid points with scipy.stats.multivariate_normal
and scipy.integrate.tplquad for Pc (at the same indicator instants only; a full-grid naive
Pc would take hours). Epochs: a converged hold on V-bar and a radial hop to the target
(Goggin's Mars case, R = 2 m), alternating.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
from scipy import integrate, stats

from benchmarks import BenchRow, median_seconds
from rvops.bodies import MARS, ChiefOrbit
from rvops.dynamics.cw import cw_stm, radial_hop_dv
from rvops.safety.assess import AssessmentConfig, assess_epochs
from rvops.safety.ellipsoid import K_3SIGMA_3D, ellipsoid_distance

RADIUS_M = 2.0
TARGETS = {1: "<= 0.3 ms/epoch", 8: "<= 1 ms/epoch"}


def benchmark_epochs(n_epochs: int, seed: int = 1):
    """States (N, 6), covariances (N, 6, 6): alternating V-bar holds and radial hops."""
    chief = ChiefOrbit.circular(MARS, 480e3)
    n = chief.mean_motion_rad_s
    rng = np.random.default_rng(seed)
    y0 = rng.uniform(10.0, 50.0, n_epochs)
    x = np.zeros((n_epochs, 6))
    x[:, 1] = y0
    hop = np.arange(n_epochs) % 2 == 1
    x[hop, 3] = radial_hop_dv(-y0[hop], n)
    P = np.zeros((n_epochs, 6, 6))
    P[:, :3, :3] = np.eye(3) * 0.1**2
    P[:, 3:, 3:] = np.eye(3) * 1e-4**2
    return chief, np.arange(n_epochs) * 10.0, x, P


def naive_assessment(
    x, P, chief, grid_points: int, horizon_revs: float, k=K_3SIGMA_3D, all_instants=True
):
    """Per-grid-point Python loop: indicators, ellipsoid distance; tplquad Pc at the indicator
    instants (only the min-Mahalanobis one when ``all_instants`` is False)."""
    n = chief.mean_motion_rad_s
    taus = np.linspace(0.0, horizon_revs * chief.period_s, grid_points)
    dp, mah, mad, ell, states = [], [], [], [], []
    for tau in taus:
        phi = cw_stm(n, tau)[:3]
        m = phi @ x
        C = phi @ P @ phi.T
        r = np.linalg.norm(m)
        dp.append(r / np.sqrt(m @ C @ m / r**2))
        mah.append(np.sqrt(m @ np.linalg.solve(C, m)))
        mad.append(_naive_mad(m, C, RADIUS_M))
        ell.append(float(ellipsoid_distance(np.zeros(3), m, C, k)))
        states.append((m, C))
    best = 0.0
    instants = {int(np.argmin(dp)), int(np.argmin(mah)), int(np.argmax(mad))}
    for i in instants if all_instants else {int(np.argmin(mah))}:
        best = max(best, _naive_pc(*states[i], RADIUS_M))
    return best, min(ell)


def _naive_mad(m, C, R):
    """Chan's MAD (Goggin eq. 3-9) in principal axes, scalar."""
    lam, V = np.linalg.eigh(C)
    rho = V.T @ m
    mu = np.sum(lam + rho**2)
    mu2 = 2 * np.sum(lam**2 + 2 * lam * rho**2)
    mu3 = 8 * np.sum(lam**3 + 3 * lam**2 * rho**2)
    nn = 8 * mu2**3 / mu3**2
    X2 = nn + np.sqrt(2 * nn / mu2) * (R**2 - mu)
    T = (np.cbrt(X2 / nn) - (1 - 2 / (9 * nn))) / np.sqrt(2 / (9 * nn))
    return stats.norm.cdf(T)


def _naive_pc(m, C, R):
    """Triple quadrature of the Gaussian pdf over the sphere (spherical coordinates)."""
    pdf = stats.multivariate_normal(m, C).pdf

    def f(phi, theta, r):
        p = r * np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
        return pdf(p) * r**2 * np.sin(theta)

    # loose tolerances keep the run to minutes; tplquad can still miss thin covariances
    val, _ = integrate.tplquad(f, 0, R, 0, np.pi, 0, 2 * np.pi, epsabs=1e-8, epsrel=1e-4)
    return val


def _assess_call(t, x, P, chief, cfg):
    return lambda: assess_epochs(t, x, P, chief, cfg)


SAMPLE_SCENARIO = (
    Path(__file__).resolve().parents[1] / "pipelines/scenarios/msr_four_hops_straight_line.toml"
)


def sample_pass_estimates(seed: int = 1):
    """(chief, t_s, x, P) of the shipped sample pass' filter estimates (simulated in memory:
    the scenario and seed of recordings/sample_pass.mcap), i.e. a real pass' epoch mix."""
    from rvops.replay.options import AnalysisOptions
    from rvops.replay.read import read_records
    from rvops.replay.stages import estimate
    from rvops.sim.scenario import load_scenario
    from rvops.sim.simulate import simulate

    sim = simulate(load_scenario(SAMPLE_SCENARIO), seed=seed)
    options = AnalysisOptions()
    est = estimate(read_records(sim.metadata, sim.records, options), options)
    return sim.metadata.chief_orbit(), est.t_s, est.x, est.P


def _sample_pass_rows(repeat: int) -> list[BenchRow]:
    chief, t, x, P = sample_pass_estimates()
    rows = []
    for check in (False, True):
        cfg = AssessmentConfig(horizon_revs=1, grid_points=1000, grid_check=check)
        per_epoch = median_seconds(_assess_call(t, x, P, chief, cfg), repeat=repeat) / t.size
        a = assess_epochs(t, x, P, chief, cfg)
        risky = np.mean(a.pc_max > 1e-12)
        label = "with grid check" if check else "indicator instants only"
        rows.append(BenchRow(
            "assessment", f"1rev_1000pt_sample_pass{'' if check else '_no_grid_check'}",
            per_epoch, repeat, TARGETS[1],
            f"per epoch over the sample pass' {t.size} epochs ({label}; {risky:.0%} of epochs with Pc > 1e-12, {a.pc_evaluations.mean():.1f} pc_sphere calls/epoch)",
        ))  # fmt: skip
    return rows


def run(quick: bool) -> list[BenchRow]:
    batch = 20 if quick else 100
    repeat = 3 if quick else 5
    rows = []
    for revs in (1, 8):
        cfg = AssessmentConfig(horizon_revs=revs, grid_points=1000, hardbody_radius_m=RADIUS_M)
        no_check = AssessmentConfig(
            horizon_revs=revs, grid_points=1000, hardbody_radius_m=RADIUS_M, grid_check=False
        )
        chief, t, x, P = benchmark_epochs(batch)
        batched = median_seconds(_assess_call(t, x, P, chief, cfg), repeat=repeat) / batch
        evals = assess_epochs(t, x, P, chief, cfg).pc_evaluations.mean()
        unchecked = median_seconds(_assess_call(t, x, P, chief, no_check), repeat=repeat) / batch
        single = median_seconds(_assess_call(t[1:2], x[1:2], P[1:2], chief, cfg), repeat)
        t0 = time.perf_counter()
        naive_assessment(x[1], P[1], chief, 1000, revs, all_instants=not quick)
        naive = time.perf_counter() - t0
        which = "Pc at the min-Mahalanobis instant" if quick else "Pc at the 3 indicator instants"
        rows += [
            BenchRow("assessment", f"{revs}rev_1000pt_batched", batched, repeat, TARGETS[revs],
                     f"per epoch, amortised over {batch} epochs, with grid check ({evals:.0f} pc_sphere calls/epoch); naive/this = {naive / batched:.0f}x"),
            BenchRow("assessment", f"{revs}rev_1000pt_batched_no_grid_check", unchecked, repeat,
                     TARGETS[revs], f"per epoch, indicator instants only; naive/this = {naive / unchecked:.0f}x"),
            BenchRow("assessment", f"{revs}rev_1000pt_single", single, repeat, "",
                     f"one epoch per call, with grid check; naive/this = {naive / single:.0f}x"),
            BenchRow("assessment", f"{revs}rev_1000pt_naive", naive, 1, "",
                     f"python loop + multivariate_normal + tplquad, {which} (1 run)"),
        ]  # fmt: skip
    return rows + _sample_pass_rows(repeat)
