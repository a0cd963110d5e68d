"""Predicted Pc at ONE epoch of a simulated pass, for the fault Monte Carlo (fast path).

The fault draw needs only the filter estimates (Goggin's window: from the first manoeuvre
until the estimated range is below the CHR) and the per-epoch fault probabilities; the
prediction needs the assessment of the drawn epoch alone. Assessing one epoch instead of the
whole pass makes a fault run ~N times cheaper than a full ``rvops analyze``. The wiring
mirrors ``rvops.replay.analyze`` (same filter, same AssessmentConfig from the same
AnalysisOptions, same window and fault probabilities); tests/trade/test_fault_mc.py checks
that this path reproduces the full analysis epoch for epoch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rvops.replay.analyze import PREDICTION_MODEL, AnalysisOptions
from rvops.sim.simulate import SimulatedRun


@dataclass
class PassEstimates:
    t_s: np.ndarray  # (N,) filter epochs, s
    x: np.ndarray  # (N, 6)
    P: np.ndarray  # (N, 6, 6)
    maneuver: np.ndarray  # (N,) bool: a burn was applied in (t_{k-1}, t_k]
    p_fault: np.ndarray  # (N,) fault probability assigned to each epoch
    in_risk_window: np.ndarray  # (N,) bool, Goggin's counting window


def _filter(options: AnalysisOptions, chief):
    cfg = options.config
    common = dict(
        q_m2_s3=cfg.q_m2_s3,
        gate_probability=cfg.gate_probability,
        initial_velocity_sigma_mps=cfg.initial_velocity_sigma_mps,
    )
    if options.model == "simplified":
        from rvops.estimation.kalman import CWKalmanFilter

        return CWKalmanFilter(chief.mean_motion_rad_s, **common)
    from rvops.estimation.ukf import J2UnscentedFilter

    return J2UnscentedFilter(chief, **common)


def _maneuver_epochs(t_s: np.ndarray, burn_t: np.ndarray) -> np.ndarray:
    """Epoch k carries the burns of (t_{k-1}, t_k] (the filter applies them before update k)."""
    flags = np.zeros(t_s.size, bool)
    if burn_t.size and t_s.size:
        idx = np.searchsorted(t_s, burn_t, side="left")
        flags[idx[idx < t_s.size]] = True
    return flags


def hardbody_radius(sim: SimulatedRun, options: AnalysisOptions) -> float:
    r = options.config.hardbody_radius_m
    return float(sim.metadata.hardbody_radius_m if r is None else r)


def pass_estimates(sim: SimulatedRun, options: AnalysisOptions) -> PassEstimates:
    """Filter the simulated measurements as ``rvops analyze`` does; window and P_F per epoch."""
    from rvops.estimation.filtering import run_filter
    from rvops.safety.risk import goggin_window
    from rvops.telemetry.records import to_impulsive_maneuver, to_position_measurement

    meta, cfg = sim.metadata, options.config
    burns = [to_impulsive_maneuver(m) for m in sim.maneuvers if m.executed]
    meas = [to_position_measurement(m) for m in sim.measurements]
    h = run_filter(_filter(options, meta.chief_orbit()), meas, burns)
    is_man = _maneuver_epochs(h.t_s, np.asarray(h.maneuver_epochs_s, dtype=float))
    p_obs = (
        meta.p_fault_per_observation
        if cfg.p_fault_per_observation is None
        else cfg.p_fault_per_observation
    )
    p_man = (
        meta.p_fault_per_maneuver if cfg.p_fault_at_maneuver is None else cfg.p_fault_at_maneuver
    )
    first_man = int(np.argmax(is_man)) if is_man.any() else None
    window = goggin_window(
        np.linalg.norm(h.x[:, :3], axis=1), hardbody_radius(sim, options), first_man
    )
    return PassEstimates(
        h.t_s, h.x, h.P, is_man, np.where(is_man, float(p_man), float(p_obs)), window
    )


def assessment_config(sim: SimulatedRun, options: AnalysisOptions):
    """The AssessmentConfig ``rvops analyze`` builds for this pass and these options."""
    from rvops.safety.assess import AssessmentConfig

    cfg = options.config
    ut = cfg.ut_reevaluation if cfg.ut_reevaluation is not None else options.model == "hifi"
    box = cfg.box_half_extents_m or sim.metadata.target_box_half_extents_m
    return AssessmentConfig(
        horizon_revs=cfg.horizon_revs,
        grid_points=cfg.grid_points,
        model=PREDICTION_MODEL[options.model],
        hardbody_radius_m=hardbody_radius(sim, options),
        box_half_extents_m=tuple(float(v) for v in box),
        ellipsoid_k=cfg.ellipsoid_k,
        warning_threshold=cfg.warning_threshold,
        consecutive_warnings=cfg.consecutive_warnings,
        horizon_mc_samples=cfg.horizon_mc_samples,
        ut_reevaluation=ut,
        arc_log_points=cfg.arc_points,
        arc_ellipsoids=max(cfg.arc_ellipsoids, 1),
        seed=cfg.seed,
    )


def predicted_pc(sim: SimulatedRun, est: PassEstimates, epochs, options: AnalysisOptions):
    """Instantaneous maximum Pc over the horizon (the analysis' pc_max) at ``epochs`` (K,)."""
    from rvops.safety.assess import assess_epochs

    k = np.atleast_1d(np.asarray(epochs, dtype=int))
    a = assess_epochs(
        est.t_s[k], est.x[k], est.P[k], sim.metadata.chief_orbit(), assessment_config(sim, options)
    )
    return np.clip(np.nan_to_num(a.max_pc, nan=0.0), 0.0, 1.0)
