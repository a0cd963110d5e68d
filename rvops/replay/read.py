"""The read stage: a pass's validated records, sorted by kind, with where they came from.

Two sources, one result (``PassInput``): ``read_file`` opens an MCAP (rvops layout or a ROS 2
topic) and streams its records through the reader's validation; ``read_records`` validates
records already in memory (a simulated pass) with the same policies
(``rvops.telemetry.memory.RecordStream``). Times are float seconds since the run epoch.
"""

from __future__ import annotations

import datetime as dt
import hashlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rvops.errors import ConfigError, MissingTopicError
from rvops.replay.options import AnalysisOptions
from rvops.telemetry.bounds import OddInputs
from rvops.telemetry.memory import MEMORY_SOURCE, RecordStream
from rvops.telemetry.records import RunMetadata


@dataclass
class Telemetry:
    """What the pass contained, in record order (times s since the run epoch)."""

    measurements: list = field(default_factory=list)  # PositionMeasurement
    maneuvers: list = field(default_factory=list)  # ImpulsiveManeuver (executed burns)
    not_executed: list = field(default_factory=list)  # ManeuverRecord with executed=False
    truth_t: list = field(default_factory=list)
    truth_x: list = field(default_factory=list)
    onboard: list = field(default_factory=list)  # OnboardEstimateRecord
    events: list = field(default_factory=list)  # EventRecord
    odd: OddInputs = field(default_factory=OddInputs)  # odd-but-possible records, counted
    maneuvers_given: bool = (
        True  # the input has a manoeuvre source (rvops layout, ROS 2 topic/file)
    )
    # records filtered as they were read and not kept (``rvops.replay.stream``)
    streamed_measurements: int = 0
    streamed_onboard: int = 0


@dataclass(frozen=True)
class Origin:
    """Where the records came from (names the input in errors, the summary, the recording)."""

    path: Path  # the MCAP file, or Path(source) for records given in memory
    sha256: str  # of the file's bytes, or of the validated records (RecordStream.sha256)
    stem: str  # run id stem
    skipped: dict  # reason -> records dropped or reordered while reading
    recovered: str | None = None  # what --recover salvaged and lost, None if undamaged
    lost_messages: int | None = 0  # messages --recover could not read (None: unknown)


@dataclass
class PassInput:
    """One pass as read: its run metadata, its telemetry, and where it came from."""

    metadata: RunMetadata
    telemetry: Telemetry
    origin: Origin


def sha256_file(path: Path, block: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(block):
            digest.update(chunk)
    return digest.hexdigest()


def read_file(path: str | Path, options: AnalysisOptions) -> PassInput:
    """Open and read one MCAP pass (every message validated by the reader)."""
    path = Path(path)
    with open_reader(path, options) as reader:
        total = sum(reader.summary.message_counts.values()) or None
        telemetry = collect(reader.iter_records(), total, options.quiet)
        telemetry.maneuvers_given = maneuver_source_given(options)
        if options.maneuvers is not None:
            add_maneuver_file(telemetry, options, path)
        return PassInput(reader.metadata, telemetry, reader_origin(reader, path))


def maneuver_source_given(options: AnalysisOptions) -> bool:
    """Does the input have a source of manoeuvres (rvops layout, a ROS 2 manoeuvre topic)?"""
    ros2 = bool(options.topic or options.config.topic)
    maneuver_topic = options.maneuver_topic or options.config.maneuver_topic
    return not ros2 or maneuver_topic is not None


def reader_origin(reader, path: Path) -> Origin:
    """Where a file's records came from, once the reader has read them (skips, losses)."""
    loss = reader.loss
    recovered = loss.describe() if loss.damaged else None
    lost = loss.messages_lost if loss.damaged else 0
    return Origin(path, sha256_file(path), path.stem, reader_skipped(reader), recovered, lost)


def read_records(
    metadata: RunMetadata,
    records: Iterable,
    options: AnalysisOptions,
    *,
    source: str = MEMORY_SOURCE,
) -> PassInput:
    """Validate records given in memory as the reader validates a file (``RecordStream``)."""
    stream = RecordStream(metadata, records, source)
    telemetry = collect(stream, stream.total, options.quiet)
    meta = stream.metadata
    stem = (meta.scenario or "in-memory") if source == MEMORY_SOURCE else Path(source).stem
    origin = Origin(Path(source), stream.sha256(), stem, dict(stream.skipped))
    return PassInput(meta, telemetry, origin)


def collect(records, total: int | None, quiet: bool) -> Telemetry:
    """Sort validated records by kind into the estimation layer's objects (progress bar), and
    count the odd-but-possible ones (``bounds.OddInputs``)."""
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

    telemetry = Telemetry()
    with progress_bar(total, "read", quiet, unit="msg") as bar:
        for rec in records:
            bar.update(1)
            telemetry.odd.note_record(rec)
            if isinstance(rec, MeasurementRecord):
                # the reader has validated it (covariance checked once, there)
                telemetry.measurements.append(to_position_measurement(rec, validated=True))
            elif isinstance(rec, ManeuverRecord):
                if rec.executed:
                    telemetry.maneuvers.append(to_impulsive_maneuver(rec))
                else:
                    telemetry.not_executed.append(rec)
            elif isinstance(rec, TruthRecord):
                telemetry.truth_t.append(rec.t_s)
                telemetry.truth_x.append(rec.state_ric())
            elif isinstance(rec, OnboardEstimateRecord):
                telemetry.onboard.append(rec)
            elif isinstance(rec, EventRecord):
                telemetry.events.append(rec)
    return telemetry


def add_maneuver_file(telemetry: Telemetry, options: AnalysisOptions, path: Path) -> None:
    """The executed burns of ``--maneuvers FILE`` (rvops.replay.maneuver_file) for an input
    that carries none (ConfigError if it does: two sources of the same burns)."""
    from rvops.replay.maneuver_file import load_maneuvers
    from rvops.telemetry.records import to_impulsive_maneuver

    if telemetry.maneuvers or telemetry.not_executed:
        raise two_maneuver_sources(options, path)
    records = load_maneuvers(options.maneuvers, options.config)
    telemetry.maneuvers.extend(to_impulsive_maneuver(m) for m in records if m.executed)
    telemetry.not_executed.extend(m for m in records if not m.executed)
    telemetry.maneuvers_given = True


def two_maneuver_sources(options: AnalysisOptions, path: Path) -> ConfigError:
    """The error of an input that carries manoeuvres analysed with --maneuvers FILE."""
    return ConfigError(
        f"--maneuvers {options.maneuvers}: {path} already carries its manoeuvres; "
        "--maneuvers is for input without them (ROS 2 bags)"
    )


def require_data(pass_input: PassInput, options: AnalysisOptions) -> None:
    """MissingTopicError (naming the input) when the pass has nothing to estimate from."""
    from rvops.telemetry import schema

    telemetry, origin = pass_input.telemetry, pass_input.origin
    if options.estimates == "onboard":
        if not (telemetry.onboard or telemetry.streamed_onboard):
            raise MissingTopicError(
                f"{origin.path}: no messages on {schema.TOPIC_ONBOARD_ESTIMATE} "
                "(needed by --estimates onboard)"
            )
        return
    if not (telemetry.measurements or telemetry.streamed_measurements):
        ros2_topic = options.topic or options.config.topic
        topic = ros2_topic or schema.TOPIC_RELATIVE_POSITION
        lost = f" ({origin.recovered})" if origin.recovered else ""
        others = sorted(
            k.split(":", 1)[1] for k in origin.skipped if k.startswith("unknown_topic:")
        )
        hint = (
            f"; its other topics: {', '.join(others)} (a ROS 2 bag: give its measurement "
            "topic with --topic)"
            if others and not ros2_topic
            else ""
        )
        raise MissingTopicError(f"{origin.path}: no measurements on {topic}{lost}{hint}")


def truth_at(telemetry: Telemetry, t_s: np.ndarray) -> np.ndarray | None:
    """True state (N, 6) at each epoch by linear interpolation of the truth samples (exact at
    a sample's instant); NaN outside the truth span. None when the pass has no truth."""
    if len(telemetry.truth_t) == 0:
        return None
    truth_t = np.asarray(telemetry.truth_t)
    truth_x = np.asarray(telemetry.truth_x)
    order = np.argsort(truth_t, kind="stable")
    truth_t, truth_x = truth_t[order], truth_x[order]
    return np.stack(
        [np.interp(t_s, truth_t, truth_x[:, i], left=np.nan, right=np.nan) for i in range(6)], 1
    )


def open_reader(path: Path, options: AnalysisOptions):
    """RunReader of an rvops MCAP, or of a ROS 2 topic (--topic / [ros2] topic)."""
    cfg = options.config
    default = _default_metadata(cfg.run, "--config")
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
            maneuver_topic=options.maneuver_topic or cfg.maneuver_topic,
            maneuver_sigmas=(cfg.maneuver_magnitude_sigma_frac, cfg.maneuver_pointing_sigma_rad),
        )
    if options.maneuver_topic:
        raise ConfigError("--maneuver-topic applies to ROS 2 input only: give --topic too")
    if options.frame:
        raise ConfigError("--frame applies to ROS 2 input only: give the topic with --topic")
    from rvops.telemetry.mcap_io import open_run

    return open_run(path, recover=options.recover, default_metadata=default)


def _default_metadata(run: dict, source: str) -> RunMetadata | None:
    """RunMetadata from the config's [run] table, or None (used only without rvops.run)."""
    if not run:
        return None
    return RunMetadata.from_mapping({k: _toml_value(v) for k, v in run.items()}, f"{source} [run]")


def _toml_value(v):
    # TOML has a native datetime type; the metadata wants ISO-8601 UTC text.
    if isinstance(v, dt.datetime):
        if v.tzinfo is not None:
            v = v.astimezone(dt.UTC).replace(tzinfo=None)
        return v.isoformat() + "Z"
    return v


def reader_skipped(reader) -> dict[str, int]:
    """What the reader dropped or reordered during the last iteration, as summary counts."""
    skipped = {k: int(v) for k, v in reader.skipped.items()}
    skipped |= {f"unknown_topic:{t}": int(v) for t, v in reader.skipped_topics.items()}
    if reader.reordered:
        skipped["reordered_in_file"] = int(reader.reordered)
    return skipped
