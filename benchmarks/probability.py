"""Benchmarks of rvops.safety.probability and ellipsoid: CPU medians per evaluation, next to the
competent numpy baseline on the same cases (``baseline.pc_gl``: a 64 x 64 Gauss-Legendre rule
in the principal frame, vectorised) with the ratio.

Realistic batches: CW free drift over one revolution from a converged filter covariance
(0.1 m, 1 mm/s per axis) at 10-50 m range, R = 2 m, split by which pc_sphere branch answers
(negligible exit, ~1 exit, quadrature) and the unsplit mix."""

from __future__ import annotations

import numpy as np

from benchmarks import BenchRow, baseline, measure
from rvops.dynamics.cw import propagate_covariance, propagate_state
from rvops.safety.ellipsoid import ellipsoid_distance
from rvops.safety.pc.exits import fast_exits
from rvops.safety.pc.quadrature import principal
from rvops.safety.probability import pc_mad, pc_sphere

# Realistic-batch scenario (see module docstring).
REAL_RADIUS_M = 2.0
REAL_MEAN_MOTION = 2.0 * np.pi / 5554.0  # ~400 km LEO, rad/s
REAL_P0 = np.diag([0.1**2] * 3 + [1e-3**2] * 3)  # m^2, (m/s)^2
REAL_VELOCITY_SIGMA = 0.01  # m/s, drift velocities of the starting states
REAL_GRID = 100  # instants per revolution

SUITE = "probability"


def _cases(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, 3, 3))
    cov = a @ np.swapaxes(a, -1, -2) * 0.3 + 1e-3 * np.eye(3)
    mean = rng.normal(size=(n, 3)) * 1.5
    return mean, cov


def _drift_cases(n_starts: int, range_m: tuple[float, float], revs: float, seed: int):
    """Predicted means/covariances (n_starts * REAL_GRID, ...) of CW free drifts."""
    rng = np.random.default_rng(seed)
    u = rng.normal(size=(n_starts, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pos = u * rng.uniform(*range_m, n_starts)[:, None]
    x0 = np.concatenate([pos, rng.normal(size=(n_starts, 3)) * REAL_VELOCITY_SIGMA], 1)
    t = np.linspace(0.0, revs * 2.0 * np.pi / REAL_MEAN_MOTION, REAL_GRID)
    means = propagate_state(x0[:, None, :], REAL_MEAN_MOTION, t[None, :])[..., :3]
    covs = propagate_covariance(REAL_P0, REAL_MEAN_MOTION, t)[..., :3, :3]
    covs = np.broadcast_to(covs, (n_starts, REAL_GRID, 3, 3))
    return means.reshape(-1, 3), covs.reshape(-1, 3, 3)


def _realistic_batches(n: int):
    """(mix of 3 n, then negligible, ~1, intermediate of about n each) batches."""
    mix = _drift_cases(max(3 * n // REAL_GRID, 1), (10.0, 50.0), 1.0, seed=1)
    # A larger pool to draw enough of each branch from; ~1 cases: drifts starting within the
    # sphere, early in the revolution.
    pool = _drift_cases(max(20 * n // REAL_GRID, 1), (10.0, 50.0), 1.0, seed=2)
    near = _drift_cases(max(n // REAL_GRID, 1), (0.0, 0.8), 0.05, seed=3)
    means = np.concatenate([pool[0], near[0]])
    covs = np.concatenate([pool[1], near[1]])
    m, lam = principal(means, covs)
    negligible, certain, _ = fast_exits(m, lam, np.full(len(m), REAL_RADIUS_M))
    middle = ~negligible & ~certain
    pick = [np.nonzero(mask)[0][:n] for mask in (negligible, certain, middle)]
    return [mix] + [(means[i], covs[i]) for i in pick]


def _per_eval(name: str, fn, n: int, repeat: int, target: str = "", note: str = "") -> BenchRow:
    t = measure(fn, repeat=repeat)
    return BenchRow(SUITE, name, t.cpu_s / n, t.wall_s / n, repeat, target, note=note)


def _realistic_rows(n: int, repeat: int) -> list[BenchRow]:
    rows = []
    names = ("mix (as predicted)", "negligible exits", "~1 exits", "intermediate (quadrature)")
    for name, (means, covs) in zip(names, _realistic_batches(n), strict=True):
        k = max(len(means), 1)
        ours = measure(lambda m=means, c=covs: pc_sphere(m, c, REAL_RADIUS_M), repeat=repeat)
        theirs = measure(lambda m=means, c=covs: baseline.pc_gl(m, c, REAL_RADIUS_M), repeat=repeat)
        rows.append(
            BenchRow(
                SUITE, f"pc_sphere realistic CW drift, {name} x{len(means)} (per eval)",
                ours.cpu_s / k, ours.wall_s / k, repeat, "",
                note=f"baseline 64x64 Gauss-Legendre {theirs.cpu_s / k * 1e6:.1f} us/eval: "
                f"{theirs.cpu_s / ours.cpu_s:.1f}x",
            )
        )  # fmt: skip
    return rows


def run(quick: bool = False) -> list[BenchRow]:
    n_batch = 200 if quick else 1000
    repeat = 5
    mean, cov = _cases(n_batch)
    rows = [
        _per_eval("pc_sphere scalar", lambda: pc_sphere(mean[0], cov[0], 1.0), 1, repeat),
        _per_eval(f"pc_sphere batched x{n_batch} (per eval)", lambda: pc_sphere(mean, cov, 1.0),
                  n_batch, repeat),
        _per_eval(f"baseline 64x64 Gauss-Legendre batched x{n_batch} (per eval)",
                  lambda: baseline.pc_gl(mean, cov, 1.0), n_batch, repeat),
        _per_eval(f"pc_mad batched x{n_batch} (per eval)", lambda: pc_mad(mean, cov, 1.0), n_batch, repeat),
        _per_eval(f"ellipsoid_distance batched x{n_batch} (per eval)",
                  lambda: ellipsoid_distance(np.zeros(3), mean, cov), n_batch, repeat),
    ]  # fmt: skip
    return rows + _realistic_rows(300 if quick else 1000, repeat)
