"""Streaming read and write of rvops runs in MCAP (layout: docs/mcap-schema.md).

``RunWriter`` writes zstd-chunked MCAP under a temporary name and renames it when closed
without error. ``open_run`` returns a ``RunReader`` whose ``iter_records`` yields typed records
in log-time order without loading the file, validating every message against its schema.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, Writer

from rvops.atomic import atomic_path
from rvops.errors import (
    CovarianceError,
    MeasurementError,
    RvopsError,
    SchemaError,
    TimeOrderError,
)
from rvops.telemetry import bounds
from rvops.telemetry import schema as sch
from rvops.telemetry.mcap_bytes import write_data_section_crc
from rvops.telemetry.mcap_source import LossReport, McapSource, topic_counts
from rvops.telemetry.messages import (
    READ_BATCH,
    batched_records,
    check_covariances,
    decode_json,
    label,
    log_time_ns,
    record_covariance,
    record_to_message,
    record_topic,
)
from rvops.telemetry.records import (
    Record,
    RunMetadata,
)

T_S_TOLERANCE_S = 1e-6  # |t_s - (log_time - epoch)/1e9| allowed: float t_s vs integer-ns log_time
LIBRARY = "rvops"


# ---------------------------------------------------------------- writer


class RunWriter:
    """Streaming writer of one run. Use as a context manager::

        with RunWriter("run.mcap", metadata) as w:
            w.write(MeasurementRecord(...))

    The file appears under its final name only when the block ends without an exception.
    ``t_s`` is quantised to integer nanoseconds (log_time); the message's t_s is the quantised value.
    Every record gets the reader's checks (a file the reader would refuse is not written): the
    schema and the physical bounds as it is written, its covariance with the next READ_BATCH
    (``check_covariances``, as the reader checks them) or when the block ends.
    """

    def __init__(
        self, path: str | os.PathLike, metadata: RunMetadata, chunk_size: int = 1024 * 1024
    ):
        self.path = Path(path)
        self.metadata = metadata
        self._epoch_ns = metadata.epoch_ns
        self._chunk_size = chunk_size
        self._stack = contextlib.ExitStack()
        self._channels: dict[str, int] = {}
        self._sequence: Counter = Counter()
        self._writer: Writer | None = None
        self._unchecked: list[tuple] = []  # (covariance, name, dim, label) written, not checked

    def __enter__(self) -> RunWriter:
        self._tmp = self._stack.enter_context(atomic_path(self.path))
        self._stream = self._stack.enter_context(open(self._tmp, "wb"))
        self._writer = Writer(
            self._stream, chunk_size=self._chunk_size, compression=CompressionType.ZSTD
        )
        self._writer.start(profile="", library=LIBRARY)
        # Metadata first, outside any chunk, so a truncated file still carries it (salvage).
        self._writer.add_metadata(sch.METADATA_NAME, self.metadata.to_mcap())
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        if exc_type is None:
            try:
                self._check_covariances()
                self._writer.finish()
                self._stream.close()
                write_data_section_crc(self._tmp)
            except BaseException as e:
                self._stack.__exit__(type(e), e, e.__traceback__)
                raise
        return self._stack.__exit__(exc_type, exc, tb)

    def _channel(self, topic: str) -> int:
        if topic not in self._channels:
            schema_id = self._writer.register_schema(
                name=sch.schema_name(topic),
                encoding=sch.SCHEMA_ENCODING,
                data=sch.schema_text(topic).encode(),
            )
            self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding=sch.MESSAGE_ENCODING, schema_id=schema_id
            )
        return self._channels[topic]

    def write(self, record: Record) -> None:
        """Write any rvops record on its topic (validated first: a file the reader would
        refuse is not written; an earlier record's bad covariance is reported first)."""
        if self._writer is None:
            raise RuntimeError("RunWriter must be used as a context manager (with RunWriter(...))")
        topic = record_topic(record)
        log_time = log_time_ns(self._epoch_ns, record.t_s)
        where = f"{self.path} {topic} record at t = {record.t_s} s"
        try:
            data = self._message_bytes(record, topic, log_time, where)
        except RvopsError:
            self._check_covariances()
            raise
        covariance = record_covariance(record)
        if covariance is not None:
            self._unchecked.append((*covariance, where))
            if len(self._unchecked) >= READ_BATCH:
                self._check_covariances()
        seq = self._sequence[topic]
        self._sequence[topic] += 1
        self._writer.add_message(
            channel_id=self._channel(topic),
            log_time=log_time,
            data=data,
            publish_time=log_time,
            sequence=seq,
        )

    def _message_bytes(self, record: Record, topic: str, log_time: int, where: str) -> bytes:
        """The JSON message of ``record``, if its time, schema and bounds are the reader's."""
        problem = bounds.record_time_problem(log_time, self._epoch_ns)
        if problem:
            raise TimeOrderError(f"{where}: {problem}")
        msg = {
            "schema_version": sch.SCHEMA_VERSION,
            "t_s": (log_time - self._epoch_ns) / 1e9,
            **record_to_message(record),
        }
        try:
            data = json.dumps(msg, allow_nan=False, separators=(",", ":")).encode()
        except ValueError:
            raise MeasurementError(f"{where}: non-finite value, not written") from None
        sch.validate_message(topic, msg, where)
        problem = bounds.message_problem(topic, msg)  # what the reader would refuse
        if problem:
            raise MeasurementError(f"{where}: {problem}, not written")
        return data

    def _check_covariances(self) -> None:
        """The reader's covariance checks of the records written since the last call (an
        error discards the file: it only appears when the block ends without one)."""
        items, self._unchecked = self._unchecked, []
        try:
            check_covariances(items)
        except CovarianceError as e:
            raise CovarianceError(f"{e}, not written") from None


# ---------------------------------------------------------------- reader


@dataclass(frozen=True)
class RunSummary:
    """Counts from the file's summary (no message is read). Times in s since the run epoch."""

    message_counts: dict[str, int]  # rvops topics only
    unknown_topics: dict[str, int]  # other topics (ignored by the reader)
    start_time_s: float | None
    end_time_s: float | None
    counts_known: bool = True  # False for salvaged files and summaries without counts/channels


def time_span(source: McapSource, epoch_ns: int) -> tuple[float | None, float | None]:
    """First and last log_time in s since the epoch, from the summary statistics."""
    stats = None if source.summary is None or source.salvage else source.summary.statistics
    if stats is None or stats.message_count == 0:
        return None, None
    return (stats.message_start_time - epoch_ns) / 1e9, (stats.message_end_time - epoch_ns) / 1e9


def open_run(
    path: str | os.PathLike, recover: bool = False, default_metadata: RunMetadata | None = None
) -> RunReader:
    """Open an rvops MCAP for streaming reading.

    ``recover``: salvage what is readable from a truncated or corrupt file (see ``.loss``).
    ``default_metadata``: run parameters to use when the file has no ``rvops.run`` record.
    Raises McapFormatError / SchemaError / TimeOrderError with a one-line message.
    """
    return RunReader(McapSource(path, recover=recover), default_metadata)


class RunReader:
    def __init__(self, source: McapSource, default_metadata: RunMetadata | None = None):
        self.source = source
        self.path = source.path
        self.skipped: Counter = Counter()  # reason -> messages dropped in the last iteration
        self.skipped_topics: Counter = Counter()  # unknown topic -> messages ignored
        try:
            self.metadata = self._find_metadata(default_metadata)
            self._epoch_ns = self.metadata.epoch_ns
            source.epoch_ns = self._epoch_ns
            self._check_channels()
            self.summary = self._make_summary()
        except BaseException:
            source.close()
            raise

    def __enter__(self) -> RunReader:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self.source.close()

    @property
    def loss(self) -> LossReport:
        return self.source.loss

    @property
    def reordered(self) -> int:
        """Messages that were stored out of log-time order and were merged into order."""
        return self.source.reordered

    def _find_metadata(self, default: RunMetadata | None) -> RunMetadata:
        found = [m for m in self.source.metadata_records if m.name == sch.METADATA_NAME]
        if len(found) > 1:
            raise SchemaError(
                f"{self.path}: {len(found)} '{sch.METADATA_NAME}' metadata records, expected one"
            )
        if found:
            return RunMetadata.from_mcap(dict(found[0].metadata), str(self.path))
        if default is not None:
            return default
        raise SchemaError(
            f"{self.path}: no '{sch.METADATA_NAME}' metadata record; give the run "
            "parameters with --config"
        )

    def _check_channels(self) -> None:
        summary = self.source.summary
        if summary is None or self.source.salvage:
            return  # checked per channel while reading
        for ch in summary.channels.values():
            self._check_channel(ch, summary.schemas.get(ch.schema_id))

    def _check_channel(self, channel, schema) -> None:
        if channel.topic not in sch.TOPICS:
            return
        if channel.message_encoding != sch.MESSAGE_ENCODING:
            raise SchemaError(
                f"{self.path} {channel.topic}: message encoding "
                f"{channel.message_encoding!r}, expected 'json'"
            )
        if schema is not None and schema.encoding not in (sch.SCHEMA_ENCODING, ""):
            raise SchemaError(
                f"{self.path} {channel.topic}: schema encoding {schema.encoding!r}, "
                "expected 'jsonschema'"
            )

    def _make_summary(self) -> RunSummary:
        counts = topic_counts(self.source)
        start, end = time_span(self.source, self._epoch_ns)
        if counts is None:
            return RunSummary({}, {}, start, end, counts_known=False)
        known = {t: counts[t] for t in sch.TOPICS if t in counts}
        unknown = {t: n for t, n in counts.items() if t not in sch.TOPICS}
        return RunSummary(known, unknown, start, end)

    def iter_records(self, topics: Iterable[str] | None = None) -> Iterator[Record]:
        """Records of ``topics`` (default: all rvops topics) in log-time order, streaming.

        Exact duplicates are dropped and counted in ``skipped['duplicate']``; conflicting
        records at one instant raise TimeOrderError; unknown topics are counted in
        ``skipped_topics`` (when ``topics`` is None). Messages are converted in batches
        (``batched_records``: the covariances of a batch checked in one call); the error raised
        is still the one of the first bad message in log-time order.
        """
        return batched_records(self._iter_messages(topics))

    def _iter_messages(self, topics: Iterable[str] | None) -> Iterator[tuple]:
        """(topic, msg, t_s, index, where) of every decoded, schema-valid, non-duplicate
        message (``iter_records`` converts them)."""
        wanted = set(sch.TOPICS) if topics is None else set(topics)
        unknown = [t for t in wanted if t not in sch.TOPICS]
        if unknown:
            raise ValueError(f"not rvops topics: {unknown}")
        count_unknown = topics is None
        self.skipped.clear()
        self.skipped_topics.clear()
        self.source.loss.messages_read = 0
        index: Counter = Counter()
        checked: set[int] = set()
        dedupe = Deduplicator()

        def want(channel) -> bool:
            return channel.topic in wanted or (count_unknown and channel.topic not in sch.TOPICS)

        for schema, channel, message in self.source.iter_raw(want):
            topic = channel.topic
            if topic not in sch.TOPICS:
                self.skipped["unknown_topic"] += 1
                self.skipped_topics[topic] += 1
                continue
            if channel.id not in checked:
                self._check_channel(channel, schema)
                checked.add(channel.id)
            i = index[topic]
            index[topic] += 1
            where = label(self.path, topic, i)
            problem = bounds.record_time_problem(message.log_time, self._epoch_ns)
            if problem:
                raise TimeOrderError(f"{where}: {problem}")
            msg = self._decode(topic, message, where)
            if dedupe.is_duplicate(topic, message.log_time, msg, where):
                self.skipped["duplicate"] += 1
                continue
            self.source.loss.messages_read += 1
            yield (topic, msg, (message.log_time - self._epoch_ns) / 1e9, i, where)
        if self.source.dropped_out_of_order:
            self.skipped["out_of_order"] = self.source.dropped_out_of_order

    def _decode(self, topic: str, message, where: str) -> dict:
        msg = decode_json(message.data, where)
        if not isinstance(msg, dict):
            raise SchemaError(
                f"{where}: message is a JSON {type(msg).__name__}, expected an object"
            )
        sch.check_version(msg.get("schema_version"), where)
        if msg["schema_version"] != self.metadata.schema_version:
            raise SchemaError(
                f"{where}: schema_version {msg['schema_version']!r} differs from the "
                f"file's {self.metadata.schema_version!r}"
            )
        sch.validate_message(topic, msg, where)
        t_log = (message.log_time - self._epoch_ns) / 1e9
        if not math.isclose(msg["t_s"], t_log, rel_tol=0.0, abs_tol=T_S_TOLERANCE_S):
            raise TimeOrderError(
                f"{where}: t_s = {msg['t_s']} s disagrees with log_time "
                f"{message.log_time} ns (= {t_log} s after the run epoch)"
            )
        return msg


class Deduplicator:
    """Tracks the messages at the current log_time (input arrives in log-time order)."""

    def __init__(self):
        self._time = None
        self._seen: dict = {}

    @staticmethod
    def _key(topic: str, msg: dict):
        if topic == sch.TOPIC_RELATIVE_POSITION:
            return topic, msg["sensor_id"]
        if topic == sch.TOPIC_EVENT:  # several different events may share an instant
            return topic, json.dumps(msg, sort_keys=True)
        return topic

    def is_duplicate(self, topic: str, log_time: int, msg: dict, where: str) -> bool:
        if log_time != self._time:
            self._time, self._seen = log_time, {}
        key = self._key(topic, msg)
        if key not in self._seen:
            self._seen[key] = (msg, where)
            return False
        first, first_where = self._seen[key]
        if first == msg:
            return True
        raise TimeOrderError(
            f"{where}: a different record on the same topic at the same log_time "
            f"{log_time} ns as {first_where}"
        )
