"""Values no spacecraft gives, through ``rvops analyze``: rejected in one line naming the record
(exit 1); values that are odd but possible: analysed, with one counted warning line
(docs/mcap-schema.md §2-§4 state the bounds, rvops/telemetry/bounds.py holds them)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tests._support import passes, ros2_bags
from tests._support.cli import assert_one_line_error, files_in, run_cli, run_cli_clean

TOPIC = "/rvops/relative_position"
SCENARIOS = Path(__file__).resolve().parents[2] / "pipelines" / "scenarios"


@pytest.fixture(scope="module")
def fast_cfg(tmp_path_factory):
    return passes.fast_config(tmp_path_factory.mktemp("cfg"))


def hold(n: int = 12, dt_ns: int = 10**10) -> list:
    return [(TOPIC, i * dt_ns, passes.measurement_json(i * dt_ns / 1e9)) for i in range(n)]


def analyze(tmp_path, fast_cfg, messages, meta=None):
    f = passes.raw_mcap(tmp_path / "in.mcap", meta or passes.metadata().to_mcap(), messages)
    return run_cli(["analyze", f, "--quiet", "--config", fast_cfg])


def assert_rejected(tmp_path, run, record: str, words: str) -> None:
    line = assert_one_line_error(run, f"in.mcap {record}: " if record else "in.mcap")
    assert words in line, line
    assert files_in(tmp_path) == ["in.mcap"]


def test_a_fix_dated_1970_is_rejected(tmp_path, fast_cfg):
    msgs = hold()
    # log_time 0 (1970-01-01) in a file whose run epoch is 2030-01-01
    msgs[4] = (TOPIC, -passes.EPOCH_NS, passes.measurement_json(-passes.EPOCH_NS / 1e9))
    run = analyze(tmp_path, fast_cfg, msgs)
    assert_rejected(tmp_path, run, f"{TOPIC} #0", "before the run epoch")


def test_a_fix_at_the_largest_log_time_is_rejected(tmp_path, fast_cfg):
    msgs = hold()
    t_ns = 2**64 - 1 - passes.EPOCH_NS
    msgs.append((TOPIC, t_ns, passes.measurement_json(t_ns / 1e9)))
    run = analyze(tmp_path, fast_cfg, msgs)
    assert_rejected(tmp_path, run, f"{TOPIC} #12", "after 2262-04-11T23:47:16.854775807Z")


@pytest.mark.parametrize(
    ("epoch", "words"),
    [
        ("2300-01-01T00:00:00Z", "is after 2262-04-11T23:47:16.854775807Z"),
        ("1969-12-31T23:59:59Z", "is before 1970-01-01T00:00:00Z"),
        ("2030-01-01T00:00:00+00:00", "ending in Z"),
        ("2030-02-30T00:00:00Z", "day is out of range for month"),
    ],
)
def test_a_run_epoch_outside_utc_in_int64_ns_is_rejected(tmp_path, fast_cfg, epoch, words):
    meta = passes.metadata().to_mcap() | {"epoch_utc": epoch}
    run = analyze(tmp_path, fast_cfg, hold(), meta)
    line = assert_one_line_error(run, "in.mcap metadata 'rvops.run': epoch_utc")
    assert words in line
    assert files_in(tmp_path) == ["in.mcap"]


@pytest.mark.parametrize(
    ("field", "value", "error"),
    [
        ("covariance_m2", [1e300, 0, 0, 0, 1e300, 0, 0, 0, 1e300], "is a sigma beyond 1e+08"),
        ("covariance_m2", [0.01, 1e300, 0, 1e300, 0.01, 0, 0, 0, 0.01], "has an entry of 1e+300"),
        ("position_m", [0.0, 1e12, 0.0], "position_m has a component of 1e+12 m"),
        (
            "covariance_m2",
            [0.01, 0, 0, 0, 1e-10, 0, 0, 0, 0.01],
            "covariance_m2 has a principal sigma of 1e-05 m, not above 0.001 m",
        ),
    ],
)
def test_a_fix_of_no_physical_size_is_rejected(tmp_path, fast_cfg, field, value, error):
    msgs = hold()
    msg = json.loads(passes.measurement_json(50.0)) | {field: value}
    msgs[5] = (TOPIC, 5 * 10**10, json.dumps(msg).encode())
    assert_rejected(tmp_path, analyze(tmp_path, fast_cfg, msgs), f"{TOPIC} #5", error)


def test_a_burn_of_no_physical_size_is_rejected(tmp_path, fast_cfg):
    burn = {
        "schema_version": "1.0", "t_s": 30.0, "dv_mps": [0.0, 2e4, 0.0], "frame": "RIC",
        "magnitude_sigma_frac": 0.01, "pointing_sigma_rad": 0.01, "kind": "hop", "executed": True,
    }  # fmt: skip
    msgs = [*hold(), ("/rvops/maneuver", 3 * 10**10, json.dumps(burn).encode())]
    run = analyze(tmp_path, fast_cfg, msgs)
    assert_rejected(tmp_path, run, "/rvops/maneuver #0", "dv_mps has a component of 20000 m/s")


def test_a_ros2_bag_stamped_years_before_its_run_epoch_is_rejected(tmp_path):
    stamps = passes.EPOCH_NS - 175_000_000 * 10**9 + np.arange(10) * 10**10  # t = -1.75e8 s
    bag = ros2_bags.write_pose_bag(tmp_path / "in.mcap", stamps, np.tile([0.0, 50.0, 0.0], (10, 1)))
    cfg = ros2_bags.write_config(tmp_path)
    run = run_cli(["analyze", bag, "--quiet", "--config", cfg])
    line = assert_one_line_error(
        run, f"in.mcap {ros2_bags.TOPIC} #0: header.stamp: t = -1.75e+08 s"
    )
    assert "before the run epoch" in line
    assert files_in(tmp_path) == ["in.mcap", "ros2.toml"]


def test_odd_but_possible_inputs_are_analysed_with_one_counted_line_each(tmp_path, fast_cfg):
    msgs = hold()
    msgs.insert(0, (TOPIC, -2 * 10**9, passes.measurement_json(-2.0)))  # 2 s before the epoch
    wide = json.loads(passes.measurement_json(60.0)) | {"sigma_m": [2e4, 2e4, 2e4]}
    del wide["covariance_m2"]
    msgs[7] = (TOPIC, 6 * 10**10, json.dumps(wide).encode())
    run = analyze(tmp_path, fast_cfg, msgs)
    assert run.code == 0, run.err
    assert "Traceback" not in run.err
    assert run.err_lines[:2] == [
        f"rvops: warning: {tmp_path / 'in.mcap'}: 1 records before the run epoch (first: "
        f"{tmp_path / 'in.mcap'} {TOPIC} #0 at t = -2 s)",
        f"rvops: warning: {tmp_path / 'in.mcap'}: 1 fixes with a sigma over 10000 m (first: "
        f"{tmp_path / 'in.mcap'} {TOPIC} #7 with a sigma of 2e+04 m)",
    ]
    # a 13-fix hold ends before the monitor arms: the third line says it has no verdict
    assert len(run.err_lines) == 3, run.err
    assert "the pass ended before the monitor armed" in run.err_lines[2]
    summary = json.loads((tmp_path / "in.summary.json").read_text())
    assert summary["input_warnings"] == {"before_epoch": 1, "large_sigma": 1}
    assert summary["measurements"] == 13


@pytest.mark.slow
def test_fixes_just_above_the_sigma_floor_are_simulated_and_analysed_cleanly(tmp_path):
    # below the floor the covariance-form filters fail: at 1e-4 m the safety-circle hold's
    # onboard filter writes a covariance that is not positive definite, at 1e-7 m the
    # ballistic pass's assessment fails on its own filter's
    scenario = (SCENARIOS / "msr_ballistic.toml").read_text()
    assert "\nsigma_m = 0.1\n" in scenario
    path = tmp_path / "fine.toml"
    path.write_text(scenario.replace("\nsigma_m = 0.1\n", "\nsigma_m = 1.01e-3\n"))
    run_cli_clean(["simulate", path, "-o", tmp_path / "fine.mcap", "--quiet"])
    run = run_cli_clean(["analyze", tmp_path / "fine.mcap", "-o", tmp_path / "out", "--quiet"])
    assert run.code == 0, run.err


def test_a_scenario_whose_drag_is_a_reentry_is_refused_in_one_line(tmp_path):
    # a deputy B of 100 m^2/kg at 400 km: 0.0123 m/s^2 (1e4 took the simulation 44 s)
    scenario = (SCENARIOS / "leo_far_range_ei_spiral.toml").read_text()
    assert "\nballistic_coeff_deputy_m2_kg = 0.010\n" in scenario
    path = tmp_path / "reentry.toml"
    path.write_text(scenario.replace("deputy_m2_kg = 0.010\n", "deputy_m2_kg = 100.0\n"))
    run = run_cli(["simulate", path, "-o", tmp_path / "x.mcap", "--quiet"])
    assert_one_line_error(
        run,
        "reentry.toml: [drag]: the drag deceleration at the chief's perigee (400 km) is up to "
        "0.0123 m/s^2; rvops models at most 0.01 m/s^2",
        exit_code=2,
    )
    assert files_in(tmp_path) == ["reentry.toml"]
