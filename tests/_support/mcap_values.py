"""Value-level damage to an MCAP pass: the file's structure stays valid, one or more messages
carry bad content (a wrong value or type, a missing or extra key, another schema version, a
shifted log time or t_s, a duplicate, an unparsable body, a broken covariance, a dropped
topic). For the value fuzz test; ``mcap_damage`` breaks bytes instead.

A pass is a list of ``Message`` (topic, log_time ns, message dict, raw body or None);
``write`` puts one into a file with plain ``mcap`` calls and rvops's schemas, as another
writer would.
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, Writer

from rvops.telemetry import schema as sch
from rvops.telemetry.messages import log_time_ns, record_to_message, record_topic
from rvops.telemetry.records import RunMetadata


@dataclass
class Message:
    topic: str
    log_time: int
    msg: dict
    raw: bytes | None = None  # the body as written, instead of the JSON of msg


def messages_of(records, metadata: RunMetadata) -> list[Message]:
    """The messages RunWriter writes for ``records``."""
    out = []
    for rec in records:
        log_time = log_time_ns(metadata.epoch_ns, rec.t_s)
        t_s = (log_time - metadata.epoch_ns) / 1e9
        msg = {"schema_version": sch.SCHEMA_VERSION, "t_s": t_s, **record_to_message(rec)}
        out.append(Message(record_topic(rec), log_time, msg))
    return out


def write(path: Path, metadata: RunMetadata, messages: list[Message]) -> Path:
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=2048, compression=CompressionType.ZSTD)
        w.start(profile="", library="value-fuzz")
        w.add_metadata(sch.METADATA_NAME, metadata.to_mcap())
        channels = {}
        for topic in sch.TOPICS:
            sid = w.register_schema(
                name=sch.schema_name(topic), encoding=sch.SCHEMA_ENCODING,
                data=sch.schema_text(topic).encode(),
            )  # fmt: skip
            channels[topic] = w.register_channel(topic, sch.MESSAGE_ENCODING, sid)
        for seq, m in enumerate(messages):
            data = m.raw if m.raw is not None else json.dumps(m.msg).encode()
            log_time = min(max(m.log_time, 0), 2**64 - 1)
            w.add_message(channels[m.topic], log_time, data, log_time, sequence=seq)
        w.finish()
    return path


# Values a message may carry instead of a good one: non-finite and extreme numbers, numbers
# no float holds, other JSON types, empty and huge strings.
BAD_VALUES = (
    float("nan"), float("inf"), -float("inf"), 1e300, -1e300, 1e-320, -0.0, 0.0, 1e9, -1e9,
    2**70, -(2**70), 10**400, "1", "RIC", "", "x" * 10_000, True, False, None, [], {}, [1.0],
    [[1.0]],
)  # fmt: skip
BAD_VERSIONS = ("1.1", "2.0", "0.9", "", 1.0, None, ["1.0"], {"v": "1.0"})
LOG_TIME_SHIFTS_NS = (-(10**10), -1, 1, 10**15)
T_S_SHIFTS = (1e-9, 1e-6, 1.0, -5.0, 1e12)
KINDS = (
    "value", "value", "value", "drop_key", "add_key", "version", "t_s", "log_time",
    "duplicate", "conflicting_duplicate", "reorder", "covariance", "body", "drop_topic",
    "frame", "values",
)  # fmt: skip


def _paths(obj, path=()):
    """The paths of every value inside obj (keys and list indices)."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield path + (k,)
            yield from _paths(v, path + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield path + (i,)
            yield from _paths(v, path + (i,))


def _set(obj, path, value) -> None:
    for p in path[:-1]:
        obj = obj[p]
    obj[path[-1]] = value


def _bad_value(msg: dict, rng) -> None:
    _set(msg, rng.choice(list(_paths(msg))), copy.deepcopy(rng.choice(BAD_VALUES)))


def mutate(messages: list[Message], rng, epoch_ns: int) -> str:
    """One random value-level damage (KINDS) to ``messages`` of a run starting at
    ``epoch_ns``, in place; returns its kind. A shifted log time keeps t_s consistent with it
    (else the t_s check fires first)."""
    kind = rng.choice(KINDS)
    i = rng.randrange(len(messages))
    m = messages[i]
    if kind == "value":
        _bad_value(m.msg, rng)
    elif kind == "values":
        for _ in range(5):
            _bad_value(rng.choice(messages).msg, rng)
    elif kind == "drop_key":
        del m.msg[rng.choice(list(m.msg))]
    elif kind == "add_key":
        key = rng.choice(["extra", "sigma_m", "covariance_m2", "data", "executed_dv_mps"])
        m.msg[key] = copy.deepcopy(rng.choice(BAD_VALUES))
    elif kind == "version":
        m.msg["schema_version"] = copy.deepcopy(rng.choice(BAD_VERSIONS))
    elif kind == "t_s":
        m.msg["t_s"] += rng.choice(T_S_SHIFTS)
    elif kind == "log_time":
        m.log_time += rng.choice([*LOG_TIME_SHIFTS_NS, -m.log_time, 2**63 - 1 - m.log_time])
        m.msg["t_s"] = (m.log_time - epoch_ns) / 1e9
    elif kind == "duplicate":
        messages.insert(i + 1, copy.deepcopy(m))
    elif kind == "conflicting_duplicate":
        twin = copy.deepcopy(m)
        floats = [p for p in _paths(twin.msg) if p[0] != "t_s" and _is_float(twin.msg, p)]
        if floats:
            _set(twin.msg, rng.choice(floats), 123.456)
        messages.insert(i + 1, twin)
    elif kind == "reorder":
        j = min(i + rng.randrange(1, 5), len(messages) - 1)
        messages[i], messages[j] = messages[j], messages[i]
    elif kind == "covariance":
        key = next((k for k in ("covariance_m2", "P") if k in m.msg), None)
        if key is not None:
            cov = m.msg[key]
            k = rng.randrange(len(cov))
            cov[k] = rng.choice([-1.0, 0.0, 1e20, 1.5 * cov[k], -cov[k], 1e-300])
    elif kind == "body":
        data = json.dumps(m.msg).encode()
        m.raw = rng.choice([
            data[: rng.randrange(len(data))], b"\xff\xfe" + data, b"[]", b"1", b"null", b"{}",
            data.replace(b"1", b"NaN", 1), b"[" * 5000, data + b"garbage",
            data.replace(b'"', b"'"),
        ])  # fmt: skip
    elif kind == "drop_topic":
        topic = rng.choice(list(sch.TOPICS))
        messages[:] = [x for x in messages if x.topic != topic]
    elif kind == "frame" and "frame" in m.msg:
        m.msg["frame"] = rng.choice(["ECI", "ric", "", "LVLH", 1])
    return kind


def _is_float(obj, path) -> bool:
    for p in path:
        obj = obj[p]
    return isinstance(obj, float)
