"""Measurement models: validation errors naming the record, the RIC angle definitions, the
range/az/el Jacobian against central finite differences, and the linearised position fix."""

import numpy as np
import pytest

from rvops.errors import CovarianceError, MeasurementError
from rvops.estimation.measurements import (
    PositionMeasurement,
    RangeAzElMeasurement,
    range_az_el,
    range_az_el_to_position,
    wrap_angle,
)

FD_STEP_M = 1e-4  # central differences: truncation ~ step^2 / r^2 ~ 1e-12 relative at 50 m
FD_ATOL = 1e-8  # rad/m or m/m
MC_SAMPLES = 200_000
# Sample covariance entries in units of sigma_i sigma_j: std. err. ~ 1/sqrt(2e5) = 0.2 %;
# the neglected second-order terms are ~ sigma_angle ~ 0.2 %.
MC_COV_TOL = 0.01
R3 = np.eye(3) * 0.01


def test_nan_position_names_the_record():
    with pytest.raises(MeasurementError, match=r"run\.mcap /nav #3: position_m has non-finite"):
        PositionMeasurement(1.0, [0.0, np.nan, 0.0], R3, record="run.mcap /nav #3")


def test_wrong_shape_names_the_record():
    with pytest.raises(MeasurementError, match="rec 9: position_m must have shape"):
        PositionMeasurement(1.0, [0.0, 1.0], R3, record="rec 9")


def test_nan_time_names_the_record():
    with pytest.raises(MeasurementError, match="rec 1: time t_s is not finite"):
        PositionMeasurement(np.nan, [0.0, 1.0, 0.0], R3, record="rec 1")


def test_non_pd_covariance_names_the_record():
    bad = np.diag([0.01, -0.01, 0.01])
    with pytest.raises(CovarianceError, match="rec 4: covariance_m2 is not positive definite"):
        PositionMeasurement(1.0, [0.0, 1.0, 0.0], bad, record="rec 4")


def test_asymmetric_covariance_names_the_record():
    bad = R3.copy()
    bad[0, 1] = 0.001
    with pytest.raises(CovarianceError, match="rec 5: covariance_m2 is not symmetric"):
        PositionMeasurement(1.0, [0.0, 1.0, 0.0], bad, record="rec 5")


def test_nan_covariance_is_a_covariance_error():
    bad = R3.copy()
    bad[2, 2] = np.nan
    with pytest.raises(CovarianceError, match="rec 6: covariance_m2 has non-finite"):
        PositionMeasurement(1.0, [0.0, 1.0, 0.0], bad, record="rec 6")


def test_unknown_frame_is_a_measurement_error():
    with pytest.raises(MeasurementError, match="rec 7: unknown frame 'ECI'"):
        PositionMeasurement(1.0, [0.0, 1.0, 0.0], R3, frame="ECI", record="rec 7")


def test_without_record_the_time_is_named():
    with pytest.raises(MeasurementError, match=r"measurement at t=12\.5 s"):
        PositionMeasurement(12.5, [np.inf, 1.0, 0.0], R3)


def test_range_az_el_bad_inputs():
    with pytest.raises(MeasurementError, match="rae 1: range_m must be > 0"):
        RangeAzElMeasurement(0.0, -1.0, 0.0, 0.0, R3, record="rae 1")
    with pytest.raises(MeasurementError, match="rae 2: elevation_rad"):
        RangeAzElMeasurement(0.0, 10.0, 0.0, 2.0, R3, record="rae 2")
    with pytest.raises(CovarianceError, match="rae 3: covariance is not positive definite"):
        RangeAzElMeasurement(0.0, 10.0, 0.0, 0.0, np.zeros((3, 3)), record="rae 3")
    overhead = RangeAzElMeasurement(0.0, 10.0, 0.0, np.pi / 2, np.eye(3), record="rae 4")
    with pytest.raises(MeasurementError, match="rae 4: elevation .* azimuth undefined"):
        overhead.position_estimate()


@pytest.mark.parametrize(
    ("rho", "expected"),
    [
        ([0.0, 50.0, 0.0], [50.0, 0.0, 0.0]),  # +V-bar: az = el = 0
        ([10.0, 0.0, 0.0], [10.0, np.pi / 2, 0.0]),  # radially out: az = +90 deg
        ([0.0, -5.0, 0.0], [5.0, np.pi, 0.0]),  # -V-bar: az = 180 deg
        ([0.0, 3.0, 3.0], [np.sqrt(18.0), 0.0, np.pi / 4]),  # toward +C: el = +45 deg
    ],
)
def test_angle_definitions_in_ric(rho, expected):
    np.testing.assert_allclose(range_az_el(rho), expected, atol=1e-15)
    np.testing.assert_allclose(range_az_el_to_position(expected), rho, atol=1e-12)


def test_range_az_el_jacobian_matches_finite_differences():
    rng = np.random.default_rng(2)
    m = RangeAzElMeasurement(0.0, 50.0, 0.1, 0.05, np.diag([0.01, 1e-6, 1e-6]))
    for _ in range(5):
        x = np.concatenate([rng.normal(0, 30, 3), rng.normal(0, 0.1, 3)])
        J = m.jacobian(x)
        fd = np.empty((3, 6))
        for i in range(6):
            dx = np.zeros(6)
            dx[i] = FD_STEP_M
            fd[:, i] = m.residual(m.predict(x + dx), m.predict(x - dx)) / (2 * FD_STEP_M)
        np.testing.assert_allclose(J, fd, atol=FD_ATOL)


def test_azimuth_residual_wraps():
    m = RangeAzElMeasurement(0.0, 5.0, np.pi - 0.01, 0.0, np.eye(3) * 1e-4)
    d = m.residual(m.z, np.array([5.0, -np.pi + 0.01, 0.0]))
    assert d[1] == pytest.approx(-0.02, abs=1e-12)
    assert wrap_angle(3 * np.pi) == pytest.approx(np.pi)


def test_range_az_el_position_estimate_matches_monte_carlo():
    R = np.diag([0.01, 2e-6, 3e-6])
    m = RangeAzElMeasurement(0.0, 50.0, 0.3, -0.2, R)
    rho, P = m.position_estimate()
    rng = np.random.default_rng(8)
    samples = range_az_el_to_position(m.z + rng.multivariate_normal(np.zeros(3), R, MC_SAMPLES))
    np.testing.assert_allclose(rho, samples.mean(axis=0), atol=1e-3)
    emp = np.cov(samples.T)
    sig = np.sqrt(np.diag(emp))
    assert np.max(np.abs(P - emp) / np.outer(sig, sig)) < MC_COV_TOL


def test_lvlh_fix_is_converted_to_ric():
    # LVLH x = V-bar (RIC y), y = -H-bar (-RIC z), z = -R-bar (-RIC x)
    m = PositionMeasurement(0.0, [1.0, 2.0, 3.0], np.diag([1.0, 2.0, 3.0]), frame="lvlh")
    np.testing.assert_allclose(m.z, [-3.0, 1.0, -2.0])
    np.testing.assert_allclose(m.R, np.diag([3.0, 1.0, 2.0]))
