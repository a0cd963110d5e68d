"""A ROS 2 bag of a quiet V-bar hold (no burn, no manoeuvre source, so manoeuvre detection is
on): the analysis filter detects no manoeuvre (docs/filters.md, "Integrity and recovery")."""

from __future__ import annotations

import numpy as np
import pytest

from rvops.replay.config import load_config
from rvops.replay.options import AnalysisOptions
from rvops.replay.read import read_file
from rvops.replay.stages import detects_maneuvers, estimate
from tests._support import passes, ros2_bags

# 1 Hz for almost three hours: 10,000 windows the test may run on, at 1e-6 each
N_FIXES = 10_000
SIGMA_M = 0.1


@pytest.mark.slow
def test_a_quiet_hold_bag_has_no_detected_manoeuvre(tmp_path):
    rng = np.random.default_rng(1)
    positions = np.array([0.0, 50.0, 0.0]) + rng.normal(0.0, SIGMA_M, (N_FIXES, 3))
    stamps = passes.EPOCH_NS + np.arange(N_FIXES) * 10**9
    bag = ros2_bags.write_pose_bag(tmp_path / "hold.mcap", stamps, positions, SIGMA_M)
    options = AnalysisOptions(config=load_config(ros2_bags.write_config(tmp_path)), quiet=True)
    pass_input = read_file(bag, options)
    assert detects_maneuvers(pass_input.telemetry, options.config)
    estimates = estimate(pass_input, options)
    assert estimates.detected_maneuvers == [], [e.text for e in estimates.nav_events]
