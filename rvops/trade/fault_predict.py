"""Predicted Pc at ONE epoch of a simulated pass, for the fault Monte Carlo (fast path).

The fault draw needs only the filter estimates (Goggin's window: from the first manoeuvre
until the capture, which depends on the estimates and the navigation's health alone) and the
per-epoch fault probabilities; the
prediction needs the assessment of the drawn epoch alone. Assessing one epoch instead of the
whole pass makes a fault run ~N times cheaper than a full ``rvops analyze``. Every piece is
a stage of the replay pipeline (``rvops.replay.read.read_records``: the records' validation;
``rvops.replay.stages``: filtering, the AssessmentConfig, the fault exposure, the Pc the risk
counts), so this path reproduces the full analysis epoch for epoch (checked by
tests/trade/test_fault_mc.py).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rvops.replay.options import AnalysisOptions
from rvops.replay.read import read_records
from rvops.replay.stages import (
    assessment_config_for,
    estimate,
    fault_exposure,
    instantaneous_pc,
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
    pass_input = read_records(sim.metadata, sim.records, options)
    estimates = estimate(pass_input, options)
    meta = pass_input.metadata
    exposure = fault_exposure(estimates, meta, options, assessment_config_for(meta, options))
    return PassEstimates(
        estimates.t_s,
        estimates.x,
        estimates.P,
        exposure.maneuver,
        exposure.p_fault,
        exposure.in_risk_window,
    )


def predicted_pc(sim: SimulatedRun, estimates: PassEstimates, epochs, options: AnalysisOptions):
    """Instantaneous maximum Pc over the horizon (the analysis' pc_max) at ``epochs`` (K,)."""
    from rvops.safety.assess import assess_epochs

    meta = sim.metadata
    k = np.atleast_1d(np.asarray(epochs, dtype=int))
    assessment = assess_epochs(
        estimates.t_s[k],
        estimates.x[k],
        estimates.P[k],
        meta.chief_orbit(),
        assessment_config_for(meta, options),
    )
    return instantaneous_pc(assessment.pc_max)
