"""Where the two free-drift predictors disagree on the peak Pc: the model uncertainty.

rvops predicts the drift with HCW (``cw``, the simplified analysis) or with J2 ROE plus
Goggin's unscented re-evaluation through the nonlinear J2 dynamics (``roe``, the hifi
analysis). Both are approximations of the same motion; where their peak Pc over the horizon
(``EpochAssessment.pc_max``) differs by more than ``factor`` the verdict depends on the model,
and the reviewer should see it. The other model is evaluated only at the epochs whose Pc in
the model in use is at least ``floor`` (where a verdict could change), on the same estimates
(x, P), so the comparison isolates the predictor from the filter. A kepler (eccentric chief)
prediction has no counterpart: HCW and the near-circular ROE are outside their validity there.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike

from rvops.bodies import ChiefOrbit
from rvops.safety.assess import AssessmentConfig, assess_epochs
from rvops.safety.indicators import PC_FLOOR
from rvops.safety.predictor import PredictionModel

DEFAULT_FACTOR = 3.0  # peak Pc ratio above which the two predictors "disagree"
DEFAULT_FLOOR = 1e-7  # compare where the model in use gives a peak Pc >= this
OTHER_MODEL: dict[str, PredictionModel] = {"cw": "roe", "roe": "cw"}


@dataclass(frozen=True)
class ModelDisagreement:
    """Per-epoch comparison of the two predictors (N,) and how it was made."""

    model: str  # the prediction model in use
    other_model: str  # the one evaluated beside it
    factor: float
    floor: float
    pc_other: np.ndarray  # (N,) the other model's peak Pc, NaN where not compared
    ratio: np.ndarray  # (N,) max / min of the two peaks (each >= PC_FLOOR), NaN if not compared
    disagree: np.ndarray  # (N,) bool: compared and ratio > factor

    @property
    def compared(self) -> np.ndarray:
        return np.isfinite(self.pc_other)


def compare_models(
    t_s: ArrayLike,
    x: ArrayLike,
    P: ArrayLike,
    chief: ChiefOrbit,
    cfg: AssessmentConfig,
    pc_max: ArrayLike,
    factor: float = DEFAULT_FACTOR,
    floor: float = DEFAULT_FLOOR,
) -> ModelDisagreement | None:
    """The other model's peak Pc at the epochs where ``pc_max`` (the model in use, (N,)) is
    >= floor, and where the two differ by more than ``factor``; None for a kepler model."""
    other = OTHER_MODEL.get(cfg.model)
    if other is None:
        return None
    pc_max = np.asarray(pc_max, dtype=float)
    idx = np.flatnonzero(np.nan_to_num(pc_max, nan=0.0) >= floor)
    pc_other = np.full(pc_max.shape, np.nan)
    if idx.size:
        # each model as its analysis runs it: hifi re-evaluates through the nonlinear J2 dynamics
        other_cfg = replace(cfg, model=other, ut_reevaluation=other == "roe", horizon_mc_samples=0)
        t_s, x, P = np.asarray(t_s, float), np.asarray(x, float), np.asarray(P, float)
        pc_other[idx] = assess_epochs(t_s[idx], x[idx], P[idx], chief, other_cfg).pc_max
    return disagreement_of(cfg.model, other, factor, floor, pc_max, pc_other)


def disagreement_of(
    model: str, other: str, factor: float, floor: float, pc_max: ArrayLike, pc_other: ArrayLike
) -> ModelDisagreement:
    """The comparison of the peaks ``pc_max`` (the model in use, (N,)) and ``pc_other`` (the
    other model's, NaN where not compared)."""
    pc_max, pc_other = np.asarray(pc_max, dtype=float), np.asarray(pc_other, dtype=float)
    lo = np.maximum(np.fmin(pc_max, pc_other), PC_FLOOR)
    hi = np.maximum(np.fmax(pc_max, pc_other), PC_FLOOR)
    ratio = np.where(np.isfinite(pc_other), hi / lo, np.nan)
    disagree = np.nan_to_num(ratio, nan=0.0) > factor
    return ModelDisagreement(model, other, factor, floor, pc_other, ratio, disagree)
