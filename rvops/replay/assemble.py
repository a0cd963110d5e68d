"""The result stage: the stages' outputs of one pass gathered into an ``AnalysisResult``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rvops import __version__
from rvops.replay.config import AnalysisConfig
from rvops.replay.events import batch_events, navigation_notes, pass_events, state_reasons
from rvops.replay.horizon_outputs import horizon_summary, nc_err_events
from rvops.replay.options import AnalysisOptions
from rvops.replay.read import Origin, PassInput, Telemetry, truth_at
from rvops.replay.result import (
    AnalysisResult,
    EpochArrays,
    Event,
    ManeuverSeries,
    MeasurementSeries,
    NavigationSeries,
    PredictedArcs,
)
from rvops.replay.stages import Estimates, FaultExposure, fix_verdicts, instantaneous_pc


@dataclass(frozen=True)
class PassModels:
    """The pass-level outputs of the model stages: the free-drift model chosen
    (``stages.model_choice``), every model used outside its validity (``stages.model_warnings``),
    how the two predictors were compared (``compared_models``, None when not) and the total
    risk with the horizon probability (None when the horizon Nc is off)."""

    model: Any = None
    warnings: tuple[str, ...] = ()
    compared: tuple[str, str, float, float] | None = None
    horizon_risk: Any = None


def compared_models(disagreement) -> tuple[str, str, float, float] | None:
    """(model, other model, factor, floor) of a ``ModelDisagreement`` (None: not compared)."""
    d = disagreement
    return None if d is None else (d.model, d.other_model, d.factor, d.floor)


def build_result(
    pass_input: PassInput,
    options: AnalysisOptions,
    *,
    estimates: Estimates,
    integrity=None,
    assessment_config,
    assessment,
    monitor_result,
    exposure: FaultExposure,
    total_risk,
    horizon_result=None,
    horizon_risk=None,
    model=None,
    model_warnings: tuple[str, ...] = (),
    disagreement=None,
) -> AnalysisResult:
    """The AnalysisResult of one pass from the outputs of every stage (a pass of one batch)."""
    epochs = batch_epochs(
        pass_input, options, estimates, integrity, assessment_config, assessment,
        monitor_result, exposure, total_risk, horizon_result=horizon_result,
        disagreement=disagreement,
    )  # fmt: skip
    measurements = measurement_series(pass_input.telemetry, estimates, options)
    aborts = list(monitor_result.aborts)
    return pass_result(
        pass_input,
        options,
        assessment_config=assessment_config,
        exposure=exposure,
        total_risk=total_risk,
        epochs=epochs,
        measurements=measurements,
        arcs=predicted_arcs(assessment, options.config),
        aborts=aborts,
        nav_events=list(estimates.nav_events),
        detected_maneuvers=list(estimates.detected_maneuvers),
        unapplied_maneuvers=estimates.unapplied_maneuvers,
        events=[batch_events(epochs, measurements, aborts)],
        models=PassModels(model, model_warnings, compared_models(disagreement), horizon_risk),
    )


def batch_epochs(
    pass_input: PassInput,
    options: AnalysisOptions,
    estimates: Estimates,
    integrity,
    assessment_config,
    assessment,
    monitor_result,
    exposure: FaultExposure,
    total_risk,
    t_first_s: float | None = None,
    *,
    horizon_result=None,
    disagreement=None,
) -> EpochArrays:
    """The per-epoch series of a batch of epochs (``t_first_s``: the pass's first epoch)."""
    epochs = epoch_arrays(
        estimates, assessment, monitor_result, exposure, total_risk, pass_input.telemetry,
        horizon_result,
    )  # fmt: skip
    add_verdict_series(
        epochs, estimates, integrity, assessment, assessment_config, monitor_result, options,
        t_first_s,
    )  # fmt: skip
    if disagreement is not None:
        epochs.pc_other_model = disagreement.pc_other
        epochs.model_disagreement = disagreement.disagree
    return epochs


def pass_result(
    pass_input: PassInput,
    options: AnalysisOptions,
    *,
    assessment_config,
    exposure: FaultExposure,
    total_risk,
    epochs: EpochArrays,
    measurements: MeasurementSeries,
    arcs: PredictedArcs,
    aborts: list,
    nav_events: list,
    detected_maneuvers: list,
    unapplied_maneuvers: int,
    events: list[tuple],
    models: PassModels = PassModels(),
) -> AnalysisResult:
    """The AnalysisResult of a pass (or of a batch of it): run-level values from the input
    and the stages, ``total_risk`` the pass's (so far), ``events`` the batches'
    ``events.batch_events`` (the notes about the input and the models are added here)."""
    skipped = dict(pass_input.origin.skipped)
    if unapplied_maneuvers:
        skipped["maneuver_outside_measurements"] = unapplied_maneuvers
    disagreement = pass_disagreement(epochs, models.compared)
    notes = telemetry_notes(pass_input.telemetry, skipped, pass_input.origin)
    notes += model_notes(models)
    notes += disagreement_events(epochs.t_s, epochs.pc_max, disagreement)
    notes += nc_err_events(epochs, assessment_config.check_floor)
    return AnalysisResult(
        **_run_fields(pass_input, options, assessment_config, exposure),
        epochs=epochs,
        measurements=measurements,
        arcs=arcs,
        totals={
            "goggin_eq12": total_risk.goggin_total,
            "breger_eq21_exact": total_risk.breger_exact,
            "breger_eq22_overbound": total_risk.breger_overbound,
        },
        aborts=aborts,
        nav_events=nav_events,
        detected_maneuvers=detected_maneuvers,
        events=pass_events(notes + navigation_notes(nav_events), events),
        skipped=skipped,
        maneuvers=maneuver_series(pass_input.telemetry),
        model_validity=model_validity(models.model, models.warnings),
        horizon=horizon_summary(
            epochs, models.horizon_risk, assessment_config.model, assessment_config.check_floor
        ),
        model_disagreement=disagreement_summary(epochs.t_s, epochs.pc_max, disagreement),
    )


def _run_fields(
    pass_input: PassInput, options: AnalysisOptions, assessment_config, exposure: FaultExposure
) -> dict[str, Any]:
    """The AnalysisResult fields that come from the input and the options alone."""
    meta, origin = pass_input.metadata, pass_input.origin
    return {
        "input_path": origin.path,
        "input_sha256": origin.sha256,
        "run_id": run_id(origin.stem, meta),
        "scenario": meta.scenario,
        "model": options.model,
        "estimates": options.estimates,
        "epoch_utc_ns": int(meta.epoch_ns),
        "period_s": float(meta.chief_orbit().period_s),
        "hardbody_radius_m": assessment_config.hardbody_radius_m,
        "box_half_extents_m": np.asarray(assessment_config.box, dtype=float),
        "p_fault_per_observation": exposure.p_fault_per_observation,
        "p_fault_per_maneuver": exposure.p_fault_per_maneuver,
        "config": options.config.as_dict(),
        "recovered": origin.recovered,
        "lost_messages": origin.lost_messages,
        "input_warnings": dict(pass_input.telemetry.odd.counts),
        "input_warning_lines": pass_input.telemetry.odd.lines(),
        "rvops_version": __version__,
        "central_body": meta.central_body,
        "chief_elements": {k: float(v) for k, v in meta.chief_elements.items()},
    }


def model_notes(models: PassModels) -> list[Event]:
    """Event-log lines of the models: used outside their validity (WARN), chosen (INFO)."""
    notes = [Event(0.0, "WARN", f"model outside its validity: {w}") for w in models.warnings]
    model_text = () if models.model is None else models.model.notes
    return notes + [Event(0.0, "INFO", f"model: {n}") for n in model_text]


def pass_disagreement(epochs: EpochArrays, compared: tuple[str, str, float, float] | None):
    """The ``ModelDisagreement`` of the epochs' ``pc_max`` and ``pc_other_model`` (None when
    the predictors were not compared): the same from the batches' columns as from the pass."""
    if compared is None or epochs.pc_other_model is None:
        return None
    from rvops.safety.model_disagreement import disagreement_of

    return disagreement_of(*compared, epochs.pc_max, epochs.pc_other_model)


def model_validity(model, warnings: tuple[str, ...]) -> dict:
    """The summary's ``model_validity``: the prediction model used, asked for, and why not."""
    from rvops.dynamics.relative_models import CIRCULAR_E_MAX

    return {
        "prediction_model": None if model is None else model.model,
        "requested": None if model is None else model.requested,
        "chief_eccentricity": None if model is None else float(model.eccentricity),
        "circular_e_max": CIRCULAR_E_MAX,
        "warnings": list(warnings),
        "notes": [] if model is None else list(model.notes),
    }


def disagreement_events(t_s: np.ndarray, pc: np.ndarray, d) -> list[Event]:
    """One WARN event per stretch of epochs where the two predictors disagree, at its start,
    with the stretch's largest ratio."""
    if d is None:
        return []
    from rvops.series import true_runs

    out = []
    for first, last in true_runs(d.disagree):
        k = first + int(np.argmax(d.ratio[first : last + 1]))
        out.append(Event(float(t_s[first]), "WARN", (
            f"prediction models disagree until t = {t_s[last]:.1f} s ({last - first + 1} "
            f"epochs): peak Pc {pc[k]:.2e} ({d.model}) vs {d.pc_other[k]:.2e} "
            f"({d.other_model}) at t = {t_s[k]:.1f} s, ratio {d.ratio[k]:.3g} > {d.factor:g}"
        )))  # fmt: skip
    return out


def disagreement_summary(t_s: np.ndarray, pc: np.ndarray, d) -> dict | None:
    """The summary's ``model_disagreement``: how the two predictors were compared, where and
    how much they differ."""
    if d is None:
        return None
    ratio = np.where(d.compared, d.ratio, -np.inf)
    k = int(np.argmax(ratio)) if np.any(d.compared) else None
    return {
        "model": d.model,
        "other_model": d.other_model,
        "factor": d.factor,
        "floor": d.floor,
        "epochs_compared": int(np.count_nonzero(d.compared)),
        "epochs_disagreeing": int(np.count_nonzero(d.disagree)),
        "max_ratio": None if k is None else float(d.ratio[k]),
        "max_ratio_time_s": None if k is None else float(t_s[k]),
        "pc_at_max_ratio": None if k is None else float(pc[k]),
        "pc_other_at_max_ratio": None if k is None else float(d.pc_other[k]),
    }


def maneuver_series(telemetry: Telemetry) -> ManeuverSeries:
    """The executed burns, in RIC, as arrays."""
    burns = telemetry.maneuvers
    if not burns:
        return ManeuverSeries.empty()
    return ManeuverSeries(
        np.array([b.t_s for b in burns], dtype=float),
        np.array([b.dv_ric_mps for b in burns], dtype=float).reshape(-1, 3),
    )


def epoch_arrays(
    estimates: Estimates,
    assessment,
    monitor_result,
    exposure: FaultExposure,
    total_risk,
    telemetry: Telemetry,
    horizon_result=None,
) -> EpochArrays:
    """The per-epoch series of the result (the epoch table's columns)."""
    h = horizon_result
    return EpochArrays(
        nc_entries=None if h is None else h.nc,
        nc_entries_err=None if h is None else h.nc_err,
        pc_inside_now=None if h is None else h.p_inside_start,
        pc_horizon_nc=None if h is None else np.clip(h.pc_horizon, 0.0, 1.0),
        t_s=estimates.t_s,
        x=estimates.x,
        P=estimates.P,
        range_m=estimates.range_m,
        pc_max=instantaneous_pc(assessment.pc_max),
        pc_max_time_s=estimates.t_s + assessment.pc_max_tau_s,
        pc_indicator=assessment.pc_max_indicator_name.astype(object),
        projection_distance_sigma=assessment.projection_distance_sigma,
        mahalanobis_distance=assessment.mahalanobis_distance,
        pc_mad=assessment.pc_mad,
        ellipsoid_distance_m=assessment.ellipsoid_distance_m,
        pc_box=assessment.pc_box,
        horizon_pc=assessment.horizon_pc,
        state=monitor_result.state_names.astype(object),
        p_fault=exposure.p_fault,
        in_risk_window=total_risk.counted,
        p_ct=total_risk.p_ct,
        total_cumulative=total_risk.cumulative_goggin,
        nis=estimates.nis,
        accepted=estimates.accepted,
        maneuver=exposure.maneuver,
        truth_x=truth_at(telemetry, estimates.t_s),
    )


def add_verdict_series(
    epochs: EpochArrays,
    estimates: Estimates,
    integrity,
    assessment,
    assessment_config,
    monitor_result,
    options: AnalysisOptions,
    t_first_s: float | None = None,
) -> None:
    """The epochs' monitor arming, corridor, navigation integrity and state reasons
    (``t_first_s``: the pass's first epoch, default the first of ``estimates``)."""
    from rvops.safety.monitor import armed_epochs

    epochs.armed = armed_epochs(estimates.t_s, assessment_config.arm_after_s, t_first_s)
    if monitor_result.in_corridor is not None:
        epochs.in_corridor = monitor_result.in_corridor
    if integrity is not None:
        epochs.navigation = navigation_series(integrity, estimates)
    epochs.state_reason = state_reasons(
        epochs, assessment.ellipsoid_hit, options.config.nis_window_fixes
    )


def navigation_series(integrity, estimates: Estimates) -> NavigationSeries:
    """The result's integrity series: the monitor's statistics and the loop's events."""
    from rvops.estimation.recovery import EVENT_NAMES

    n = estimates.t_s.size
    codes = np.zeros(n, np.int8) if estimates.nav_event is None else estimates.nav_event
    names = np.array([EVENT_NAMES[c] for c in range(len(EVENT_NAMES))], dtype=object)
    return NavigationSeries(
        integrity.nis_window_mean,
        integrity.nis_window_count,
        integrity.nis_window_limit,
        integrity.rejected_run,
        integrity.rejected_fraction,
        integrity.time_since_accepted_s,
        integrity.covariance_growth,
        integrity.reasons,
        names[codes],
    )


def run_id(stem: str, meta) -> str:
    seed = "" if meta.seed is None else f"-seed{meta.seed}"
    return f"{stem}{seed}"


def measurement_series(
    telemetry: Telemetry, estimates: Estimates, options: AnalysisOptions
) -> MeasurementSeries:
    """The measurements as replayed, with the gate's verdict when the filter was re-run."""
    m = telemetry.measurements
    t = np.array([x.t_s for x in m], dtype=float)
    pos = np.array([x.z for x in m], dtype=float).reshape(-1, 3)
    if options.estimates == "reprocess":
        return MeasurementSeries(t, pos, estimates.accepted.copy(), estimates.nis.copy())
    return MeasurementSeries(
        t, pos, *fix_verdicts(t, estimates.t_s, estimates.accepted, estimates.nis)
    )


def predicted_arcs(
    assessment, cfg: AnalysisConfig, pass_epochs: int | None = None, first_epoch: int = 0
) -> PredictedArcs:
    """Arcs for the recording, at most ``cfg.max_arcs`` epochs of the pass (evenly strided).
    For a batch of a pass: ``pass_epochs`` the pass's epoch count, ``first_epoch`` the
    batch's first; the indices are the batch's."""
    a = assessment
    n = a.t_s.size
    total = n if pass_epochs is None else pass_epochs
    stride = max(1, -(-total // cfg.max_arcs)) if cfg.max_arcs else total + 1
    first = -(-first_epoch // stride) * stride  # the first strided epoch in the batch
    idx = np.arange(first, first_epoch + n, stride) - first_epoch
    if not cfg.max_arcs:
        idx = np.zeros(0, np.int64)
    j = cfg.arc_ellipsoids
    return PredictedArcs(
        epoch_index=idx,
        positions_m=a.arc_means[idx],
        pc_max_center_m=a.pc_max_mean[idx],
        pc_max_cov_m2=a.pc_max_cov[idx],
        along_center_m=a.ellipsoid_means[idx][:, :j],
        along_cov_m2=a.ellipsoid_covs[idx][:, :j],
    )


def telemetry_notes(telemetry: Telemetry, skipped: dict, origin: Origin) -> list[Event]:
    """Event-log lines about the input itself: telemetry events, commanded burns that were not
    executed, records skipped while reading, what --recover lost."""
    notes = [
        Event(float(e.t_s), "INFO", f"telemetry event [{e.kind}] {e.text}".strip())
        for e in telemetry.events
    ]
    for m in telemetry.not_executed:
        notes.append(
            Event(
                float(m.t_s),
                "WARN",
                f"manoeuvre [{m.kind}] commanded but not executed ({m.record})",
            )
        )
    notes += [Event(0.0, "WARN", f"odd input: {line}") for line in telemetry.odd.lines()]
    if skipped:
        text = ", ".join(f"{k}: {v}" for k, v in sorted(skipped.items()))
        notes.append(Event(0.0, "WARN", f"records skipped or reordered while reading: {text}"))
    if origin.recovered:
        lost = "an unknown number of" if origin.lost_messages is None else origin.lost_messages
        notes.append(Event(0.0, "WARN", f"damaged input: {lost} messages lost; {origin.recovered}"))
    return notes
