"""Manoeuvre execution-error model (Goggin & Spencer 2018 Exhibit 4: 1.5 % magnitude,
1.5 % pointing, after Chioma & Titus 2008) against Monte Carlo and geometry."""

import numpy as np
import pytest

from rvops.dynamics.maneuvers import (
    ImpulsiveManeuver,
    execution_covariance,
    execution_covariance_6x6,
    sample_executed_dv,
)
from rvops.errors import ConfigError

N_MC = 100_000
# Sample variance of N Gaussian draws has relative standard error sqrt(2/N) = 0.45 %;
# 2 % is 4.5 sigma (the required agreement).
MC_VARIANCE_REL = 0.02
SIGMA_M, SIGMA_P = 0.015, 0.015

COMMANDS = [
    np.array([0.05, 0.0, 0.0]),
    np.array([0.0, -0.3, 0.0]),
    np.array([0.02, 0.07, -0.04]),
    np.array([1.5, -0.2, 0.9]),
]


def _rotation_to(u):
    """Orthonormal rows [u, p1, p2] with u first: the burn frame."""
    u = u / np.linalg.norm(u)
    helper = np.eye(3)[np.argmin(np.abs(u))]
    p1 = np.cross(u, helper)
    p1 /= np.linalg.norm(p1)
    return np.stack([u, p1, np.cross(u, p1)])


@pytest.mark.parametrize("dv", COMMANDS)
def test_covariance_matches_100k_monte_carlo_on_each_variance(dv):
    samples = sample_executed_dv(dv, SIGMA_M, SIGMA_P, rng=np.random.default_rng(11), size=N_MC)
    P_mc = np.cov(samples, rowvar=False)
    P = execution_covariance(dv, SIGMA_M, SIGMA_P)
    np.testing.assert_allclose(np.diag(P_mc), np.diag(P), rtol=MC_VARIANCE_REL)
    # the same check in the burn frame, where the variances are the model's own numbers
    R = _rotation_to(dv)
    np.testing.assert_allclose(np.diag(R @ P_mc @ R.T), np.diag(R @ P @ R.T), rtol=MC_VARIANCE_REL)
    np.testing.assert_array_less(np.abs(samples.mean(axis=0) - dv), 5 * np.sqrt(np.diag(P) / N_MC))


@pytest.mark.parametrize("dv", COMMANDS)
def test_covariance_in_burn_frame_is_magnitude_and_pointing_variances(dv):
    R = _rotation_to(dv)
    P_burn = R @ execution_covariance(dv, 0.02, 0.01) @ R.T
    m = np.linalg.norm(dv)
    expected = np.diag([(0.02 * m) ** 2, (0.01 * m) ** 2, (0.01 * m) ** 2])
    np.testing.assert_allclose(P_burn, expected, atol=1e-15 * m**2 + 1e-18)


def test_pointing_error_is_an_angle_in_small_angle_limit():
    # tilt of the executed vector from the command, 1 sigma per axis = pointing_sigma_rad:
    # the angle's second moment is 2 sigma_p^2 (two axes), magnitude error does not tilt.
    dv = np.array([0.0, 0.4, 0.0])
    s = sample_executed_dv(dv, 0.0, 1e-3, rng=np.random.default_rng(2), size=N_MC)
    angle = np.arccos(np.clip(s @ dv / (np.linalg.norm(s, axis=1) * 0.4), -1, 1))
    np.testing.assert_allclose(np.mean(angle**2), 2 * 1e-6, rtol=MC_VARIANCE_REL)


def test_covariance_broadcasts_over_leading_axes_and_embeds_in_6x6():
    dvs = np.stack(COMMANDS).reshape(2, 2, 3)
    P = execution_covariance(dvs)
    assert P.shape == (2, 2, 3, 3)
    np.testing.assert_array_equal(P[1, 0], execution_covariance(COMMANDS[2]))
    P6 = execution_covariance_6x6(dvs)
    assert P6.shape == (2, 2, 6, 6)
    np.testing.assert_array_equal(P6[..., 3:, 3:], P)
    np.testing.assert_array_equal(P6[..., :3, :], 0.0)
    np.testing.assert_array_equal(P6[..., :, :3], 0.0)


def test_zero_command_has_zero_error():
    np.testing.assert_array_equal(execution_covariance(np.zeros(3)), np.zeros((3, 3)))
    s = sample_executed_dv(np.zeros(3), rng=1, size=10)
    np.testing.assert_array_equal(s, np.zeros((10, 3)))


def test_sampling_is_reproducible_and_vectorised_over_commands():
    dvs = np.stack(COMMANDS)
    a = sample_executed_dv(dvs, rng=np.random.default_rng(5), size=(7,))
    b = sample_executed_dv(dvs, rng=5, size=7)
    assert a.shape == (7, 4, 3)
    np.testing.assert_array_equal(a, b)
    assert sample_executed_dv(COMMANDS[0], rng=1).shape == (3,)


def test_maneuver_dataclass_uses_goggin_defaults():
    m = ImpulsiveManeuver(t_s=100.0, dv_ric_mps=[0.1, 0.0, 0.0])
    assert (m.magnitude_sigma_frac, m.pointing_sigma_rad) == (0.015, 0.015)
    np.testing.assert_allclose(m.covariance(), np.diag([0.0015**2] * 3))
    np.testing.assert_array_equal(m.covariance_6x6()[3:, 3:], m.covariance())


def test_bad_inputs_raise_config_error():
    with pytest.raises(ConfigError, match="dv_ric_mps must be 3 finite numbers"):
        ImpulsiveManeuver(t_s=0.0, dv_ric_mps=[0.1, np.nan, 0.0])
    with pytest.raises(ConfigError, match="magnitude_sigma_frac must be >= 0"):
        execution_covariance(COMMANDS[0], -0.01, 0.01)
    with pytest.raises(ConfigError, match="pointing_sigma_rad must be >= 0"):
        ImpulsiveManeuver(t_s=0.0, dv_ric_mps=[0.1, 0.0, 0.0], pointing_sigma_rad=np.inf)
