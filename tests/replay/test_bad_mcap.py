"""Damaged MCAP containers and hostile messages through ``rvops analyze``: one line and exit 1,
or with ``--recover`` an analysis of what is readable whose loss is counted (``lost_messages``
in the summary, a WARN event, one warning line) — never a traceback, never a silent loss.

Each file is a good small pass with one thing broken at the byte level
(tests/_support/mcap_damage.py), so each failure is the one meant.
"""

from __future__ import annotations

import json
import os

import pytest

from tests._support import mcap_damage as dmg
from tests._support import passes, rrd_read
from tests._support.cli import assert_one_line_error, files_in, run_cli

N_EPOCHS = 60  # measurements; with truth that is 120 messages in 4 KiB chunks


@pytest.fixture(scope="module")
def fast_cfg(tmp_path_factory):
    return passes.fast_config(tmp_path_factory.mktemp("cfg"))


@pytest.fixture(scope="module")
def good_pass(tmp_path_factory) -> bytes:
    path = tmp_path_factory.mktemp("good") / "pass.mcap"
    return passes.write_pass(path, n=N_EPOCHS, chunk_size=4096).read_bytes()


@pytest.fixture(scope="module")
def unindexed_pass(tmp_path_factory, good_pass) -> bytes:
    folder = tmp_path_factory.mktemp("unindexed")
    (folder / "src.mcap").write_bytes(good_pass)
    return dmg.unindexed_copy(folder / "src.mcap", folder / "u.mcap").read_bytes()


def analyze(tmp_path, data: bytes, cfg, *extra: str):
    f = tmp_path / "in.mcap"
    f.write_bytes(data)
    return run_cli(["analyze", f, "--quiet", "--config", cfg, *extra])


def assert_failed(tmp_path, run, match: str) -> None:
    assert_one_line_error(run, match)
    assert files_in(tmp_path) == ["in.mcap"], "outputs or temporaries left behind"


def recovered_summary(tmp_path, run) -> dict:
    """The summary of an exit-0 --recover run, after checking its one warning line."""
    assert run.code == 0, run.err
    assert len(run.err_lines) == 1, run.err
    assert run.err_lines[0].startswith("rvops: warning: "), run.err
    return json.loads((tmp_path / "in.summary.json").read_text())


def length_edits(data: bytes) -> dict[str, bytes]:
    chunk = dmg.chunks(data)[1]
    records_length = dmg.chunk_records_length_offset(data, chunk)
    return {
        "chunk-record-length-2^40": dmg.set_u64(data, chunk.offset + dmg.CHUNK_LENGTH, 2**40),
        "chunk-record-length-2^63": dmg.set_u64(data, chunk.offset + dmg.CHUNK_LENGTH, 2**63),
        "uncompressed-size-2^40": dmg.set_u64(
            data, chunk.offset + dmg.CHUNK_UNCOMPRESSED_SIZE, 2**40
        ),
        "uncompressed-size-2^63": dmg.set_u64(
            data, chunk.offset + dmg.CHUNK_UNCOMPRESSED_SIZE, 2**63
        ),
        "records-length-2^40": dmg.set_u64(data, records_length, 2**40),
        "records-length-2^63": dmg.set_u64(data, records_length, 2**63),
    }


EDITS = (
    "chunk-record-length-2^40",
    "chunk-record-length-2^63",
    "uncompressed-size-2^40",
    "uncompressed-size-2^63",
    "records-length-2^40",
    "records-length-2^63",
)


@pytest.mark.parametrize("layout", ["indexed", "unindexed"])
@pytest.mark.parametrize("edit", EDITS)
def test_length_field_beyond_the_file_is_one_line(
    tmp_path, fast_cfg, good_pass, unindexed_pass, layout, edit
):
    data = length_edits(good_pass if layout == "indexed" else unindexed_pass)[edit]
    assert_failed(tmp_path, analyze(tmp_path, data, fast_cfg), "in.mcap: ")


@pytest.mark.parametrize("edit", EDITS)
def test_length_field_beyond_the_file_with_recover_counts_the_loss(
    tmp_path, fast_cfg, good_pass, edit
):
    run = analyze(tmp_path, length_edits(good_pass)[edit], fast_cfg, "--recover")
    summary = recovered_summary(tmp_path, run)
    lost = summary["lost_messages"]
    assert lost > 0
    # every measurement is either analysed or counted lost (with truth: 2 messages per epoch)
    assert summary["measurements"] + lost // 2 == N_EPOCHS
    assert f"lost {lost} messages" in run.err


@pytest.mark.parametrize("size", [8, 16, 40])
def test_a_file_with_little_more_than_the_magic(tmp_path, fast_cfg, good_pass, size):
    data = good_pass[:8] * (size // 8)
    for extra in ((), ("--recover",)):
        run = analyze(tmp_path, data, fast_cfg, *extra)
        assert_failed(tmp_path, run, "in.mcap: ")


def hostile_message(data_json: bytes) -> bytes:
    meta = passes.metadata().to_mcap()
    msgs = [("/rvops/relative_position", i * 10**10, passes.measurement_json(i * 10.0)) for i in range(5)]  # fmt: skip
    msgs[3] = ("/rvops/relative_position", 3 * 10**10, data_json)
    return meta, msgs


HOSTILE = {
    "nested-100k-deep": (
        b'{"schema_version": "1.0", "t_s": 30.0, "x": ' + b"[" * 100_000 + b"]" * 100_000 + b"}",
        "nested too deeply",
    ),
    "t_s-400-digits": (
        passes.measurement_json(30.0).replace(b'"t_s": 30.0', b'"t_s": ' + b"9" * 400),
        "integer with 400 digits",
    ),
    "t_s-5000-digits": (
        passes.measurement_json(30.0).replace(b'"t_s": 30.0', b'"t_s": ' + b"9" * 5000),
        "integer with 5000 digits",
    ),
    "number-overflowing-to-infinity": (
        passes.measurement_json(30.0).replace(b"50.0", b"5e400"),
        "overflows to infinity",
    ),
}


@pytest.mark.parametrize("case", list(HOSTILE))
def test_hostile_json_is_one_line_naming_the_record(tmp_path, fast_cfg, case):
    data_json, words = HOSTILE[case]
    meta, msgs = hostile_message(data_json)
    f = passes.raw_mcap(tmp_path / "in.mcap", meta, msgs)
    for extra in ((), ("--recover",)):
        run = run_cli(["analyze", f, "--quiet", "--config", fast_cfg, *extra])
        line = assert_one_line_error(run, "in.mcap /rvops/relative_position #3: ")
        assert words in line
        assert files_in(tmp_path) == ["in.mcap"]


def test_swapped_chunks_fail_or_count_the_loss(tmp_path, fast_cfg, good_pass):
    data = dmg.swap_chunks(good_pass, 1, 3)
    assert_failed(tmp_path, analyze(tmp_path, data, fast_cfg), "in.mcap: corrupt chunk at byte")
    summary = recovered_summary(tmp_path, analyze(tmp_path, data, fast_cfg, "--recover"))
    assert summary["lost_messages"] > 0
    assert summary["measurements"] + summary["lost_messages"] // 2 == N_EPOCHS


def test_zeroed_chunk_header_is_an_error_not_a_silent_loss(tmp_path, fast_cfg, good_pass):
    data = dmg.zero_chunk_header(good_pass, dmg.chunks(good_pass)[1])
    assert_failed(tmp_path, analyze(tmp_path, data, fast_cfg), "in.mcap: corrupt chunk at byte")


def test_zeroed_chunk_header_with_recover_reports_the_exact_loss(tmp_path, fast_cfg, good_pass):
    data = dmg.zero_chunk_header(good_pass, dmg.chunks(good_pass)[1])
    run = analyze(tmp_path, data, fast_cfg, "--recover")
    summary = recovered_summary(tmp_path, run)
    lost = summary["lost_messages"]
    assert lost > 0
    assert lost % 2 == 0  # a measurement and its truth record per epoch
    assert summary["measurements"] == N_EPOCHS - lost // 2
    assert f"lost {lost} messages" in run.err_lines[0]
    events = rrd_read.texts(tmp_path / "in.rrd")
    assert any(f"{lost} messages lost" in t for t in events), events


def test_fewer_messages_than_the_statistics_promise(tmp_path, fast_cfg, good_pass):
    data = dmg.promise_more_messages(good_pass, 5)
    run = analyze(tmp_path, data, fast_cfg)
    line = assert_one_line_error(run, "in.mcap: ")
    assert "5 fewer messages than its summary promises" in line
    assert files_in(tmp_path) == ["in.mcap"]
    summary = recovered_summary(tmp_path, analyze(tmp_path, data, fast_cfg, "--recover"))
    assert summary["lost_messages"] == 5
    assert summary["measurements"] == N_EPOCHS


def test_an_intact_file_reports_no_loss(tmp_path, fast_cfg, good_pass):
    run = analyze(tmp_path, good_pass, fast_cfg)
    assert run.code == 0, run.err
    assert run.err == ""
    summary = json.loads((tmp_path / "in.summary.json").read_text())
    assert summary["lost_messages"] == 0
    assert summary["recovered"] is None


def test_a_fifo_as_input_is_refused_not_waited_on(tmp_path, fast_cfg):
    fifo = tmp_path / "in.mcap"
    os.mkfifo(fifo)
    line = assert_one_line_error(run_cli(["analyze", fifo, "-q", "--config", fast_cfg]), "in.mcap")
    assert "not a regular file" in line


def test_a_changed_metadata_value_is_caught_by_the_data_section_crc(tmp_path, fast_cfg, good_pass):
    # "hardbody_radius_m": "1.0" -> "3.0": a valid value, so only the CRC can tell
    at = good_pass.index(b"1.0", good_pass.index(b"hardbody_radius_m"))
    data = good_pass[:at] + b"3" + good_pass[at + 1 :]
    line = assert_one_line_error(analyze(tmp_path, data, fast_cfg), "in.mcap: data section CRC")
    assert "--recover" in line
    assert files_in(tmp_path) == ["in.mcap"]
    run = analyze(tmp_path, data, fast_cfg, "--recover")
    summary = recovered_summary(tmp_path, run)
    assert "values may be wrong" in run.err_lines[0]
    assert "values may be wrong" in summary["recovered"]


def test_a_damaged_summary_section_is_not_trusted(tmp_path, fast_cfg, good_pass):
    stats = dmg.statistics_offset(good_pass)
    data = good_pass[: stats + 20] + bytes([good_pass[stats + 20] ^ 0x10]) + good_pass[stats + 21 :]
    assert_failed(tmp_path, analyze(tmp_path, data, fast_cfg), "in.mcap: summary section CRC")
    summary = recovered_summary(tmp_path, analyze(tmp_path, data, fast_cfg, "--recover"))
    assert summary["measurements"] == N_EPOCHS  # read in file order: nothing lost
    assert summary["lost_messages"] is None  # but the damaged summary cannot say so
