"""Horizon collision probability: P(the drifting chaser enters the sphere at ANY time).

Goggin's instantaneous Pc is the largest probability at a single instant; the chance that a
free-drifting chaser enters the combined hard-body sphere at some time within the horizon is
larger (the union over instants). It has no closed form, so it is estimated by Monte Carlo
over the prediction model (beyond the papers):

1. draw S initial states from N(x, P);
2. propagate them all on the CW grid at once: r_s(tau_g) = Phi_r(tau_g) x_s (one matmul);
3. a sample counts as a collision if a grid point is inside the sphere or if the straight
   segment between two consecutive grid points passes within R of the target (closest
   point of the chord, clamped to the segment).

The chord differs from the true arc by at most a h^2 / 8 (a = the largest acceleration,
h = grid step), well below a millimetre for a 1,000-point grid over one rev at the speeds of
proximity operations. The standard error is sqrt(p (1 - p) / S) (binomial).

``entries_monte_carlo`` is the independent check of the deterministic Nc
(``horizon_nc.expected_entries``): on any model's grid it counts ENTRIES (outside at one
node, inside at the next or the chord dipping in), as CARA's Monte Carlo does, and reports
P(inside at some time), P(>= 1 entry) and the mean number of entries, each with its
standard error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import ConfigError
from rvops.linalg import psd_sqrt
from rvops.safety.predictor import PredictionGrid

_CHUNK_FLOATS = 3_000_000  # bounds memory: samples x grid x 3 per chunk


def _chord_inside(positions: np.ndarray, radius_m: float) -> np.ndarray:
    """(S, G-1): whether the straight segment between consecutive points passes within R."""
    p0, p1 = positions[:, :-1], positions[:, 1:]
    seg = p1 - p0
    seg2 = np.einsum("sgi,sgi->sg", seg, seg)
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.clip(-np.einsum("sgi,sgi->sg", p0, seg) / seg2, 0.0, 1.0)
    u = np.where(seg2 > 0, u, 0.0)
    closest = p0 + u[..., None] * seg
    c2 = np.einsum("sgi,sgi->sg", closest, closest)
    return c2 <= radius_m**2


def entered_sphere(positions: np.ndarray, radius_m: float) -> np.ndarray:
    """For sampled tracks (S, G, 3) m: whether each track comes within R, incl. between points."""
    r2 = np.einsum("sgi,sgi->sg", positions, positions)
    return (r2 <= radius_m**2).any(1) | _chord_inside(positions, radius_m).any(1)


def count_entries(positions: np.ndarray, radius_m: float) -> np.ndarray:
    """Entries (S,) into the sphere along sampled tracks (S, G, 3): outside at a node and
    inside at the next, or outside at both with the chord passing inside (in and out again)."""
    inside = np.einsum("sgi,sgi->sg", positions, positions) <= radius_m**2
    outside_before = ~inside[:, :-1]
    through = outside_before & ~inside[:, 1:] & _chord_inside(positions, radius_m)
    return (outside_before & inside[:, 1:]).sum(1) + through.sum(1)


@dataclass(frozen=True)
class EntryMonteCarlo:
    """Per epoch (B,): P(inside at some grid time), P(>= 1 entry), mean entries, std errors."""

    p_any: np.ndarray
    p_entered: np.ndarray
    mean_entries: np.ndarray
    p_any_se: np.ndarray
    p_entered_se: np.ndarray
    mean_entries_se: np.ndarray
    n_samples: int = 0


def entries_monte_carlo(
    x: ArrayLike,
    P: ArrayLike,
    phi_pos: ArrayLike,
    radius_m: float,
    n_samples: int,
    rng: np.random.Generator | int | None,
) -> EntryMonteCarlo:
    """Monte Carlo of sphere entries for x (B, 6), P (B, 6, 6) on a model's grid.

    phi_pos (G, 3, 6) shared, or (B, G, 3, 6) per epoch: the position rows of Phi(tau_g) (any
    linear model: HCW, two-body). ``rng`` a numpy Generator or a seed.
    """
    if int(n_samples) < 2:
        raise ConfigError(f"entries Monte Carlo: n_samples must be >= 2, got {n_samples!r}")
    rng = np.random.default_rng(rng)
    x = np.atleast_2d(np.asarray(x, dtype=float))
    P = np.asarray(P, dtype=float).reshape(-1, 6, 6)
    phi_pos = np.asarray(phi_pos, dtype=float)
    B, G = x.shape[0], phi_pos.shape[-3]
    chunk = max(1, _CHUNK_FLOATS // (3 * G))
    sums = np.zeros((B, 4))  # any, entered, entries, entries^2
    for b in range(B):
        L, phi = psd_sqrt(P[b]), phi_pos if phi_pos.ndim == 3 else phi_pos[b]
        for start in range(0, n_samples, chunk):
            s = min(chunk, n_samples - start)
            positions = np.einsum("gij,sj->sgi", phi, x[b] + rng.standard_normal((s, 6)) @ L.T)
            n = count_entries(positions, radius_m)
            sums[b] += [
                entered_sphere(positions, radius_m).sum(),
                (n > 0).sum(),
                n.sum(),
                (n * n).sum(),
            ]
    p_any, p_in, mean_n = sums[:, 0] / n_samples, sums[:, 1] / n_samples, sums[:, 2] / n_samples
    var_n = np.maximum(sums[:, 3] / n_samples - mean_n**2, 0.0) * n_samples / (n_samples - 1)
    return EntryMonteCarlo(
        p_any, p_in, mean_n,
        np.sqrt(p_any * (1 - p_any) / n_samples), np.sqrt(p_in * (1 - p_in) / n_samples),
        np.sqrt(var_n / n_samples), int(n_samples),
    )  # fmt: skip


def horizon_probability(
    x: ArrayLike,
    P: ArrayLike,
    grid: PredictionGrid,
    radius_m: float,
    n_samples: int,
    rng: np.random.Generator | int | None,
) -> tuple[np.ndarray, np.ndarray]:
    """MC estimate and standard error (B,) of any-time entry, for x (B, 6) and P (B, 6, 6).

    ``rng`` is a numpy Generator or a seed; same seed, same result.
    """
    if int(n_samples) < 1:
        raise ConfigError(f"horizon probability: n_samples must be >= 1, got {n_samples!r}")
    rng = np.random.default_rng(rng)
    x = np.atleast_2d(np.asarray(x, dtype=float))
    P = np.asarray(P, dtype=float).reshape(-1, 6, 6)
    G = grid.tau_s.size
    chunk = max(1, _CHUNK_FLOATS // (3 * G))
    phi_r = grid.phi_pos
    p = np.empty(x.shape[0])
    for b in range(x.shape[0]):
        L = psd_sqrt(P[b], f"horizon probability, epoch {b}")
        hits = 0
        for start in range(0, n_samples, chunk):
            s = min(chunk, n_samples - start)
            samples = x[b] + rng.standard_normal((s, 6)) @ L.T
            positions = np.einsum("gij,sj->sgi", phi_r, samples)
            hits += int(entered_sphere(positions, radius_m).sum())
        p[b] = hits / n_samples
    return p, np.sqrt(p * (1.0 - p) / n_samples)
