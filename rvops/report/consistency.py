"""Filter consistency for the report: the fraction of NIS values inside their chi-square bounds.

A consistent filter's NIS of a d-dimensional fix is chi2(d) distributed (Bar-Shalom, Li &
Kirubarajan 2001, sec. 5.4.2); for a single run the two-sided 95 % interval is
[chi2.ppf(0.025, d), chi2.ppf(0.975, d)], so about 95 % of the values should fall inside it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rvops.estimation.consistency import chi2_bounds

NIS_DOF = 3  # rvops fixes are 3D relative positions (docs/mcap-schema.md)
NIS_PROBABILITY = 0.95  # two-sided interval each NIS should fall in


@dataclass(frozen=True)
class NisConsistency:
    fraction_inside: float | None  # None: no NIS in the run (e.g. --estimates onboard)
    samples: int  # finite NIS values counted
    lower: float
    upper: float
    dof: int = NIS_DOF
    probability: float = NIS_PROBABILITY


def nis_consistency(
    nis, dof: int = NIS_DOF, probability: float = NIS_PROBABILITY
) -> NisConsistency:
    """Fraction of the finite NIS values within the single-run chi2(dof) ``probability`` bounds."""
    nis = np.asarray(nis, dtype=float)
    finite = nis[np.isfinite(nis)]
    lo, hi = chi2_bounds(dof, 1, probability)
    if finite.size == 0:
        return NisConsistency(None, 0, lo, hi, dof, probability)
    inside = (finite >= lo) & (finite <= hi)
    return NisConsistency(float(np.mean(inside)), int(finite.size), lo, hi, dof, probability)
