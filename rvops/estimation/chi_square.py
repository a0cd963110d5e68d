"""Chi-square quantiles from scipy.special.

The same calls as ``scipy.stats.chi2.ppf`` and ``chi2.isf`` (bit for bit: scipy's chi2
distribution evaluates exactly these), without importing ``scipy.stats``, which costs about
half a CPU-second of start-up in every process that analyses a pass.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import chdtri, gammaincinv


def chi2_ppf(probability: ArrayLike, dof: ArrayLike) -> np.ndarray:
    """x with P(chi2(dof) <= x) = ``probability`` (broadcast)."""
    return 2.0 * gammaincinv(np.asarray(dof, dtype=float) / 2.0, np.asarray(probability, float))


def chi2_isf(probability: ArrayLike, dof: ArrayLike) -> np.ndarray:
    """x with P(chi2(dof) > x) = ``probability`` (broadcast)."""
    return chdtri(np.asarray(dof, dtype=float), np.asarray(probability, dtype=float))
