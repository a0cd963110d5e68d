"""Predicted Pc at ONE epoch of a simulated pass, for the fault Monte Carlo (fast path).

The fault draw needs only the filter estimates (Goggin's window: from the first manoeuvre
until the estimated range is below the CHR) and the per-epoch fault probabilities; the
prediction needs the assessment of the drawn epoch alone. Assessing one epoch instead of the
whole pass makes a fault run ~N times cheaper than a full ``rvops analyze``. Every piece is
the replay pipeline's own (``rvops.replay.analyze``: the records' validation and filtering,
the AssessmentConfig, manoeuvre epochs, fault probabilities and window), so this path
reproduces the full analysis epoch for epoch (checked by tests/trade/test_fault_mc.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rvops.replay.analyze import (
    AnalysisOptions,
    assessment_config_for,
    estimate_records,
    fault_probabilities_for,
    maneuver_epochs,
    risk_window,
)
from rvops.sim.simulate import SimulatedRun


@dataclass
class PassEstimates:
    t_s: np.ndarray  # (N,) filter epochs, s
    x: np.ndarray  # (N, 6)
    P: np.ndarray  # (N, 6, 6)
    maneuver: np.ndarray  # (N,) bool: a burn was applied in (t_{k-1}, t_k]
    p_fault: np.ndarray  # (N,) fault probability assigned to each epoch
    in_risk_window: np.ndarray  # (N,) bool, Goggin's counting window


def pass_estimates(sim: SimulatedRun, options: AnalysisOptions) -> PassEstimates:
    """Filter the simulated pass as ``rvops analyze`` does; window and P_F per epoch."""
    meta = sim.metadata
    est = estimate_records(meta, sim.records, options)
    is_man = maneuver_epochs(est.t_s, est.maneuver_epochs_s)
    p_obs, p_man = fault_probabilities_for(meta, options)
    radius_m = assessment_config_for(meta, options).hardbody_radius_m
    window = risk_window(np.linalg.norm(est.x[:, :3], axis=1), is_man, radius_m)
    return PassEstimates(est.t_s, est.x, est.P, is_man, np.where(is_man, p_man, p_obs), window)


def predicted_pc(sim: SimulatedRun, est: PassEstimates, epochs, options: AnalysisOptions):
    """Instantaneous maximum Pc over the horizon (the analysis' pc_max) at ``epochs`` (K,)."""
    from rvops.safety.assess import assess_epochs

    meta = sim.metadata
    k = np.atleast_1d(np.asarray(epochs, dtype=int))
    a = assess_epochs(
        est.t_s[k], est.x[k], est.P[k], meta.chief_orbit(), assessment_config_for(meta, options)
    )
    return np.clip(np.nan_to_num(a.max_pc, nan=0.0), 0.0, 1.0)
