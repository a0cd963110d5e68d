"""run_filter bookkeeping and bad inputs: time going backwards, bad initial covariance,
manoeuvres outside the measurement span, range/az/el fixes through both filters."""

import numpy as np
import pytest

from rvops.bodies import MARS, ChiefOrbit
from rvops.dynamics.maneuvers import ImpulsiveManeuver
from rvops.dynamics.orbit import propagate_relative
from rvops.errors import ConfigError, CovarianceError, MeasurementError, TimeOrderError
from rvops.estimation.consistency import nees
from rvops.estimation.filtering import run_filter
from rvops.estimation.kalman import CWKalmanFilter
from rvops.estimation.measurements import PositionMeasurement, RangeAzElMeasurement, range_az_el
from rvops.estimation.ukf import J2UnscentedFilter
from tests._support.consistency import summarize
from tests._support.estimation_truth import HOLD_STATE, MARS_ALTITUDE_M, MEAS_DT_S, initial_truth

CHIEF = ChiefOrbit.circular(MARS, MARS_ALTITUDE_M)
N = CHIEF.mean_motion_rad_s
R3 = np.eye(3) * 0.01
RAE_SIGMA = np.array([0.1, 0.002, 0.002])  # m, rad, rad: ~0.1 m at 50 m, like the xyz case
RAE_RUNS = 30
RAE_REV = 0.05
# 30 runs x 73 epochs: bounds chi2(30 d)/30; the EKF/UT linearisation of range/az/el at 50 m
# is good to sigma_angle ~ 0.2 %, so both filters must be consistent like the xyz case.
MIN_FRACTION_INSIDE = 0.85


def fixes(times, record="stream"):
    return [
        PositionMeasurement(t, [0.0, 50.0, 0.0], R3, record=f"{record} #{k}")
        for k, t in enumerate(times)
    ]


@pytest.mark.parametrize("make", [lambda: CWKalmanFilter(N), lambda: J2UnscentedFilter(CHIEF)])
def test_time_going_backwards_names_the_record(make):
    ms = fixes([0.0, 5.0, 10.0, 7.0, 15.0], "run.mcap /nav")
    with pytest.raises(TimeOrderError, match=r"run\.mcap /nav #3: t=7\.0 s is before"):
        run_filter(make(), ms)


def test_predict_backwards_and_update_off_epoch_raise():
    kf = CWKalmanFilter(N)
    kf.initialize_from(fixes([10.0])[0])
    with pytest.raises(TimeOrderError, match="rec X: t=5.0 s is before the filter epoch"):
        kf.predict(5.0, record="rec X")
    with pytest.raises(TimeOrderError, match="differs from the filter epoch"):
        kf.update(fixes([20.0], "late")[0])
    with pytest.raises(TimeOrderError, match="manoeuvre at t=1.0 s"):
        kf.apply_maneuver(ImpulsiveManeuver(1.0, np.array([0.01, 0, 0])))


def test_bad_initial_state_and_covariance_raise():
    kf = CWKalmanFilter(N)
    with pytest.raises(CovarianceError, match="initial covariance is not positive definite"):
        kf.initialize(0.0, HOLD_STATE, np.diag([1.0, 1, 1, 1, 1, 0]))
    with pytest.raises(MeasurementError, match="initial state has non-finite"):
        kf.initialize(0.0, [np.nan] * 6, np.eye(6))
    with pytest.raises(ConfigError, match="predict before initialize"):
        CWKalmanFilter(N).predict(1.0)
    with pytest.raises(ConfigError, match="mean_motion_rad_s must be > 0"):
        CWKalmanFilter(0.0)
    with pytest.raises(ConfigError, match="gate_probability"):
        CWKalmanFilter(N, gate_probability=1.5)


def test_first_fix_initialises_with_the_stated_prior():
    kf = CWKalmanFilter(N, initial_velocity_mps=[0.0, 0.0, 0.001], initial_velocity_sigma_mps=0.02)
    h = run_filter(kf, fixes([3.0]))
    np.testing.assert_array_equal(h.x[0], [0.0, 50.0, 0.0, 0.0, 0.0, 0.001])
    expected = np.diag([0.01, 0.01, 0.01, 4e-4, 4e-4, 4e-4])
    np.testing.assert_allclose(h.P[0], expected)
    assert h.accepted[0]
    assert np.isnan(h.nis[0])
    assert np.all(np.isnan(h.innovation[0]))


def test_maneuvers_outside_the_measurement_span_are_reported_not_applied():
    burns = [ImpulsiveManeuver(t, np.array([0.001, 0, 0])) for t in (-1.0, 0.0, 7.0, 99.0)]
    h = run_filter(CWKalmanFilter(N), fixes([0.0, 5.0, 10.0]), burns)
    assert h.maneuver_epochs_s.tolist() == [7.0]
    assert h.unapplied_maneuver_epochs_s.tolist() == [-1.0, 0.0, 99.0]
    assert h.t_s.tolist() == [0.0, 5.0, 10.0]


def test_equal_times_are_allowed_and_both_fixes_used():
    h = run_filter(CWKalmanFilter(N), fixes([0.0, 5.0, 5.0]))
    assert h.accepted.all()
    assert h.P[2, 0, 0] < h.P[1, 0, 0]


def test_empty_stream_gives_an_empty_history():
    h = run_filter(CWKalmanFilter(N), [])
    assert h.x.shape == (0, 6)
    assert h.n_rejected == 0


@pytest.fixture(scope="module")
def rae_mc():
    rng = np.random.default_rng(17)
    t = np.arange(0.0, RAE_REV * CHIEF.period_s, MEAS_DT_S)
    truth = propagate_relative(CHIEF, initial_truth(HOLD_STATE, 0.01, RAE_RUNS, rng), t, j2=True)
    z = range_az_el(truth[..., :3]) + RAE_SIGMA * rng.standard_normal(truth[..., :3].shape)
    R = np.diag(RAE_SIGMA**2)
    streams = [
        [
            RangeAzElMeasurement(tk, *zk, R, record=f"rae {m} #{k}")
            for k, (tk, zk) in enumerate(zip(t, z[m]))
        ]
        for m in range(RAE_RUNS)
    ]
    return truth, streams


@pytest.mark.parametrize(
    "make", [lambda: CWKalmanFilter(N, 1e-16), lambda: J2UnscentedFilter(CHIEF, 1e-16)]
)
def test_range_az_el_fixes_give_a_consistent_filter(rae_mc, make):
    truth, streams = rae_mc
    hs = [run_filter(make(), s) for s in streams]
    x = np.stack([h.x for h in hs])
    P = np.stack([h.P for h in hs])
    s = summarize(nees(x - truth, P), dof=6)
    assert s.fraction_inside >= MIN_FRACTION_INSIDE, s
    s = summarize(np.stack([h.nis for h in hs])[:, 1:], dof=3)
    assert s.fraction_inside >= MIN_FRACTION_INSIDE, s
