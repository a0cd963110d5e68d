"""An rvops pass converted to a ROS 2 bag (what a GNC team would record): its fixes as
geometry_msgs/msg/PoseWithCovarianceStamped, optionally its burns as Vector3Stamped delta-v,
and the analysis config that gives rvops the run parameters the bag cannot carry."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from mcap_ros2.writer import Writer as Ros2Writer

from rvops.telemetry.mcap_io import open_run
from rvops.telemetry.records import ManeuverRecord, MeasurementRecord, RunMetadata
from tests._support.ros2_msgdefs import POSE_COV_MSGDEF, VECTOR3_MSGDEF

POSE_TOPIC = "/chaser/pose"
DV_TOPIC = "/chaser/delta_v"


def _header(epoch_ns: int, t_s: float, frame_id: str) -> tuple[int, dict]:
    ns = epoch_ns + int(round(t_s * 1e9))
    return ns, {"stamp": {"sec": ns // 10**9, "nanosec": ns % 10**9}, "frame_id": frame_id}


def _pose(rec: MeasurementRecord, header: dict) -> dict:
    cov = np.zeros((6, 6))
    cov[:3, :3] = rec.covariance_m2
    cov[3:, 3:] = np.eye(3) * 1e6  # orientation unknown
    position = dict(zip("xyz", map(float, rec.position_m), strict=True))
    return {
        "header": header,
        "pose": {
            "pose": {"position": position, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}},
            "covariance": cov.ravel().tolist(),
        },
    }


def convert(src: Path, dst: Path, with_maneuvers: bool = False) -> RunMetadata:
    """Write ``src``'s fixes (and burns) to the ROS 2 bag ``dst``; returns src's metadata."""
    reader = open_run(src)
    meta = reader.metadata
    records = list(reader.iter_records())
    with open(dst, "wb") as f:
        w = Ros2Writer(f)
        pose = w.register_msgdef("geometry_msgs/msg/PoseWithCovarianceStamped", POSE_COV_MSGDEF)
        dv = w.register_msgdef("geometry_msgs/msg/Vector3Stamped", VECTOR3_MSGDEF)
        for i, rec in enumerate(records):
            if isinstance(rec, MeasurementRecord):
                ns, header = _header(meta.epoch_ns, rec.t_s, "target_ric")
                w.write_message(POSE_TOPIC, pose, _pose(rec, header), ns, ns, i)
            elif with_maneuvers and isinstance(rec, ManeuverRecord) and rec.executed:
                ns, header = _header(meta.epoch_ns, rec.t_s, rec.frame)
                vector = dict(zip("xyz", map(float, rec.dv_mps), strict=True))
                w.write_message(DV_TOPIC, dv, {"header": header, "vector": vector}, ns, ns, i)
        w.finish()
    return meta


def _value(v) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    return repr(float(v)) if isinstance(v, float) else str(v)


def analysis_config(meta: RunMetadata, **tables: dict) -> str:
    """The --config text: [run] from ``meta`` (with its capture corridor as the config's
    [capture_corridor]) and extra ``tables`` ({table: {key: value}})."""
    run = {
        "central_body": meta.central_body,
        "epoch_utc": meta.epoch_utc,
        "chief_orbit": dict(meta.chief_elements),
        "hardbody_radius_m": meta.hardbody_radius_m,
        "target_box_half_extents_m": list(meta.target_box_half_extents_m),
        "p_fault_per_observation": meta.p_fault_per_observation,
        "p_fault_per_maneuver": meta.p_fault_per_maneuver,
        "scenario": "ros2 " + meta.scenario,
    }
    doc = {"run": run, **tables}
    if meta.capture_corridor is not None:
        doc["capture_corridor"] = dict(meta.capture_corridor)
    return "\n".join(
        f"[{name}]\n" + "".join(f"{k} = {_value(v)}\n" for k, v in table.items())
        for name, table in doc.items()
    )
