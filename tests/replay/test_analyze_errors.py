"""Bad input through the CLI: one line on stderr naming file and record, exit code, no outputs.

Each case is built so that exactly one thing is wrong; the expected exception class is the
one docs/mcap-schema.md §6 promises for it.
"""

from __future__ import annotations

import json

import numpy as np
import polars as pl
import pytest

from tests._support import passes
from tests._support.cli import run_cli as run_rvops


@pytest.fixture(scope="module")
def fast_cfg(tmp_path_factory):
    # Plumbing and error handling, not physics: the cheap config, written outside the output
    # folders so that "no outputs left behind" sees only what analyze wrote.
    return str(passes.fast_config(tmp_path_factory.mktemp("cfg")))


@pytest.fixture
def run_cli(fast_cfg):
    def run(args: list[str]) -> tuple[int, str, str]:
        if args[0] == "analyze" and "--config" not in args:
            args = [*args, "--config", fast_cfg]
        result = run_rvops(args)
        return result.code, result.out, result.err

    return run


def outputs_in(folder) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if not p.name.endswith(".mcap"))


def assert_one_line_failure(code, err, folder, match: str, exit_code: int = 1):
    assert code == exit_code, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("rvops: error: ")
    assert match in lines[0], lines[0]
    assert outputs_in(folder) == [], "partial outputs left behind"


def test_empty_file(tmp_path, run_cli):
    f = tmp_path / "empty.mcap"
    f.write_bytes(b"")
    code, _, err = run_cli(["analyze", str(f), "--quiet"])
    assert_one_line_failure(code, err, tmp_path, f"{f}: empty file")


def test_not_an_mcap(tmp_path, run_cli):
    f = tmp_path / "notes.mcap"
    f.write_text("this is a text file, not telemetry\n")
    code, _, err = run_cli(["analyze", str(f), "--quiet"])
    assert_one_line_failure(code, err, tmp_path, f"{f}: not an MCAP file")


@pytest.fixture
def chunked_pass(tmp_path):
    # Small chunks so that a cut leaves whole chunks before it.
    return passes.write_pass(tmp_path / "pass.mcap", n=120, chunk_size=4096)


def test_truncated_file_fails_without_recover(tmp_path, chunked_pass, run_cli):
    data = chunked_pass.read_bytes()
    chunked_pass.write_bytes(data[: len(data) * 6 // 10])
    code, _, err = run_cli(["analyze", str(chunked_pass), "--quiet"])
    assert_one_line_failure(code, err, tmp_path, "truncated MCAP")
    assert "--recover" in err


def test_truncated_file_with_recover_analyses_the_readable_part(tmp_path, chunked_pass, run_cli):
    data = chunked_pass.read_bytes()
    chunked_pass.write_bytes(data[: len(data) * 6 // 10])
    code, _, err = run_cli(["analyze", str(chunked_pass), "--quiet", "--recover"])
    assert code == 0, err
    assert "recovered" in err
    assert "lost" in err
    summary = json.loads((tmp_path / "pass.summary.json").read_text())
    df = pl.read_parquet(tmp_path / "pass.epochs.parquet")
    assert 0 < summary["epochs"] < 120
    assert df.height == summary["epochs"]
    assert "recovered" in summary["recovered"]
    assert "bytes" in summary["recovered"]


def test_missing_measurement_topic(tmp_path, run_cli):
    meta = passes.metadata().to_mcap()
    truth = json.dumps(
        {"schema_version": "1.0", "t_s": 0.0, "state": [0, 50, 0, 0, 0, 0], "frame": "RIC"}
    )
    f = passes.raw_mcap(tmp_path / "truth_only.mcap", meta, [("/rvops/truth", 0, truth.encode())])
    code, _, err = run_cli(["analyze", str(f), "--quiet"])
    assert_one_line_failure(code, err, tmp_path, "/rvops/relative_position")
    assert str(f) in err


def test_unknown_schema_version(tmp_path, run_cli):
    meta = passes.metadata().to_mcap() | {"schema_version": "9.9"}
    f = passes.raw_mcap(
        tmp_path / "v99.mcap", meta, [("/rvops/relative_position", 0, passes.measurement_json(0.0))]
    )
    code, _, err = run_cli(["analyze", str(f), "--quiet"])
    assert_one_line_failure(code, err, tmp_path, "9.9")


def test_nan_in_a_measurement(tmp_path, run_cli):
    msgs = [
        ("/rvops/relative_position", i * 10**10, passes.measurement_json(i * 10.0))
        for i in range(5)
    ]
    msgs[3] = (
        "/rvops/relative_position",
        3 * 10**10,
        passes.measurement_json(30.0, position=(0.0, float("nan"), 0.0)),
    )
    f = passes.raw_mcap(tmp_path / "nan.mcap", passes.metadata().to_mcap(), msgs)
    code, _, err = run_cli(["analyze", str(f), "--quiet"])
    assert_one_line_failure(code, err, tmp_path, "/rvops/relative_position #3")


def test_non_positive_definite_covariance(tmp_path, run_cli):
    bad = [1.0, 0, 0, 0, -1.0, 0, 0, 0, 1.0]
    msgs = [
        ("/rvops/relative_position", i * 10**10, passes.measurement_json(i * 10.0))
        for i in range(5)
    ]
    msgs[2] = ("/rvops/relative_position", 2 * 10**10, passes.measurement_json(20.0, cov=bad))
    f = passes.raw_mcap(tmp_path / "npd.mcap", passes.metadata().to_mcap(), msgs)
    code, _, err = run_cli(["analyze", str(f), "--quiet"])
    assert_one_line_failure(code, err, tmp_path, "/rvops/relative_position #2")
    assert "positive definite" in err


def _hold_messages(n: int, dt_ns: int = 10**10):
    return [
        ("/rvops/relative_position", i * dt_ns, passes.measurement_json(i * dt_ns / 1e9))
        for i in range(n)
    ]


def test_out_of_order_storage_is_sorted_and_counted(tmp_path, run_cli):
    # Indexed file written out of order: read in log-time order, the reordering is counted.
    msgs = _hold_messages(30)
    msgs[10], msgs[11] = msgs[11], msgs[10]
    f = passes.raw_mcap(tmp_path / "ooo.mcap", passes.metadata().to_mcap(), msgs)
    code, _, err = run_cli(["analyze", str(f), "--quiet"])
    assert code == 0, err
    s = json.loads((tmp_path / "ooo.summary.json").read_text())
    assert s["epochs"] == 30
    assert s["skipped_records"].get("reordered_in_file", 0) >= 1
    t = pl.read_parquet(tmp_path / "ooo.epochs.parquet")["t_s"].to_numpy()
    assert np.all(np.diff(t) > 0)


def test_time_going_back_in_an_unindexed_file(tmp_path, run_cli):
    msgs = _hold_messages(10)
    msgs[5], msgs[6] = msgs[6], msgs[5]
    f = passes.raw_mcap(
        tmp_path / "unindexed.mcap", passes.metadata().to_mcap(), msgs, chunked=False
    )
    code, _, err = run_cli(["analyze", str(f), "--quiet"])
    assert_one_line_failure(code, err, tmp_path, "goes back")


def test_identical_duplicates_are_dropped_and_counted(tmp_path, run_cli):
    msgs = _hold_messages(20)
    msgs.insert(8, msgs[7])
    f = passes.raw_mcap(tmp_path / "dup.mcap", passes.metadata().to_mcap(), msgs)
    code, _, err = run_cli(["analyze", str(f), "--quiet"])
    assert code == 0, err
    s = json.loads((tmp_path / "dup.summary.json").read_text())
    assert s["epochs"] == 20
    assert s["skipped_records"]["duplicate"] == 1


def test_conflicting_duplicates_are_rejected(tmp_path, run_cli):
    msgs = _hold_messages(20)
    msgs.insert(
        8,
        (
            "/rvops/relative_position",
            7 * 10**10,
            passes.measurement_json(70.0, position=(0.0, 49.0, 0.0)),
        ),
    )
    f = passes.raw_mcap(tmp_path / "conflict.mcap", passes.metadata().to_mcap(), msgs)
    code, _, err = run_cli(["analyze", str(f), "--quiet"])
    assert_one_line_failure(code, err, tmp_path, "same log_time")


def test_usage_errors_exit_2(tmp_path, run_cli):
    f = passes.write_pass(tmp_path / "ok.mcap", n=5)
    code, _, err = run_cli(["analyze", str(f), "--quiet", "--model", "fancy"])
    assert_one_line_failure(code, err, tmp_path, "--model 'fancy'", exit_code=2)
    bad_cfg = tmp_path / "bad.toml"
    bad_cfg.write_text("[monitor]\nwarning_threshold = 5\n")
    code, _, err = run_cli(["analyze", str(f), "--quiet", "--config", str(bad_cfg)])
    assert code == 2
    assert "bad.toml" in err
