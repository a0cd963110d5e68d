"""The monitor arms after the filter has converged (Goggin Exhibit 6: within 0.05 rev).

On the shipped four-hops + straight-line sample (Goggin case 2) there must be no alarm at the
first fixes, where the Pc describes the filter's velocity prior (and, the straight line being
the planned capture corridor, none at all: docs/safety.md §6).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from rvops.errors import ConfigError
from rvops.replay.analyze import analyze_run
from rvops.replay.config import AnalysisConfig
from rvops.replay.options import AnalysisOptions
from rvops.replay.tables import summary

SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "sample_pass.mcap"
STRAIGHT_LINE_START_S = 18_000.0  # after the half-rev hold and four half-rev hops (~18,310 s)


@pytest.fixture(scope="module")
def armed_and_unarmed():
    armed = summary(analyze_run(SAMPLE))
    unarmed = summary(analyze_run(SAMPLE, AnalysisOptions(config=AnalysisConfig(arm_after_revs=0))))
    return armed, unarmed


def test_no_alarm_while_the_filter_converges(armed_and_unarmed):
    armed, unarmed = armed_and_unarmed
    assert unarmed["first_warning_time_s"] == 0.0  # the prior alone is alarm-level
    assert armed["first_caution_time_s"] == 0.0
    assert armed["first_warning_time_s"] is None
    assert armed["abort_recommendations"] == []
    assert armed["time_in_state_s"]["FINAL_APPROACH"] > 0.0
    assert armed["peak_pc_time_s"] > STRAIGHT_LINE_START_S  # the start-up is not the peak
    assert armed["peak_pc_unarmed_time_s"] < STRAIGHT_LINE_START_S
    # Arming changes states only, never the Pc series or the total probability.
    assert armed["total_collision_probability"] == unarmed["total_collision_probability"]
    assert unarmed["peak_pc_unarmed"] is None  # armed from the first fix


def test_arm_after_revs_is_validated():
    with pytest.raises(ConfigError, match="arm_after_revs"):
        AnalysisConfig(arm_after_revs=-1.0)
