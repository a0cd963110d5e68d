"""Telemetry I/O: the rvops MCAP layout (docs/mcap-schema.md), streaming reader and writer,
and the ROS 2 input adapter."""

from rvops.telemetry.mcap_io import RunReader, RunSummary, RunWriter, open_run
from rvops.telemetry.records import (
    EventRecord,
    ManeuverRecord,
    MeasurementRecord,
    OnboardEstimateRecord,
    RunMetadata,
    TruthRecord,
    to_impulsive_maneuver,
    to_position_measurement,
)
from rvops.telemetry.ros2 import open_ros2_run
from rvops.telemetry.schema import SCHEMA_VERSION

__all__ = [
    "SCHEMA_VERSION",
    "EventRecord",
    "ManeuverRecord",
    "MeasurementRecord",
    "OnboardEstimateRecord",
    "RunMetadata",
    "RunReader",
    "RunSummary",
    "RunWriter",
    "TruthRecord",
    "open_ros2_run",
    "open_run",
    "to_impulsive_maneuver",
    "to_position_measurement",
]
