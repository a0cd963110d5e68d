"""The real ``rvops analyze`` command (a subprocess) on a ROS 2 bag written here with
mcap-ros2-support alone: topic and frame from the ``--topic`` / ``--frame`` flags, run
parameters from ``--config`` (docs/mcap-schema.md §7)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import polars as pl
import pytest
from mcap_ros2.writer import Writer as Ros2Writer

from tests._support import passes
from tests._support.ros2_msgdefs import POINT_MSGDEF, POSE_COV_MSGDEF, pose_covariance

POINT_TOPIC = "/chaser/point"  # PointStamped, frame_id that rvops does not know
POSE_TOPIC = "/chaser/pose"  # PoseWithCovarianceStamped, frame_id "target_ric"
N_POINTS = 40
N_POSES = 25
DT_S = 10.0
SIGMA_M = 0.1
# The hold is at +50 m on V-bar; a converged filter sits within a few sigma of it.
HOLD_TOL_M = 5 * SIGMA_M
CLI_TIMEOUT_S = 300  # the machine is shared: a cold interpreter start can take a while

CONFIG = f"""
[ros2]
topic = "{POSE_TOPIC}"   # the --topic flag must win over this
point_sigma_m = {SIGMA_M}
[prediction]
grid_points = 200
[run]
central_body = "mars"
epoch_utc = 2030-01-01T00:00:00Z
chief_orbit = {{ a_m = 3875190.0, e = 0.0, i_rad = 0.0, raan_rad = 0.0, argp_rad = 0.0, nu0_rad = 0.0 }}
hardbody_radius_m = 1.0
target_box_half_extents_m = [1.0, 1.0, 1.0]
p_fault_per_observation = 1e-4
p_fault_per_maneuver = 1e-3
scenario = "ros2 cli"
"""


def _stamp(t_s: float) -> tuple[int, dict]:
    ns = passes.EPOCH_NS + int(round(t_s * 1e9))
    return ns, {"sec": ns // 10**9, "nanosec": ns % 10**9}


def write_bag(path):
    """Two topics of a +50 m V-bar hold: points in Posch LVLH under an unknown frame_id, and
    poses in RIC."""
    rng = np.random.default_rng(11)
    t = np.arange(max(N_POINTS, N_POSES)) * DT_S
    truth = passes.cw_truth((0.0, 50.0, 0.0, 0.0, 0.0, 0.0), t)
    cov = pose_covariance(SIGMA_M)
    with open(path, "wb") as f:
        w = Ros2Writer(f)
        point = w.register_msgdef("geometry_msgs/msg/PointStamped", POINT_MSGDEF)
        pose = w.register_msgdef("geometry_msgs/msg/PoseWithCovarianceStamped", POSE_COV_MSGDEF)
        for i in range(t.size):
            ns, stamp = _stamp(t[i])
            ric = truth[i, :3] + rng.normal(0, SIGMA_M, 3)
            if i < N_POINTS:
                lvlh = [ric[1], -ric[2], -ric[0]]  # Posch LVLH: x V-bar, y -H-bar, z -R-bar
                msg = {
                    "header": {"stamp": stamp, "frame_id": "chaser_camera"},
                    "point": dict(zip("xyz", lvlh)),
                }
                w.write_message(POINT_TOPIC, point, msg, log_time=ns, publish_time=ns, sequence=i)
            if i < N_POSES:
                msg = {
                    "header": {"stamp": stamp, "frame_id": "target_ric"},
                    "pose": {
                        "pose": {
                            "position": dict(zip("xyz", ric.tolist())),
                            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                        },
                        "covariance": cov.ravel().tolist(),
                    },
                }
                w.write_message(POSE_TOPIC, pose, msg, log_time=ns, publish_time=ns, sequence=i)
        w.finish()
    return path


def rvops_analyze(*args) -> subprocess.CompletedProcess:
    env = os.environ | {"RERUN_ANALYTICS": "off", "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, "-m", "rvops.cli", "analyze", *map(str, args), "--quiet"],
        capture_output=True,
        text=True,
        env=env,
        timeout=CLI_TIMEOUT_S,
    )


@pytest.mark.slow
def test_topic_and_frame_flags_select_and_convert_the_measurements(tmp_path):
    bag = write_bag(tmp_path / "bag.mcap")
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG)
    out = tmp_path / "out" / "hold.rrd"
    out.parent.mkdir()
    done = rvops_analyze(bag, "--topic", POINT_TOPIC, "--frame", "LVLH", "--config", cfg, "-o", out)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.parent.iterdir()) == [
        "hold.epochs.parquet",
        "hold.rrd",
        "hold.summary.json",
    ]
    df = pl.read_parquet(out.parent / "hold.epochs.parquet")
    s = json.loads((out.parent / "hold.summary.json").read_text())
    assert df.height == N_POINTS
    assert s["epochs"] == N_POINTS
    assert s["measurements"] == N_POINTS
    assert s["scenario"] == "ros2 cli"
    assert s["config"]["grid_points"] == 200
    last = df.tail(10)
    # --frame LVLH: the points' x (V-bar) is RIC y; read as RIC the hold would be radial.
    np.testing.assert_allclose(last["y_hat"].to_numpy(), 50.0, atol=HOLD_TOL_M)
    np.testing.assert_allclose(last["x_hat"].to_numpy(), 0.0, atol=HOLD_TOL_M)


def test_missing_topic_is_one_line_naming_it_and_leaves_no_output(tmp_path):
    bag = write_bag(tmp_path / "bag.mcap")
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG)
    done = rvops_analyze(bag, "--topic", "/nonexistent", "--frame", "RIC", "--config", cfg)
    assert done.returncode == 1
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1, done.stderr
    assert "'/nonexistent'" in lines[0]
    assert f"topics: {POINT_TOPIC}, {POSE_TOPIC}" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag.mcap", "run.toml"]


def test_unknown_frame_id_without_frame_flag_asks_for_it(tmp_path):
    bag = write_bag(tmp_path / "bag.mcap")
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG)
    done = rvops_analyze(bag, "--topic", POINT_TOPIC, "--config", cfg)
    assert done.returncode == 1
    assert "'chaser_camera'" in done.stderr
    assert "pass --frame RIC|LVLH" in done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag.mcap", "run.toml"]


def test_frame_flag_needs_a_ros2_topic_and_a_known_frame(tmp_path, capsys):
    from rvops.cli import main as cli_main

    bag = write_bag(tmp_path / "bag.mcap")
    run = passes.write_pass(tmp_path / "run.mcap", n=5)  # rvops layout, no ROS 2 topic
    cases = [
        ([bag, "--topic", POINT_TOPIC, "--frame", "ENU"], "--frame 'ENU': expected RIC or LVLH"),
        ([run, "--frame", "LVLH"], "--frame applies to ROS 2 input only"),
    ]
    for args, message in cases:
        try:
            cli_main(["analyze", *map(str, args), "--quiet"])
            code = 0
        except SystemExit as exc:
            code = exc.code
        err = capsys.readouterr().err.strip()
        assert code == 2, err
        assert message in err
        assert "\n" not in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag.mcap", "run.mcap"]
