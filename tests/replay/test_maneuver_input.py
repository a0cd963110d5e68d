"""How a pass gets its manoeuvres and its capture corridor, and what bad input does: the
--maneuvers file, the ROS 2 manoeuvre topic, the run metadata's capture_corridor; one line on
stderr and the documented exit code for each mistake, no outputs; and the one stderr line of a
pass whose navigation never became healthy."""

from __future__ import annotations

import json

import pytest
from mcap_ros2.writer import Writer as Ros2Writer

from rvops.cli import main as cli_main
from rvops.errors import ConfigError, SchemaError
from rvops.replay.config import AnalysisConfig
from rvops.replay.maneuver_file import load_maneuvers
from rvops.telemetry.mcap_io import open_run
from rvops.telemetry.records import RunMetadata
from tests._support import passes, ros2_bag
from tests._support.cli import run_cli_clean
from tests._support.ros2_msgdefs import POINT_MSGDEF

FILE = """
[[maneuver]]
t_s = 300.0
dv_mps = [0.001, 0.0, 0.0]
frame = "LVLH"
kind = "hop"

[[maneuver]]
t_s = 100.0
dv_mps = [0.0, -0.002, 0.0]
magnitude_sigma_frac = 0.02
executed = false
"""


def cli(args, capsys) -> tuple[int, str]:
    try:
        cli_main(["analyze", *map(str, args), "--quiet"])
        code = 0
    except SystemExit as exc:
        code = exc.code or 0
    return code, capsys.readouterr().err.strip()


def test_maneuvers_file_reads_the_maneuver_records_in_time_order(tmp_path):
    path = tmp_path / "burns.toml"
    path.write_text(FILE)
    first, second = load_maneuvers(path, AnalysisConfig())
    assert (first.t_s, first.executed, first.magnitude_sigma_frac) == (100.0, False, 0.02)
    assert (second.t_s, second.frame, second.kind) == (300.0, "LVLH", "hop")
    assert second.pointing_sigma_rad == AnalysisConfig().maneuver_pointing_sigma_rad
    assert first.record == f"{path} [[maneuver]] #2"


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[[maneuver]]\ndv_mps = [0, 0, 0]", r"\[\[maneuver\]\] #1 t_s: required key is missing"),
        ('[[maneuver]]\nt_s = 1\ndv_mps = [0, 0, 0]\nframe = "ECI"', r"frame: expected one of"),
        ("[[maneuver]]\nt_s = 1\ndv_mps = [0, 0]", r"dv_mps: expected a list of 3 numbers"),
        ('[[maneuver]]\nt_s = 1\ndv_mps = [0, 0, 0]\nkind = "Hop!"', r"kind: expected"),
        ("[[maneuver]]\nt_s = 1\ndv_mps = [0, 0, 0]\ndvv = 1", r"dvv: unknown key"),
        ("[burns]\nx = 1", r"\[burns\]: unknown table"),
        # the bounds of the /rvops/maneuver records (rvops.telemetry.bounds); past them the
        # arithmetic overflowed into tracebacks
        (
            "[[maneuver]]\nt_s = 1e300\ndv_mps = [0, 0, 0]",
            r"#1 t_s: expected a number in \[-86400, ",
        ),
        (
            "[[maneuver]]\nt_s = -1e12\ndv_mps = [0, 0, 0]",
            r"#1 t_s: expected a number in \[-86400, ",
        ),
        ("[[maneuver]]\nt_s = 1\ndv_mps = [0, 1e300, 0]", r"dv_mps: .* in \[-10000, 10000\]"),
        (
            "[[maneuver]]\nt_s = 1\ndv_mps = [0, 0, 0]\nmagnitude_sigma_frac = 1e300",
            r"magnitude_sigma_frac: expected a number in \[0, 1\], got 1e\+300",
        ),
        (
            "[[maneuver]]\nt_s = 1\ndv_mps = [0, 0, 0]\npointing_sigma_rad = 4",
            r"pointing_sigma_rad: expected a number in \[0, 3\.14159\], got 4",
        ),
        # a burn listed twice (or two at one instant) was applied twice, without a word
        (
            "[[maneuver]]\nt_s = 5\ndv_mps = [0.02, 0, 0]\n[[maneuver]]\nt_s = 1\n"
            "dv_mps = [0, 0, 0]\n[[maneuver]]\nt_s = 5\ndv_mps = [0.02, 0, 0]",
            r"burns\.toml: \[\[maneuver\]\]: #1 and #3 are both at t_s = 5 \(one burn listed twice",
        ),
    ],
)
def test_bad_maneuvers_file_is_one_config_error_naming_the_entry(tmp_path, text, match):
    path = tmp_path / "burns.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_maneuvers(path, AnalysisConfig())


def test_a_burn_at_the_bounds_of_a_maneuvers_file_analyses_without_overflow(tmp_path):
    """The largest burn, execution errors and burn time a file may hold keep the arithmetic
    finite: no numpy warning, at most a one-line error."""
    src = passes.write_pass(tmp_path / "run.mcap", n=30)
    meta = ros2_bag.convert(src, tmp_path / "bag.mcap")
    burns = tmp_path / "burns.toml"
    burns.write_text(
        "[[maneuver]]\nt_s = 100\ndv_mps = [1e4, -1e4, 1e4]\nmagnitude_sigma_frac = 1\n"
        "pointing_sigma_rad = 3.14159\n[[maneuver]]\nt_s = 31622400\ndv_mps = [1, 0, 0]\n"
    )
    cfg = tmp_path / "run.toml"
    cfg.write_text(
        ros2_bag.analysis_config(meta, prediction={"horizon_revs": 0.05, "grid_points": 16})
    )
    args = [tmp_path / "bag.mcap", "--topic", ros2_bag.POSE_TOPIC, "--config", cfg]
    run = run_cli_clean(["analyze", *args, "-q", "--maneuvers", burns])
    assert run.code in (0, 1), run.err
    assert all(line.startswith("rvops: ") for line in run.err_lines), run.err


def test_maneuvers_file_for_a_pass_that_has_its_own_is_a_usage_error(tmp_path, capsys):
    run = passes.write_pass(tmp_path / "run.mcap", n=10, burns=[(45.0, (0.001, 0.0, 0.0))])
    burns = tmp_path / "burns.toml"
    burns.write_text(FILE)
    code, err = cli([run, "--maneuvers", burns, "--config", passes.fast_config(tmp_path)], capsys)
    assert code == 2
    assert "already carries its manoeuvres" in err
    assert "\n" not in err
    assert not (tmp_path / "run.rrd").exists()


def test_maneuver_topic_needs_a_ros2_input(tmp_path, capsys):
    run = passes.write_pass(tmp_path / "run.mcap", n=5)
    code, err = cli([run, "--maneuver-topic", "/dv"], capsys)
    assert code == 2
    assert "--maneuver-topic applies to ROS 2 input only" in err


def test_maneuver_topic_of_the_wrong_type_or_missing_is_bad_input(tmp_path, capsys):
    src = passes.write_pass(tmp_path / "run.mcap", n=10)
    meta = ros2_bag.convert(src, tmp_path / "bag.mcap")
    cfg = tmp_path / "run.toml"
    cfg.write_text(ros2_bag.analysis_config(meta))
    base = [tmp_path / "bag.mcap", "--topic", ros2_bag.POSE_TOPIC, "--config", cfg]
    code, err = cli([*base, "--maneuver-topic", "/nope"], capsys)
    assert code == 1
    assert "no topic '/nope'" in err
    code, err = cli([*base, "--maneuver-topic", ros2_bag.POSE_TOPIC], capsys)
    assert code == 2
    assert "is the measurement topic" in err
    wrong = tmp_path / "wrong.mcap"
    with open(wrong, "wb") as f:
        w = Ros2Writer(f)
        sid = w.register_msgdef("geometry_msgs/msg/PointStamped", POINT_MSGDEF)
        msg = {"header": {"stamp": {"sec": 1893456001, "nanosec": 0}, "frame_id": "ric"},
               "point": {"x": 0.0, "y": 0.0, "z": 0.0}}  # fmt: skip
        w.write_message("/dv", sid, msg, passes.EPOCH_NS + 10**9, passes.EPOCH_NS + 10**9, 0)
        w.finish()
    code, err = cli([wrong, "--topic", "/dv", "--maneuver-topic", "/dv", "--config", cfg], capsys)
    assert code == 2  # the same topic twice
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".rrd") == []


def test_capture_corridor_round_trips_through_the_run_metadata(tmp_path):
    corridor = {
        "start_s": 10.0,
        "axis_ric": [0.0, 1.0, 0.0],
        "half_angle_deg": 10.0,
        "length_m": 12.5,
    }
    meta = passes.metadata(capture_corridor=corridor)
    path = passes.write_pass(tmp_path / "run.mcap", n=5, meta=meta)
    assert open_run(path).metadata.capture_corridor == corridor


def test_bad_capture_corridor_in_the_metadata_is_a_schema_error():
    data = passes.metadata().to_mcap() | {"capture_corridor": json.dumps({"length_m": -2})}
    with pytest.raises(
        SchemaError, match=r"run.mcap metadata 'rvops.run': capture_corridor: length_m"
    ):
        RunMetadata.from_mcap(data, "run.mcap")


def test_a_pass_whose_navigation_never_became_healthy_says_so_on_stderr(tmp_path, capsys):
    # a gate that rejects nearly every fix (threshold 0.024): never healthy once armed
    run = passes.write_pass(tmp_path / "run.mcap", n=40, sigma_m=0.1)
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(passes.FAST_CONFIG + "[filter]\ngate_probability = 0.001\n")
    code, err = cli([run, "--config", cfg], capsys)
    assert code == 0  # a bad pass is not bad input
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert "navigation never became healthy" in lines[0]
    assert "collision verdict of this pass is not trusted" in lines[0]
    s = json.loads((tmp_path / "run.summary.json").read_text())
    assert s["navigation"]["ever_healthy"] is False
    assert s["worst_state"] == "NAV_DEGRADED"
    assert s["nav_degraded_time_s"] >= 0.9 * s["epochs"] * 10.0


UNARMED_LINE = "the pass ended before the monitor armed"


def test_a_clean_hold_shorter_than_the_arming_time_is_not_reported_degraded(tmp_path, capsys):
    # 100 s of fixes: the monitor arms 0.05 rev (366 s on Mars) after the first fix
    run = passes.write_pass(tmp_path / "run.mcap", n=10, sigma_m=0.1)
    code, err = cli([run, "--config", passes.fast_config(tmp_path)], capsys)
    assert code == 0
    lines = err.splitlines()
    assert len(lines) == 1, err  # no verdict, but no navigation failure either
    assert UNARMED_LINE in lines[0]
    assert "not a collision verdict" in lines[0]
    s = json.loads((tmp_path / "run.summary.json").read_text())
    assert s["navigation"]["ever_healthy"] is True
    assert s["nav_degraded_time_s"] == 0.0
    assert s["armed_time_s"] == 0.0


def test_an_armed_pass_has_its_armed_time_and_no_unarmed_line(tmp_path, capsys):
    run = passes.write_pass(tmp_path / "run.mcap", n=40, sigma_m=0.1)  # 400 s > 366 s
    code, err = cli([run, "--config", passes.fast_config(tmp_path)], capsys)
    assert code == 0
    assert UNARMED_LINE not in err
    s = json.loads((tmp_path / "run.summary.json").read_text())
    assert 0.0 < s["armed_time_s"] <= sum(s["time_in_state_s"].values())


def test_a_short_hold_locked_out_by_the_gate_is_still_reported(tmp_path, capsys):
    run = passes.write_pass(tmp_path / "run.mcap", n=10, sigma_m=0.1)
    cfg = tmp_path / "cfg.toml"
    cfg.write_text(passes.FAST_CONFIG + "[filter]\ngate_probability = 0.001\n")
    code, err = cli([run, "--config", cfg], capsys)
    assert code == 0
    lines = err.splitlines()
    assert len(lines) == 2, err
    assert UNARMED_LINE in lines[0]
    assert "navigation never became healthy (" in lines[1]
    assert "fixes rejected" in lines[1]
    s = json.loads((tmp_path / "run.summary.json").read_text())
    assert s["navigation"]["ever_healthy"] is False
    assert s["worst_state"] == "NAV_DEGRADED"
