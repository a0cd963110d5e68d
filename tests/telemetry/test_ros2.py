"""ROS 2 input: MCAPs written here with mcap_ros2.writer (no rvops writer) read correctly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from mcap.writer import Writer as McapWriter
from mcap_ros2.writer import Writer as Ros2Writer

from rvops.errors import (
    ConfigError,
    CovarianceError,
    MissingTopicError,
    SchemaError,
    TimeOrderError,
)
from rvops.telemetry.records import RunMetadata
from rvops.telemetry.ros2 import open_ros2_run

EPOCH_NS = 1893456000 * 10**9  # 2030-01-01T00:00:00Z
SEP = "=" * 80
TIME = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
HEADER = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
POINT = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
QUAT = "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
POSE_COV_DEF = "\n".join(
    [
        "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose",
        SEP,
        HEADER,
        SEP,
        TIME,
        SEP,
        "MSG: geometry_msgs/PoseWithCovariance\ngeometry_msgs/Pose pose\nfloat64[36] covariance",
        SEP,
        "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
        SEP,
        POINT,
        SEP,
        QUAT,
    ]
)
POINT_DEF = "\n".join(
    ["std_msgs/Header header\ngeometry_msgs/Point point", SEP, HEADER, SEP, TIME, SEP, POINT]
)


def config_metadata() -> RunMetadata:
    """What a --config TOML [run] table gives (native values)."""
    return RunMetadata.from_mapping(
        {
            "central_body": "earth",
            "epoch_utc": "2030-01-01T00:00:00Z",
            "chief_orbit": {
                "a_m": 6778137.0,
                "e": 0.001,
                "i_rad": 1.5,
                "raan_rad": 0.0,
                "argp_rad": 0.0,
                "nu0_rad": 0.0,
            },
            "hardbody_radius_m": 2.0,
            "target_box_half_extents_m": [1.0, 1.0, 1.0],
            "p_fault_per_observation": 1e-5,
            "p_fault_per_maneuver": 1e-3,
        },
        "cfg.toml",
    )


def header(t_ns: int, frame_id: str) -> dict:
    return {"stamp": {"sec": t_ns // 10**9, "nanosec": t_ns % 10**9}, "frame_id": frame_id}


def cov6(i: int) -> np.ndarray:
    a = np.arange(36.0).reshape(6, 6) * 0.001 * (i + 1)
    return a @ a.T + np.eye(6)


def pose_message(t_ns: int, i: int, frame_id: str = "ric") -> dict:
    """A PoseWithCovarianceStamped message at (1, 2, 3) m with covariance ``cov6(i)``."""
    return {
        "header": header(t_ns, frame_id),
        "pose": {
            "pose": {
                "position": {"x": 1.0, "y": 2.0, "z": 3.0},
                "orientation": {"x": 0, "y": 0, "z": 0, "w": 1},
            },
            "covariance": cov6(i).ravel().tolist(),
        },
    }


def write_pose_file(path: Path, frame_id="target_lvlh", n=5, stamps=None, cov=cov6) -> Path:
    with open(path, "wb") as f:
        w = Ros2Writer(f)
        schema = w.register_msgdef("geometry_msgs/msg/PoseWithCovarianceStamped", POSE_COV_DEF)
        for i in range(n):
            t_ns = EPOCH_NS + (stamps[i] if stamps else i * 500_000_000)
            msg = {
                "header": header(t_ns, frame_id),
                "pose": {
                    "pose": {
                        "position": {"x": 1.0 + i, "y": -2.0, "z": 0.5 * i},
                        "orientation": {"x": 0, "y": 0, "z": 0, "w": 1},
                    },
                    "covariance": cov(i).ravel().tolist(),
                },
            }
            w.write_message(
                "/chaser/relpos",
                schema,
                msg,
                log_time=EPOCH_NS + i * 500_000_000 + 7,
                publish_time=t_ns,
                sequence=i,
            )
        w.finish()
    return path


def write_point_file(path: Path, frame_id="ric", n=4) -> Path:
    with open(path, "wb") as f:
        w = Ros2Writer(f)
        schema = w.register_msgdef("geometry_msgs/msg/PointStamped", POINT_DEF)
        for i in range(n):
            t_ns = EPOCH_NS + 10**9 * i + 250
            w.write_message(
                "/lidar/point",
                schema,
                {"header": header(t_ns, frame_id), "point": {"x": 10.0 * i, "y": 20.0, "z": -1.0}},
                log_time=t_ns,
                publish_time=t_ns,
            )
        w.finish()
    return path


def test_pose_with_covariance_reads_position_block_frame_and_stamp(tmp_path):
    path = write_pose_file(tmp_path / "pose.mcap")
    with open_ros2_run(path, "/chaser/relpos", metadata=config_metadata()) as run:
        recs = list(run.iter_records())
        assert run.summary.message_counts == {"/rvops/relative_position": 5}
    assert [r.t_s for r in recs] == [0.0, 0.5, 1.0, 1.5, 2.0]  # header.stamp, not log_time (+7 ns)
    for i, r in enumerate(recs):
        np.testing.assert_array_equal(r.position_m, [1.0 + i, -2.0, 0.5 * i])
        np.testing.assert_array_equal(r.covariance_m2, cov6(i)[:3, :3])
        assert r.frame == "LVLH"
        assert r.record == f"{path} /chaser/relpos #{i}"


def test_point_stamped_uses_configured_sigma_and_frame_override(tmp_path):
    path = write_point_file(tmp_path / "pt.mcap", frame_id="base_link")
    with open_ros2_run(
        path,
        "/lidar/point",
        metadata=config_metadata(),
        frame="lvlh",
        point_sigma_m=[0.1, 0.2, 0.3],
    ) as run:
        recs = list(run.iter_records())
    assert [r.t_s for r in recs] == [0.00000025, 1.00000025, 2.00000025, 3.00000025]
    np.testing.assert_array_equal(recs[2].position_m, [20.0, 20.0, -1.0])
    np.testing.assert_array_equal(recs[2].covariance_m2, np.diag(np.array([0.1, 0.2, 0.3]) ** 2))
    assert {r.frame for r in recs} == {"LVLH"}


def test_unknown_frame_id_asks_for_frame(tmp_path):
    path = write_point_file(tmp_path / "pt.mcap", frame_id="base_link")
    with (
        open_ros2_run(path, "/lidar/point", metadata=config_metadata(), point_sigma_m=0.1) as run,
        pytest.raises(
            SchemaError,
            match=r"pt\.mcap /lidar/point #0: header\.frame_id 'base_link' .* pass --frame",
        ),
    ):
        list(run.iter_records())


def test_a_known_frame_id_is_read_as_itself_and_frame_names_the_others(tmp_path):
    # --frame overrode every frame_id: following the unknown-frame error's advice for a burn
    # topic re-read the RIC fixes as LVLH, a silently wrong pass
    path = write_pose_file(tmp_path / "p.mcap", frame_id="target_ric")
    with open_ros2_run(path, "/chaser/relpos", metadata=config_metadata(), frame="lvlh") as run:
        assert {r.frame for r in run.iter_records()} == {"RIC"}


def _pose_and_point_file(path: Path, truncate: int = 0) -> Path:
    """Five poses on /chaser/relpos and four points on /lidar/point, chunked; the last
    ``truncate`` bytes cut off (its summary lost: read only with recover)."""
    with open(path, "wb") as f:
        w = Ros2Writer(f, chunk_size=256)
        pose = w.register_msgdef("geometry_msgs/msg/PoseWithCovarianceStamped", POSE_COV_DEF)
        point = w.register_msgdef("geometry_msgs/msg/PointStamped", POINT_DEF)
        for i in range(5):
            t_ns = EPOCH_NS + i * 10**9
            msg = pose_message(t_ns, i)
            w.write_message("/chaser/relpos", pose, msg, log_time=t_ns, publish_time=t_ns)
            if i < 4:
                msg = {"header": header(t_ns + 1, "ric"), "point": {"x": 1.0, "y": 2.0, "z": 3.0}}
                w.write_message("/lidar/point", point, msg, log_time=t_ns + 1, publish_time=t_ns)
        w.finish()
    if truncate:
        data = path.read_bytes()
        path.write_bytes(data[:-truncate])
    return path


def test_the_other_topics_are_counted_as_ignored(tmp_path):
    path = _pose_and_point_file(tmp_path / "two.mcap")
    with open_ros2_run(path, "/chaser/relpos", metadata=config_metadata()) as run:
        assert len(list(run.iter_records())) == 5
        assert run.skipped_topics == {"/lidar/point": 4}
        assert run.skipped["unknown_topic"] == 4


def test_a_misspelt_maneuver_topic_in_a_salvaged_bag_is_a_missing_topic(tmp_path):
    # a salvaged file has no channel list to check the name against when it is opened: the
    # burns were silently not applied
    path = _pose_and_point_file(tmp_path / "cut.mcap", truncate=40)
    with (
        open_ros2_run(
            path, "/chaser/relpos", metadata=config_metadata(), recover=True,
            maneuver_topic="/chaser/deltav",
        ) as run,
        pytest.raises(
            MissingTopicError,
            match=r"cut\.mcap: no topic '/chaser/deltav' among the messages read \(topics: "
            r"/chaser/relpos, /lidar/point\)",
        ),
    ):  # fmt: skip
        list(run.iter_records())


def test_point_stamped_without_sigma_is_a_config_error(tmp_path):
    path = write_point_file(tmp_path / "pt.mcap")
    with pytest.raises(
        ConfigError, match=r"pt\.mcap /lidar/point: PointStamped carries no covariance"
    ):
        open_ros2_run(path, "/lidar/point", metadata=config_metadata())


def test_missing_topic_lists_present_topics(tmp_path):
    path = write_point_file(tmp_path / "pt.mcap")
    with pytest.raises(
        MissingTopicError, match=r"pt\.mcap: no topic '/relpos' \(topics: /lidar/point\)"
    ):
        open_ros2_run(path, "/relpos", metadata=config_metadata(), point_sigma_m=0.1)


def test_no_metadata_and_no_config(tmp_path):
    path = write_point_file(tmp_path / "pt.mcap")
    with pytest.raises(
        SchemaError,
        match=r"pt\.mcap: no 'rvops\.run' metadata record; give the run parameters with --config",
    ):
        open_ros2_run(path, "/lidar/point", point_sigma_m=0.1)


def test_zero_covariance_without_sigma_is_rejected(tmp_path):
    path = write_pose_file(tmp_path / "zero.mcap", n=2, cov=lambda i: np.zeros((6, 6)))
    with (
        open_ros2_run(path, "/chaser/relpos", metadata=config_metadata()) as run,
        pytest.raises(
            CovarianceError,
            match=r"zero\.mcap /chaser/relpos #0: covariance_m2 is not positive definite",
        ),
    ):
        list(run.iter_records())


def test_a_pose_covariance_below_the_sigma_floor_is_rejected(tmp_path):
    path = write_pose_file(tmp_path / "tiny.mcap", n=2, cov=lambda i: np.eye(6) * 1e-10)
    with (
        open_ros2_run(path, "/chaser/relpos", metadata=config_metadata()) as run,
        pytest.raises(
            CovarianceError,
            match=r"tiny\.mcap /chaser/relpos #0: covariance_m2 has a principal sigma of 1e-05 m, "
            r"not above 0\.001 m \(no relative-navigation sensor measures a position that "
            r"precisely\) \(position block of pose\.covariance\)",
        ),
    ):
        list(run.iter_records())


def test_zero_covariance_with_sigma_uses_the_sigma(tmp_path):
    path = write_pose_file(tmp_path / "zero.mcap", n=2, cov=lambda i: np.zeros((6, 6)))
    with open_ros2_run(
        path, "/chaser/relpos", metadata=config_metadata(), point_sigma_m=0.5
    ) as run:
        recs = list(run.iter_records())
    np.testing.assert_array_equal(recs[1].covariance_m2, 0.25 * np.eye(3))


def test_stamps_going_back_are_sorted_and_counted(tmp_path):
    path = write_pose_file(tmp_path / "back.mcap", n=3, stamps=[0, 2 * 10**9, 10**9])
    with open_ros2_run(path, "/chaser/relpos", metadata=config_metadata()) as run:
        recs = list(run.iter_records())
    assert [r.t_s for r in recs] == [0.0, 1.0, 2.0]
    assert [r.record.split()[-1] for r in recs] == ["#0", "#2", "#1"]
    assert run.skipped == {"reordered_stamps": 1}


def _bad_pose_file(path: Path, definition: str, mutate) -> Path:
    """A PoseWithCovarianceStamped file whose message definition (and messages) differ from
    the standard ones; ``mutate(msg)`` edits each message to match ``definition``."""
    with open(path, "wb") as f:
        w = Ros2Writer(f)
        schema = w.register_msgdef("geometry_msgs/msg/PoseWithCovarianceStamped", definition)
        for i in range(3):
            t_ns = EPOCH_NS + i * 10**9
            msg = pose_message(t_ns, i)
            mutate(msg)
            w.write_message("/chaser/relpos", schema, msg, log_time=t_ns, publish_time=t_ns)
        w.finish()
    return path


def _set(path: str, value):
    def mutate(msg):
        *parents, leaf = path.split(".")
        node = msg
        for name in parents:
            node = node[name]
        if value is None:
            del node[leaf]
        else:
            node[leaf] = value

    return mutate


@pytest.mark.parametrize(
    ("old", "new", "mutate", "match"),
    [
        ("float64[36] covariance", "float64[9] covariance",
         _set("pose.covariance", [1.0] * 9), "pose.covariance has 9 entries, expected 36"),
        ("float64[36] covariance", "float64[] covariance",
         _set("pose.covariance", []), "pose.covariance has 0 entries, expected 36"),
        ("float64 y\nfloat64 z\n", "float64 y\n",
         _set("pose.pose.position.z", None), "has no field pose.pose.position.z"),
        ("std_msgs/Header header\n", "",
         _set("header", None), "has no field header.stamp.sec"),
        ("string frame_id", "int32 frame_id",
         _set("header.frame_id", 7), "header.frame_id is 'int', not a string"),
        ("int32 sec", "float64 sec",
         _set("header.stamp.sec", float(EPOCH_NS // 10**9)), "header.stamp.sec is 'float', not an integer"),
        ("float64 x\nfloat64 y\nfloat64 z\n", "string x\nfloat64 y\nfloat64 z\n",
         _set("pose.pose.position.x", "1"), "pose.pose.position.x is 'str', not a number"),
    ],
)  # fmt: skip
def test_a_non_standard_definition_is_a_schema_error_naming_the_field(
    tmp_path, old, new, mutate, match
):
    assert old in POSE_COV_DEF
    path = _bad_pose_file(tmp_path / "bad.mcap", POSE_COV_DEF.replace(old, new, 1), mutate)
    reader = open_ros2_run(path, "/chaser/relpos", metadata=config_metadata())
    with pytest.raises(SchemaError, match=match):
        list(reader.iter_records())


def test_a_stamp_whose_nanosec_is_a_second_or_more_is_refused(tmp_path):
    path = _bad_pose_file(
        tmp_path / "ns.mcap", POSE_COV_DEF, _set("header.stamp.nanosec", 1_500_000_000)
    )
    reader = open_ros2_run(path, "/chaser/relpos", metadata=config_metadata())
    with pytest.raises(TimeOrderError, match=r"nanosec = 1500000000 is outside \[0, 1e9\)"):
        list(reader.iter_records())


def _raw_pose_file(path: Path, definition: bytes, encoding: str = "ros2msg") -> Path:
    with open(path, "wb") as f:
        w = McapWriter(f)
        w.start()
        sid = w.register_schema("geometry_msgs/msg/PoseWithCovarianceStamped", encoding, definition)
        cid = w.register_channel("/chaser/relpos", "cdr", sid)
        w.add_message(cid, EPOCH_NS, b"\x00\x01\x00\x00" + bytes(300), EPOCH_NS, 0)
        w.finish()
    return path


def test_an_unparseable_definition_is_one_schema_error_and_prints_nothing(tmp_path, capsys):
    path = _raw_pose_file(tmp_path / "garbage.mcap", b"this is not ]] a message definition")
    reader = open_ros2_run(path, "/chaser/relpos", metadata=config_metadata())
    with pytest.raises(SchemaError, match="cannot parse the file's definition of geometry_msgs"):
        list(reader.iter_records())
    assert capsys.readouterr().err == ""  # the parser's own complaint is not printed


def test_an_idl_definition_is_refused_on_opening(tmp_path):
    path = _raw_pose_file(tmp_path / "idl.mcap", POSE_COV_DEF.encode(), encoding="ros2idl")
    with pytest.raises(SchemaError, match="is 'ros2idl'; rvops reads ros2msg definitions"):
        open_ros2_run(path, "/chaser/relpos", metadata=config_metadata())
