"""The pipeline stages after reading: estimate -> assess -> monitor -> fault exposure -> risk.

Each stage is a plain function of the previous stages' outputs and the ``AnalysisOptions``;
``rvops.replay.analyze`` runs them all for one pass, ``rvops.trade.fault_predict`` runs the
ones the fault Monte Carlo needs. The numerics live in ``rvops.estimation`` and
``rvops.safety``; these functions choose them from the options and the run metadata.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

from rvops.replay.config import AnalysisConfig
from rvops.replay.options import PREDICTION_MODEL_OF, AnalysisOptions
from rvops.replay.read import PassInput, require_data
from rvops.telemetry.records import RunMetadata
from rvops.telemetry.world import world_of

ASSESS_BATCH_EPOCHS = 500  # epochs per assessment call: progress granularity, bounded memory


# ---------------------------------------------------------------- estimate


@dataclass
class Estimates:
    """The state estimates the analysis assesses (filter re-run, or the onboard ones)."""

    t_s: np.ndarray  # (N,) epochs, s since the run epoch
    x: np.ndarray  # (N, 6) RIC state, m and m/s
    P: np.ndarray  # (N, 6, 6) its covariance, m^2, m^2/s, m^2/s^2
    nis: np.ndarray  # (N,) NIS of the epoch's fix (onboard: against the estimate; NaN: no test)
    accepted: np.ndarray  # (N,) bool, the fix passed the gate (onboard: the fix residual test)
    maneuver_epochs_s: np.ndarray  # (M,) times of the burns applied or detected, s
    unapplied_maneuvers: int  # burns outside the measurement span
    nav_event: np.ndarray | None = None  # (N,) int8 recovery.EVENT_NAMES codes (reprocess)
    nav_events: list = field(default_factory=list)  # recovery.NavigationEvent
    detected_maneuvers: list = field(default_factory=list)  # recovery.DetectedManeuver

    @property
    def range_m(self) -> np.ndarray:
        """(N,) estimated range |x[:3]|, m."""
        return np.linalg.norm(self.x[:, :3], axis=1)


FILTER_OF_MODEL = {"simplified": "kf", "hifi": "ukf"}


def make_filter(model: str, chief, cfg: AnalysisConfig, world=None):
    """The navigation filter of ``model``: CW Kalman (simplified) or J2 unscented (hifi), with
    the process noise of its acceleration budget in ``world`` (rvops.estimation.navigation;
    default: two-body + J2 of the chief's body) unless the config fixes ``q_m2_s3``."""
    from rvops.estimation.acceleration_budget import Dynamics
    from rvops.estimation.navigation import make_navigation_filter

    return make_navigation_filter(
        FILTER_OF_MODEL[model],
        chief,
        Dynamics() if world is None else world,
        q_m2_s3=cfg.q_m2_s3,
        unmodelled_accel_mps2=cfg.unmodelled_accel_mps2,
        gate_probability=cfg.gate_probability,
        initial_velocity_sigma_mps=cfg.initial_velocity_sigma_mps,
        model_compensation=cfg.model_compensation,
        time_update=cfg.time_update,
    )


def estimate(pass_input: PassInput, options: AnalysisOptions) -> Estimates:
    """Re-run the filter on the measurements, or take the onboard estimates as they are.

    MissingTopicError (naming the input) when the pass has nothing to estimate from.
    """
    require_data(pass_input, options)
    telemetry = pass_input.telemetry
    if options.estimates == "onboard":
        t, x, P = onboard_arrays(telemetry.onboard)
        nis, accepted = onboard_fix_test(t, x, P, telemetry.measurements, options)
        return Estimates(t, x, P, nis, accepted, np.array([m.t_s for m in telemetry.maneuvers]), 0)
    from rvops.estimation.filtering import run_filter

    history = run_filter(
        filter_for(pass_input, options),
        telemetry.measurements,
        telemetry.maneuvers,
        recovery_config(options.config, detect=detects_maneuvers(telemetry, options.config)),
    )
    return estimates_of(history, len(history.unapplied_maneuver_epochs_s))


def onboard_arrays(records) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t (N,), x (N, 6), P (N, 6, 6)) of onboard estimate records, in RIC."""
    x, P = zip(*(r.in_ric() for r in records), strict=True)
    return np.array([r.t_s for r in records]), np.array(x), np.array(P)


def onboard_fix_test(
    t_s: np.ndarray, x: np.ndarray, P: np.ndarray, measurements, options: AnalysisOptions
) -> tuple[np.ndarray, np.ndarray]:
    """(NIS, within the gate) of the fixes against the onboard estimates of their epochs
    (``integrity.fix_residual_test``, the analysis filter's gate): what the integrity monitor
    judges an onboard navigation by. NaN / True where an estimate has no fix at its time."""
    from rvops.estimation.base import gate_threshold
    from rvops.estimation.integrity import fix_residual_test
    from rvops.estimation.recovery import fixes_arrays

    if not measurements:
        return np.full(t_s.size, np.nan), np.ones(t_s.size, bool)
    t_fix, z, R = fixes_arrays(measurements)
    order = np.argsort(t_fix, kind="stable")
    gate = gate_threshold(options.config.gate_probability)
    return fix_residual_test(t_s, x, P, t_fix[order], z[order], R[order], gate)


def fix_verdicts(
    t_fix_s: np.ndarray, t_est_s: np.ndarray, accepted: np.ndarray, nis: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per fix (K,): the test verdict and NIS of the onboard estimate with its time (``t_est_s``
    increasing); True / NaN for a fix no estimate has the time of."""
    ok, value = np.ones(t_fix_s.size, bool), np.full(t_fix_s.size, np.nan)
    if t_est_s.size and t_fix_s.size:
        k = np.minimum(np.searchsorted(t_est_s, t_fix_s), t_est_s.size - 1)
        hit = t_est_s[k] == t_fix_s
        ok[hit], value[hit] = accepted[k[hit]], nis[k[hit]]
    return ok, value


def filter_for(pass_input: PassInput, options: AnalysisOptions):
    """The navigation filter that re-processes the pass's measurements (``make_filter``)."""
    chief = pass_input.metadata.chief_orbit()
    world = world_of(pass_input.metadata, str(pass_input.origin.path))
    return make_filter(options.model, chief, options.config, world)


def estimates_of(history, unapplied: int) -> Estimates:
    """The Estimates of a filter history (a whole pass, or a batch of one)."""
    detected = np.array([d.t_s for d in history.detected_maneuvers])
    return Estimates(
        history.t_s,
        history.x,
        history.P,
        history.nis,
        history.accepted,
        np.sort(np.concatenate([history.maneuver_epochs_s, detected])),
        unapplied,
        history.nav_event,
        history.nav_events,
        history.detected_maneuvers,
    )


def integrity_config(cfg: AnalysisConfig):
    """The navigation integrity thresholds of an analysis config ([navigation])."""
    from rvops.estimation.integrity import IntegrityConfig

    return IntegrityConfig(
        window_fixes=cfg.nis_window_fixes,
        nis_false_alarm_probability=cfg.nis_false_alarm_probability,
        max_consecutive_rejections=cfg.max_consecutive_rejections,
        max_rejected_fraction=cfg.max_rejected_fraction,
        max_time_since_accepted_s=cfg.max_time_since_accepted_s,
        max_covariance_growth=cfg.max_covariance_growth,
    )


def recovery_config(cfg: AnalysisConfig, detect: bool):
    """What the filter loop does when navigation fails ([navigation])."""
    from rvops.estimation.recovery import RecoveryConfig

    return RecoveryConfig(
        integrity=integrity_config(cfg),
        reacquire_after_rejections=cfg.reacquire_after_rejections,
        inflate_on_nis_failure=cfg.inflate_on_nis_failure,
        detect_maneuvers=detect,
        maneuver_window_fixes=cfg.maneuver_window_fixes,
        maneuver_false_alarm_probability=cfg.maneuver_false_alarm_probability,
    )


def detects_maneuvers(telemetry, cfg: AnalysisConfig) -> bool:
    """Manoeuvre detection on? "auto": when the input has no manoeuvre source."""
    if cfg.detect_maneuvers == "auto":
        return not telemetry.maneuvers_given
    return cfg.detect_maneuvers == "on"


def navigation_integrity(estimates: Estimates, cfg: AnalysisConfig):
    """Per-epoch navigation integrity (``rvops.estimation.integrity``) of the estimates."""
    return navigation_integrity_batch(estimates, cfg)[0]


def navigation_integrity_batch(estimates: Estimates, cfg: AnalysisConfig, carry=None):
    """``navigation_integrity`` of the next batch of a pass: (IntegrityStatus, IntegrityCarry)."""
    from rvops.estimation.integrity import integrity_status

    restart = None if estimates.nav_event is None else estimates.nav_event != 0
    trace = np.trace(estimates.P[:, :3, :3], axis1=1, axis2=2)
    return integrity_status(
        estimates.t_s,
        estimates.nis,
        estimates.accepted,
        trace,
        restart,
        integrity_config(cfg),
        carry,
    )


# ---------------------------------------------------------------- assess and monitor


def model_choice(meta: RunMetadata, options: AnalysisOptions):
    """The free-drift model for this chief (``relative_models.choose_prediction_model``)."""
    from rvops.dynamics.relative_models import choose_prediction_model

    cfg = options.config
    return choose_prediction_model(
        meta.chief_orbit(), PREDICTION_MODEL_OF[options.model], cfg.prediction_model,
        cfg.horizon_revs,
    )  # fmt: skip


def model_warnings(meta: RunMetadata, options: AnalysisOptions) -> tuple[str, ...]:
    """Every model used outside its validity in this analysis (filter and prediction)."""
    from rvops.dynamics.relative_models import filter_warnings

    filt = (
        ()
        if options.estimates == "onboard"
        else filter_warnings(meta.chief_orbit(), options.model, options.config.time_update)
    )
    return filt + model_choice(meta, options).warnings


def assessment_config_for(meta: RunMetadata, options: AnalysisOptions):
    """The AssessmentConfig of a pass with run metadata ``meta`` analysed with ``options``."""
    from rvops.safety.assess import AssessmentConfig

    cfg = options.config
    ut = cfg.ut_reevaluation if cfg.ut_reevaluation is not None else options.model == "hifi"
    return AssessmentConfig(
        horizon_revs=cfg.horizon_revs,
        grid_points=cfg.grid_points,
        model=model_choice(meta, options).model,
        hardbody_radius_m=hardbody_radius_m(meta, cfg),
        box_half_extents_m=box_half_extents_m(meta, cfg),
        ellipsoid_k=cfg.ellipsoid_k,
        warning_threshold=cfg.warning_threshold,
        consecutive_warnings=cfg.consecutive_warnings,
        arm_after_s=cfg.arm_after_revs * float(meta.chief_orbit().period_s),
        horizon_mc_samples=cfg.horizon_mc_samples,
        ut_reevaluation=ut,
        arc_log_points=cfg.arc_points,
        arc_ellipsoids=max(cfg.arc_ellipsoids, 1),
        seed=cfg.seed,
        corridor=capture_corridor(meta, cfg),
        capture_sigma=cfg.capture_sigma,
    )


def capture_corridor(meta: RunMetadata, cfg: AnalysisConfig):
    """The config's capture corridor, else the run's (None: no planned capture)."""
    from rvops.safety.corridor import corridor_from_mapping

    mapping = cfg.capture_corridor if cfg.capture_corridor is not None else meta.capture_corridor
    return None if mapping is None else corridor_from_mapping(mapping)


def hardbody_radius_m(meta: RunMetadata, cfg: AnalysisConfig) -> float:
    """The config's combined hard-body radius, else the run's."""
    radius = cfg.hardbody_radius_m
    return float(meta.hardbody_radius_m if radius is None else radius)


def box_half_extents_m(meta: RunMetadata, cfg: AnalysisConfig) -> tuple[float, float, float]:
    """The config's target box half extents, else the run's."""
    box = cfg.box_half_extents_m
    return tuple(float(v) for v in (meta.target_box_half_extents_m if box is None else box))


def pass_blocks(n: int, first_epoch: int = 0) -> list[tuple[int, int]]:
    """(start, stop) of the blocks of ASSESS_BATCH_EPOCHS pass epochs met by a batch of ``n``
    epochs from pass index ``first_epoch`` (the first and last may be partial)."""
    cuts = list(range(0, n, ASSESS_BATCH_EPOCHS))
    if first_epoch % ASSESS_BATCH_EPOCHS:
        head = ASSESS_BATCH_EPOCHS - first_epoch % ASSESS_BATCH_EPOCHS
        cuts = [0, *range(head, n, ASSESS_BATCH_EPOCHS)]
    return list(zip(cuts, [*cuts[1:], n], strict=True))


def assess(
    estimates: Estimates,
    chief,
    assessment_config,
    quiet: bool = True,
    first_epoch: int = 0,
    bar=None,
):
    """``assess_epochs`` in blocks of ASSESS_BATCH_EPOCHS epochs of the pass (progress bar),
    concatenated into one EpochAssessment. ``first_epoch``: the pass index of the estimates'
    first epoch (a batch of a pass); the blocks, and the seed of each block's horizon Monte
    Carlo, are those of the whole pass when batches start at multiples of the block size."""
    from rvops.progress import progress_bar
    from rvops.safety.assess import assess_epochs

    n = estimates.t_s.size
    parts = []
    with progress_bar(n, "assess", quiet or bar is not None, unit="epoch") as own_bar:
        for start, stop in pass_blocks(n, first_epoch):
            sl = slice(start, stop)
            # A distinct, reproducible seed per block for the horizon Monte Carlo.
            block = (first_epoch + start) // ASSESS_BATCH_EPOCHS
            batch_config = replace(assessment_config, seed=assessment_config.seed + block)
            parts.append(
                assess_epochs(
                    estimates.t_s[sl], estimates.x[sl], estimates.P[sl], chief, batch_config
                )
            )
            (bar or own_bar).update(sl.stop - sl.start)
    if not parts:
        return assess_epochs(estimates.t_s, estimates.x, estimates.P, chief, assessment_config)
    return parts[0] if len(parts) == 1 else _concatenate(parts)


def _concatenate(parts: list):
    """One EpochAssessment from batches of epochs (the grid-wide fields are shared)."""
    from rvops.safety.assess import EpochAssessment

    shared = {"arc_tau_s", "ellipsoid_tau_s", "indicator_names"}
    values = {}
    for f in fields(EpochAssessment):
        first = getattr(parts[0], f.name)
        values[f.name] = (
            first if f.name in shared else np.concatenate([getattr(p, f.name) for p in parts])
        )
    return EpochAssessment(**values)


def horizon(
    estimates: Estimates, chief, assessment_config, cfg: AnalysisConfig, bar=None, skip=None
):
    """Hall's expected entries over the horizon at every epoch (``safety.horizon_pass``), or
    None when ``cfg.horizon_nc`` is off. HCW for cw/roe runs, two-body for kepler ones;
    ``bar`` (a progress bar) advances by the epochs done. ``skip`` (N,) bool: epochs not
    integrated, NaN in the result (after the capture, ``states.after_capture``)."""
    if not cfg.horizon_nc:
        return None
    from rvops.safety.horizon_pass import horizon_over_epochs

    e = estimates
    keep = np.ones(e.t_s.size, bool) if skip is None else ~np.asarray(skip, bool)
    if bar is not None and not keep.all():
        bar.update(int(np.count_nonzero(~keep)))  # first: the integration's updates end the bar
    result = horizon_over_epochs(
        e.t_s[keep], e.x[keep], e.P[keep], chief, assessment_config.horizon_revs,
        assessment_config.hardbody_radius_m,
        "kepler" if assessment_config.model == "kepler" else "cw",
        progress=None if bar is None else bar.update,
    )  # fmt: skip
    return result if keep.all() else result.placed(keep)


def model_disagreement(
    estimates: Estimates, chief, assessment_config, assessment, cfg, first_epoch: int = 0,
    skip=None,
):  # fmt: skip
    """The other predictor's peak Pc where the one in use gives >= the floor, and where they
    differ by more than the factor (``safety.model_disagreement``); None when off or for a
    kepler prediction (no counterpart). Compared in the assessment's blocks of the pass
    (``pass_blocks``; ``first_epoch`` as for ``assess``): the other model's integration of
    the epochs of a block is shared, so its bits are the whole pass's when batches start at
    multiples of the block size. ``skip`` (N,) bool: epochs not compared (after the capture)."""
    if not cfg.model_disagreement:
        return None
    from rvops.safety.model_disagreement import compare_models, disagreement_of

    pc = instantaneous_pc(assessment.pc_max)
    compared_pc = pc if skip is None else np.where(skip, np.nan, pc)  # NaN: no Pc to compare
    e = estimates
    parts = [
        compare_models(
            e.t_s[a:b],
            e.x[a:b],
            e.P[a:b],
            chief,
            assessment_config,
            compared_pc[a:b],
            cfg.model_disagreement_factor,
            cfg.model_disagreement_floor,
        )  # fmt: skip
        for a, b in pass_blocks(e.t_s.size, first_epoch) or [(0, 0)]
    ]
    d = parts[0]
    if d is None:
        return None
    pc_other = np.concatenate([p.pc_other for p in parts])
    return disagreement_of(d.model, d.other_model, d.factor, d.floor, pc, pc_other)


def horizon_pc(horizon_result, n: int) -> np.ndarray:
    """(N,) P(inside at some time in the horizon) <= p_inside_now + Nc, clipped to [0, 1]
    (NaN everywhere when the horizon Nc is off)."""
    if horizon_result is None:
        return np.full(n, np.nan)
    return np.clip(np.nan_to_num(horizon_result.pc_horizon, nan=0.0), 0.0, 1.0)


def monitor(estimates: Estimates, assessment, chief, assessment_config, integrity=None):
    """Safety states, transitions and abort recommendations (``rvops.safety.monitor``);
    ``integrity`` (IntegrityStatus) makes unhealthy navigation epochs NAV_DEGRADED."""
    return monitor_batch(estimates, assessment, chief, assessment_config, integrity)[0]


def monitor_batch(
    estimates: Estimates, assessment, chief, assessment_config, integrity=None, carry=None
):
    """``monitor`` of the next batch of a pass: (MonitorResult, MonitorCarry)."""
    from rvops.safety import monitor as safety_monitor

    return safety_monitor.monitor_batch(
        estimates.t_s,
        estimates.x,
        estimates.P,
        assessment,
        chief,
        assessment_config,
        nav_degraded=None if integrity is None else integrity.degraded,
        carry=carry,
    )


def instantaneous_pc(pc_max: np.ndarray) -> np.ndarray:
    """The per-epoch Pc the risk counts: the assessment's maximum, NaN as 0, within [0, 1]."""
    return np.clip(np.nan_to_num(pc_max, nan=0.0), 0.0, 1.0)


# ---------------------------------------------------------------- fault exposure and risk


@dataclass
class FaultExposure:
    """Where a fault can start a collision: fault probabilities and Goggin's window."""

    maneuver: np.ndarray  # (N,) bool: a burn was applied in (t_{k-1}, t_k]
    p_fault: np.ndarray  # (N,) fault probability assigned to each epoch
    in_risk_window: np.ndarray  # (N,) bool, Goggin's counting window
    p_fault_per_observation: float
    p_fault_per_maneuver: float


def fault_probabilities_for(meta: RunMetadata, options: AnalysisOptions) -> tuple[float, float]:
    """(P_F per observation, P_F at a manoeuvre): the config's overrides, else the run's."""
    cfg = options.config
    p_obs = cfg.p_fault_per_observation
    p_man = cfg.p_fault_per_maneuver
    return (
        float(meta.p_fault_per_observation if p_obs is None else p_obs),
        float(meta.p_fault_per_maneuver if p_man is None else p_man),
    )


def maneuver_epochs(t_s: np.ndarray, burn_t: np.ndarray) -> np.ndarray:
    """(N,) bool: epoch k is a manoeuvre epoch if a burn happened in (t_{k-1}, t_k] (the
    filter applies burns before the next measurement update)."""
    flags = np.zeros(t_s.size, bool)
    burn_t = np.asarray(burn_t, dtype=float)
    if burn_t.size and t_s.size:
        idx = np.searchsorted(t_s, burn_t, side="left")
        flags[idx[idx < t_s.size]] = True
    return flags


@dataclass(frozen=True)
class ExposureCarry:
    """What ``fault_exposure_batch`` carries to a pass's next batch."""

    pass_has_maneuvers: bool  # a manoeuvre epoch somewhere in the pass (the window's start)
    t_last_s: float = -np.inf  # the previous batch's last epoch
    window: object = None  # rvops.safety.risk.WindowCarry


def exposure_start(maneuver_epochs_s: np.ndarray, t_last_s: float) -> ExposureCarry:
    """The carry at the start of a pass whose burns are at ``maneuver_epochs_s`` and whose last
    epoch is ``t_last_s`` (an epoch is a manoeuvre epoch if a burn is in (t_{k-1}, t_k])."""
    return ExposureCarry(bool(np.any(np.asarray(maneuver_epochs_s) <= t_last_s)))


def fault_exposure(
    estimates: Estimates, meta: RunMetadata, options: AnalysisOptions, assessment_config
) -> FaultExposure:
    """Manoeuvre epochs, fault probability per epoch and the risk window of a whole pass (the
    window closes at the monitor's capture: ``safety.monitor.captured_epochs``)."""
    from rvops.safety.monitor import captured_epochs

    integrity = navigation_integrity(estimates, options.config)
    captured = captured_epochs(
        estimates.t_s, estimates.x, estimates.P, assessment_config, integrity.degraded
    )
    t_last = float(estimates.t_s[-1]) if estimates.t_s.size else -np.inf
    carry = exposure_start(estimates.maneuver_epochs_s, t_last)
    return fault_exposure_batch(estimates, meta, options, captured, carry)[0]


def fault_exposure_batch(
    estimates: Estimates,
    meta: RunMetadata,
    options: AnalysisOptions,
    captured: np.ndarray,
    carry: ExposureCarry,
) -> tuple[FaultExposure, ExposureCarry]:
    """``fault_exposure`` of the next batch of a pass (``estimates.maneuver_epochs_s``: all the
    pass's burn times; ``captured`` (N,) bool: the batch's CAPTURED epochs, from its monitor):
    (FaultExposure, ExposureCarry)."""
    from rvops.safety.risk import goggin_window_batch

    p_obs, p_man = fault_probabilities_for(meta, options)
    burns = np.asarray(estimates.maneuver_epochs_s, dtype=float)
    is_man = maneuver_epochs(estimates.t_s, burns[burns > carry.t_last_s])
    window, window_carry = goggin_window_batch(
        captured, is_man, carry.pass_has_maneuvers, carry.window
    )
    t_last = float(estimates.t_s[-1]) if estimates.t_s.size else carry.t_last_s
    exposure = FaultExposure(is_man, np.where(is_man, p_man, p_obs), window, p_obs, p_man)
    return exposure, replace(carry, t_last_s=t_last, window=window_carry)


def risk(pc: np.ndarray, exposure: FaultExposure, carry=None):
    """Total collision probability of the pass (Goggin eq. 11-12, Breger eq. 20-22);
    ``carry`` (rvops.safety.risk.RiskCarry, in the result's ``carry``): the pass's earlier
    batches."""
    from rvops.safety.risk import total_collision_probability

    return total_collision_probability(
        pc,
        exposure.p_fault_per_observation,
        exposure.maneuver,
        exposure.p_fault_per_maneuver,
        mask=exposure.in_risk_window,
        carry=carry,
    )
