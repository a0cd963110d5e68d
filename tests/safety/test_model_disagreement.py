"""Predictor disagreement on constructed cases whose answer is known: a chaser put on an exact
HCW collision course 4.4 km from the client in an 85 deg LEO, where J2 (propagated here through
the nonlinear J2 dynamics of orbit.py, independently of both predictors) moves the pass metres
off the client, so the two predictions must differ; the same course at 440 m, where J2 moves
the pass by a fraction of the position sigma, so they must agree; and a state far from the
client, below the floor, which is not compared."""

import numpy as np
import pytest

from rvops.bodies import EARTH, ChiefOrbit
from rvops.dynamics.cw import cw_stm
from rvops.dynamics.orbit import propagate_relative
from rvops.safety.assess import AssessmentConfig, assess_epochs
from rvops.safety.model_disagreement import compare_models

CHIEF = ChiefOrbit.circular(EARTH, 400e3, i_rad=np.radians(85.0))
N = CHIEF.mean_motion_rad_s
TAU_S = 0.5 * CHIEF.period_s  # the HCW collision half an orbit ahead
P0 = np.diag([1.0, 1.0, 1.0, 1e-6, 1e-6, 1e-6])  # 1 m, 1 mm/s
# the default grid: at ~1 m/s a coarser grid steps over the 2 m sphere (Pc 1e-9 at 400 points)
CFG = AssessmentConfig(model="cw", hardbody_radius_m=2.0, grid_points=1000)


def _course(v_mps):
    """The state that HCW brings to the client's centre with velocity v after TAU_S."""
    return cw_stm(N, -TAU_S) @ np.r_[0.0, 0.0, 0.0, v_mps]


FAR = _course([0.5, -0.3, 1.0])  # 4.4 km away
NEAR = _course([0.05, -0.03, 0.1])  # 440 m away
AWAY = FAR + np.r_[0.0, 200.0, 0.0, 0.0, 0.0, 0.0]  # the same course 200 m down-track


def _j2_miss_m(x0):
    out = propagate_relative(CHIEF, x0[None], np.array([0.0, TAU_S]), j2=True, t0_s=0.0)
    return float(np.linalg.norm(out[0, -1, :3]))


@pytest.fixture(scope="module")
def compared():
    x = np.array([FAR, NEAR, AWAY])
    P = np.repeat(P0[None], 3, axis=0)
    t = np.array([0.0, 10.0, 20.0])
    pc = assess_epochs(t, x, P, CHIEF, CFG).pc_max
    return pc, compare_models(t, x, P, CHIEF, CFG, pc, factor=3.0, floor=1e-7)


def test_the_constructed_cases_have_the_known_geometry():
    # nonlinear J2 truth: metres off at 4.4 km (several position sigmas), near the centre at 440 m
    assert _j2_miss_m(FAR) > 8.0
    assert _j2_miss_m(NEAR) < 3.0


def test_disagreement_is_flagged_where_j2_moves_the_pass_and_not_where_it_does_not(compared):
    pc, d = compared
    assert d.model == "cw"
    assert d.other_model == "roe"
    assert pc[0] > 1e-3  # CW: on the collision course
    assert pc[1] > 1e-3
    assert pc[2] < 1e-7  # 200 m off: far below the floor
    assert d.compared.tolist() == [True, True, False]
    assert d.disagree.tolist() == [True, False, False]
    assert d.pc_other[0] < pc[0] / 1e3  # J2 + UT: metres off, orders of magnitude lower
    assert d.ratio[0] == pytest.approx(pc[0] / d.pc_other[0], rel=1e-12)
    assert d.ratio[1] < 3.0
    assert np.isnan(d.pc_other[2])


def test_hifi_in_use_compares_against_cw_and_kepler_has_no_counterpart(compared):
    pc_cw = compared[0]
    hifi = AssessmentConfig(model="roe", ut_reevaluation=True, hardbody_radius_m=2.0)
    x, P = FAR[None], P0[None]
    pc = assess_epochs([0.0], x, P, CHIEF, hifi).pc_max
    d = compare_models([0.0], x, P, CHIEF, hifi, pc, floor=1e-20)
    assert d.other_model == "cw"
    assert d.pc_other[0] == pytest.approx(pc_cw[0], rel=1e-9)  # the same CW assessment
    assert d.disagree[0]
    kepler = AssessmentConfig(model="kepler", hardbody_radius_m=2.0)
    assert compare_models([0.0], x, P, CHIEF, kepler, pc) is None
