"""The capture corridor, the capture test with uncertainty, the new states' priorities and the
severity order (rvops.safety.corridor, monitor.classify_states, states)."""

import warnings
from dataclasses import replace

import numpy as np
import pytest

from rvops.errors import ConfigError
from rvops.safety.assess import AssessmentConfig
from rvops.safety.corridor import (
    MAX_CORRIDOR_M,
    CaptureCorridor,
    capture_flags,
    corridor_from_mapping,
    corridor_problems,
    in_corridor,
)
from rvops.safety.monitor import captured_epochs, classify_states
from rvops.safety.risk import goggin_window
from rvops.safety.states import SEVERITY, STATE_NAMES, SafetyState, severity_rank, worst_state
from rvops.telemetry.bounds import MAX_DISTANCE_M

S = SafetyState
R_M = 2.0
CORRIDOR = CaptureCorridor(length_m=12.5, start_s=100.0, half_angle_deg=10.0)


@pytest.mark.parametrize(
    ("t_s", "position", "inside"),
    [
        (150.0, (0.0, 10.0, 0.0), True),  # on the V-bar
        (150.0, (1.5, 10.0, 0.0), True),  # 8.5 deg off the axis
        (150.0, (2.5, 10.0, 0.0), False),  # 14 deg off the axis, outside the R cylinder
        (150.0, (0.0, 13.0, 0.0), False),  # beyond the corridor's length
        (150.0, (0.0, -5.0, 0.0), False),  # behind the target
        (150.0, (1.9, 0.5, 0.0), True),  # near the target: the cylinder of radius R
        (50.0, (0.0, 10.0, 0.0), False),  # before the planned final approach
    ],
)
def test_corridor_geometry(t_s, position, inside):
    assert in_corridor([t_s], [position], CORRIDOR, R_M).tolist() == [inside]


def test_no_corridor_means_never_inside():
    assert not in_corridor([1.0, 2.0], np.zeros((2, 3)), None, R_M).any()


def test_corridor_problems_name_each_bad_key():
    problems = dict(corridor_problems({"length_m": -1, "half_angle_deg": 95, "axis_ric": [0, 0, 0],
                                       "start_s": 10.0, "end_s": 5.0, "colour": "red"}))  # fmt: skip
    assert set(problems) == {"length_m", "half_angle_deg", "axis_ric", "end_s", "colour"}
    assert corridor_problems({}) == [
        ("length_m", "required (a cone), or give planned_arc (a tube)")
    ]
    with pytest.raises(
        ConfigError, match=r"capture corridor: length_m: expected a number in \(0, 1e\+08\]"
    ):
        corridor_from_mapping({"length_m": 0.0})


def test_corridor_lengths_have_the_records_distance_bound():
    """Past it the corridor's arithmetic overflowed (numpy warnings) and a planned arc of 1e300
    m was accepted."""
    assert MAX_CORRIDOR_M == MAX_DISTANCE_M  # one bound; this layer cannot import telemetry
    problems = dict(corridor_problems({"length_m": 1e300, "radius_m": 2e8}))
    assert problems == {
        "length_m": "expected a number in (0, 1e+08], got 1e+300",
        "radius_m": "expected a number in (0, 1e+08], got 200000000.0",
    }
    arc = [[0.0, 0.0, 1e300, 0.0, 0.0], [10.0, 0.0, 49.0, 0.0, 1.0]]
    assert corridor_problems({"planned_arc": arc}) == [
        ("planned_arc", "positions and tube radii must be within 1e+08 m")
    ]


@pytest.mark.parametrize("axis", [(1e300, 0.0, 0.0), (1e-320, 0.0, 0.0), (3.0, 0.0, 0.0)])
def test_an_axis_of_any_length_is_its_direction(axis):
    """Normalised by its largest component first: [1e300, 0, 0] overflowed to a zero axis (and
    a silently wrong corridor), [1e-320, 0, 0] underflowed and was refused as zero."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        corridor = CaptureCorridor(axis_ric=axis, length_m=50.0)
    assert corridor.axis_ric == (1.0, 0.0, 0.0)


# A planned arc: from (0, 50, 0) at t = 100 s to the centre at t = 200 s, tube 0 -> 4 m.
ARC = CaptureCorridor(
    planned_arc=((100.0, 0.0, 50.0, 0.0, 0.0), (150.0, 10.0, 25.0, 0.0, 2.0), (200.0, 0.0, 0.0, 0.0, 4.0)),
    end_s=210.0,
)  # fmt: skip


@pytest.mark.parametrize(
    ("t_s", "position", "inside"),
    [
        (100.0, (0.0, 51.9, 0.0), True),  # at the burn: within R of the plan
        (100.0, (0.0, 52.1, 0.0), False),
        (125.0, (5.0, 37.5, 0.0), True),  # on the arc, interpolated in time
        (125.0, (5.0, 37.5, 2.9), True),  # tube 1 m + R = 3 m
        (125.0, (5.0, 37.5, 3.1), False),
        (125.0, (0.0, 25.0, 0.0), False),  # on the path, but early: the plan is a trajectory
        (150.0, (0.0, 25.0, 0.0), False),  # 10 m off the plan radially (no cone would hold
        (190.0, (2.0, 5.0, 0.0), True),  # the arc arriving across the V-bar)
        (205.0, (0.0, 5.9, 0.0), True),  # after the planned arrival: held at the centre
        (205.0, (0.0, 6.1, 0.0), False),
        (215.0, (0.0, 0.5, 0.0), False),  # after end_s
        (99.0, (0.0, 50.0, 0.0), False),  # before the burn
    ],
)
def test_planned_arc_tube_geometry(t_s, position, inside):
    assert in_corridor([t_s], [position], ARC, R_M).tolist() == [inside]


def test_planned_arc_problems_and_the_mapping_round_trip():
    rows = [list(r) for r in ARC.planned_arc]
    assert corridor_from_mapping({"planned_arc": rows, "end_s": 210.0}) == ARC
    assert ARC.window_s() == (100.0, 210.0)
    problems = dict(corridor_problems({"planned_arc": rows, "length_m": 5.0}))
    assert problems == {"length_m": "not with planned_arc (a tube)"}
    for arc, message in [
        (rows[:1], "expected at least 2 rows"),
        ([rows[0], rows[1][:4]], "row 1: expected 5 finite numbers"),
        ([rows[1], rows[0]], "times .column 0. must increase"),
        ([rows[0], [*rows[1][:4], -1.0]], "tube radii .column 4. must be >= 0"),
    ]:
        with pytest.raises(ConfigError, match=f"capture corridor: planned_arc: {message}"):
            corridor_from_mapping({"planned_arc": arc})
    with pytest.raises(ConfigError, match="end_s: must be after start_s = 100.0, got 90.0"):
        corridor_from_mapping({"planned_arc": rows, "end_s": 90.0})


def test_leaving_the_planned_arc_brings_the_alarms_back():
    # a collision course all along (Pc = 1): on the plan, then 6 m off it from t = 140 s
    t = np.arange(100.0, 200.0, 10.0)
    arc = np.asarray(ARC.planned_arc)
    planned = np.stack([np.interp(t, arc[:, 0], arc[:, k]) for k in (1, 2, 3)], axis=-1)
    x = planned + np.where(t >= 140.0, 6.0, 0.0)[:, None] * [0.0, 0.0, 1.0]
    inside = in_corridor(t, x, ARC, R_M)
    ones = np.ones(t.size)
    states = classify_states(ones, ones.astype(bool), np.full(t.size, 10.0), R_M, 1e-5, 3,
                             corridor=inside, capture=np.zeros(t.size, bool))  # fmt: skip
    assert [S(s).name for s in states] == ["FINAL_APPROACH"] * 4 + ["WARNING"] * 2 + ["ABORT"] * 4


def test_capture_uses_the_uncertainty_and_the_closing_distance_in_the_corridor():
    # last fixes of a docking at 0.05 m/s every 10 s; position sigma 0.04 m
    t = np.array([0.0, 10.0, 20.0])
    x = np.array([[0.0, 3.1, 0.0, 0, -0.05, 0], [0.0, 2.6, 0.0, 0, -0.05, 0], [0.0, 2.03, 0.0, 0, -0.05, 0]])  # fmt: skip
    P = np.tile(np.diag([0.04**2] * 3 + [1e-6] * 3), (3, 1, 1))
    inside = np.ones(3, bool)
    # 3.1 - 0.12 - 0.5 > 2; 2.6 - 0.12 - 0.5 < 2; 2.03 - 0.12 - 0.5 < 2
    assert capture_flags(t, x, P, R_M, inside, np.ones(3, bool), 3.0).tolist() == [
        False,
        True,
        True,
    ]
    # outside the corridor only the range counts
    assert not capture_flags(t, x, P, R_M, ~inside, np.ones(3, bool), 3.0).any()
    hold = x.copy()
    hold[:, 4] = 0.0  # a hold at 2.6 m is not a capture
    assert capture_flags(t, hold, P, R_M, inside, np.ones(3, bool), 3.0).tolist() == [
        False,
        False,
        True,
    ]


def test_an_unhealthy_navigation_filter_captures_nothing():
    # the estimate inside the sphere, in and out of the corridor: a capture only while the
    # filter is healthy (an estimate that drifts into the sphere unchecked is no capture)
    t = np.array([0.0, 10.0, 20.0])
    x = np.array([[0.0, 2.6, 0.0, 0, -0.05, 0], [0.0, 1.5, 0.0, 0, -0.05, 0], [0.0, 0.5, 0.0, 0, -0.05, 0]])  # fmt: skip
    P = np.tile(np.diag([0.04**2] * 3 + [1e-6] * 3), (3, 1, 1))
    healthy = np.array([True, False, True])
    for corridor in (np.ones(3, bool), np.zeros(3, bool)):
        assert not capture_flags(t, x, P, R_M, corridor, np.zeros(3, bool), 3.0).any()
        # 2.6 m is outside; 1.5 m is inside the 2 m sphere but unchecked; 0.5 m checked
        assert capture_flags(t, x, P, R_M, corridor, healthy, 3.0).tolist() == [False, False, True]
    # in the state machine: NAV_DEGRADED (not CAPTURED) while the estimate is unchecked
    ones = np.ones(3)
    capture = capture_flags(t, x, P, R_M, np.ones(3, bool), healthy, 3.0)
    states = classify_states(ones, ones.astype(bool), np.linalg.norm(x[:, :3], axis=1), R_M,
                             1e-5, 3, nav_degraded=~healthy, corridor=np.ones(3, bool),
                             capture=capture)  # fmt: skip
    assert [S(s).name for s in states] == ["FINAL_APPROACH", "NAV_DEGRADED", "CAPTURED"]


def test_the_risk_window_closes_at_the_confirmed_capture():
    # a coast into the sphere with lost navigation, then a healthy epoch: the counting goes
    # on through the unchecked epochs and ends before the first CAPTURED one; a corridor
    # capture at 2.03 m (outside the 2 m sphere) ends it too
    t = np.arange(5) * 10.0
    x = np.zeros((5, 6))
    x[:, 1], x[:, 4] = [8.0, 5.0, 1.5, 0.5, 0.2], -0.01
    P = np.tile(np.diag([0.04**2] * 3 + [1e-6] * 3), (5, 1, 1))
    cfg = AssessmentConfig(hardbody_radius_m=R_M)
    degraded = np.array([False, False, True, False, False])
    captured = captured_epochs(t, x, P, cfg, degraded)
    assert captured.tolist() == [False, False, False, True, True]
    assert goggin_window(captured, 1).tolist() == [False, True, True, False, False]
    x[:, 1] = [8.0, 5.0, 2.6, 2.03, 2.03]
    corridor = replace(cfg, corridor=CaptureCorridor(length_m=12.5, start_s=0.0))
    captured = captured_epochs(t, x, P, corridor, np.zeros(5, bool))
    assert goggin_window(captured, 0).tolist() == [True, True, True, False, False]
    # without the corridor 2.03 m is no capture: the window stays open to the end
    assert goggin_window(captured_epochs(t, x, P, cfg), 0).all()


def test_state_priorities():
    pc = np.array([0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0])
    hit = np.array([0, 1, 1, 1, 1, 1, 1, 1, 0, 1, 1, 1], bool)
    corridor = np.array([0, 0, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0], bool)
    degraded = np.array([0, 1, 0, 0, 0, 0, 1, 0, 1, 0, 0, 0], bool)
    capture = np.zeros(12, bool)
    capture[-1] = True
    states = classify_states(pc, hit, np.full(12, 10.0), R_M, 1e-5, 3, None, degraded, corridor, capture)  # fmt: skip
    assert [S(s).name for s in states] == [
        "NOMINAL", "NAV_DEGRADED", "WARNING", "WARNING", "ABORT",  # NAV_DEGRADED > CAUTION
        "FINAL_APPROACH", "NAV_DEGRADED",  # no WARNING/ABORT in the corridor
        "CAUTION", "NAV_DEGRADED", "WARNING", "WARNING",  # the count restarts after it
        "CAPTURED",
    ]  # fmt: skip


def test_severity_order_and_worst_state():
    assert worst_state(["NOMINAL", "CAPTURED", "FINAL_APPROACH"]) == "FINAL_APPROACH"
    assert worst_state(["NOMINAL", "NAV_DEGRADED", "CAUTION", "CAPTURED"]) == "NAV_DEGRADED"
    assert worst_state(["NAV_DEGRADED", "WARNING"]) == "WARNING"
    assert worst_state(["ABORT", "CAPTURED"]) == "ABORT"
    assert worst_state([]) is None
    assert severity_rank("NOMINAL") < severity_rank("NAV_DEGRADED") < severity_rank("ABORT")
    assert sorted(s.name for s in SEVERITY) == sorted(STATE_NAMES)  # every state is ranked
