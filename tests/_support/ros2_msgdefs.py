"""ROS 2 message definitions (ros2msg text, as mcap-ros2-support registers them) of the
messages the tests write: geometry_msgs/msg/PointStamped and PoseWithCovarianceStamped."""

import numpy as np

SEP = "=" * 80
HEADER_DEFS = f"""{SEP}
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
{SEP}
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
{SEP}
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
"""
POINT_MSGDEF = "std_msgs/Header header\ngeometry_msgs/Point point\n" + HEADER_DEFS
POSE_COV_MSGDEF = (
    "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose\n"
    + HEADER_DEFS
    + f"""{SEP}
MSG: geometry_msgs/PoseWithCovariance
geometry_msgs/Pose pose
float64[36] covariance
{SEP}
MSG: geometry_msgs/Pose
geometry_msgs/Point position
geometry_msgs/Quaternion orientation
{SEP}
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w
"""
)


def pose_covariance(sigma_m: float) -> np.ndarray:
    """The 6x6 PoseWithCovariance covariance of a position fix: sigma_m per axis, orientation
    unknown (1e6)."""
    cov = np.zeros((6, 6))
    cov[:3, :3] = np.eye(3) * sigma_m**2
    cov[3:, 3:] = np.eye(3) * 1e6
    return cov


VECTOR3_MSGDEF = (
    "std_msgs/Header header\ngeometry_msgs/Vector3 vector\n"
    + HEADER_DEFS.split(f"{SEP}\nMSG: geometry_msgs/Point")[0]
    + f"""{SEP}
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
"""
)
