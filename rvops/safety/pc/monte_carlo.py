"""Monte Carlo P(|r| <= R) with its standard error: the independent check of the quadratures."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import InputError
from rvops.safety.pc.inputs import check_inputs

# Samples per chunk in pc_monte_carlo (3 doubles each: ~24 MB per chunk).
MC_CHUNK = 1_000_000


def pc_monte_carlo(
    mean: ArrayLike, cov: ArrayLike, radius_m: ArrayLike, n_samples: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Monte Carlo P(|r| <= R): (estimate, standard error) with shapes (...).

    Samples r = mean + L z with L = V sqrt(Lambda) from the eigendecomposition of cov (valid
    for singular cov), chunked so memory stays ~MC_CHUNK * 3 doubles whatever n_samples and
    the batch size.
    """
    mean, cov, r = check_inputs(mean, cov, radius_m, "pc_monte_carlo")
    if int(n_samples) < 1:
        raise InputError(f"pc_monte_carlo: n_samples must be >= 1, got {n_samples!r}")
    shape = np.broadcast_shapes(mean.shape[:-1], cov.shape[:-2], r.shape)
    lam, vec = np.linalg.eigh(np.broadcast_to(cov, shape + (3, 3)))
    root = vec * np.sqrt(np.maximum(lam, 0.0))[..., None, :]
    mean = np.broadcast_to(mean, shape + (3,))
    r2 = np.broadcast_to(r, shape) ** 2
    batch = max(int(np.prod(shape)), 1)
    per_chunk = max(MC_CHUNK // batch, 1)
    hits = np.zeros(shape)
    done = 0
    while done < n_samples:
        n = min(per_chunk, n_samples - done)
        z = rng.standard_normal(shape + (n, 3))
        x = mean[..., None, :] + np.einsum("...ij,...nj->...ni", root, z)
        hits += np.count_nonzero(np.sum(x * x, axis=-1) <= r2[..., None], axis=-1)
        done += n
    p = hits / n_samples
    return p, np.sqrt(p * (1.0 - p) / n_samples)
