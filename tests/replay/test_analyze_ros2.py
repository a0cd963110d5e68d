"""A ROS 2 bag written here with mcap-ros2-support alone (no rvops writer) is analysed."""

from __future__ import annotations

import json

import numpy as np
import polars as pl
from mcap_ros2.writer import Writer as Ros2Writer

from rvops.cli import main as cli_main
from tests._support import passes
from tests._support.cli import assert_one_line_error, run_cli
from tests._support.ros2_msgdefs import POSE_COV_MSGDEF, pose_covariance

N = 60
DT_S = 10.0
SIGMA_M = 0.1
# Filter converged on a hold: the estimate must be within a few sigma of the 50 m V-bar point.
HOLD_TOL_M = 5 * SIGMA_M


def write_bag(path):
    rng = np.random.default_rng(5)
    t = np.arange(N) * DT_S
    truth = passes.cw_truth((0.0, 50.0, 0.0, 0.0, 0.0, 0.0), t)
    cov = pose_covariance(SIGMA_M)
    with open(path, "wb") as f:
        w = Ros2Writer(f)
        schema = w.register_msgdef("geometry_msgs/msg/PoseWithCovarianceStamped", POSE_COV_MSGDEF)
        for i in range(N):
            ric = truth[i, :3] + rng.normal(0, SIGMA_M, 3)
            lvlh = np.array([ric[1], -ric[2], -ric[0]])  # Posch LVLH: x V-bar, y -H-bar, z -R-bar
            stamp_ns = passes.EPOCH_NS + int(t[i] * 1e9)
            msg = {
                "header": {
                    "stamp": {"sec": stamp_ns // 10**9, "nanosec": stamp_ns % 10**9},
                    "frame_id": "target_lvlh",
                },
                "pose": {
                    "pose": {
                        "position": dict(zip("xyz", lvlh.tolist())),
                        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                    },
                    "covariance": cov.ravel().tolist(),
                },
            }
            w.write_message(
                "/chaser/relpos", schema, msg, log_time=stamp_ns, publish_time=stamp_ns, sequence=i
            )
        w.finish()
    return path


CONFIG_WITHOUT_TOPIC = """
[run]
central_body = "mars"
epoch_utc = 2030-01-01T00:00:00Z
chief_orbit = { a_m = 3875190.0, e = 0.0, i_rad = 0.0, raan_rad = 0.0, argp_rad = 0.0, nu0_rad = 0.0 }
hardbody_radius_m = 1.0
target_box_half_extents_m = [1.0, 1.0, 1.0]
p_fault_per_observation = 1e-4
p_fault_per_maneuver = 1e-3
scenario = "ros2 bag"
"""


def test_ros2_pose_with_covariance_bag_is_analysed(tmp_path, capsys):
    bag = write_bag(tmp_path / "bag.mcap")
    cfg = tmp_path / "ros.toml"
    cfg.write_text('[ros2]\ntopic = "/chaser/relpos"\n' + CONFIG_WITHOUT_TOPIC)
    try:
        cli_main(["analyze", str(bag), "--config", str(cfg), "--quiet"])
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    err = capsys.readouterr().err
    assert code == 0, err
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["bag.mcap", "ros.toml", "bag.rrd", "bag.epochs.parquet", "bag.summary.json"]
    )
    df = pl.read_parquet(tmp_path / "bag.epochs.parquet")
    s = json.loads((tmp_path / "bag.summary.json").read_text())
    assert df.height == N
    assert s["epochs"] == N
    assert s["scenario"] == "ros2 bag"
    last = df.tail(10)
    # LVLH -> RIC at the boundary: the hold is at +50 m in-track (RIC y), not along LVLH x.
    np.testing.assert_allclose(last["y_hat"].to_numpy(), 50.0, atol=HOLD_TOL_M)
    np.testing.assert_allclose(last["x_hat"].to_numpy(), 0.0, atol=HOLD_TOL_M)
    # A V-bar hold 50 m out is passively safe once the filter has converged (the first fixes
    # carry the diffuse velocity prior, see docs/analysis-config.md): Pc far below 1e-5.
    converged = df.tail(N // 2)
    assert converged["pc_max"].max() < 1e-9
    assert set(converged["state"].to_list()) == {"NOMINAL"}


def test_a_bag_analysed_without_its_topic_names_its_topics_and_the_flag(tmp_path):
    bag = write_bag(tmp_path / "bag.mcap")
    cfg = tmp_path / "run.toml"
    cfg.write_text(CONFIG_WITHOUT_TOPIC)
    run = run_cli(["analyze", bag, "--config", cfg, "--quiet"])
    assert_one_line_error(
        run,
        "no measurements on /rvops/relative_position; its other topics: /chaser/relpos "
        "(a ROS 2 bag: give its measurement topic with --topic)",
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bag.mcap", "run.toml"]
