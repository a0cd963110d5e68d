"""Dynamic model compensation (rvops.estimation.gauss_markov): the augmented transition and
process noise against an independent numerical integration and closed forms, the UKF's
decaying acceleration against an independent inertial integration, and both filters
estimating a known constant unmodelled acceleration on simulated passes."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rvops.bodies import MARS, ChiefOrbit
from rvops.dynamics.cw import constant_acceleration_response, cw_stm
from rvops.dynamics.orbit import acceleration, chief_state_at
from rvops.errors import ConfigError
from rvops.estimation.acceleration_budget import CW, Dynamics, acceleration_budget
from rvops.estimation.filtering import run_filter
from rvops.estimation.gauss_markov import (
    augmented_matrix,
    augmented_q,
    augmented_transition,
    time_constant_s,
)
from rvops.estimation.kalman import CWKalmanFilter
from rvops.estimation.navigation import process_noise_for
from rvops.estimation.process_noise import ProcessNoise
from rvops.estimation.relative_dynamics import DecayingAcceleration, propagate_relative_states
from rvops.estimation.ukf import J2UnscentedFilter
from rvops.frames import inertial_delta_to_ric, ric_angular_velocity, ric_to_inertial_delta
from tests._support.estimation_truth import make_measurements

CHIEF = ChiefOrbit.circular(MARS, 479e3)
N_RAD_S = CHIEF.mean_motion_rad_s
TAU_S = 1.0 / N_RAD_S
SIGMA_A = np.array([2e-7, 5e-7, 1e-7])  # m/s^2, steady-state RMS per RIC axis
# solve_ivp (DOP853) at rtol 1e-12 against expm: agreement to ~1e-9 of the largest entry.
IVP_RTOL = 1e-8
FIX_SIGMA_M = 0.1
FIX_DT_S = 10.0


def _covariance_ode(A, W, dt):
    """Phi(dt) and Q(dt) from dPhi/dt = A Phi, dQ/dt = A Q + Q A^T + W (independent of Van Loan)."""
    n = A.shape[0]

    def rhs(_t, y):
        Phi, Q = y[: n * n].reshape(n, n), y[n * n :].reshape(n, n)
        return np.concatenate([(A @ Phi).ravel(), (A @ Q + Q @ A.T + W).ravel()])

    y0 = np.concatenate([np.eye(n).ravel(), np.zeros(n * n)])
    sol = solve_ivp(rhs, (0.0, dt), y0, method="DOP853", rtol=1e-12, atol=1e-30)
    y = sol.y[:, -1]
    return y[: n * n].reshape(n, n), y[n * n :].reshape(n, n)


@pytest.mark.parametrize("dt_s", [10.0, 600.0, 3000.0])
def test_augmented_transition_and_q_match_the_integrated_covariance_ode(dt_s):
    A9 = augmented_matrix(N_RAD_S, TAU_S)
    W = np.zeros((9, 9))
    W[6:, 6:] = np.diag(2.0 * SIGMA_A**2 / TAU_S)  # q_w = 2 sigma^2 / tau
    Phi_ref, Q_ref = _covariance_ode(A9, W, dt_s)
    Phi = augmented_transition(N_RAD_S, TAU_S, dt_s)
    Q = augmented_q(N_RAD_S, TAU_S, dt_s, SIGMA_A)
    np.testing.assert_allclose(Phi, Phi_ref, rtol=IVP_RTOL, atol=IVP_RTOL * np.abs(Phi_ref).max())
    for block in (np.s_[:3, :3], np.s_[3:6, 3:6], np.s_[6:, 6:], np.s_[:6, 6:]):
        ref = Q_ref[block]
        np.testing.assert_allclose(Q[block], ref, rtol=IVP_RTOL, atol=IVP_RTOL * np.abs(ref).max())


def test_acceleration_block_is_the_gauss_markov_closed_form():
    # a_u(dt) = e a_u(0) + noise of variance sigma^2 (1 - e^2), e = exp(-dt / tau)
    for dt in (1.0, 100.0, 5.0 * TAU_S):
        e = np.exp(-dt / TAU_S)
        Phi = augmented_transition(N_RAD_S, TAU_S, dt)
        Q = augmented_q(N_RAD_S, TAU_S, dt, SIGMA_A)
        np.testing.assert_allclose(Phi[6:, 6:], e * np.eye(3), rtol=1e-12)
        np.testing.assert_allclose(np.diag(Q[6:, 6:]), SIGMA_A**2 * (1.0 - e * e), rtol=1e-9)
        np.testing.assert_allclose(Phi[:6, :6], cw_stm(N_RAD_S, dt), rtol=1e-10, atol=1e-12)


def test_a_very_long_time_constant_is_a_constant_acceleration():
    # tau -> inf: the [r, v] response to a_u is the closed-form constant-acceleration response
    dt = 900.0
    Phi = augmented_transition(N_RAD_S, 1e12, dt)
    B = constant_acceleration_response(N_RAD_S, dt)
    np.testing.assert_allclose(Phi[:6, 6:], B, rtol=1e-8, atol=1e-12 * np.abs(B).max())


def test_time_constant_and_sigma_come_from_the_budget():
    budget = acceleration_budget(CHIEF, Dynamics(), CW)
    assert time_constant_s(budget) == pytest.approx(1.0 / N_RAD_S, rel=1e-12)
    filt = CWKalmanFilter(
        N_RAD_S, process_noise=ProcessNoise(budget=budget, compensation="gauss_markov")
    )
    x0 = np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0])
    filt.initialize(0.0, x0, np.eye(6))
    gm = filt.gauss_markov
    assert gm is not None
    np.testing.assert_allclose(np.diag(gm.P_aa), budget.sigma_mps2(x0) ** 2, rtol=1e-12)


def test_gauss_markov_needs_a_budget():
    with pytest.raises(ConfigError, match="needs the acceleration budget"):
        ProcessNoise(1e-12, compensation="gauss_markov")
    with pytest.raises(ConfigError, match="cannot be used with a fixed q_m2_s3"):
        process_noise_for("kf", CHIEF, Dynamics(), 1e-12, model_compensation="gauss_markov")
    with pytest.raises(ConfigError, match="model_compensation must be one of"):
        ProcessNoise(compensation="colored")


def _inertial_reference(rel0, a0_ric, tau, dt):
    """Deputy and chief integrated inertially (two-body + J2) with the deputy's extra
    acceleration C(t)^T a0 exp(-t / tau), C from rvops.frames (independent of the RK4)."""
    c0 = chief_state_at(CHIEF, 0.0)
    d0 = ric_to_inertial_delta(c0, rel0, acceleration(MARS, c0[:3], None, True))

    def rhs(t, y):
        c, dep = y[:6], y[6:]
        acc = acceleration(MARS, np.stack([c[:3], dep[:3]]), None, True)
        C, _ = ric_angular_velocity(c)
        extra = C.T @ (a0_ric * np.exp(-t / tau))
        return np.concatenate([c[3:], acc[0], dep[3:], acc[1] + extra])

    y0 = np.concatenate([c0, c0 + d0])
    y = solve_ivp(rhs, (0.0, dt), y0, method="DOP853", rtol=1e-12, atol=1e-9).y[:, -1]
    c1 = y[:6]
    return inertial_delta_to_ric(c1, y[6:] - c1, acceleration(MARS, c1[:3], None, True))


def test_ukf_dynamics_with_a_decaying_acceleration_match_an_inertial_integration():
    rel0 = np.array([[0.0, 50.0, 10.0, 0.01, 0.0, -0.005]])
    a0 = np.array([3e-5, -5e-5, 2e-5])  # large: ~20 m over the step, so an error would show
    dt = 600.0
    ref = _inertial_reference(rel0[0], a0, TAU_S, dt)
    out = propagate_relative_states(
        MARS,
        chief_state_at(CHIEF, 0.0),
        chief_state_at(CHIEF, dt),
        rel0,
        dt,
        True,
        10.0,
        DecayingAcceleration(a0[None, :], TAU_S),
    )[0]
    free = propagate_relative_states(
        MARS, chief_state_at(CHIEF, 0.0), chief_state_at(CHIEF, dt), rel0, dt, True, 10.0
    )[0]
    assert np.linalg.norm(free[:3] - ref[:3]) > 5.0  # the acceleration matters
    np.testing.assert_allclose(out[:3], ref[:3], atol=1e-4)  # m
    np.testing.assert_allclose(out[3:], ref[3:], atol=1e-7)  # m/s


# Known constant unmodelled acceleration, per RIC axis (within the budget's 1-sigma above).
A_TRUE = np.array([1.5e-7, -4e-7, 0.8e-7])


def _cw_truth_with_acceleration(t):
    x0 = np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0])
    return cw_stm(N_RAD_S, t) @ x0 + constant_acceleration_response(N_RAD_S, t) @ A_TRUE


def _estimated_acceleration(filt, measurements):
    """Run the filter fix by fix; (a_u (N, 3), its sigma (N, 3)) after each fix."""
    a, s = [], []
    for m in measurements:
        if filt.initialized:
            filt.step(m)
        else:
            filt.initialize_from(m)
        gm = filt.gauss_markov
        a.append(gm.a_mps2.copy())
        s.append(np.sqrt(np.diag(gm.P_aa)))
    return np.array(a), np.array(s)


def _check_estimate(a, s, t, start):
    """After ``start``: the error inside 3 sigma of the filter's own a_u covariance on >= 95 %
    of the fixes, and the mean estimate 40-120 % of the truth on every axis. A Gauss-Markov
    prior of time constant 1 / n pulls the estimate of a constant toward 0 (the model says it
    decorrelates; 0.1 m fixes see ~0.3 m of its effect per time constant) and its 1-sigma stays
    ~0.8 of the steady-state RMS: measured 55 / 70 / 51 % of the truth (R / I / C) for the KF,
    54 / 68 / 49 % for the UKF, 1-sigma 1.7e-7 / 3.8e-7 / 8.7e-8 m/s^2."""
    late = t >= start
    inside = np.all(np.abs(a[late] - A_TRUE) <= 3.0 * s[late], axis=1)
    assert inside.mean() >= 0.95
    ratio = a[late].mean(axis=0) / A_TRUE  # the white-noise filter estimates none of it
    assert np.all((ratio >= 0.4) & (ratio <= 1.2)), ratio


def _budget_noise(world, model):
    budget = acceleration_budget(CHIEF, world, model, extra_sigma_mps2=SIGMA_A)
    return ProcessNoise(budget=budget, compensation="gauss_markov")


def test_kf_estimates_a_constant_unmodelled_acceleration():
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 2.0 * CHIEF.period_s, FIX_DT_S)
    truth = _cw_truth_with_acceleration(t)
    z = truth[:, :3] + FIX_SIGMA_M * rng.standard_normal((t.size, 3))
    filt = CWKalmanFilter(
        N_RAD_S, process_noise=_budget_noise(CW, CW), initial_velocity_sigma_mps=0.01
    )
    a, s = _estimated_acceleration(filt, make_measurements(t, z, FIX_SIGMA_M))
    _check_estimate(a, s, t, CHIEF.period_s)


@pytest.mark.slow
def test_ukf_estimates_a_constant_unmodelled_acceleration():
    rng = np.random.default_rng(8)
    t = np.arange(0.0, 1.5 * CHIEF.period_s, FIX_DT_S)
    x = np.array([[0.0, 50.0, 0.0, 0.0, 0.0, 0.0]])
    push = DecayingAcceleration(A_TRUE[None, :], np.inf)  # constant in RIC (checked above)
    truth = [x[0]]
    for k in range(1, t.size):
        c0, c1 = chief_state_at(CHIEF, t[k - 1]), chief_state_at(CHIEF, t[k])
        x = propagate_relative_states(MARS, c0, c1, x, FIX_DT_S, True, 10.0, push)
        truth.append(x[0])
    z = np.array(truth)[:, :3] + FIX_SIGMA_M * rng.standard_normal((t.size, 3))
    world = Dynamics("nonlinear", j2=True)
    filt = J2UnscentedFilter(
        CHIEF, process_noise=_budget_noise(world, world), initial_velocity_sigma_mps=0.01
    )
    a, s = _estimated_acceleration(filt, make_measurements(t, z, FIX_SIGMA_M))
    _check_estimate(a, s, t, 0.5 * CHIEF.period_s)


def test_the_pipeline_sees_six_states_and_the_marginal_covariance():
    t = np.arange(0.0, 600.0, FIX_DT_S)
    truth = _cw_truth_with_acceleration(t)
    fixes = make_measurements(t, truth[:, :3], FIX_SIGMA_M)
    filt = CWKalmanFilter(N_RAD_S, process_noise=_budget_noise(CW, CW))
    h = run_filter(filt, fixes)
    assert h.x.shape == (t.size, 6)
    assert h.P.shape == (t.size, 6, 6)
    X9, P9 = filt.gauss_markov.joint(filt.x, filt.P)
    np.testing.assert_array_equal(P9[:6, :6], h.P[-1])
    assert np.all(np.linalg.eigvalsh(P9) > 0.0)
    # a re-initialisation resets the acceleration states
    filt.initialize(t[-1], filt.x, filt.P)
    assert not filt.gauss_markov.a_mps2.any()
    assert not filt.gauss_markov.P_xa.any()
