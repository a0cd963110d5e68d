"""rvops records <-> the JSON messages of the MCAP layout (docs/mcap-schema.md): topics,
conversion both ways with each record's checks, the batched covariance check, and the strict
JSON decoding of a message."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
import orjson

from rvops.errors import CovarianceError, MeasurementError, RvopsError, SchemaError
from rvops.linalg import check_covariance
from rvops.telemetry import bounds
from rvops.telemetry import schema as sch
from rvops.telemetry.records import (
    EventRecord,
    ManeuverRecord,
    MeasurementRecord,
    OnboardEstimateRecord,
    Record,
    TruthRecord,
)

READ_BATCH = 512  # messages converted (and their covariances checked) together


def label(path: Path | str, topic: str, index: int) -> str:
    """Human label of a record for error messages: 'run.mcap /rvops/truth #12'."""
    return f"{path} {topic} #{index}"


def log_time_ns(epoch_ns: int, t_s: float) -> int:
    """MCAP log_time (int ns) of ``t_s`` seconds after the run epoch."""
    return int(epoch_ns) + int(round(float(t_s) * 1e9))


# ---------------------------------------------------------------- record <-> message


def _flat(a) -> list[float]:
    return [float(v) for v in np.asarray(a, dtype=float).ravel()]


def record_topic(record: Record) -> str:
    return _TOPIC_OF[type(record)]


def record_to_message(record: Record) -> dict:
    """The JSON message (without schema_version/t_s) for ``record``."""
    if isinstance(record, MeasurementRecord):
        return {
            "position_m": _flat(record.position_m),
            "covariance_m2": _flat(record.covariance_m2),
            "frame": record.frame,
            "sensor_id": record.sensor_id,
        }
    if isinstance(record, ManeuverRecord):
        out = {
            "dv_mps": _flat(record.dv_mps),
            "frame": record.frame,
            "magnitude_sigma_frac": float(record.magnitude_sigma_frac),
            "pointing_sigma_rad": float(record.pointing_sigma_rad),
            "kind": record.kind,
            "executed": bool(record.executed),
        }
        if record.executed_dv_mps is not None:
            out["executed_dv_mps"] = _flat(record.executed_dv_mps)
        return out
    if isinstance(record, TruthRecord):
        return {"state": _flat(record.state), "frame": record.frame}
    if isinstance(record, OnboardEstimateRecord):
        return {"x": _flat(record.x), "P": _flat(record.P), "frame": record.frame}
    if isinstance(record, EventRecord):
        out = {"kind": record.kind, "text": record.text}
        if record.data:
            out["data"] = dict(record.data)
        return out
    raise TypeError(f"not an rvops record: {type(record).__name__}")


def check_record_covariance(cov, where: str, name: str, dim: int = 3) -> np.ndarray:
    """A record's covariance (row-major list or array): of physical size (``bounds``: checked
    first, so that the definiteness test cannot overflow), then ``linalg.check_covariance``,
    then, for a position fix (dim 3), no principal sigma at or below ``bounds.MIN_SIGMA_M``."""
    problem = bounds.covariance_problem(name, np.ravel(cov).tolist(), dim, _limits(dim))
    if problem:
        raise CovarianceError(f"{where}: {problem}")
    checked = check_covariance(np.reshape(cov, (dim, dim)), where, name, dim=dim)
    if dim == 3 and not above_sigma_floor(checked[None]):
        lam = np.linalg.eigvalsh(checked)
        smallest = math.sqrt(max(float(lam[0]), 0.0))
        if smallest <= bounds.MIN_SIGMA_M:
            raise CovarianceError(
                f"{where}: {name} has a principal sigma of {smallest:.3g} m, not above "
                f"{bounds.MIN_SIGMA_M:g} m (no relative-navigation sensor measures a position "
                "that precisely)"
            )
        raise CovarianceError(
            f"{where}: {name} has principal sigmas from {smallest:.3g} m to "
            f"{math.sqrt(float(lam[-1])):.3g} m, the smallest not above {bounds.MIN_SIGMA_RATIO:g}"
            " x sqrt(trace) (so ill-conditioned that the filter's update would lose the "
            "covariance's positive definiteness)"
        )
    return checked


def above_sigma_floor(covs: np.ndarray) -> bool:
    """Has each of the symmetric (n, 3, 3) position covariances every principal sigma above
    ``bounds.MIN_SIGMA_M`` and above ``bounds.MIN_SIGMA_RATIO`` sqrt(trace) (C - floor I
    positive definite: its Cholesky factorisation succeeds)? The one test of the floor, for a
    reader's batch and for one record."""
    trace = np.trace(covs, axis1=-2, axis2=-1)
    floor = np.maximum(bounds.MIN_SIGMA_M**2, bounds.MIN_SIGMA_RATIO**2 * trace)
    try:
        np.linalg.cholesky(covs - floor[:, None, None] * np.eye(3))
    except np.linalg.LinAlgError:
        return False
    return True


def _limits(dim: int) -> list[float]:
    return [bounds.MAX_SIGMA_M] * 3 if dim == 3 else bounds.state_limits(dim)


def message_to_record(
    topic: str, msg: dict, t_s: float, index: int, where: str, check: bool = True
) -> Record:
    """Typed record from a schema-valid message; checks its values (MeasurementError) and,
    unless ``check`` is False (``messages_to_records`` checks a batch's covariances
    together), its covariance (CovarianceError), against ``bounds``."""
    problem = bounds.message_problem(topic, msg)
    if problem:
        raise MeasurementError(f"{where}: {problem}")
    if topic == sch.TOPIC_RELATIVE_POSITION:
        if "covariance_m2" in msg:
            cov = msg["covariance_m2"]
            if check:
                check_record_covariance(cov, where, "covariance_m2")
        else:
            cov = np.diag(np.square(msg["sigma_m"]))
        return MeasurementRecord(
            t_s, msg["position_m"], cov, msg["frame"], msg["sensor_id"], index, where
        )
    if topic == sch.TOPIC_MANEUVER:
        return ManeuverRecord(
            t_s,
            msg["dv_mps"],
            msg["frame"],
            msg["magnitude_sigma_frac"],
            msg["pointing_sigma_rad"],
            msg["kind"],
            msg["executed"],
            msg.get("executed_dv_mps"),
            index,
            where,
        )
    if topic == sch.TOPIC_TRUTH:
        return TruthRecord(t_s, msg["state"], msg["frame"], index, where)
    if topic == sch.TOPIC_ONBOARD_ESTIMATE:
        rec = OnboardEstimateRecord(t_s, msg["x"], msg["P"], msg["frame"], index, where)
        if check:
            check_record_covariance(rec.P, where, "P", dim=6)
        return rec
    return EventRecord(t_s, msg["kind"], msg["text"], dict(msg.get("data", {})), index, where)


# Messages converted together by the reader: their covariances are checked in one call per kind.


def record_covariance(rec: Record) -> tuple[np.ndarray, str, int] | None:
    """(covariance, name, dim) of a record whose covariance the reader checks, else None."""
    if isinstance(rec, MeasurementRecord):
        return rec.covariance_m2, "covariance_m2", 3
    if isinstance(rec, OnboardEstimateRecord):
        return rec.P, "P", 6
    return None


def check_record_covariances(records: list[Record]) -> None:
    """The covariance check of ``message_to_record`` for many records (``check_covariances``,
    each record labelled by its own ``record``)."""
    check_covariances(
        [(*c, rec.record) for rec in records if (c := record_covariance(rec)) is not None]
    )


def check_covariances(items: list[tuple[np.ndarray, str, int, str]]) -> None:
    """``check_record_covariance`` of many (covariance, name, dim, label) items: one batched
    ``check_covariance`` per kind; on a failure the items are checked one by one, in order,
    so the error is the one the first offending item raises alone."""
    try:
        for name, dim in (("covariance_m2", 3), ("P", 6)):
            covs = [item[0] for item in items if item[1] == name]
            if covs:
                stack = np.stack(covs)
                _check_sizes(stack, dim)
                checked = check_covariance(stack, "reader batch", name, dim=dim, batched=True)
                if dim == 3 and not above_sigma_floor(checked):
                    raise CovarianceError("reader batch: a sigma at or below the floor")
    except CovarianceError:
        for cov, name, dim, where in items:
            check_record_covariance(cov, where, name, dim=dim)
        raise


def _check_sizes(covs: np.ndarray, dim: int) -> None:
    """CovarianceError when any of (n, dim, dim) is beyond ``bounds`` (vectorised; the caller
    then finds the first offender with ``check_record_covariance``)."""
    if not np.all(covariance_sizes_ok(covs, _limits(dim))):
        raise CovarianceError("reader batch: a covariance beyond its physical bounds")


def covariance_sizes_ok(covs: np.ndarray, sigma_limits) -> np.ndarray:
    """(n,) bool: the (n, dim, dim) covariances within ``bounds.covariance_problem``'s sizes
    (NaN fails), as whole arrays; a False row may still pass that exact check."""
    limits = np.square(sigma_limits)
    variances = np.diagonal(covs, axis1=1, axis2=2)
    return (variances <= limits).all(1) & (np.abs(covs) <= limits.max()).all((1, 2))


def batched_records(items: Iterable[tuple[str, dict, float, int, str]]) -> Iterator[Record]:
    """``messages_to_records`` of a stream of (topic, msg, t_s, index, where) items, READ_BATCH
    at a time (the covariances of a batch checked in one call). Whatever fails first in the
    stream's order is what raises: an error producing an item comes after the bad covariance
    of an earlier item still pending."""
    pending: list = []
    try:
        for item in items:
            pending.append(item)
            if len(pending) >= READ_BATCH:
                batch, pending = pending, []
                yield from messages_to_records(batch)
    except Exception:
        batch, pending = pending, []
        yield from messages_to_records(batch)  # an earlier bad record is reported first
        raise
    yield from messages_to_records(pending)


def messages_to_records(items: list[tuple[str, dict, float, int, str]]) -> list[Record]:
    """``message_to_record`` of (topic, msg, t_s, index, where) items with their covariances
    checked together (``check_record_covariances``); whatever fails first, in record order,
    is what raises."""
    records: list[Record] = []
    try:
        for topic, msg, t_s, index, where in items:
            records.append(message_to_record(topic, msg, t_s, index, where, check=False))
    except RvopsError:
        check_record_covariances(records)  # an earlier record's bad covariance comes first
        raise
    check_record_covariances(records)
    return records


_TOPIC_OF = {
    MeasurementRecord: sch.TOPIC_RELATIVE_POSITION,
    ManeuverRecord: sch.TOPIC_MANEUVER,
    TruthRecord: sch.TOPIC_TRUTH,
    OnboardEstimateRecord: sch.TOPIC_ONBOARD_ESTIMATE,
    EventRecord: sch.TOPIC_EVENT,
}


class _NonFinite(ValueError):
    pass


# Digits of the largest integer a message may hold: past 1e300 a float cannot hold it (and
# Python refuses to parse integers over 4300 digits at all).
MAX_INTEGER_DIGITS = 300


def _reject_constant(name: str):
    raise _NonFinite(f"non-finite value {name}")


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise _NonFinite(f"number {text} overflows to infinity")
    return value


def _bounded_int(text: str) -> int:
    digits = len(text.lstrip("-"))
    if digits > MAX_INTEGER_DIGITS:
        raise _NonFinite(f"integer with {digits} digits (more than {MAX_INTEGER_DIGITS})")
    return int(text)


_DECODER = json.JSONDecoder(
    parse_constant=_reject_constant, parse_float=_finite_float, parse_int=_bounded_int
)


def decode_json(data: bytes, where: str) -> object:
    """json.loads that rejects NaN/Infinity and numbers no float holds (MeasurementError), bad
    or too deeply nested JSON (SchemaError).

    orjson first (4x faster than the stdlib decoder on these messages, and it rejects NaN,
    Infinity, numbers that overflow, integers past 64 bits, invalid UTF-8 and deep nesting
    itself); what it refuses goes through the stdlib decoder, whose verdict and message are
    the reader's."""
    try:
        return orjson.loads(data)
    except orjson.JSONDecodeError:
        pass
    try:
        return _DECODER.decode(data.decode("utf-8"))
    except _NonFinite as e:
        raise MeasurementError(f"{where}: {e} in the message") from None
    except RecursionError:
        raise SchemaError(f"{where}: message is nested too deeply to be a record") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise SchemaError(f"{where}: message is not valid UTF-8 JSON ({e})") from None
