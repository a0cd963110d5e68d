"""Breger & How eq. 1-5: the planner's discrete HCW model against cw_stm, quadrature, the
matrix exponential and numerical integration of the HCW ODE."""

import numpy as np
import pytest
from scipy.integrate import quad_vec, solve_ivp
from scipy.linalg import expm

from rvops.dynamics.cw import constant_acceleration_response, cw_matrix, cw_stm
from rvops.guidance.safe_discretize import input_response

N_RAD_S = 1e-3  # Breger sec. IV
DT_S = 2 * np.pi / N_RAD_S / 20  # 20 steps per orbit
QUAD_RTOL = 1e-11  # quad_vec of a smooth integrand: near machine precision relative
EXPM_RTOL = 1e-9  # expm of the augmented 9x9 matrix (Van Loan): ~1e-12 relative, margin x1000
ODE_ATOL_M = 1e-7  # solve_ivp rtol=atol=1e-12 over one orbit: errors ~1e-9 m, margin x100


def discrete_system(n: float, dt: float, model: str) -> tuple[np.ndarray, np.ndarray]:
    """(A_d, B_d) of eq. 1, x_{k+1} = A_d x_k + B_d dv_k, with dv_k the step delta-v (m/s)."""
    return cw_stm(n, dt), input_response(n, dt, dt, model)


def convolution_matrix(n: float, dt: float, k: int, model: str) -> np.ndarray:
    """Gamma_k of eq. 4-5, (6, 3k): [A^{k-1} B, ..., A B, B] acting on [dv_0; ...; dv_{k-1}]."""
    blocks = input_response(n, dt, (k - np.arange(k)) * dt, model)  # block i = A^{k-1-i} B_d
    return np.concatenate(list(blocks), axis=1)


@pytest.mark.parametrize("tau", [1.0, 137.0, DT_S, 2.5 * DT_S])
def test_constant_acceleration_response_is_the_integral_of_cw_stm(tau):
    quad, _ = quad_vec(lambda s: cw_stm(N_RAD_S, s)[:, 3:], 0.0, tau, epsabs=0, epsrel=1e-13)
    np.testing.assert_allclose(
        constant_acceleration_response(N_RAD_S, tau), quad, rtol=QUAD_RTOL, atol=1e-12
    )


def test_constant_acceleration_response_matches_the_matrix_exponential():
    # Van Loan: expm([[A, B], [0, 0]] dt) holds B_d = int_0^dt e^{A s} ds B in its top-right block
    M = np.zeros((9, 9))
    M[:6, :6] = cw_matrix(N_RAD_S)
    M[3:6, 6:9] = np.eye(3)
    B_d = expm(M * DT_S)[:6, 6:]
    np.testing.assert_allclose(
        constant_acceleration_response(N_RAD_S, DT_S), B_d, rtol=EXPM_RTOL, atol=1e-9
    )


def _ode_with_accel(x0, accel, dt):
    """Integrate x' = A x + [0; a] over each step with the acceleration of that step."""
    A = cw_matrix(N_RAD_S)
    x = np.asarray(x0, float)
    states = [x]
    for a in accel:
        sol = solve_ivp(
            lambda t, y, a=a: A @ y + np.concatenate([np.zeros(3), a]),
            (0.0, dt),
            x,
            rtol=1e-12,
            atol=1e-12,
            method="DOP853",
        )
        x = sol.y[:, -1]
        states.append(x)
    return np.array(states)


def test_convolution_reproduces_step_by_step_simulation():
    rng = np.random.default_rng(9)
    k = 20
    x0 = np.array([-4.0, 13.9, 6.9, 6.9e-3, 8e-3, 4e-3])
    dv = rng.normal(scale=2e-3, size=(k, 3))  # step delta-v, m/s
    for model in ("zoh", "impulsive"):
        A_d, B_d = discrete_system(N_RAD_S, DT_S, model)
        x = x0.copy()
        for step in range(k):  # eq. 1, step by step
            x = A_d @ x + B_d @ dv[step]
        gamma = convolution_matrix(N_RAD_S, DT_S, k, model)  # eq. 4-5
        np.testing.assert_allclose(
            cw_stm(N_RAD_S, k * DT_S) @ x0 + gamma @ dv.ravel(), x, atol=1e-9
        )
    # and the ZOH convolution against integrating the HCW ODE with the held accelerations
    states = _ode_with_accel(x0, dv / DT_S, DT_S)
    gamma = convolution_matrix(N_RAD_S, DT_S, k, "zoh")
    np.testing.assert_allclose(
        cw_stm(N_RAD_S, k * DT_S) @ x0 + gamma @ dv.ravel(), states[-1], atol=ODE_ATOL_M
    )


def test_input_response_between_steps_matches_integration():
    # mid-burn and after-burn samples of one ZOH step, against the ODE
    a = np.array([1e-5, -2e-5, 3e-5])
    A = cw_matrix(N_RAD_S)
    taus = np.array([0.3 * DT_S, DT_S, 1.7 * DT_S])
    sol = solve_ivp(
        lambda t, y: A @ y + np.concatenate([np.zeros(3), a if t <= DT_S else np.zeros(3)]),
        (0, taus[-1]),
        np.zeros(6),
        t_eval=taus,
        rtol=1e-12,
        atol=1e-14,
        max_step=DT_S / 50,
    )
    got = input_response(N_RAD_S, DT_S, taus, "zoh") @ (a * DT_S)
    np.testing.assert_allclose(got, sol.y.T, atol=ODE_ATOL_M)
    assert np.all(input_response(N_RAD_S, DT_S, np.array([-5.0, 0.0]), "zoh") == 0.0)
