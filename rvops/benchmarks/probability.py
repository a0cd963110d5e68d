"""Benchmarks of rvops.safety.probability and ellipsoid: medians per evaluation, and the naive
reference (scipy nested quadrature of the multivariate normal pdf over the sphere) in the
same run with the speed-up ratio."""

from __future__ import annotations

import numpy as np

from rvops.benchmarks import BenchRow, median_seconds
from rvops.safety.ellipsoid import ellipsoid_distance
from rvops.safety.probability import pc_mad, pc_sphere

SUITE = "probability"


def _cases(n: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, 3, 3))
    cov = a @ np.swapaxes(a, -1, -2) * 0.3 + 1e-3 * np.eye(3)
    mean = rng.normal(size=(n, 3)) * 1.5
    return mean, cov


def _naive_pc(mean, cov, radius):
    """Python triple quadrature over the ball of multivariate_normal.pdf (the naive way)."""
    from scipy import integrate
    from scipy.stats import multivariate_normal

    dist = multivariate_normal(mean=mean, cov=cov)

    def f(z, y, x):
        return dist.pdf([x, y, z])

    return integrate.tplquad(
        f,
        -radius,
        radius,
        lambda x: -np.sqrt(max(radius**2 - x * x, 0)),
        lambda x: np.sqrt(max(radius**2 - x * x, 0)),
        lambda x, y: -np.sqrt(max(radius**2 - x * x - y * y, 0)),
        lambda x, y: np.sqrt(max(radius**2 - x * x - y * y, 0)),
        epsabs=1e-9,
        epsrel=1e-6,
    )[0]


def run(quick: bool = False) -> list[BenchRow]:
    n_batch = 200 if quick else 1000
    repeat = 3 if quick else 5
    mean, cov = _cases(n_batch)
    rows = []
    scalar = median_seconds(lambda: pc_sphere(mean[0], cov[0], 1.0), repeat=repeat, number=3)
    rows.append(BenchRow(SUITE, "pc_sphere scalar", scalar, repeat, "well under 1 ms"))
    batched = median_seconds(lambda: pc_sphere(mean, cov, 1.0), repeat=repeat) / n_batch
    rows.append(
        BenchRow(SUITE, f"pc_sphere batched x{n_batch} (per eval)", batched, repeat, "<= ~20 us")
    )
    mad = median_seconds(lambda: pc_mad(mean, cov, 1.0), repeat=repeat) / n_batch
    rows.append(BenchRow(SUITE, f"pc_mad batched x{n_batch} (per eval)", mad, repeat))
    ell = (
        median_seconds(lambda: ellipsoid_distance(np.zeros(3), mean, cov), repeat=repeat) / n_batch
    )
    rows.append(BenchRow(SUITE, f"ellipsoid_distance batched x{n_batch} (per eval)", ell, repeat))
    naive = median_seconds(lambda: _naive_pc(mean[1], cov[1], 1.0), repeat=1 if quick else 3)
    rows.append(
        BenchRow(
            SUITE,
            "naive tplquad + multivariate_normal.pdf (per eval)",
            naive,
            1 if quick else 3,
            note=f"speed-up vs pc_sphere batched {naive / batched:.0f}x, scalar {naive / scalar:.0f}x",
        )
    )
    return rows
