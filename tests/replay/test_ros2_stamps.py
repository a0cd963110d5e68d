"""ROS 2 measurements whose header.stamp goes back along the bag's log-time order (a sensor's
variable latency): ``rvops analyze`` sorts them by stamp and counts them, with or without
``--recover``; an identical repeat is dropped and counted, a different measurement at the same
stamp is an error naming both records."""

from __future__ import annotations

import json

import numpy as np
import polars as pl
import pytest

from tests._support import passes, ros2_bags
from tests._support.cli import assert_one_line_error, files_in, run_cli

N = 12
DT_NS = 10 * 10**9


def bag(tmp_path, stamps_ns, positions=None):
    positions = np.tile([0.0, 50.0, 0.0], (len(stamps_ns), 1)) if positions is None else positions
    log_times = passes.EPOCH_NS + np.arange(len(stamps_ns)) * DT_NS + 10**6  # in file order
    path = ros2_bags.write_pose_bag(
        tmp_path / "in.mcap", passes.EPOCH_NS + np.asarray(stamps_ns), positions, 0.1, log_times
    )
    return path, ros2_bags.write_config(tmp_path)


@pytest.mark.parametrize("recover", [False, True])
def test_a_stamp_going_back_is_sorted_and_counted(tmp_path, recover):
    stamps = np.arange(N) * DT_NS
    stamps[[4, 5]] = stamps[[5, 4]]  # the 6th fix arrived before the 5th
    f, cfg = bag(tmp_path, stamps)
    run = run_cli(["analyze", f, "-q", "--config", cfg, *(["--recover"] if recover else [])])
    assert run.code == 0, run.err
    assert all(line.startswith("rvops: warning: ") for line in run.err_lines), run.err
    summary = json.loads((tmp_path / "in.summary.json").read_text())
    assert summary["epochs"] == N
    assert summary["skipped_records"]["reordered_stamps"] == 1
    t = pl.read_parquet(tmp_path / "in.epochs.parquet")["t_s"].to_numpy()
    np.testing.assert_array_equal(t, np.arange(N) * DT_NS / 1e9)


def test_a_log_time_going_back_in_a_salvaged_bag_is_counted(tmp_path):
    # read without its summary (--recover on a truncated bag), a message whose log time goes
    # back is dropped by the salvage: it vanished without a count
    log_times = passes.EPOCH_NS + np.arange(N) * DT_NS + 10**6
    log_times[[4, 5]] = log_times[[5, 4]]
    path = ros2_bags.write_pose_bag(
        tmp_path / "in.mcap", passes.EPOCH_NS + np.arange(N) * DT_NS,
        np.tile([0.0, 50.0, 0.0], (N, 1)), 0.1, log_times,
    )  # fmt: skip
    path.write_bytes(path.read_bytes()[:-40])
    run = run_cli(
        ["analyze", path, "-q", "--config", ros2_bags.write_config(tmp_path), "--recover"]
    )
    assert run.code == 0, run.err
    summary = json.loads((tmp_path / "in.summary.json").read_text())
    assert summary["skipped_records"]["out_of_order"] == N - summary["epochs"] >= 1


def test_an_identical_repeat_is_dropped_and_counted(tmp_path):
    stamps = np.r_[np.arange(N) * DT_NS, 3 * DT_NS]  # fix #3 sent again at the end
    positions = np.tile([0.0, 50.0, 0.0], (N + 1, 1))
    f, cfg = bag(tmp_path, stamps, positions)
    run = run_cli(["analyze", f, "-q", "--config", cfg])
    assert run.code == 0, run.err
    summary = json.loads((tmp_path / "in.summary.json").read_text())
    assert summary["epochs"] == N
    assert summary["skipped_records"]["duplicate"] == 1


def test_a_different_fix_at_the_same_stamp_is_an_error(tmp_path):
    stamps = np.r_[np.arange(N) * DT_NS, 3 * DT_NS]
    positions = np.tile([0.0, 50.0, 0.0], (N + 1, 1))
    positions[-1] = [0.0, 49.0, 0.0]
    f, cfg = bag(tmp_path, stamps, positions)
    run = run_cli(["analyze", f, "-q", "--config", cfg])
    line = assert_one_line_error(run, f"in.mcap {ros2_bags.TOPIC} #12: ")
    assert f"{ros2_bags.TOPIC} #3" in line
    assert "same header.stamp" in line
    assert files_in(tmp_path) == ["in.mcap", "ros2.toml"]
