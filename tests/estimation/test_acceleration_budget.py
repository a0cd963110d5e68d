"""The unmodelled-acceleration budget against numerical integration of the truth models.

The CW filter's one-step prediction residual along a truth trajectory, w = x(t + dt) -
Phi_cw(dt) x(t), is the process noise the truth actually injects; its velocity part / dt is the
unmodelled acceleration. The budget (a closed linear operator averaged over the orbit, plus
the second-order and drag terms) must reproduce its RMS per axis. Truth: DOP853 at rtol 1e-12
(rvops.dynamics.orbit.propagate_relative), independent of the budget's linearisation.
"""

import numpy as np
import pytest

from rvops.bodies import EARTH, MARS, ChiefOrbit
from rvops.dynamics.cw import cw_stm
from rvops.dynamics.orbit import DragModel, propagate_relative
from rvops.errors import ConfigError
from rvops.estimation.acceleration_budget import CW, Dynamics, acceleration_budget

DT_S = 10.0
J2_WORLD = Dynamics("nonlinear", j2=True)
# Goggin Exhibit 4: Mars 479 km circular, i = 0, hold at +50 m V-bar.
MARS_CHIEF = ChiefOrbit.circular(MARS, 479e3)
HOLD = np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0])
# Posch: LEO 400 km, i = 85 deg, e/i-separated ~9 km behind (pipelines/scenarios/leo_*.toml).
LEO_CHIEF = ChiefOrbit.circular(EARTH, 400e3, np.radians(85.0), np.radians(30.0))
LEO_EI = np.array([520.2, -9063.2, 267.7, 0.5299, -1.1771, -0.3363])
LEO_DRAG = DragModel(3.7e-12, 400e3, 58e3, 0.005, 0.010)
RMS_RTOL = 0.03  # budget RMS vs integrated residual RMS, per axis (observed < 2 %)


def _residual_acceleration(chief, x0, j2, drag):
    """(truth states (K, 6), CW one-step residual accelerations (K - 1, 3)) over one rev."""
    t = np.arange(0.0, chief.period_s, DT_S)
    X = propagate_relative(chief, x0, t, j2=j2, drag=drag)
    W = X[1:] - X[:-1] @ cw_stm(chief.mean_motion_rad_s, DT_S).T
    return t, X, W[:, 3:] / DT_S


def _rms(a):
    return np.sqrt(np.mean(np.square(a), axis=0))


def test_mars_hold_budget_is_the_j2_eccentricity_mismatch():
    t, X, acc = _residual_acceleration(MARS_CHIEF, HOLD, True, None)
    budget = acceleration_budget(MARS_CHIEF, J2_WORLD, CW)
    sigma = np.array([budget.sigma_mps2(x) for x in X])
    np.testing.assert_allclose(_rms(sigma)[:2], _rms(acc)[:2], rtol=RMS_RTOL)
    assert _rms(acc)[2] == 0.0  # equatorial, z = 0: no cross-track mismatch
    assert _rms(sigma)[2] == 0.0
    # Closed form: the osculating-circular chief's J2 eccentricity e = 3/2 J2 (R/a)^2 drives
    # 2 e n^2 y radially and e n^2 y in-track, once per rev (RMS = amplitude / sqrt2).
    b = MARS_CHIEF.body
    e = 1.5 * b.j2 * (b.radius_m / MARS_CHIEF.a_m) ** 2
    amp = e * MARS_CHIEF.mean_motion_rad_s**2 * HOLD[1] * np.array([2.0, 1.0])
    np.testing.assert_allclose(_rms(acc)[:2], amp / np.sqrt(2.0), rtol=RMS_RTOL)


def test_phase_resolved_budget_follows_the_instantaneous_mismatch():
    t, X, acc = _residual_acceleration(MARS_CHIEF, HOLD, True, None)
    budget = acceleration_budget(MARS_CHIEF, J2_WORLD, CW)
    inst = np.array([budget.sigma_mps2(x, tk, DT_S) for x, tk in zip(X[:-1], t[:-1])])
    for axis in (0, 1):
        assert np.corrcoef(inst[:, axis], np.abs(acc[:, axis]))[0, 1] > 0.99


def test_windowed_budget_is_the_mean_square_along_the_hcw_past():
    """linear_rms against its definition summed term by term: the mean over the w samples
    ending at phase k of (D_i(t_k - j dt) Phi_HCW(-j dt) x)^2; over a whole orbit, for a
    V-bar hold (an HCW equilibrium), the orbit average x^T S_i x."""
    budget = acceleration_budget(MARS_CHIEF, J2_WORLD, CW)
    K, n = budget.samples, MARS_CHIEF.mean_motion_rad_s
    dt = budget.period_s / K
    x = np.array([3.0, 40.0, -2.0, 0.01, -0.02, 0.005])
    for k, w in ((0, 1), (5, 7), (17, 64), (300, 360), (359, 215)):  # lengths on the 2^(1/4) ladder
        y = np.array(
            [budget.operator[(k - j) % K] @ cw_stm(n, -j * dt) @ x for j in range(w)]
        )  # (w, 3)
        want = np.sqrt(np.mean(y**2, axis=0))
        got = budget.linear_rms(x, (k + 0.5) * dt + 3 * budget.period_s, w * dt)
        np.testing.assert_allclose(got, want, rtol=1e-12)
    whole = budget.linear_rms(HOLD, 0.0, 2 * budget.period_s)
    np.testing.assert_allclose(whole**2, (budget.rate_gram @ HOLD) @ HOLD, rtol=1e-12)


@pytest.mark.slow
def test_leo_ei_budget_with_drag_matches_the_integrated_residual():
    _, X, acc = _residual_acceleration(LEO_CHIEF, LEO_EI, True, LEO_DRAG)
    world = Dynamics("nonlinear", True, LEO_DRAG)
    budget = acceleration_budget(LEO_CHIEF, world, CW)
    sigma = np.array([budget.sigma_mps2(x) for x in X])
    np.testing.assert_allclose(_rms(sigma), _rms(acc), rtol=RMS_RTOL)


def test_differential_drag_is_the_ukf_budget():
    # The UKF models two-body + J2 but no drag: what is left is -1/2 (B_d - B_c) rho v_r^2,
    # v_r the speed relative to the co-rotating atmosphere (mostly in-track). Without J2 the
    # chief stays at its circular altitude (with J2 it dips ~ a e below it: +7 % density).
    world = Dynamics("nonlinear", False, LEO_DRAG)
    budget = acceleration_budget(LEO_CHIEF, world, Dynamics("nonlinear", False))
    v = np.sqrt(EARTH.mu_m3_s2 / LEO_CHIEF.a_m)
    v_rel = v - EARTH.rotation_rate_rad_s * LEO_CHIEF.a_m * np.cos(LEO_CHIEF.i_rad)
    expected = 0.5 * LEO_DRAG.rho0_kg_m3 * v_rel**2 * 0.005
    assert budget.bias_mps2[1] == pytest.approx(expected, rel=0.02)
    assert budget.bias_mps2[0] < 0.05 * expected
    # the drag-perturbed chief and the density gradient add little at 9 km
    assert budget.sigma_mps2(LEO_EI)[1] == pytest.approx(expected, rel=0.05)


def test_a_filter_whose_model_is_the_world_has_no_budget():
    budget = acceleration_budget(MARS_CHIEF, J2_WORLD, Dynamics("nonlinear", True))
    assert not np.any(budget.sigma_mps2(HOLD))
    assert not np.any(acceleration_budget(MARS_CHIEF, CW, CW).sigma_mps2(HOLD))


def test_the_mismatch_is_symmetric_in_world_and_model():
    kf = acceleration_budget(MARS_CHIEF, J2_WORLD, CW)
    ukf_in_cw_world = acceleration_budget(MARS_CHIEF, CW, Dynamics("nonlinear", True))
    np.testing.assert_allclose(ukf_in_cw_world.operator, -kf.operator)


def test_second_order_term_is_the_two_body_expansion():
    # KF (linear) in a Keplerian world at 10 km along-track: the budget's second-order term
    # against the exact two-body difference minus its gradient term.
    chief = ChiefOrbit.circular(EARTH, 400e3)
    budget = acceleration_budget(chief, Dynamics("nonlinear", j2=False), CW)
    a, mu = chief.a_m, EARTH.mu_m3_s2
    # third-order terms are ~|rho| / a = 3e-4 of the second-order ones at 2 km
    for rho in ([0.0, 2e3, 0.0], [1e3, 1e3, 0.0], [1e3, 0.0, 1e3], [2e3, 0.0, 0.0]):
        rho = np.asarray(rho)
        r = np.array([a, 0.0, 0.0]) + rho
        exact = -mu * r / np.linalg.norm(r) ** 3 + mu / a**2 * np.array([1.0, 0.0, 0.0])
        linear = mu / a**3 * np.array([2.0, -1.0, -1.0]) * rho
        sigma = budget.sigma_mps2(np.concatenate([rho, np.zeros(3)]))
        np.testing.assert_allclose(sigma, np.abs(exact - linear), rtol=1e-3, atol=1e-9)


def test_bad_inputs_are_config_errors():
    with pytest.raises(ConfigError, match=r"extra sigma must be 3 numbers >= 0"):
        acceleration_budget(MARS_CHIEF, J2_WORLD, CW, (0.0, -1e-9, 0.0))
    with pytest.raises(ConfigError, match=r"kind must be 'cw' or 'nonlinear'"):
        Dynamics("kepler")
