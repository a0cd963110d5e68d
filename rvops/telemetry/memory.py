"""Records given in memory (a simulated pass, a trade-study case), validated exactly as the
MCAP reader validates a file (docs/mcap-schema.md), for ``rvops.replay.analyze.analyze_records``."""

from __future__ import annotations

import hashlib
import json
import math
from collections import Counter
from collections.abc import Iterable, Iterator, Sized

from rvops.errors import MeasurementError, SchemaError, TimeOrderError
from rvops.telemetry.bounds import record_time_problem

MEMORY_SOURCE = "<memory>"  # the input name of records analysed in memory


class RecordStream:
    """Records given in memory, checked with the MCAP reader's policies (docs/mcap-schema.md).

    Each record becomes the JSON message ``RunWriter`` would write and goes through the
    reader's own checks: non-finite values -> MeasurementError (JSON has no NaN); the topic's
    JSON Schema -> SchemaError; covariance symmetric positive definite -> CovarianceError
    (``message_to_record``); exact duplicates at one instant dropped and counted in
    ``skipped["duplicate"]``, conflicting ones -> TimeOrderError. Times are quantised to
    integer ns like MCAP log_time. Records must come in non-decreasing time (the unindexed-
    file policy: there is no index to merge by, and silently reordering would hide a producer
    bug); one older than its predecessor -> TimeOrderError. The metadata gets the reader's
    checks too (round trip through the ``rvops.run`` map). Iterating yields records equal to
    what ``open_run`` yields for the same pass written with ``RunWriter``, converted in batches
    as the reader converts them (``batched_records``); once iterated, ``sha256()`` is the hash
    of the metadata map and of the validated messages.
    """

    def __init__(self, metadata, records: Iterable, source: str = MEMORY_SOURCE):
        from rvops.telemetry.records import RunMetadata

        if not isinstance(metadata, RunMetadata):
            raise SchemaError(
                f"{source}: metadata is a {type(metadata).__name__}, expected a RunMetadata"
            )
        run_map = metadata.to_mcap()
        self.metadata = RunMetadata.from_mcap(run_map, source)
        self.source = source
        self.skipped: Counter = Counter()
        self.total = len(records) if isinstance(records, Sized) else None
        self._records = records
        self._hash = hashlib.sha256(json.dumps(run_map, sort_keys=True).encode())

    def sha256(self) -> str:
        """Hash of the metadata and of every record validated so far (hex)."""
        return self._hash.hexdigest()

    def __iter__(self) -> Iterator:
        from rvops.telemetry.messages import batched_records

        return batched_records(self._messages())

    def _messages(self) -> Iterator[tuple]:
        """(topic, msg, t_s, index, where) of every validated, non-duplicate record."""
        from rvops.telemetry.mcap_io import Deduplicator
        from rvops.telemetry.messages import label

        epoch_ns = self.metadata.epoch_ns
        index: Counter = Counter()
        dedupe = Deduplicator()  # the reader's duplicate policy, on the same messages
        previous: tuple[int, str] | None = None  # (log_time, label) of the last record
        for n, rec in enumerate(self._records):
            topic = _record_topic(rec, f"{self.source} record #{n}")
            where = label(self.source, topic, index[topic])
            index[topic] += 1
            log_time = _record_log_time(rec, epoch_ns, where)
            if previous is not None and log_time < previous[0]:
                raise TimeOrderError(
                    f"{where}: t_s = {rec.t_s} s goes back before {previous[1]} at "
                    f"{(previous[0] - epoch_ns) / 1e9} s (records must be in time order)"
                )
            previous = (log_time, where)
            t_s = (log_time - epoch_ns) / 1e9
            msg, data = self._message(topic, rec, t_s, where)
            if dedupe.is_duplicate(topic, log_time, msg, where):
                self.skipped["duplicate"] += 1
                continue
            self._hash.update(f"{topic} {log_time} ".encode() + data + b"\n")
            yield topic, msg, t_s, index[topic] - 1, where

    def _message(self, topic: str, rec, t_s: float, where: str) -> tuple[dict, bytes]:
        """The validated message of ``rec`` and its JSON bytes (as RunWriter writes them)."""
        from rvops.telemetry import schema as sch
        from rvops.telemetry.messages import record_to_message

        msg = {"schema_version": self.metadata.schema_version, "t_s": t_s}
        msg |= record_to_message(rec)
        try:
            data = json.dumps(msg, allow_nan=False, separators=(",", ":")).encode()
        except ValueError:
            bad = ", ".join(k for k, v in msg.items() if not _all_finite(v))
            raise MeasurementError(f"{where}: non-finite value in {bad or 'the record'}") from None
        sch.validate_message(topic, msg, where)
        return msg, data


def _record_topic(rec, where: str) -> str:
    from rvops.telemetry.messages import record_topic

    try:
        return record_topic(rec)
    except KeyError:
        raise SchemaError(f"{where}: a {type(rec).__name__} is not an rvops record") from None


def _record_log_time(rec, epoch_ns: int, where: str) -> int:
    """MCAP log_time (int ns) of a record, with the writer's checks."""
    from rvops.telemetry.messages import log_time_ns

    try:
        t = float(rec.t_s)
    except (TypeError, ValueError):
        raise SchemaError(f"{where}: t_s {rec.t_s!r} is not a number") from None
    if not math.isfinite(t):
        raise MeasurementError(f"{where}: non-finite value in t_s ({t})")
    log_time = log_time_ns(epoch_ns, t)
    problem = record_time_problem(log_time, epoch_ns)
    if problem:
        raise TimeOrderError(f"{where}: {problem}")
    return log_time


def _all_finite(value) -> bool:
    if isinstance(value, dict):
        return all(_all_finite(v) for v in value.values())
    if isinstance(value, list):
        return all(_all_finite(v) for v in value)
    return not isinstance(value, float) or math.isfinite(value)
