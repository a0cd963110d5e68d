"""Relative-position measurements from ROS 2 MCAP files (ros2msg schemas, CDR messages).

Supported message types on the caller's topic (docs/mcap-schema.md §ROS 2 input):

- ``geometry_msgs/msg/PoseWithCovarianceStamped``: position = pose.pose.position, covariance =
  the 3x3 position block (rows/cols 0..2) of the row-major 6x6 pose.covariance; an all-zero
  covariance (ROS's "unknown") is replaced by ``point_sigma_m`` if given, else rejected.
- ``geometry_msgs/msg/PointStamped``: position = point, covariance = diag(point_sigma_m^2).

Time = header.stamp (the measurement instant; log_time when the stamp is zero) minus the run
epoch. Frame = ``frame`` override, else header.frame_id mapped by FRAME_IDS.

Manoeuvres, optionally, on a second topic of ``geometry_msgs/msg/Vector3Stamped``: the
executed impulsive delta-v ``vector`` (m/s) at ``header.stamp``, in the frame named by
``header.frame_id`` (FRAME_IDS; the ``frame`` override applies to it too), with the execution-error
model given by the caller (``maneuver_sigmas``: 1-sigma magnitude fraction, pointing rad).
"""

from __future__ import annotations

import contextlib
import io
import os
from collections import Counter
from collections.abc import Callable, Iterator

import numpy as np
from mcap_ros2.decoder import DecoderFactory

from rvops.errors import (
    ConfigError,
    CovarianceError,
    MeasurementError,
    MissingTopicError,
    SchemaError,
    TimeOrderError,
)
from rvops.telemetry import bounds
from rvops.telemetry import schema as sch
from rvops.telemetry.mcap_io import RunReader, RunSummary, time_span
from rvops.telemetry.mcap_source import DAMAGE_ERRORS, McapSource, topic_counts
from rvops.telemetry.messages import check_record_covariance, label
from rvops.telemetry.records import ManeuverRecord, MeasurementRecord, RunMetadata

POSE_WITH_COVARIANCE = "geometry_msgs/msg/PoseWithCovarianceStamped"
POINT = "geometry_msgs/msg/PointStamped"
SUPPORTED_TYPES = (POSE_WITH_COVARIANCE, POINT)
VECTOR3 = "geometry_msgs/msg/Vector3Stamped"  # manoeuvre topic: delta-v, m/s
ROS2MSG = "ros2msg"  # the schema encoding of .msg definitions (mcap-ros2-support reads no IDL)
DEFAULT_MANEUVER_SIGMAS = (0.015, 0.015)  # Goggin Exhibit 4: 1.5 % magnitude, 0.015 rad

# header.frame_id (lower-cased, leading '/' removed) -> rvops frame. LVLH is Posch's
# (x V-bar, y -H-bar, z -R-bar); RSW/RTN/Hill are RIC's other names.
FRAME_IDS = {
    "ric": "RIC",
    "target_ric": "RIC",
    "rsw": "RIC",
    "rtn": "RIC",
    "hill": "RIC",
    "target_hill": "RIC",
    "lvlh": "LVLH",
    "target_lvlh": "LVLH",
}


def frame_from_id(frame_id: str, where: str, given: str | None = None) -> str:
    """The frame a header.frame_id names; ``given`` (--frame) is the frame of the ids rvops
    does not know, so that a fix and a burn named differently can both be read."""
    key = frame_id.strip().lstrip("/").lower()
    if key in FRAME_IDS:
        return FRAME_IDS[key]
    if given is not None:
        return given
    raise SchemaError(
        f"{where}: header.frame_id {frame_id!r} is not a relative frame rvops "
        f"knows ({', '.join(sorted(FRAME_IDS))}); pass --frame RIC|LVLH for it"
    )


_MISSING = object()
_NS_PER_S = 1_000_000_000


def _field(msg, path: str, kind: str, where: str):
    """The field at dotted ``path`` of a decoded message; a SchemaError naming it where the
    file's definition of ``kind`` has no such field (it is not the standard one)."""
    value = msg
    for name in path.split("."):
        value = getattr(value, name, _MISSING)
        if value is _MISSING:
            raise SchemaError(
                f"{where}: {kind} has no field {path} (the file's definition of {kind} "
                f"is not the standard one)"
            )
    return value


def _is_number(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _number(msg, path: str, kind: str, where: str) -> float:
    value = _field(msg, path, kind, where)
    if not _is_number(value):
        raise SchemaError(f"{where}: {kind} {path} is {type(value).__name__!r}, not a number")
    return float(value)


def _xyz(msg, path: str, kind: str, where: str) -> np.ndarray:
    return np.array([_number(msg, f"{path}.{axis}", kind, where) for axis in "xyz"])


def _stamp_ns(msg, kind: str, where: str) -> int:
    """header.stamp in ns (0 for a zero stamp): builtin_interfaces/Time's integer sec and
    nanosec in [0, 1e9)."""
    sec = _field(msg, "header.stamp.sec", kind, where)
    nanosec = _field(msg, "header.stamp.nanosec", kind, where)
    for name, value in (("sec", sec), ("nanosec", nanosec)):
        if not isinstance(value, int) or isinstance(value, bool):
            raise SchemaError(
                f"{where}: {kind} header.stamp.{name} is {type(value).__name__!r}, not an integer"
            )
    if not 0 <= nanosec < _NS_PER_S:
        raise TimeOrderError(
            f"{where}: header.stamp.nanosec = {nanosec} is outside [0, 1e9) "
            "(builtin_interfaces/Time)"
        )
    return sec * _NS_PER_S + nanosec


def _frame_id(msg, kind: str, where: str) -> str:
    frame_id = _field(msg, "header.frame_id", kind, where)
    if not isinstance(frame_id, str):
        raise SchemaError(
            f"{where}: {kind} header.frame_id is {type(frame_id).__name__!r}, not a string"
        )
    return frame_id


def _pose_covariance(msg, kind: str, where: str) -> np.ndarray:
    """pose.covariance as (6, 6): 36 numbers, row-major."""
    values = _field(msg, "pose.covariance", kind, where)
    if not (isinstance(values, list | tuple) and len(values) == 36):
        size = len(values) if isinstance(values, list | tuple) else type(values).__name__
        raise SchemaError(f"{where}: {kind} pose.covariance has {size} entries, expected 36")
    if not all(_is_number(v) for v in values):
        raise SchemaError(f"{where}: {kind} pose.covariance holds a value that is not a number")
    return np.asarray(values, dtype=float).reshape(6, 6)


def _decoder(factory: DecoderFactory, schema, kind: str, where: str):
    """The CDR decoder of a ros2msg definition (built once per schema by ``factory``); a
    definition its parser refuses is a one-line SchemaError."""
    with contextlib.redirect_stderr(io.StringIO()):  # the parser also prints its complaint
        try:
            return factory.decoder_for("cdr", schema)
        except Exception as e:  # the parser's exception classes are private
            reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise SchemaError(
                f"{where}: cannot parse the file's definition of {kind} ({reason})"
            ) from None


def _sigma_cov(point_sigma_m) -> np.ndarray:
    sigma = np.broadcast_to(np.asarray(point_sigma_m, dtype=float), (3,))
    return np.diag(sigma**2)


def open_ros2_run(
    path: str | os.PathLike,
    topic: str,
    metadata: RunMetadata | None = None,
    frame: str | None = None,
    point_sigma_m=None,
    recover: bool = False,
    sensor_id: str = "",
    maneuver_topic: str | None = None,
    maneuver_sigmas: tuple[float, float] = DEFAULT_MANEUVER_SIGMAS,
) -> Ros2RunReader:
    """Open a ROS 2 MCAP; ``metadata`` is used when the file has no ``rvops.run`` record.
    ``maneuver_topic``: Vector3Stamped delta-v (module doc), or None."""
    if frame is not None and frame.upper() not in sch.FRAMES:
        raise ConfigError(f"--frame {frame!r}: expected RIC or LVLH")
    if maneuver_topic is not None and maneuver_topic == topic:
        raise ConfigError(f"the manoeuvre topic {maneuver_topic!r} is the measurement topic")
    source = McapSource(path, recover=recover)
    try:
        return Ros2RunReader(
            source, topic, metadata, frame, point_sigma_m, sensor_id, maneuver_topic,
            maneuver_sigmas,
        )  # fmt: skip
    except BaseException:
        source.close()
        raise


class Ros2RunReader(RunReader):
    """RunReader over a ROS 2 topic: ``iter_records`` yields MeasurementRecords, and
    ManeuverRecords from the manoeuvre topic if one is given."""

    def __init__(
        self,
        source: McapSource,
        topic: str,
        default_metadata: RunMetadata | None,
        frame: str | None,
        point_sigma_m,
        sensor_id: str,
        maneuver_topic: str | None = None,
        maneuver_sigmas: tuple[float, float] = DEFAULT_MANEUVER_SIGMAS,
    ):
        self.topic = topic
        self.maneuver_topic = maneuver_topic
        self.maneuver_sigmas = tuple(float(v) for v in maneuver_sigmas)
        self.frame = None if frame is None else frame.upper()
        self.point_sigma_m = point_sigma_m
        self.sensor_id = sensor_id or topic
        super().__init__(source, default_metadata)

    def _check_channels(self) -> None:
        summary = self.source.summary
        if summary is None or self.source.salvage or not summary.channels:
            return  # channels unknown until read: checked per message
        for topic in (self.topic, self.maneuver_topic):
            if topic is None:
                continue
            channels = [c for c in summary.channels.values() if c.topic == topic]
            if not channels:
                present = ", ".join(sorted({c.topic for c in summary.channels.values()}))
                raise MissingTopicError(
                    f"{self.path}: no topic {topic!r} (topics: {present or 'none'})"
                )
            for c in channels:
                self._check_type(summary.schemas.get(c.schema_id), c)

    def _check_type(self, schema, channel) -> str:
        name = "" if schema is None else schema.name
        if schema is not None and schema.encoding != ROS2MSG:
            raise SchemaError(
                f"{self.path} {channel.topic}: the definition of {name or '<unnamed>'!r} is "
                f"{schema.encoding or '<no encoding>'!r}; rvops reads {ROS2MSG} definitions"
            )
        if channel.topic == self.maneuver_topic:
            if channel.message_encoding != "cdr" or name != VECTOR3:
                raise SchemaError(
                    f"{self.path} {channel.topic}: type {name or '<none>'!r} "
                    f"({channel.message_encoding}); a manoeuvre topic carries {VECTOR3}"
                )
            return name
        if channel.message_encoding != "cdr" or name not in SUPPORTED_TYPES:
            raise SchemaError(
                f"{self.path} {channel.topic}: type {name or '<none>'!r} "
                f"({channel.message_encoding}); rvops reads {' or '.join(SUPPORTED_TYPES)}"
            )
        if name == POINT and self.point_sigma_m is None:
            raise ConfigError(
                f"{self.path} {channel.topic}: PointStamped carries no covariance; "
                "give the measurement sigma (point_sigma_m / config)"
            )
        return name

    def _make_summary(self) -> RunSummary:
        counts = topic_counts(self.source)
        start, end = time_span(self.source, self._epoch_ns)
        if counts is None:
            return RunSummary({}, {}, start, end, counts_known=False)
        known = {sch.TOPIC_RELATIVE_POSITION: counts.get(self.topic, 0)}
        if self.maneuver_topic is not None:
            known[sch.TOPIC_MANEUVER] = counts.get(self.maneuver_topic, 0)
        unknown = {t: n for t, n in counts.items() if t not in (self.topic, self.maneuver_topic)}
        return RunSummary(known, unknown, start, end)

    def iter_records(self, topics=None) -> Iterator[MeasurementRecord | ManeuverRecord]:
        """Measurements (and manoeuvres) in header.stamp order.

        Each topic is read in log-time order and its records are sorted by stamp in memory
        (measurements and burns only): stamps that go back along a topic's log (a sensor's
        variable latency) are counted in ``skipped['reordered_stamps']``; an identical record
        at a repeated stamp of its topic is dropped (``skipped['duplicate']``), a different one
        raises TimeOrderError naming both.
        """
        wanted = {self.topic, self.maneuver_topic} - {None}
        if topics is not None:
            if sch.TOPIC_RELATIVE_POSITION not in topics:
                wanted.discard(self.topic)
            if sch.TOPIC_MANEUVER not in topics:
                wanted.discard(self.maneuver_topic)
        if not wanted:
            return
        self.skipped = Counter()
        self.skipped_topics = Counter()
        self.source.loss.messages_read = 0
        seen: set[str] = set()
        read = list(self._read_topics(wanted, seen, count_others=topics is None))
        if self.source.dropped_out_of_order:
            self.skipped["out_of_order"] = self.source.dropped_out_of_order
        if self.maneuver_topic in wanted and self.maneuver_topic not in seen:
            # a salvaged file has no channel list to check the name against beforehand
            present = ", ".join(sorted(seen)) or "none"
            raise MissingTopicError(
                f"{self.path}: no topic {self.maneuver_topic!r} among the messages read "
                f"(topics: {present})"
            )
        last: dict[str, int] = {}
        for stamp, topic, _ in read:
            if stamp < last.get(topic, stamp):
                self.skipped["reordered_stamps"] += 1
            last[topic] = stamp
        read.sort(key=lambda item: item[0])  # stable: equal stamps keep their log order
        previous: dict[str, tuple[int, MeasurementRecord | ManeuverRecord]] = {}
        for stamp, topic, record in read:
            before = previous.get(topic)
            if before is not None and stamp == before[0]:
                if record == before[1]:
                    self.skipped["duplicate"] += 1
                    continue
                raise TimeOrderError(
                    f"{record.record}: a different record at the same header.stamp {stamp} ns "
                    f"as {before[1].record}"
                )
            previous[topic] = (stamp, record)
            self.source.loss.messages_read += 1
            yield record

    def _read_topics(
        self, wanted: set, seen: set, count_others: bool
    ) -> Iterator[tuple[int, str, MeasurementRecord]]:
        """(header.stamp ns, topic, record) of every message on ``wanted``, in log-time order;
        every channel's topic into ``seen``, and, with ``count_others``, the messages of the
        other topics into ``skipped_topics`` (ignored and reported, as the native reader does)."""
        factory = DecoderFactory()
        decoders: dict[int, Callable] = {}  # by schema id: the definition parsed once
        count: Counter = Counter()
        ours = {self.topic, self.maneuver_topic} - {None}

        def want(channel) -> bool:
            seen.add(channel.topic)
            return channel.topic in wanted or (count_others and channel.topic not in ours)

        for schema, channel, message in self.source.iter_raw(want):
            topic = channel.topic
            if topic not in wanted:
                self.skipped["unknown_topic"] += 1
                self.skipped_topics[topic] += 1
                continue
            index = count[topic]
            where = label(self.path, topic, index)
            count[topic] += 1
            kind = self._check_type(schema, channel)
            decode = decoders.get(schema.id)
            if decode is None:
                decode = decoders[schema.id] = _decoder(
                    factory, schema, kind, f"{self.path} {topic}"
                )
            try:
                ros_message = decode(message.data)
            except DAMAGE_ERRORS as e:
                raise SchemaError(
                    f"{where}: cannot decode {kind} ({type(e).__name__}: {e})"
                ) from None
            stamp = _stamp_ns(ros_message, kind, where) or message.log_time
            problem = bounds.record_time_problem(stamp, self._epoch_ns)
            if problem:
                raise TimeOrderError(f"{where}: header.stamp: {problem}")
            t_s = (stamp - self._epoch_ns) / 1e9
            if kind == VECTOR3:
                yield stamp, topic, self._maneuver(ros_message, t_s, index, where)
            else:
                yield stamp, topic, self._measurement(kind, ros_message, t_s, index, where)

    def _maneuver(self, ros_message, t_s: float, index: int, where: str) -> ManeuverRecord:
        dv = _xyz(ros_message, "vector", VECTOR3, where)
        if not np.all(np.isfinite(dv)):
            raise MeasurementError(f"{where}: non-finite delta-v")
        problem = bounds.vector_problem("delta-v", dv, bounds.MAX_DV_MPS, "m/s")
        if problem:
            raise MeasurementError(f"{where}: {problem}")
        frame = frame_from_id(_frame_id(ros_message, VECTOR3, where), where, self.frame)
        mag, point = self.maneuver_sigmas
        return ManeuverRecord(t_s, dv, frame, mag, point, "other", True, None, index, where)

    def _measurement(
        self, kind: str, ros_message, t_s: float, index: int, where: str
    ) -> MeasurementRecord:
        frame = frame_from_id(_frame_id(ros_message, kind, where), where, self.frame)
        if kind == POINT:
            position = _xyz(ros_message, "point", kind, where)
            cov = _sigma_cov(self.point_sigma_m)
        else:
            position = _xyz(ros_message, "pose.pose.position", kind, where)
            full = _pose_covariance(ros_message, kind, where)
            cov = full[:3, :3]
            if not np.any(full) and self.point_sigma_m is not None:
                cov = _sigma_cov(self.point_sigma_m)
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(cov))):
            raise MeasurementError(f"{where}: non-finite position or covariance")
        problem = bounds.vector_problem("position", position, bounds.MAX_DISTANCE_M, "m")
        if problem:
            raise MeasurementError(f"{where}: {problem}")
        try:
            check_record_covariance(cov, where, "covariance_m2")
        except CovarianceError as e:
            raise CovarianceError(f"{e} (position block of pose.covariance)") from None
        return MeasurementRecord(t_s, position, cov, frame, self.sensor_id, index, where)
