"""Small ROS 2 bags (PoseWithCovarianceStamped) written with mcap-ros2-support alone, and the
``--config`` that gives their run parameters (docs/mcap-schema.md §7)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap_ros2.writer import Writer as Ros2Writer

from tests._support.ros2_msgdefs import POSE_COV_MSGDEF, pose_covariance

TOPIC = "/chaser/pose"
POSE_TYPE = "geometry_msgs/msg/PoseWithCovarianceStamped"

CONFIG = """
[ros2]
topic = "{topic}"
[prediction]
horizon_revs = 0.05
grid_points = 16
[run]
central_body = "mars"
epoch_utc = {epoch_utc}
chief_orbit = {{ a_m = 3875190.0, e = 0.0, i_rad = 0.0, raan_rad = 0.0, argp_rad = 0.0, nu0_rad = 0.0 }}
hardbody_radius_m = 1.0
target_box_half_extents_m = [1.0, 1.0, 1.0]
p_fault_per_observation = 1e-4
p_fault_per_maneuver = 1e-3
"""


def write_config(folder: Path, epoch_utc: str = "2030-01-01T00:00:00Z", topic=TOPIC) -> Path:
    path = folder / "ros2.toml"
    path.write_text(CONFIG.format(topic=topic, epoch_utc=epoch_utc), encoding="utf-8")
    return path


def write_pose_bag(
    path: Path,
    stamps_ns,
    positions_m,
    sigma_m: float = 0.1,
    log_times_ns=None,
    frame_id: str = "target_ric",
    topic: str = TOPIC,
) -> Path:
    """One pose per stamp (absolute ns), logged at ``log_times_ns`` (default: the stamps)."""
    cov = pose_covariance(sigma_m).ravel().tolist()
    log_times_ns = stamps_ns if log_times_ns is None else log_times_ns
    with open(path, "wb") as f:
        w = Ros2Writer(f)
        schema = w.register_msgdef(POSE_TYPE, POSE_COV_MSGDEF)
        for i, (stamp, log_time, p) in enumerate(
            zip(stamps_ns, log_times_ns, np.asarray(positions_m, float), strict=True)
        ):
            stamp = int(stamp)
            msg = {
                "header": {
                    "stamp": {"sec": stamp // 10**9, "nanosec": stamp % 10**9},
                    "frame_id": frame_id,
                },
                "pose": {
                    "pose": {
                        "position": dict(zip("xyz", p.tolist(), strict=True)),
                        "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
                    },
                    "covariance": cov,
                },
            }
            w.write_message(
                topic, schema, msg, log_time=int(log_time), publish_time=int(log_time), sequence=i
            )
        w.finish()
    return path
