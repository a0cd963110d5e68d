"""Filter-test summary of a NEES/NIS series: its average over runs and the fraction of epochs
inside the chi2 interval of that average (``rvops.estimation.consistency.chi2_bounds``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from rvops.estimation.consistency import chi2_bounds


@dataclass(frozen=True)
class ConsistencySummary:
    """An averaged NEES/NIS series over M runs and how much of it lies in its chi2 bounds."""

    average: np.ndarray  # (N,) mean over runs at every epoch
    lower: float
    upper: float
    fraction_inside: float  # of the N epochs
    time_average: float  # mean of ``average`` over the epochs
    dof: int
    n_runs: int


def summarize(series: ArrayLike, dof: int, probability: float = 0.95) -> ConsistencySummary:
    """Average ``series`` (M runs, N epochs) over runs (ignoring NaN) and compare with the
    chi2(M dof)/M interval at ``probability`` (single run: M = 1)."""
    series = np.atleast_2d(np.asarray(series, dtype=float))
    M = series.shape[0]
    avg = np.nanmean(series, axis=0)
    lo, hi = chi2_bounds(dof, M, probability)
    inside = (avg >= lo) & (avg <= hi)
    return ConsistencySummary(avg, lo, hi, float(np.mean(inside)), float(np.mean(avg)), dof, M)
