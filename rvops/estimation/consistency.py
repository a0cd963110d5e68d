"""Filter consistency statistics: NEES (truth known) and NIS with their chi-square bounds.

For a consistent filter the normalised estimation error squared eps = e^T P^-1 e of a d-dof
error is chi2(d); averaged over M independent Monte Carlo runs, M * mean(eps) is chi2(M d),
so the two-sided probability-p interval of the average is chi2.ppf((1 -+ p)/2, M d) / M
(Bar-Shalom, Li & Kirubarajan 2001, sec. 5.4.2, eq. 5.4.2-5 to -9). The same holds for the
NIS nu^T S^-1 nu with d the measurement dimension.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from rvops.estimation.chi_square import chi2_ppf


def nees(error: ArrayLike, P: ArrayLike) -> np.ndarray:
    """e^T P^-1 e (...) for errors (..., d) and covariances (..., d, d), broadcast."""
    error = np.asarray(error, dtype=float)
    sol = np.linalg.solve(np.asarray(P, dtype=float), error[..., None])[..., 0]
    return np.sum(error * sol, axis=-1)


def chi2_bounds(dof: int, n_runs: int = 1, probability: float = 0.95) -> tuple[float, float]:
    """Two-sided ``probability`` interval of the average of ``n_runs`` chi2(dof) variables."""
    lo, hi = chi2_ppf(
        np.array([(1.0 - probability) / 2.0, (1.0 + probability) / 2.0]), n_runs * dof
    )
    return float(lo / n_runs), float(hi / n_runs)


@dataclass(frozen=True)
class EpochBand:
    """A run-averaged statistic over runs of unequal length and its per-epoch chi2 band."""

    average: np.ndarray  # (N,) mean over the runs present at each epoch (NaN where none)
    runs: np.ndarray  # (N,) number of runs present
    lower: np.ndarray  # (N,) chi2(runs dof) / runs at (1 - probability) / 2 (NaN where none)
    upper: np.ndarray  # (N,) the same at (1 + probability) / 2

    @property
    def inside(self) -> np.ndarray:
        """(N,) bool: the average lies in its band."""
        return (self.average >= self.lower) & (self.average <= self.upper)


def epoch_band(series: ArrayLike, dof: int, probability: float = 0.95) -> EpochBand:
    """Average ``series`` (M runs, N epochs; NaN where a run has no value) over the runs present
    at each epoch, with the chi2 interval of an average of that many chi2(dof) values."""
    series = np.atleast_2d(np.asarray(series, dtype=float))
    runs = np.sum(np.isfinite(series), axis=0)
    safe = np.maximum(runs, 1)
    with np.errstate(invalid="ignore"):
        avg = np.nansum(series, axis=0) / safe
        lo = chi2_ppf((1.0 - probability) / 2.0, safe * dof) / safe
        hi = chi2_ppf((1.0 + probability) / 2.0, safe * dof) / safe
    none = runs == 0
    avg[none], lo[none], hi[none] = np.nan, np.nan, np.nan
    return EpochBand(avg, runs, lo, hi)
