"""The replay pipeline: read → filter → predict/assess → monitor → risk → (outputs).

One code path, two entries: ``analyze_run(path, options)`` opens an MCAP and streams its
validated records, ``analyze_records(metadata, records, options)`` validates records already
in memory (a simulated pass, for trade studies) with the reader's own policies; both hand the
records to the same core and return an AnalysisResult without writing anything.
``write_outputs(result, out_rrd)`` writes ``OUT.rrd``, ``OUT.epochs.parquet`` and
``OUT.summary.json`` together (all or none). Each stage is a function of another module; this
one only wires them and keeps records. The wiring pieces other modules reuse (trade fault
Monte Carlo) are public: ``estimate_records``, ``assessment_config_for``,
``fault_probabilities_for``, ``maneuver_epochs``, ``risk_window``.

Models: ``simplified`` = CW Kalman filter + CW prediction (Goggin's simplified model);
``hifi`` = J2 unscented filter + ROE prediction with J2 (Posch eq. 1-2; without differential
drag, eq. 3: the run metadata carries no drag model) + Goggin's unscented re-evaluation through
the nonlinear J2 dynamics at the instants the indicators select.
"""

from __future__ import annotations

import datetime as dt
import hashlib
from collections.abc import Iterable
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from rvops import __version__
from rvops.atomic import atomic_group
from rvops.errors import (
    ConfigError,
    MissingTopicError,
)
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
from rvops.telemetry.memory import MEMORY_SOURCE, RecordStream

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


@dataclass(frozen=True)
class _Origin:
    """Where the records came from (names the input in errors, the summary, the recording)."""

    path: Path  # the MCAP file, or Path(source) for records given in memory
    sha256: str  # of the file's bytes, or of the validated records (RecordStream.sha256)
    stem: str  # run id stem
    skipped: dict  # reason -> records dropped or reordered while reading
    recovered: str | None = None  # what --recover salvaged and lost, None if undamaged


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
    """RunReader of an rvops MCAP, or of a ROS 2 topic (--topic / [ros2] topic)."""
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
        )
    if options.frame:
        raise ConfigError("--frame applies to ROS 2 input only: give the topic with --topic")
    from rvops.telemetry.mcap_io import open_run

    return open_run(path, recover=options.recover, default_metadata=default)


def _reader_skipped(reader) -> dict[str, int]:
    """What the reader dropped or reordered during the last iteration, as summary counts."""
    skipped = {k: int(v) for k, v in reader.skipped.items()}
    skipped |= {f"unknown_topic:{t}": int(v) for t, v in reader.skipped_topics.items()}
    if reader.reordered:
        skipped["reordered_in_file"] = int(reader.reordered)
    return skipped


def _collect(records, total: int | None, quiet: bool) -> _Telemetry:
    """Sort validated records by kind into the estimation layer's objects (progress bar)."""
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

    tel = _Telemetry()
    with progress_bar(total, "read", quiet, unit="msg") as bar:
        for rec in records:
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


def _require_data(tel: _Telemetry, options: AnalysisOptions, where, lost: str | None) -> None:
    from rvops.telemetry import schema as sch

    if options.estimates == "onboard":
        if not tel.onboard:
            raise MissingTopicError(
                f"{where}: no messages on {sch.TOPIC_ONBOARD_ESTIMATE} (needed by --estimates onboard)"
            )
        return
    if not tel.measurements:
        topic = options.topic or options.config.topic or sch.TOPIC_RELATIVE_POSITION
        raise MissingTopicError(
            f"{where}: no measurements on {topic}{f' ({lost})' if lost else ''}"
        )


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
class Estimates:
    """The state estimates the analysis assesses (filter re-run, or the onboard ones)."""

    t_s: np.ndarray  # (N,) epochs, s since the run epoch
    x: np.ndarray  # (N, 6) RIC state, m and m/s
    P: np.ndarray  # (N, 6, 6) its covariance, m^2, m^2/s, m^2/s^2
    nis: np.ndarray  # (N,) normalised innovation squared (NaN for onboard estimates)
    accepted: np.ndarray  # (N,) bool, measurement passed the gate
    maneuver_epochs_s: np.ndarray  # (M,) times of the burns applied, s
    unapplied_maneuvers: int  # burns outside the measurement span


def _estimate(tel: _Telemetry, chief, options: AnalysisOptions) -> Estimates:
    if options.estimates == "onboard":
        x, P = zip(*(r.in_ric() for r in tel.onboard), strict=True)
        n = len(tel.onboard)
        return Estimates(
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
    return Estimates(
        h.t_s, h.x, h.P, h.nis, h.accepted, h.maneuver_epochs_s, len(h.unapplied_maneuver_epochs_s)
    )


def estimate_records(
    metadata, records: Iterable, options: AnalysisOptions | None = None, *, source=MEMORY_SOURCE
) -> Estimates:
    """The estimates ``analyze_records`` would assess, without assessing them (records
    validated as in ``analyze_records``; MissingTopicError without measurements)."""
    options = options or AnalysisOptions()
    stream = RecordStream(metadata, records, source)
    tel = _collect(stream, stream.total, quiet=True)
    _require_data(tel, options, source, None)
    return _estimate(tel, stream.metadata.chief_orbit(), options)


# ---------------------------------------------------------------- assessment


def assessment_config_for(meta, options: AnalysisOptions):
    """The AssessmentConfig of a pass with run metadata ``meta`` analysed with ``options``."""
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


def _assess(est: Estimates, chief, acfg, quiet: bool):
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


def fault_probabilities_for(meta, options: AnalysisOptions) -> tuple[float, float]:
    """(P_F per observation, P_F at a manoeuvre): the config's overrides, else the run's."""
    cfg = options.config
    p_obs = cfg.p_fault_per_observation
    p_man = cfg.p_fault_at_maneuver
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


_maneuver_epochs = maneuver_epochs  # the former private name (tests/replay/test_outputs.py)


def risk_window(range_m: np.ndarray, is_maneuver: np.ndarray, hardbody_radius_m: float):
    """(N,) bool: Goggin's counting window, from the first manoeuvre epoch until the
    estimated range (m) is inside the hard-body radius (``rvops.safety.risk.goggin_window``)."""
    from rvops.safety.risk import goggin_window

    first = int(np.argmax(is_maneuver)) if is_maneuver.any() else None
    return goggin_window(range_m, hardbody_radius_m, first)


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

    Open + read (the reader validates every message) -> the core shared with
    ``analyze_records``. Raises the specific rvops.errors exception (one line naming file and
    record) on bad input.
    """
    options = options or AnalysisOptions()
    path = Path(path)
    with _open_reader(path, options) as reader:
        total = sum(reader.summary.message_counts.values()) or None
        tel = _collect(reader.iter_records(), total, options.quiet)
        recovered = reader.loss.describe() if reader.loss.damaged else None
        origin = _Origin(path, sha256_file(path), path.stem, _reader_skipped(reader), recovered)
        meta = reader.metadata
    return _analyze(tel, meta, options, origin)


def analyze_records(
    metadata,
    records: Iterable,
    options: AnalysisOptions | None = None,
    *,
    source: str = MEMORY_SOURCE,
) -> AnalysisResult:
    """Analyse a pass given in memory: ``metadata`` (RunMetadata) and ``records`` (the record
    dataclasses ``open_run(...).iter_records()`` yields, in time order), e.g. a simulated pass.

    The records get the reader's validation (``RecordStream``; errors name ``source`` and the
    record, e.g. "<memory> /rvops/relative_position #12") and then the same core as
    ``analyze_run``. ``source`` is the result's input name; ``input_sha256`` is the hash of the
    metadata and records (``RecordStream.sha256``), not of a file. ``options.topic``,
    ``frame`` and ``recover`` concern reading files and are not used.
    """
    options = options or AnalysisOptions()
    stream = RecordStream(metadata, records, source)
    tel = _collect(stream, stream.total, options.quiet)
    meta = stream.metadata
    stem = (meta.scenario or "in-memory") if source == MEMORY_SOURCE else Path(source).stem
    origin = _Origin(Path(source), stream.sha256(), stem, dict(stream.skipped))
    return _analyze(tel, meta, options, origin)


def _analyze(tel: _Telemetry, meta, options: AnalysisOptions, origin: _Origin) -> AnalysisResult:
    """The pipeline after reading: estimate -> assess -> monitor -> risk -> AnalysisResult."""
    from rvops.safety.monitor import run_monitor
    from rvops.safety.risk import total_collision_probability

    _require_data(tel, options, origin.path, origin.recovered)
    skipped = dict(origin.skipped)
    chief = meta.chief_orbit()
    est = _estimate(tel, chief, options)
    if est.unapplied_maneuvers:
        skipped["maneuver_outside_measurements"] = est.unapplied_maneuvers
    acfg = assessment_config_for(meta, options)
    assessment = _assess(est, chief, acfg, options.quiet)
    mon = run_monitor(est.t_s, est.x, est.P, assessment, chief, acfg)

    cfg = options.config
    p_obs, p_man = fault_probabilities_for(meta, options)
    is_man = maneuver_epochs(est.t_s, est.maneuver_epochs_s)
    range_m = np.linalg.norm(est.x[:, :3], axis=1)
    window = risk_window(range_m, is_man, acfg.hardbody_radius_m)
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
    notes = _notes(tel, skipped, origin.recovered)
    return AnalysisResult(
        input_path=origin.path,
        input_sha256=origin.sha256,
        run_id=_run_id(origin.stem, meta),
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
        recovered=origin.recovered,
        rvops_version=__version__,
    )


def _run_id(stem: str, meta) -> str:
    seed = "" if meta.seed is None else f"-seed{meta.seed}"
    return f"{stem}{seed}"


def _measurement_series(tel: _Telemetry, est: Estimates, options) -> MeasurementSeries:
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
