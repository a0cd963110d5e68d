"""HCW state-transition matrix, propagation and targeting, against numerical integration of
the HCW ODE and the closed-form facts of Fehse (2003, sec. 3.3)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rvops.dynamics.cw import (
    cw_matrix,
    cw_stm,
    propagate_covariance,
    propagate_state,
    radial_hop_dv,
    two_impulse_transfer,
)
from rvops.errors import InputError

# solve_ivp at rtol 1e-13 / atol 1e-15 (unit-scale state) is good to ~1e-11 relative over a
# few revolutions; 1e-9 leaves two orders of margin (the required accuracy).
STM_VS_ODE_REL = 1e-9
# Products of closed-form matrices: rounding of entries of size ~ 3 n t (<= 100) times eps.
COMPOSITION_REL = 1e-12
# Position targeting error after solving a 3x3 system with condition number < 1e4.
TARGET_POS_M = 1e-6

MEAN_MOTIONS = [1.13e-3, 1.0e-3, 7.3e-5, 4.0e-4]  # LEO, Mars 479 km, GEO-ish, in between


def _integrate_hcw(n, x0, t_grid):
    A = cw_matrix(n)
    sol = solve_ivp(lambda _t, x: A @ x, (0.0, t_grid[-1]), x0, method="DOP853",
                    rtol=1e-13, atol=1e-15, t_eval=t_grid)  # fmt: skip
    return sol.y.T


@pytest.mark.parametrize("n", MEAN_MOTIONS)
def test_stm_columns_match_integrated_hcw_over_several_revolutions(n):
    t_grid = np.linspace(0.0, 3.5 * 2 * np.pi / n, 41)
    Phi = cw_stm(n, t_grid)
    for j in range(6):
        e_j = np.eye(6)[j]
        ode = _integrate_hcw(n, e_j, t_grid)
        # relative to each component's amplitude over the grid (entries reach 6 n t, 3 t);
        # components identically zero must be zero to the same absolute level
        scale = np.max(np.abs(ode), axis=0, keepdims=True)
        scale = np.where(scale > 0, scale, 1.0)
        np.testing.assert_array_less(np.abs(Phi[:, :, j] - ode) / scale, STM_VS_ODE_REL)


def test_stm_shape_broadcasts_over_n_and_t():
    n = np.array(MEAN_MOTIONS)[:, None]
    t = np.linspace(0.0, 1e4, 7)[None, :]
    assert cw_stm(n, t).shape == (4, 7, 6, 6)
    np.testing.assert_array_equal(cw_stm(n, t)[2, 3], cw_stm(MEAN_MOTIONS[2], t[0, 3]))


def test_stm_at_zero_is_identity_and_derivative_is_A():
    n = 1.1e-3
    np.testing.assert_array_equal(cw_stm(n, 0.0), np.eye(6))
    h = 1e-3
    dPhi = (cw_stm(n, h) - cw_stm(n, -h)) / (2 * h)  # central difference, error O(h^2 n^3)
    np.testing.assert_allclose(dPhi, cw_matrix(n), atol=1e-9)


@pytest.mark.parametrize("n", MEAN_MOTIONS)
def test_stm_composition_property(n):
    rng = np.random.default_rng(7)
    for t1, t2 in rng.uniform(-2e4, 4e4, size=(5, 2)):
        lhs = cw_stm(n, t1 + t2)
        rhs = cw_stm(n, t1) @ cw_stm(n, t2)
        np.testing.assert_allclose(lhs, rhs, rtol=0, atol=COMPOSITION_REL * np.abs(lhs).max())


def test_vbar_point_at_rest_is_an_equilibrium():
    n = 1.13e-3
    x0 = np.array([0.0, -250.0, 0.0, 0.0, 0.0, 0.0])
    states = propagate_state(x0, n, np.linspace(0.0, 5 * 2 * np.pi / n, 50))
    np.testing.assert_allclose(states, np.broadcast_to(x0, states.shape), atol=1e-12)


@pytest.mark.parametrize("n", MEAN_MOTIONS)
def test_radial_impulse_gives_in_track_displacement_4dv_over_n_after_half_rev(n):
    dvx = 0.05
    x0 = np.array([0.0, -100.0, 0.0, dvx, 0.0, 0.0])
    x_half = propagate_state(x0, n, np.pi / n)
    # Fehse 2003, eq. 3.30: a radial impulse moves the point by -4 dvx / n in-track, back to
    # zero altitude, with the opposite radial velocity and zero in-track velocity.
    np.testing.assert_allclose(x_half[1] - x0[1], -4.0 * dvx / n, rtol=1e-12)
    np.testing.assert_allclose(x_half[[0, 2, 4, 5]], 0.0, atol=1e-9)
    np.testing.assert_allclose(x_half[3], -dvx, rtol=1e-12)


def test_radial_hop_dv_moves_a_vbar_point_by_the_requested_distance():
    n = 1.0e-3
    dy = 150.0
    dvx = radial_hop_dv(dy, n)
    x = propagate_state(np.array([0.0, -300.0, 0.0, dvx, 0.0, 0.0]), n, np.pi / n)
    np.testing.assert_allclose(x[:3], [0.0, -150.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("T", [600.0, 1500.0, 4000.0])
def test_two_impulse_transfer_hits_target_and_stops(T):
    n = 1.1e-3
    x0 = np.array([120.0, -800.0, 40.0, 0.01, -0.02, 0.003])
    r1 = np.array([0.0, -100.0, 0.0])
    dv0, dv1 = two_impulse_transfer(x0, r1, n, T)
    x_after = x0 + np.concatenate([np.zeros(3), dv0])
    # check with the integrated ODE, not the STM that produced the solution
    arrival = _integrate_hcw(n, x_after, np.array([0.0, T]))[-1]
    np.testing.assert_allclose(arrival[:3], r1, atol=TARGET_POS_M)
    np.testing.assert_allclose(arrival[3:] + dv1, 0.0, atol=1e-9)


def test_propagated_covariance_equals_linear_map_of_samples():
    # Phi P Phi^T against the sample covariance of Phi-mapped Gaussian samples (Monte Carlo,
    # 200,000 draws: relative standard error of a variance sqrt(2/N) = 0.3 %, bound 2 %).
    n, t = 1.1e-3, 2500.0
    L = np.diag([10.0, 30.0, 5.0, 0.01, 0.02, 0.005])
    P0 = L @ L.T
    samples = np.random.default_rng(3).standard_normal((200_000, 6)) @ L.T
    mapped = propagate_state(samples, n, t)
    P_mc = np.cov(mapped, rowvar=False)
    P = propagate_covariance(P0, n, t)
    np.testing.assert_allclose(np.diag(P_mc), np.diag(P), rtol=0.02)


def test_covariance_to_10000_grid_times_is_one_vectorised_call():
    n = 1.13e-3
    t_grid = np.linspace(0.0, 2 * 2 * np.pi / n, 10_000)
    A = np.random.default_rng(1).standard_normal((6, 6))
    P0 = A @ A.T + 6 * np.eye(6)
    covs = propagate_covariance(P0, n, t_grid)
    assert covs.shape == (10_000, 6, 6)
    for k in (0, 1234, 9999):
        Phi = cw_stm(n, t_grid[k])
        np.testing.assert_allclose(covs[k], Phi @ P0 @ Phi.T, rtol=1e-13, atol=1e-12)


def test_non_positive_mean_motion_is_rejected():
    with pytest.raises(InputError, match="mean motion n must be > 0"):
        cw_stm(np.array([1e-3, 0.0]), 10.0)
