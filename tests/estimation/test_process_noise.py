"""Van Loan process noise against adaptive quadrature of its defining integral, and the
white-acceleration closed form in the n -> 0 limit (double integrator)."""

import numpy as np
import pytest

from rvops.dynamics.cw import cw_stm
from rvops.estimation.process_noise import (
    ProcessNoise,
    constant_acceleration_q,
    cw_transition,
    equivalent_psd,
    white_acceleration_q,
)
from tests._support.estimation_truth import quadrature_q

N_MARS = 1.0 / 1165.8  # rad/s, 479 km Mars orbit
Q_RTOL = 1e-9  # Van Loan (expm) vs quad_vec at epsrel 1e-12


@pytest.mark.parametrize("dt", [1.0, 5.0, 60.0, 600.0, 3000.0])
def test_van_loan_matches_quadrature(dt):
    Q = white_acceleration_q(N_MARS, dt, 1e-12)
    ref = quadrature_q(N_MARS, dt, 1e-12)
    np.testing.assert_allclose(Q, ref, rtol=Q_RTOL, atol=Q_RTOL * np.max(np.abs(ref)))


def test_short_step_approaches_the_double_integrator():
    # n dt -> 0: Q -> q [[dt^3/3 I, dt^2/2 I], [dt^2/2 I, dt I]] (Bar-Shalom 2001, eq. 6.2.2-12)
    dt, q = 1.0, 2e-10
    Q = white_acceleration_q(1e-7, dt, q)
    I3 = np.eye(3)
    ref = q * np.block([[dt**3 / 3 * I3, dt**2 / 2 * I3], [dt**2 / 2 * I3, dt * I3]])
    # Coriolis coupling enters at relative order n dt = 1e-7
    np.testing.assert_allclose(Q, ref, rtol=1e-6, atol=1e-6 * np.max(np.abs(ref)))


def test_zero_psd_or_zero_step_gives_zero():
    assert not np.any(white_acceleration_q(N_MARS, 5.0, 0.0))
    assert not np.any(white_acceleration_q(N_MARS, 0.0, 1e-12))


def test_cached_transition_is_cw_stm():
    np.testing.assert_array_equal(cw_transition(N_MARS, 5.0), cw_stm(N_MARS, 5.0))


# ---------------------------------------------------------------- per-axis PSD, the budget's PSD


def test_per_axis_psd_matches_quadrature_axis_by_axis():
    from scipy.integrate import quad_vec

    q = np.array([3e-12, 1e-12, 0.0])
    dt = 60.0

    def integrand(s):
        B = cw_stm(N_MARS, s)[:, 3:]
        return B @ np.diag(q) @ B.T

    ref, _ = quad_vec(integrand, 0.0, dt, epsabs=0.0, epsrel=1e-12)
    Q = white_acceleration_q(N_MARS, dt, q)
    np.testing.assert_allclose(Q, ref, rtol=Q_RTOL, atol=Q_RTOL * np.max(np.abs(ref)))


@pytest.mark.parametrize("dt", [10.0, 600.0])
def test_constant_acceleration_covariance_is_the_integrated_response(dt):
    # g_i: the CW state change from a unit constant acceleration on axis i, integrated here by
    # DOP853 (independent of the expm block formula).
    from scipy.integrate import solve_ivp

    from rvops.dynamics.cw import cw_matrix

    A = cw_matrix(N_MARS)
    sigma = np.array([2e-7, 1e-7, 5e-8])
    G = []
    for i in range(3):
        a = np.zeros(6)
        a[3 + i] = 1.0
        sol = solve_ivp(lambda t, x, a=a: A @ x + a, (0.0, dt), np.zeros(6), rtol=1e-12, atol=1e-15)
        G.append(sol.y[:, -1])
    G = np.array(G)
    ref = np.einsum("i,ij,ik->jk", sigma**2, G, G)
    Q = constant_acceleration_q(N_MARS, dt, sigma)
    np.testing.assert_allclose(Q, ref, rtol=1e-8, atol=1e-12 * np.max(np.abs(ref)))


def test_equivalent_psd_fills_one_nees_dof_with_the_lag_of_a_constant_acceleration():
    # Kalman-Bucy steady state of a double integrator (scipy's CARE and Lyapunov solvers): with
    # q from equivalent_psd, the lag bias of a constant acceleration sigma has NEES 1 and the
    # measurement noise alone fills the other degree of freedom (process_noise module doc).
    from scipy.linalg import solve_continuous_are, solve_continuous_lyapunov

    sigma_a, var_m, interval = 1.2e-7, 0.01, 10.0
    q = float(equivalent_psd([sigma_a] * 3, [var_m] * 3, interval)[0])
    r = var_m * interval
    A = np.array([[0.0, 1.0], [0.0, 0.0]])
    G = np.array([[0.0], [1.0]])
    H = np.array([[1.0, 0.0]])
    P = solve_continuous_are(A.T, H.T, q * G @ G.T, np.array([[r]]))
    K = P @ H.T / r
    F = A - K @ H
    bias = -np.linalg.solve(F, G[:, 0] * sigma_a)  # equilibrium of e_dot = F e + G a
    assert bias @ np.linalg.solve(P, bias) == pytest.approx(1.0, rel=1e-6)
    measurement_part = solve_continuous_lyapunov(F, -r * K @ K.T)
    assert np.trace(np.linalg.solve(P, measurement_part)) == pytest.approx(1.0, rel=1e-6)


def test_discrete_filter_at_the_equivalent_psd_is_consistent_under_a_constant_push():
    # The same statement for the discrete filter with fixes every 10 s (the continuous result
    # assumes u T << 1): its steady state (scipy's DARE) under a constant acceleration sigma on
    # every axis gives a total NEES (lag bias + measurement noise) within 5 % of the 6 dof.
    # n -> 0 decouples the axes (the continuous derivation's double integrator).
    from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

    from rvops.dynamics.cw import constant_acceleration_response

    n, T, var_m = 1e-9, 10.0, 0.01
    sigma = np.full(3, 1.2e-7)
    Phi = cw_stm(n, T)
    Q = white_acceleration_q(n, T, equivalent_psd(sigma, [var_m] * 3, T))
    H = np.hstack([np.eye(3), np.zeros((3, 3))])
    R = var_m * np.eye(3)
    P_prior = solve_discrete_are(Phi.T, H.T, Q, R)
    K = P_prior @ H.T @ np.linalg.inv(H @ P_prior @ H.T + R)
    IKH = np.eye(6) - K @ H
    P_post = IKH @ P_prior
    F = IKH @ Phi  # posterior error: e_k = F e_{k-1} + (I - K H) g a - K v_k
    push = constant_acceleration_response(n, T) @ sigma
    bias = np.linalg.solve(np.eye(6) - F, IKH @ push)
    measurement_part = solve_discrete_lyapunov(F, K @ R @ K.T)
    total = bias @ np.linalg.solve(P_post, bias) + np.trace(
        np.linalg.solve(P_post, measurement_part)
    )
    assert total == pytest.approx(6.0, rel=0.05)


def test_process_noise_fixed_psd_and_bad_psd():
    from rvops.errors import ConfigError

    noise = ProcessNoise(2e-12)
    x = np.zeros(6)
    Q = noise.covariance(N_MARS, 10.0, x, 0.0, np.full(3, 0.01), 10.0)
    np.testing.assert_array_equal(Q, white_acceleration_q(N_MARS, 10.0, 2e-12))
    with pytest.raises(ConfigError, match=r"PSD must be >= 0 per axis"):
        ProcessNoise([1e-12, -1e-12, 0.0])


def test_budget_noise_over_a_gap_holds_the_constant_acceleration():
    # Over a gap much longer than the filter's memory the unmodelled acceleration acts as a
    # constant: the velocity variance grows at least as sigma^2 dt^2.
    from rvops.bodies import MARS, ChiefOrbit
    from rvops.estimation.acceleration_budget import CW, Dynamics, acceleration_budget

    chief = ChiefOrbit.circular(MARS, 479e3)
    budget = acceleration_budget(chief, Dynamics(), CW)
    noise = ProcessNoise(budget=budget)
    hold = np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0])
    gap = 3000.0
    Q = noise.covariance(N_MARS, gap, hold, 1000.0, np.full(3, 0.01), 10.0)
    sigma = noise.budget_sigma(hold, 1000.0, np.full(3, 0.01), 10.0)
    assert np.all(np.diag(Q)[3:5] >= (sigma[:2] * gap) ** 2)
    assert noise.covariance(N_MARS, 10.0, np.zeros(6), 0.0, np.full(3, 0.01), 10.0)[3, 3] == 0.0
