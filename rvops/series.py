"""Helpers over per-epoch series."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike


def true_runs(flags: ArrayLike) -> list[tuple[int, int]]:
    """(first, last) indices of every maximal run of consecutive true values."""
    edges = np.diff(np.r_[0, np.asarray(flags, bool).astype(np.int8), 0])
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return list(zip(starts.tolist(), stops.tolist(), strict=True))
