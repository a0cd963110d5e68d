"""RunWriter / open_run: round trip, order and duplicate policy, damaged and invalid inputs."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer

from rvops.errors import (
    CovarianceError,
    McapFormatError,
    MeasurementError,
    SchemaError,
    TimeOrderError,
)
from rvops.telemetry import schema as sch
from rvops.telemetry.mcap_io import RunWriter, open_run
from rvops.telemetry.messages import READ_BATCH
from rvops.telemetry.records import MeasurementRecord

EPOCH_NS = 1893456000 * 10**9  # 2030-01-01T00:00:00Z
SMALL_CHUNK_B = 2048  # several chunks for a few dozen records, so chunk damage is local


def write_run(path: Path, metadata, records, chunk_size=1024 * 1024) -> Path:
    with RunWriter(path, metadata, chunk_size=chunk_size) as w:
        for r in records:
            w.write(r)
    return path


def read_all(path, **kw):
    with open_run(path, **kw) as run:
        return list(run.iter_records()), run


def meas_msg(t_s: float, **over) -> dict:
    msg = {
        "schema_version": "1.0",
        "t_s": t_s,
        "position_m": [1.0, 2.0, 3.0],
        "sigma_m": [0.1, 0.1, 0.1],
        "frame": "RIC",
        "sensor_id": "lidar",
    }
    msg.update(over)
    return msg


def plain_file(path: Path, metadata, messages, chunked=True, encode=json.dumps) -> Path:
    """Write (topic, log_time offset ns, message dict) with plain mcap calls."""
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, use_chunking=chunked)
        w.start()
        if metadata is not None:
            w.add_metadata("rvops.run", metadata.to_mcap())
        channels = {}
        for topic, t_ns, msg in messages:
            if topic not in channels:
                sid = (
                    w.register_schema(
                        sch.schema_name(topic), "jsonschema", sch.schema_text(topic).encode()
                    )
                    if topic in sch.TOPICS
                    else 0
                )
                channels[topic] = w.register_channel(topic, "json", sid)
            w.add_message(channels[topic], EPOCH_NS + t_ns, encode(msg).encode(), EPOCH_NS + t_ns)
        w.finish()
    return path


def measurements(n: int) -> list:
    return [(sch.TOPIC_RELATIVE_POSITION, i * 10**9, meas_msg(float(i))) for i in range(n)]


# ---------------------------------------------------------------- round trip


def test_round_trip_is_identical(tmp_path, run_metadata, records):
    path = write_run(tmp_path / "run.mcap", run_metadata, records)
    back, run = read_all(path)
    assert run.metadata == run_metadata
    assert back == sorted(records, key=lambda r: r.t_s)
    assert run.skipped == {}
    assert run.reordered == 0
    assert run.summary.message_counts[sch.TOPIC_RELATIVE_POSITION] == 12
    assert back[0].record == f"{path} {sch.TOPIC_RELATIVE_POSITION} #0"
    assert back[0].index == 0


def test_topic_filter_and_indices(tmp_path, run_metadata, records):
    path = write_run(tmp_path / "run.mcap", run_metadata, records)
    with open_run(path) as run:
        truth = list(run.iter_records([sch.TOPIC_TRUTH]))
    assert [t.index for t in truth] == list(range(12))
    assert truth == [r for r in records if type(r).__name__ == "TruthRecord"]


def write_then_fail(final, metadata, records, error):
    with RunWriter(final, metadata, chunk_size=SMALL_CHUNK_B) as w:
        for r in records:
            w.write(r)
        raise error


def test_writer_leaves_nothing_when_it_fails_midway(tmp_path, run_metadata, records):
    final = tmp_path / "run.mcap"
    with pytest.raises(RuntimeError, match="boom"):
        write_then_fail(final, run_metadata, records, RuntimeError("boom"))
    assert os.listdir(tmp_path) == []


def test_writer_rejects_an_invalid_record_midway_and_leaves_nothing(
    tmp_path, run_metadata, records
):
    final = tmp_path / "run.mcap"
    bad = MeasurementRecord(99.0, [0, 0, 0], np.eye(3), frame="ECI")
    with pytest.raises(
        SchemaError,
        match=r"run\.mcap /rvops/relative_position record at t = 99\.0 s: .* at \$\.frame",
    ):
        write_then_fail(final, run_metadata, [*records, bad], AssertionError("not reached"))
    assert os.listdir(tmp_path) == []


def test_writer_rejects_nan_and_leaves_nothing(tmp_path, run_metadata):
    final = tmp_path / "run.mcap"
    with (
        pytest.raises(
            MeasurementError,
            match=r"run\.mcap /rvops/relative_position record at t = 2\.0 s: non-finite",
        ),
        RunWriter(final, run_metadata) as w,
    ):
        w.write(MeasurementRecord(2.0, [np.nan, 0, 0], np.eye(3)))
    assert os.listdir(tmp_path) == []


def test_writer_refuses_what_the_reader_would_and_leaves_nothing(tmp_path, run_metadata):
    """A simulated chaser drifting past the distance bound was written, then refused when read."""
    final = tmp_path / "run.mcap"
    beyond = r"t = 2\.0 s: position_m has a component of 200000000 m, beyond 1e\+08 m, not written"
    with pytest.raises(MeasurementError, match=beyond), RunWriter(final, run_metadata) as w:
        w.write(MeasurementRecord(2.0, [0.0, 2e8, 0.0], np.eye(3)))
    assert os.listdir(tmp_path) == []


def _fixes(n, bad=None, bad_cov=None):
    return [
        MeasurementRecord(float(k), [0.0, 50.0, 0.0], bad_cov if k == bad else 0.01 * np.eye(3))
        for k in range(n)
    ]


def _write_all(path, metadata, records):
    with RunWriter(path, metadata) as w:
        for rec in records:
            w.write(rec)


@pytest.mark.parametrize(
    ("bad_cov", "problem"),
    [
        (np.diag([1.0, 1.0, -1e-3]), r"covariance_m2 is not positive definite"),
        (np.diag([1.0, 1.0, 1e-8]), r"covariance_m2 has a principal sigma of 0\.0001 m"),
    ],
)
def test_writer_refuses_a_covariance_the_reader_would_and_leaves_nothing(
    tmp_path, run_metadata, bad_cov, problem
):
    """Checked with its batch (past the first one here) or when the block ends, as the reader
    checks them: a simulated onboard filter's covariance was written, then refused when read."""
    for n, bad in ((READ_BATCH + 40, READ_BATCH + 20), (20, 19)):
        with pytest.raises(
            CovarianceError,
            match=rf"run\.mcap /rvops/relative_position record at t = {bad}\.0 s: {problem}"
            r".*, not written$",
        ):
            _write_all(tmp_path / "run.mcap", run_metadata, _fixes(n, bad, bad_cov))
        assert os.listdir(tmp_path) == []


def test_writer_reports_an_earlier_bad_covariance_before_a_later_records_error(
    tmp_path, run_metadata
):
    records = _fixes(10, bad=3, bad_cov=np.diag([1.0, 1.0, -1e-3]))
    records[6] = MeasurementRecord(6.0, [0.0, 2e8, 0.0], np.eye(3))  # beyond the bounds
    with pytest.raises(CovarianceError, match=r"t = 3\.0 s: covariance_m2 is not positive"):
        _write_all(tmp_path / "run.mcap", run_metadata, records)
    assert os.listdir(tmp_path) == []


# ---------------------------------------------------------------- order and duplicates


def test_out_of_order_indexed_file_is_sorted_and_counted(tmp_path, run_metadata):
    msgs = [measurements(5)[i] for i in (0, 3, 1, 2, 4)]
    recs, run = read_all(plain_file(tmp_path / "o.mcap", run_metadata, msgs))
    assert [r.t_s for r in recs] == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert run.reordered == 1


def test_out_of_order_unindexed_file_is_rejected(tmp_path, run_metadata):
    msgs = [measurements(3)[i] for i in (0, 2, 1)]
    path = plain_file(tmp_path / "u.mcap", run_metadata, msgs, chunked=False)
    with pytest.raises(
        TimeOrderError, match=r"u\.mcap /rvops/relative_position: log_time .* goes back"
    ):
        read_all(path)


def test_exact_duplicates_dropped_and_counted(tmp_path, run_metadata):
    m = measurements(3)
    recs, run = read_all(plain_file(tmp_path / "d.mcap", run_metadata, [m[0], m[1], m[1], m[2]]))
    assert [r.t_s for r in recs] == [0.0, 1.0, 2.0]
    assert run.skipped == {"duplicate": 1}


def test_same_time_other_sensor_is_not_a_duplicate(tmp_path, run_metadata):
    m = measurements(2) + [(sch.TOPIC_RELATIVE_POSITION, 10**9, meas_msg(1.0, sensor_id="radar"))]
    recs, run = read_all(plain_file(tmp_path / "s.mcap", run_metadata, m))
    assert len(recs) == 3
    assert run.skipped == {}


def test_conflicting_duplicates_raise_naming_both(tmp_path, run_metadata):
    m = measurements(2) + [
        (sch.TOPIC_RELATIVE_POSITION, 10**9, meas_msg(1.0, position_m=[9, 9, 9]))
    ]
    path = plain_file(tmp_path / "c.mcap", run_metadata, m)
    with pytest.raises(
        TimeOrderError,
        match=r"c\.mcap /rvops/relative_position #2: a different record .* as .*c\.mcap /rvops/relative_position #1",
    ):
        read_all(path)


def test_t_s_disagreeing_with_log_time_is_rejected(tmp_path, run_metadata):
    m = measurements(2) + [(sch.TOPIC_RELATIVE_POSITION, 2 * 10**9, meas_msg(2.5))]
    with pytest.raises(TimeOrderError, match=r"#2: t_s = 2\.5 s disagrees with log_time"):
        read_all(plain_file(tmp_path / "t.mcap", run_metadata, m))


def test_unknown_topics_are_ignored_and_reported(tmp_path, run_metadata):
    m = measurements(3) + [("/tf", i * 10**9, {"x": i}) for i in range(4)]
    recs, run = read_all(
        plain_file(tmp_path / "x.mcap", run_metadata, sorted(m, key=lambda x: x[1]))
    )
    assert len(recs) == 3
    assert run.skipped_topics == {"/tf": 4}
    assert run.skipped == {"unknown_topic": 4}
    assert run.summary.unknown_topics == {"/tf": 4}


# ---------------------------------------------------------------- bad input


def test_empty_file(tmp_path):
    (tmp_path / "e.mcap").write_bytes(b"")
    with pytest.raises(McapFormatError, match=r"e\.mcap: empty file \(0 bytes\)"):
        open_run(tmp_path / "e.mcap")


def test_not_an_mcap(tmp_path):
    (tmp_path / "n.mcap").write_bytes(b"PK\x03\x04 this is a zip file, honest")
    with pytest.raises(McapFormatError, match=r"n\.mcap: not an MCAP file \(starts with b'PK"):
        open_run(tmp_path / "n.mcap")


def test_missing_file(tmp_path):
    with pytest.raises(McapFormatError, match=r"nope\.mcap: cannot open"):
        open_run(tmp_path / "nope.mcap")


def truncated_copy(path: Path, keep: int) -> Path:
    out = path.with_name("cut.mcap")
    out.write_bytes(path.read_bytes()[:keep])
    return out


def test_truncated_file_names_file_and_offers_recover(tmp_path, run_metadata, records):
    path = write_run(tmp_path / "run.mcap", run_metadata, records, SMALL_CHUNK_B)
    cut = truncated_copy(path, path.stat().st_size // 2)
    with pytest.raises(
        McapFormatError, match=r"cut\.mcap: truncated MCAP: no footer/end magic .*--recover"
    ):
        open_run(cut)


def test_recover_salvages_a_truncated_prefix_and_reports_loss(tmp_path, run_metadata, records):
    path = write_run(tmp_path / "run.mcap", run_metadata, records, SMALL_CHUNK_B)
    cut = truncated_copy(path, path.stat().st_size // 2)
    recs, run = read_all(cut, recover=True)
    assert 0 < len(recs) < len(records)
    assert recs == records[: len(recs)]  # written in time order, so the salvage is a prefix
    assert run.metadata == run_metadata
    loss = run.loss
    assert loss.damaged
    assert loss.messages_lost is None
    assert loss.messages_read == len(recs)
    assert 0 < loss.bytes_readable <= cut.stat().st_size
    assert re.search(rf"recovered {len(recs)} messages, lost an unknown number", loss.describe())


def test_recover_reads_the_head_of_a_chunk_the_end_of_the_file_cuts_off(
    tmp_path, run_metadata, record_factory
):
    # one 1 MiB chunk, as a writer's last: a cut anywhere in it used to lose all of it
    records = record_factory(400, np.random.default_rng(5))
    path = write_run(tmp_path / "run.mcap", run_metadata, records)
    (chunk,) = chunk_indexes(path)
    cut = truncated_copy(path, chunk.chunk_start_offset + int(0.7 * chunk.chunk_length))
    recs, run = read_all(cut, recover=True)
    assert 0.5 * len(records) < len(recs) < len(records)
    assert recs == records[: len(recs)]  # a prefix: nothing guessed beyond the whole blocks
    assert run.loss.truncated_chunk_at == chunk.chunk_start_offset
    assert run.loss.messages_from_truncated_chunk >= len(recs)
    assert f"the chunk at byte {chunk.chunk_start_offset}, cut off by the file's end" in (
        run.loss.describe()
    )


def test_recover_with_only_the_footer_cut_gets_everything(tmp_path, run_metadata, records):
    path = write_run(tmp_path / "run.mcap", run_metadata, records, SMALL_CHUNK_B)
    recs, run = read_all(truncated_copy(path, path.stat().st_size - 8), recover=True)
    assert recs == records
    assert run.loss.damaged


def chunk_indexes(path: Path):
    with open(path, "rb") as f:
        return make_reader(f).get_summary().chunk_indexes


def corrupt_second_chunk(path: Path):
    ci = chunk_indexes(path)[1]
    data = bytearray(path.read_bytes())
    middle = ci.chunk_start_offset + ci.chunk_length // 2
    data[middle : middle + 16] = b"\xff" * 16
    path.write_bytes(bytes(data))
    return ci


def test_corrupt_chunk_names_its_offset(tmp_path, run_metadata, records):
    path = write_run(tmp_path / "run.mcap", run_metadata, records, SMALL_CHUNK_B)
    ci = corrupt_second_chunk(path)
    with (
        open_run(path) as run,
        pytest.raises(
            McapFormatError,
            match=rf"run\.mcap: corrupt chunk at byte {ci.chunk_start_offset} .*--recover",
        ),
    ):
        list(run.iter_records())


def test_recover_skips_a_corrupt_chunk_and_counts_its_messages(tmp_path, run_metadata, records):
    path = write_run(tmp_path / "run.mcap", run_metadata, records, SMALL_CHUNK_B)
    ci = corrupt_second_chunk(path)
    lo, hi = (ci.message_start_time - EPOCH_NS) / 1e9, (ci.message_end_time - EPOCH_NS) / 1e9
    in_chunk = [r for r in records if lo <= r.t_s <= hi]  # written in time order: contiguous
    recs, run = read_all(path, recover=True)
    assert recs == [r for r in records if r not in in_chunk]
    assert run.loss.chunks_skipped == 1
    assert run.loss.messages_lost == len(in_chunk)


def test_schema_violation_names_topic_index_and_path(tmp_path, run_metadata):
    m = measurements(4)
    m[3] = (m[3][0], m[3][1], meas_msg(3.0, position_m=[1.0, 2.0]))
    with pytest.raises(
        SchemaError,
        match=r"v\.mcap /rvops/relative_position #3: message violates the rvops\.RelativePosition schema at \$\.position_m",
    ):
        read_all(plain_file(tmp_path / "v.mcap", run_metadata, m))


@pytest.mark.parametrize("version, shown", [("2.0", r"'2\.0'"), (["1.0"], r"\['1\.0'\]")])
def test_unknown_message_version(tmp_path, run_metadata, version, shown):
    m = measurements(2) + [
        (sch.TOPIC_RELATIVE_POSITION, 2 * 10**9, meas_msg(2.0, schema_version=version))
    ]
    with pytest.raises(
        SchemaError, match=rf"/rvops/relative_position #2: unknown schema_version {shown}"
    ):
        read_all(plain_file(tmp_path / "v.mcap", run_metadata, m))


def test_unknown_metadata_version(tmp_path, run_metadata):
    path = plain_file(tmp_path / "mv.mcap", None, measurements(2))
    data = run_metadata.to_mcap() | {"schema_version": "9.9"}
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("rvops.run", data)
        w.finish()
    with pytest.raises(
        SchemaError, match=r"mv\.mcap metadata 'rvops\.run': unknown schema_version '9\.9'"
    ):
        open_run(path)


def test_missing_metadata_and_default(tmp_path, run_metadata):
    path = plain_file(tmp_path / "nm.mcap", None, measurements(2))
    with pytest.raises(SchemaError, match=r"nm\.mcap: no 'rvops\.run' metadata record"):
        open_run(path)
    recs, run = read_all(path, default_metadata=run_metadata)
    assert len(recs) == 2
    assert run.metadata is run_metadata


def test_nan_in_a_message(tmp_path, run_metadata):
    m = measurements(3)
    m[1] = (m[1][0], m[1][1], meas_msg(1.0, position_m=[float("nan"), 0.0, 0.0]))
    with pytest.raises(
        MeasurementError, match=r"n\.mcap /rvops/relative_position #1: non-finite value NaN"
    ):
        read_all(plain_file(tmp_path / "n.mcap", run_metadata, m))


def test_non_positive_definite_covariance(tmp_path, run_metadata):
    m = measurements(1) + [
        (
            sch.TOPIC_RELATIVE_POSITION,
            10**9,
            {
                k: v
                for k, v in meas_msg(1.0, covariance_m2=[1, 0, 0, 0, -1, 0, 0, 0, 1]).items()
                if k != "sigma_m"
            },
        )
    ]
    with pytest.raises(
        CovarianceError,
        match=r"/rvops/relative_position #1: covariance_m2 is not positive definite",
    ):
        read_all(plain_file(tmp_path / "p.mcap", run_metadata, m))


def test_wrong_message_encoding(tmp_path, run_metadata):
    path = tmp_path / "enc.mcap"
    with open(path, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("rvops.run", run_metadata.to_mcap())
        cid = w.register_channel(sch.TOPIC_RELATIVE_POSITION, "cdr", 0)
        w.add_message(cid, EPOCH_NS, b"\x00\x01", EPOCH_NS)
        w.finish()
    with pytest.raises(
        SchemaError, match=r"enc\.mcap /rvops/relative_position: message encoding 'cdr'"
    ):
        open_run(path)


def test_reading_is_lazy_chunk_by_chunk(tmp_path, run_metadata, records):
    """Streaming: the first records come out before a damaged last chunk is ever touched."""
    path = write_run(tmp_path / "run.mcap", run_metadata, records, SMALL_CHUNK_B)
    last = chunk_indexes(path)[-1]
    assert len(chunk_indexes(path)) >= 3
    data = bytearray(path.read_bytes())
    middle = last.chunk_start_offset + last.chunk_length // 2
    data[middle : middle + 16] = b"\xff" * 16
    path.write_bytes(bytes(data))
    with open_run(path) as run:
        it = run.iter_records()
        first = [next(it) for _ in range(5)]
        assert first == records[:5]
        with pytest.raises(
            McapFormatError, match=rf"corrupt chunk at byte {last.chunk_start_offset}"
        ):
            list(it)


def test_unindexed_file_in_order_reads(tmp_path, run_metadata):
    recs, run = read_all(
        plain_file(tmp_path / "u.mcap", run_metadata, measurements(4), chunked=False)
    )
    assert [r.t_s for r in recs] == [0.0, 1.0, 2.0, 3.0]
    assert run.skipped == {}


def test_writer_is_deterministic(tmp_path, run_metadata, records):
    """Same records, same bytes (what `rvops simulate`'s same-seed-same-bytes rests on)."""
    a = write_run(tmp_path / "a.mcap", run_metadata, records).read_bytes()
    b = write_run(tmp_path / "b.mcap", run_metadata, records).read_bytes()
    assert a == b


@pytest.mark.parametrize(
    "writer_options",
    [
        {"repeat_channels": False, "repeat_schemas": False},
        {"index_types": IndexType.NONE, "repeat_channels": False, "use_statistics": False},
    ],
)
def test_files_with_a_sparse_summary_read(tmp_path, run_metadata, writer_options):
    path = tmp_path / "sparse.mcap"
    with open(path, "wb") as f:
        w = Writer(f, **writer_options)
        w.start()
        w.add_metadata("rvops.run", run_metadata.to_mcap())
        cid = w.register_channel(sch.TOPIC_RELATIVE_POSITION, "json", 0)
        for i in range(5):
            w.add_message(
                cid,
                EPOCH_NS + i * 10**9,
                json.dumps(meas_msg(float(i))).encode(),
                EPOCH_NS + i * 10**9,
            )
        w.finish()
    recs, _ = read_all(path)
    assert [r.t_s for r in recs] == [0.0, 1.0, 2.0, 3.0, 4.0]
