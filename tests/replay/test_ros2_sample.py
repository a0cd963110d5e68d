"""The shipped sample pass converted to a ROS 2 bag (PoseWithCovarianceStamped, the same fixes)
against the native file: with its burns on a Vector3Stamped topic or in a
--maneuvers file the states are the native ones epoch for epoch; without them rvops detects
the burns in the innovations, tracks the truth, and differs from the native states only in a
stated window after each burn, and only by being more cautious."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from rvops.replay.analyze import analyze_run
from rvops.replay.config import load_config
from rvops.replay.options import AnalysisOptions
from rvops.replay.read import read_file, truth_at
from rvops.safety.states import severity_rank
from rvops.telemetry.mcap_io import open_run
from rvops.telemetry.records import ManeuverRecord
from tests._support import ros2_bag

SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "sample_pass.mcap"
CLI_TIMEOUT_S = 300
WITHIN_3SIGMA_MIN = 0.95  # required fraction of epochs with the truth inside 3 sigma
# Without its manoeuvres the bag's analysis learns each hop's delta-v from the fixes: about
# 15 fixes to detect a 2-4 mm/s impulse at 0.1 m noise, then some 20 more until the velocity
# uncertainty is back near the execution error the native file knows (1.5 %). Meanwhile the
# honest, larger covariance can raise WARNING/ABORT. Measured: all differences within 322 s of
# a burn (docs/filters.md, "Manoeuvre detection").
DIFFERENCE_WINDOW_S = 400.0
BURN_TIME_TOL_S = 30.0  # detected burn time vs the recorded one


def states_of(path: Path) -> np.ndarray:
    return pl.read_parquet(path)["state"].to_numpy()


def run_cli(*args) -> subprocess.CompletedProcess:
    env = os.environ | {"RERUN_ANALYTICS": "off", "MPLBACKEND": "Agg"}
    cmd = [sys.executable, "-m", "rvops.cli", "analyze", *map(str, args), "--quiet"]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=CLI_TIMEOUT_S)


@pytest.fixture(scope="module")
def native(tmp_path_factory):
    folder = tmp_path_factory.mktemp("native")
    done = run_cli(SAMPLE, "-o", folder / "native.rrd")
    assert done.returncode == 0, done.stderr
    return folder / "native.epochs.parquet"


@pytest.fixture(scope="module")
def bag(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bag")
    meta = ros2_bag.convert(SAMPLE, folder / "bag.mcap", with_maneuvers=True)
    (folder / "run.toml").write_text(ros2_bag.analysis_config(meta))
    return folder


def burn_times() -> np.ndarray:
    return np.array(
        [r.t_s for r in open_run(SAMPLE).iter_records() if isinstance(r, ManeuverRecord)]
    )


@pytest.mark.slow
def test_the_manoeuvre_topic_gives_the_native_states(native, bag):
    out = bag / "topic.rrd"
    done = run_cli(bag / "bag.mcap", "--topic", ros2_bag.POSE_TOPIC, "--maneuver-topic",
                   ros2_bag.DV_TOPIC, "--config", bag / "run.toml", "-o", out)  # fmt: skip
    assert done.returncode == 0, done.stderr
    np.testing.assert_array_equal(states_of(bag / "topic.epochs.parquet"), states_of(native))
    s = json.loads((bag / "topic.summary.json").read_text())
    assert s["navigation"]["detected_maneuvers"] == []
    assert s["final_state"] == "CAPTURED"


@pytest.mark.slow
def test_a_maneuvers_file_gives_the_native_states(native, bag):
    lines = []
    for r in open_run(SAMPLE).iter_records():
        if isinstance(r, ManeuverRecord):
            dv = ", ".join(repr(float(v)) for v in r.dv_mps)
            lines += ["[[maneuver]]", f"t_s = {r.t_s!r}", f"dv_mps = [{dv}]",
                      f'frame = "{r.frame}"', f'kind = "{r.kind}"', ""]  # fmt: skip
    burns = bag / "burns.toml"
    burns.write_text("\n".join(lines))
    options = AnalysisOptions(
        topic=ros2_bag.POSE_TOPIC, config=load_config(bag / "run.toml"), maneuvers=burns
    )
    result = analyze_run(bag / "bag.mcap", options)
    np.testing.assert_array_equal(result.epochs.state.astype(str), states_of(native))


@pytest.fixture(scope="module")
def detected(bag):
    options = AnalysisOptions(topic=ros2_bag.POSE_TOPIC, config=load_config(bag / "run.toml"))
    return analyze_run(bag / "bag.mcap", options)


@pytest.mark.slow
def test_without_manoeuvres_the_burns_are_detected(detected):
    found = np.array([d.t_s for d in detected.detected_maneuvers])
    hops = burn_times()[:5]  # four hops and the start of the straight line
    assert found.size >= hops.size
    assert np.all(np.min(np.abs(found[:, None] - hops[None, :]), axis=0) <= BURN_TIME_TOL_S)
    assert detected.epochs.state[-1] == "CAPTURED"


@pytest.mark.slow
def test_without_manoeuvres_the_estimate_stays_within_3_sigma(detected):
    e = detected.epochs
    truth = truth_at(read_file(SAMPLE, AnalysisOptions()).telemetry, e.t_s)
    sd = np.sqrt(np.diagonal(e.P[:, :3, :3], axis1=1, axis2=2))
    inside = np.all(np.abs(e.x[:, :3] - truth[:, :3]) <= 3 * sd, axis=1)
    assert inside.mean() >= WITHIN_3SIGMA_MIN


@pytest.mark.slow
def test_without_manoeuvres_the_states_differ_only_after_burns_and_to_the_cautious_side(
    native, detected
):
    mine, theirs = detected.epochs.state.astype(str), states_of(native)
    t = detected.epochs.t_s
    differ = np.flatnonzero(mine != theirs)
    burns = burn_times()
    since = t[differ, None] - burns[None, :]
    since = np.where(since >= 0, since, np.inf).min(axis=1)
    assert np.all(since <= DIFFERENCE_WINDOW_S), t[differ][since > DIFFERENCE_WINDOW_S]
    assert all(severity_rank(a) >= severity_rank(b) for a, b in zip(mine[differ], theirs[differ], strict=True))  # fmt: skip


@pytest.mark.slow
def test_without_detection_the_lock_out_is_nav_degraded_and_recovered(bag):
    cfg = bag / "off.toml"
    cfg.write_text((bag / "run.toml").read_text() + '\n[navigation]\ndetect_maneuvers = "off"\n')
    options = AnalysisOptions(topic=ros2_bag.POSE_TOPIC, config=load_config(cfg))
    result = analyze_run(bag / "bag.mcap", options)
    e = result.epochs
    kinds = [ev.name for ev in result.nav_events]
    assert "reacquired" in kinds
    assert np.any(e.state.astype(str) == "NAV_DEGRADED")
    assert result.detected_maneuvers == []
