"""The replay pipeline: read → filter → predict/assess → monitor → risk → (outputs).

``analyze_run(path, options)`` does everything in memory and returns an AnalysisResult (the
trade helper uses it without writing anything); ``write_outputs(result, out_rrd)`` writes
``OUT.rrd``, ``OUT.epochs.parquet`` and ``OUT.summary.json`` together (all or none).
Each stage is a function of another module; this one only wires them and keeps records.

Models: ``simplified`` = CW Kalman filter + CW prediction (Goggin's simplified model);
``hifi`` = J2 unscented filter + ROE prediction with J2 (Posch eq. 1-2; without differential
drag, eq. 3: the run metadata carries no drag model) + Goggin's unscented re-evaluation through
the nonlinear J2 dynamics at the instants the indicators select.
"""

from __future__ import annotations

import datetime as dt
import hashlib
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from rvops import __version__
from rvops.atomic import atomic_group
from rvops.errors import ConfigError, MissingTopicError
from rvops.replay.config import AnalysisConfig
from rvops.replay.events import build_events
from rvops.replay.result import (
    AbortRecommendation,
    AnalysisResult,
    EpochArrays,
    Event,
    MeasurementSeries,
    PredictedArcs,
)

MODELS = ("simplified", "hifi")
ESTIMATES = ("reprocess", "onboard")
PREDICTION_MODEL = {"simplified": "cw", "hifi": "roe"}
ASSESS_BATCH_EPOCHS = 500  # epochs per assessment call: progress granularity, bounded memory
TRUTH_MATCH_TOLERANCE_S = 1e-6  # truth sample "at" an epoch (ns log_time quantisation)


@dataclass(frozen=True)
class AnalysisOptions:
    """How to analyse one file (CLI flags; ``config`` holds the --config TOML values)."""

    model: str = "simplified"
    estimates: str = "reprocess"
    config: AnalysisConfig = field(default_factory=AnalysisConfig)
    topic: str | None = None  # ROS 2 measurement topic; None: rvops's own layout
    frame: str | None = None  # ROS 2 frame override
    recover: bool = False
    quiet: bool = True

    def __post_init__(self):
        if self.model not in MODELS:
            raise ConfigError(f"--model {self.model!r}: expected one of {', '.join(MODELS)}")
        if self.estimates not in ESTIMATES:
            raise ConfigError(
                f"--estimates {self.estimates!r}: expected one of {', '.join(ESTIMATES)}"
            )


def output_paths(out_rrd: Path) -> tuple[Path, Path, Path]:
    """(OUT.rrd, OUT.epochs.parquet, OUT.summary.json) beside each other."""
    out_rrd = Path(out_rrd)
    stem = out_rrd.with_suffix("") if out_rrd.suffix == ".rrd" else out_rrd
    return (
        stem.with_name(stem.name + ".rrd"),
        stem.with_name(stem.name + ".epochs.parquet"),
        stem.with_name(stem.name + ".summary.json"),
    )


def sha256_file(path: Path, block: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(block):
            h.update(chunk)
    return h.hexdigest()


# ---------------------------------------------------------------- reading


@dataclass
class _Telemetry:
    """What the pass contained, in record order (times s since the run epoch)."""

    measurements: list = field(default_factory=list)  # PositionMeasurement
    maneuvers: list = field(default_factory=list)  # ImpulsiveManeuver (executed burns)
    not_executed: list = field(default_factory=list)  # ManeuverRecord with executed=False
    truth_t: list = field(default_factory=list)
    truth_x: list = field(default_factory=list)
    onboard: list = field(default_factory=list)  # OnboardEstimateRecord
    events: list = field(default_factory=list)  # EventRecord


def _default_metadata(cfg: AnalysisConfig, source: str):
    """RunMetadata from the config's [run] table, or None (used only without rvops.run)."""
    if not cfg.run:
        return None
    from rvops.telemetry.records import RunMetadata

    run = {k: _toml_value(v) for k, v in cfg.run.items()}
    return RunMetadata.from_mapping(run, f"{source} [run]")


def _toml_value(v):
    # TOML has a native datetime type; the metadata wants ISO-8601 UTC text.
    if isinstance(v, dt.datetime):
        if v.tzinfo is not None:
            v = v.astimezone(dt.UTC).replace(tzinfo=None)
        return v.isoformat() + "Z"
    return v


def _open_reader(path: Path, options: AnalysisOptions):
    cfg = options.config
    default = _default_metadata(cfg, "--config")
    topic = options.topic or cfg.topic
    if topic:
        from rvops.telemetry.ros2 import open_ros2_run

        return open_ros2_run(
            path,
            topic,
            metadata=default,
            frame=options.frame or cfg.frame,
            point_sigma_m=cfg.point_sigma_m,
            recover=options.recover,
        ), True
    from rvops.telemetry.mcap_io import open_run

    return open_run(path, recover=options.recover, default_metadata=default), False


def _read(reader, is_ros2: bool, options: AnalysisOptions) -> _Telemetry:
    from rvops.progress import progress_bar
    from rvops.telemetry.records import (
        EventRecord,
        ManeuverRecord,
        MeasurementRecord,
        OnboardEstimateRecord,
        TruthRecord,
        to_impulsive_maneuver,
        to_position_measurement,
    )

    total = sum(reader.summary.message_counts.values()) or None
    tel = _Telemetry()
    with progress_bar(total, "read", options.quiet, unit="msg") as bar:
        for rec in reader.iter_records():
            bar.update(1)
            if isinstance(rec, MeasurementRecord):
                tel.measurements.append(to_position_measurement(rec))
            elif isinstance(rec, ManeuverRecord):
                if rec.executed:
                    tel.maneuvers.append(to_impulsive_maneuver(rec))
                else:
                    tel.not_executed.append(rec)
            elif isinstance(rec, TruthRecord):
                tel.truth_t.append(rec.t_s)
                tel.truth_x.append(rec.state_ric())
            elif isinstance(rec, OnboardEstimateRecord):
                tel.onboard.append(rec)
            elif isinstance(rec, EventRecord):
                tel.events.append(rec)
    return tel


def _require_data(path: Path, tel: _Telemetry, reader, options: AnalysisOptions) -> None:
    from rvops.telemetry import schema as sch

    if options.estimates == "onboard":
        if not tel.onboard:
            raise MissingTopicError(
                f"{path}: no messages on {sch.TOPIC_ONBOARD_ESTIMATE} (needed by --estimates onboard)"
            )
        return
    if not tel.measurements:
        where = options.topic or options.config.topic or sch.TOPIC_RELATIVE_POSITION
        lost = f" ({reader.loss.describe()})" if reader.loss.damaged else ""
        raise MissingTopicError(f"{path}: no measurements on {where}{lost}")


# ---------------------------------------------------------------- estimation


def _make_filter(model: str, chief, cfg: AnalysisConfig):
    common = dict(
        q_m2_s3=cfg.q_m2_s3,
        gate_probability=cfg.gate_probability,
        initial_velocity_sigma_mps=cfg.initial_velocity_sigma_mps,
    )
    if model == "simplified":
        from rvops.estimation.kalman import CWKalmanFilter

        return CWKalmanFilter(chief.mean_motion_rad_s, **common)
    from rvops.estimation.ukf import J2UnscentedFilter

    return J2UnscentedFilter(chief, **common)


@dataclass
class _Estimates:
    t_s: np.ndarray
    x: np.ndarray
    P: np.ndarray
    nis: np.ndarray
    accepted: np.ndarray
    maneuver_epochs_s: np.ndarray
    unapplied_maneuvers: int


def _estimate(tel: _Telemetry, chief, options: AnalysisOptions) -> _Estimates:
    if options.estimates == "onboard":
        x, P = zip(*(r.in_ric() for r in tel.onboard), strict=True)
        n = len(tel.onboard)
        return _Estimates(
            np.array([r.t_s for r in tel.onboard]),
            np.array(x),
            np.array(P),
            np.full(n, np.nan),
            np.ones(n, bool),
            np.array([m.t_s for m in tel.maneuvers]),
            0,
        )
    from rvops.estimation.filtering import run_filter

    h = run_filter(
        _make_filter(options.model, chief, options.config), tel.measurements, tel.maneuvers
    )
    return _Estimates(
        h.t_s, h.x, h.P, h.nis, h.accepted, h.maneuver_epochs_s, len(h.unapplied_maneuver_epochs_s)
    )


# ---------------------------------------------------------------- assessment


def _assessment_config(meta, options: AnalysisOptions):
    from rvops.safety.assess import AssessmentConfig

    cfg = options.config
    ut = cfg.ut_reevaluation if cfg.ut_reevaluation is not None else options.model == "hifi"
    return AssessmentConfig(
        horizon_revs=cfg.horizon_revs,
        grid_points=cfg.grid_points,
        model=PREDICTION_MODEL[options.model],
        hardbody_radius_m=_hardbody_radius(meta, cfg),
        box_half_extents_m=_box(meta, cfg),
        ellipsoid_k=cfg.ellipsoid_k,
        warning_threshold=cfg.warning_threshold,
        consecutive_warnings=cfg.consecutive_warnings,
        arm_after_s=cfg.arm_after_revs * float(meta.chief_orbit().period_s),
        horizon_mc_samples=cfg.horizon_mc_samples,
        ut_reevaluation=ut,
        arc_log_points=cfg.arc_points,
        arc_ellipsoids=max(cfg.arc_ellipsoids, 1),
        seed=cfg.seed,
    )


def _hardbody_radius(meta, cfg: AnalysisConfig) -> float:
    return float(
        cfg.hardbody_radius_m if cfg.hardbody_radius_m is not None else meta.hardbody_radius_m
    )


def _box(meta, cfg: AnalysisConfig) -> tuple[float, float, float]:
    box = (
        cfg.box_half_extents_m
        if cfg.box_half_extents_m is not None
        else meta.target_box_half_extents_m
    )
    return tuple(float(v) for v in box)


def _assess(est: _Estimates, chief, acfg, quiet: bool):
    """assess_epochs in batches (progress bar), concatenated into one EpochAssessment."""
    from dataclasses import replace

    from rvops.progress import progress_bar
    from rvops.safety.assess import EpochAssessment, assess_epochs

    n = est.t_s.size
    parts = []
    with progress_bar(n, "assess", quiet, unit="epoch") as bar:
        for k, start in enumerate(range(0, n, ASSESS_BATCH_EPOCHS)):
            sl = slice(start, min(n, start + ASSESS_BATCH_EPOCHS))
            # A distinct, reproducible seed per batch for the horizon Monte Carlo.
            cfg_k = replace(acfg, seed=acfg.seed + k)
            parts.append(assess_epochs(est.t_s[sl], est.x[sl], est.P[sl], chief, cfg_k))
            bar.update(sl.stop - sl.start)
    if len(parts) == 1:
        return parts[0]
    shared = {"arc_tau_s", "ellipsoid_tau_s", "indicator_names"}
    values = {}
    for f in fields(EpochAssessment):
        first = getattr(parts[0], f.name)
        values[f.name] = (
            first if f.name in shared else np.concatenate([getattr(p, f.name) for p in parts])
        )
    return EpochAssessment(**values)


def _maneuver_epochs(t_s: np.ndarray, burn_t: np.ndarray) -> np.ndarray:
    """Epoch k is a manoeuvre epoch if a burn happened in (t_{k-1}, t_k] (the filter applies
    burns before the next measurement update)."""
    flags = np.zeros(t_s.size, bool)
    if burn_t.size and t_s.size:
        idx = np.searchsorted(t_s, burn_t, side="left")
        flags[idx[idx < t_s.size]] = True
    return flags


def _truth_at(tel: _Telemetry, t_s: np.ndarray) -> np.ndarray | None:
    """True state at each epoch: the sample at that instant, else linear interpolation;
    NaN outside the truth span. None when the file has no truth."""
    if not tel.truth_t:
        return None
    tt = np.asarray(tel.truth_t)
    xt = np.asarray(tel.truth_x)
    order = np.argsort(tt, kind="stable")
    tt, xt = tt[order], xt[order]
    out = np.stack([np.interp(t_s, tt, xt[:, i], left=np.nan, right=np.nan) for i in range(6)], 1)
    return out


# ---------------------------------------------------------------- the pipeline


def analyze_run(path: str | Path, options: AnalysisOptions | None = None) -> AnalysisResult:
    """Analyse one MCAP pass in memory (no output files) and return its AnalysisResult.

    Raises the specific rvops.errors exception (one line naming file and record) on bad input.
    """
    from rvops.safety.monitor import run_monitor
    from rvops.safety.risk import goggin_window, total_collision_probability

    options = options or AnalysisOptions()
    path = Path(path)
    reader, is_ros2 = _open_reader(path, options)
    with reader:
        tel = _read(reader, is_ros2, options)
        _require_data(path, tel, reader, options)
        skipped = {k: int(v) for k, v in reader.skipped.items()}
        skipped |= {f"unknown_topic:{t}": int(v) for t, v in reader.skipped_topics.items()}
        if reader.reordered:
            skipped["reordered_in_file"] = int(reader.reordered)
        recovered = reader.loss.describe() if reader.loss.damaged else None
        meta = reader.metadata
    chief = meta.chief_orbit()
    est = _estimate(tel, chief, options)
    if est.unapplied_maneuvers:
        skipped["maneuver_outside_measurements"] = est.unapplied_maneuvers
    acfg = _assessment_config(meta, options)
    assessment = _assess(est, chief, acfg, options.quiet)
    mon = run_monitor(est.t_s, est.x, est.P, assessment, chief, acfg)

    cfg = options.config
    p_obs = cfg.p_fault_per_observation
    p_obs = float(meta.p_fault_per_observation if p_obs is None else p_obs)
    p_man = cfg.p_fault_at_maneuver
    p_man = float(meta.p_fault_per_maneuver if p_man is None else p_man)
    is_man = _maneuver_epochs(est.t_s, est.maneuver_epochs_s)
    range_m = np.linalg.norm(est.x[:, :3], axis=1)
    first_man = int(np.argmax(is_man)) if is_man.any() else None
    window = goggin_window(range_m, acfg.hardbody_radius_m, first_man)
    pc = np.clip(np.nan_to_num(assessment.max_pc, nan=0.0), 0.0, 1.0)
    risk = total_collision_probability(pc, p_obs, is_man, p_man, mask=window)

    epochs = EpochArrays(
        t_s=est.t_s,
        x=est.x,
        P=est.P,
        range_m=range_m,
        pc_max=pc,
        pc_max_time_s=est.t_s + assessment.max_pc_tau_s,
        pc_indicator=assessment.max_pc_indicator_name.astype(object),
        projection_distance_m=assessment.projection_min,
        mahalanobis_distance=assessment.mahalanobis_min,
        pc_mad=assessment.mad_max,
        ellipsoid_distance_m=assessment.ellipsoid_min_distance_m,
        pc_box=assessment.box_pc,
        horizon_pc=assessment.horizon_pc,
        state=mon.state_names.astype(object),
        p_fault=np.where(is_man, p_man, p_obs),
        in_risk_window=risk.counted,
        p_ct=risk.p_ct,
        total_cumulative=risk.cumulative_goggin,
        nis=est.nis,
        accepted=est.accepted,
        maneuver=is_man,
        truth_x=_truth_at(tel, est.t_s),
    )
    measurements = _measurement_series(tel, est, options)
    arcs = _arcs(assessment, cfg)
    aborts = [
        AbortRecommendation(
            a.t_s,
            np.asarray(a.dv_ric_mps, dtype=float),
            a.candidate if a.found else f"{a.candidate} (no safe candidate found; lowest Pc)",
            a.predicted_max_pc,
        )
        for a in mon.aborts
    ]
    notes = _notes(tel, skipped, recovered)
    return AnalysisResult(
        input_path=path,
        input_sha256=sha256_file(path),
        run_id=_run_id(path, meta),
        scenario=meta.scenario,
        model=options.model,
        estimates=options.estimates,
        epoch_utc_ns=int(meta.epoch_ns),
        period_s=float(chief.period_s),
        hardbody_radius_m=acfg.hardbody_radius_m,
        box_half_extents_m=np.asarray(acfg.box, dtype=float),
        p_fault_per_observation=p_obs,
        p_fault_at_maneuver=p_man,
        config=cfg.as_dict(),
        epochs=epochs,
        measurements=measurements,
        arcs=arcs,
        totals={
            "goggin_eq12": risk.goggin_total,
            "breger_eq21_exact": risk.breger_exact,
            "breger_eq22_overbound": risk.breger_overbound,
        },
        aborts=aborts,
        events=build_events(epochs, measurements, aborts, notes),
        skipped=skipped,
        recovered=recovered,
        rvops_version=__version__,
    )


def _run_id(path: Path, meta) -> str:
    seed = "" if meta.seed is None else f"-seed{meta.seed}"
    return f"{path.stem}{seed}"


def _measurement_series(tel: _Telemetry, est: _Estimates, options) -> MeasurementSeries:
    m = tel.measurements
    t = np.array([x.t_s for x in m], dtype=float)
    pos = np.array([x.z for x in m], dtype=float).reshape(-1, 3)
    if options.estimates == "reprocess":
        return MeasurementSeries(t, pos, est.accepted.copy(), est.nis.copy())
    return MeasurementSeries(t, pos, np.ones(t.size, bool), np.full(t.size, np.nan))


def _arcs(a, cfg: AnalysisConfig) -> PredictedArcs:
    """Arcs for the recording, at most ``cfg.max_arcs`` epochs (evenly strided)."""
    n = a.t_s.size
    stride = max(1, -(-n // cfg.max_arcs)) if cfg.max_arcs else n + 1
    idx = np.arange(0, n, stride) if cfg.max_arcs else np.zeros(0, np.int64)
    j = cfg.arc_ellipsoids
    return PredictedArcs(
        epoch_index=idx,
        positions_m=a.arc_means[idx],
        max_pc_center_m=a.max_pc_mean[idx],
        max_pc_cov_m2=a.max_pc_cov[idx],
        along_center_m=a.ellipsoid_means[idx][:, :j],
        along_cov_m2=a.ellipsoid_covs[idx][:, :j],
    )


def _notes(tel: _Telemetry, skipped: dict, recovered: str | None) -> list[Event]:
    notes = [
        Event(float(e.t_s), "INFO", f"telemetry event [{e.kind}] {e.text}".strip())
        for e in tel.events
    ]
    for m in tel.not_executed:
        notes.append(
            Event(
                float(m.t_s),
                "WARN",
                f"manoeuvre [{m.kind}] commanded but not executed ({m.record})",
            )
        )
    if skipped:
        text = ", ".join(f"{k}: {v}" for k, v in sorted(skipped.items()))
        notes.append(Event(0.0, "WARN", f"records skipped or reordered while reading: {text}"))
    if recovered:
        notes.append(Event(0.0, "ERROR", f"damaged input, analysed what was readable: {recovered}"))
    return notes


# ---------------------------------------------------------------- outputs


def write_outputs(result: AnalysisResult, out_rrd: str | Path) -> tuple[Path, Path, Path]:
    """Write the recording, the epoch table and the summary; all three appear or none."""
    from rvops.replay.rerun_log import write_recording
    from rvops.replay.tables import write_epoch_table, write_summary

    finals = output_paths(Path(out_rrd))
    with atomic_group(list(finals)) as (rrd, parquet, summary):
        write_recording(result, rrd)
        write_epoch_table(result, parquet)
        write_summary(result, summary)
    return finals
