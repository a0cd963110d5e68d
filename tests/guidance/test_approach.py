"""Approach guidance (rvops.guidance.approach) against HCW closed forms and the STM."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rvops.dynamics.cw import cw_matrix, cw_stm, radial_hop_dv, two_impulse_transfer
from rvops.errors import ConfigError
from rvops.guidance import approach

N_MARS_479KM = 8.5788e-4  # rad/s, Goggin Exhibit 4 orbit (Mars, 479 km)
POS_TOL_M = 1e-9  # targeting is a linear solve on O(100 m) states: round-off is ~1e-12 m
DV_TOL_MPS = 1e-12  # closed-form impulses of O(1e-2) m/s, compared to round-off
RATE_REL_TOL = (
    0.01  # impulsive straight line vs continuous 2 n v: error O(n dt) ~ 1e-2 at dt = 10 s
)


def _arrive(x0, dv, n, T):
    x = np.array(x0, dtype=float)
    x[3:] += dv
    return cw_stm(n, T) @ x


@pytest.mark.parametrize("T_frac", [0.1, 0.37, 0.5, 0.81, 1.3])
def test_targeting_reaches_the_target_position(T_frac):
    rng = np.random.default_rng(4)
    n = N_MARS_479KM
    T = T_frac * 2 * np.pi / n
    for _ in range(5):
        x0 = np.concatenate([rng.normal(0, 30, 3), rng.normal(0, 0.01, 3)])
        r1 = rng.normal(0, 20, 3)
        if abs(np.sin(n * T)) < 1e-6:
            r1[2] = -x0[2]  # at a half period no impulse moves z(T) (cw_targeting_velocity doc)
        dv = approach.cw_targeting_dv(x0, r1, n, T)
        np.testing.assert_allclose(_arrive(x0, dv, n, T)[:3], r1, atol=POS_TOL_M)


def test_targeting_against_numerical_integration_of_the_hcw_ode():
    n = N_MARS_479KM
    x0 = np.array([3.0, 40.0, -2.0, 1e-3, -2e-3, 5e-4])
    r1 = np.array([0.0, 10.0, 0.0])
    T = 2000.0
    dv = approach.cw_targeting_dv(x0, r1, n, T)
    A = cw_matrix(n)
    y0 = x0.copy()
    y0[3:] += dv
    sol = solve_ivp(lambda t, y: A @ y, (0, T), y0, rtol=1e-12, atol=1e-12, method="DOP853")
    np.testing.assert_allclose(sol.y[:3, -1], r1, atol=1e-7)  # integrator tolerance


def test_targeting_broadcasts_over_leading_axes():
    n = N_MARS_479KM
    rng = np.random.default_rng(1)
    x0 = rng.normal(0, 10, (4, 6)) * [1, 1, 1, 1e-3, 1e-3, 1e-3]
    r1 = rng.normal(0, 10, (4, 3))
    batch = approach.cw_targeting_dv(x0, r1, n, 1500.0)
    for k in range(4):
        np.testing.assert_allclose(batch[k], approach.cw_targeting_dv(x0[k], r1[k], n, 1500.0))


def test_targeting_matches_cw_two_impulse_transfer_departure():
    n = N_MARS_479KM
    x0 = np.array([1.0, 30.0, 2.0, 1e-4, 0.0, -1e-4])
    r1 = np.array([0.0, 5.0, 0.0])
    dv1, _ = two_impulse_transfer(x0, r1, n, 1234.0)
    np.testing.assert_allclose(approach.cw_targeting_dv(x0, r1, n, 1234.0), dv1, atol=DV_TOL_MPS)


def test_radial_hop_from_vbar_rest_is_the_pure_radial_impulse():
    # Fehse 2003 sec. 3.3.2: dvx = -n dy / 4, no in-track or cross-track component.
    n = N_MARS_479KM
    x0 = np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0])
    T = approach.half_revolution_s(n)
    dv = approach.cw_targeting_dv(x0, (0.0, 0.0, 0.0), n, T)
    np.testing.assert_allclose(dv, [float(radial_hop_dv(-50.0, n)), 0.0, 0.0], atol=DV_TOL_MPS)
    assert dv[0] == pytest.approx(n * 50.0 / 4.0, rel=1e-12)
    # and it arrives at the target after half a revolution
    np.testing.assert_allclose(_arrive(x0, dv, n, T)[:3], 0.0, atol=POS_TOL_M)


def test_half_revolution_cross_track_is_left_alone():
    # sin(nT) = 0: z(T) = -z0 for every vz0; the planner cancels vz (smallest oscillation).
    n = N_MARS_479KM
    x0 = np.array([0.0, 50.0, 0.3, 0.0, 0.0, 2e-5])
    dv = approach.cw_targeting_dv(x0, (0.0, 0.0, 0.0), n, np.pi / n)
    assert dv[2] == pytest.approx(-2e-5, abs=1e-15)
    np.testing.assert_allclose(_arrive(x0, dv, n, np.pi / n)[:3], [0, 0, -0.3], atol=POS_TOL_M)


def test_vbar_hop_waypoints_are_equal_steps_ending_at_the_target():
    wp = approach.vbar_hop_waypoints(50.0, 10.0, 4)
    np.testing.assert_allclose(wp, [40.0, 30.0, 20.0, 10.0])
    np.testing.assert_allclose(approach.vbar_hop_waypoints(50.0, 0.0, 1), [0.0])
    with pytest.raises(ConfigError, match="number of hops"):
        approach.vbar_hop_waypoints(50.0, 0.0, 0)


def test_straight_line_schedule_constant_speed():
    t, y = approach.straight_line_schedule(10.0, 0.0, 200.0, 10.0)
    assert t.size == 20
    np.testing.assert_allclose(np.diff(t), 10.0)
    np.testing.assert_allclose(y, 10.0 - 0.5 * np.arange(1, 21))
    t, _ = approach.straight_line_schedule(10.0, 0.0, 205.0, 10.0)  # not a multiple: 21 legs
    np.testing.assert_allclose(np.diff(t), 205.0 / 21)
    with pytest.raises(ConfigError, match="must be > 0"):
        approach.straight_line_schedule(10.0, 0.0, 0.0, 10.0)


def test_impulsive_straight_line_delivers_the_forced_motion_acceleration():
    # Fly the impulsive straight line on exact HCW: each leg arrives at its waypoint, and the
    # radial impulses average to the continuous forced-motion acceleration a_x = 2 n v
    # (Fehse 2003 sec. 3.4).
    n, v, dt = N_MARS_479KM, 0.05, 10.0
    times, ys = approach.straight_line_schedule(10.0, 0.0, 10.0 / v, dt)
    x = np.array([0.0, 10.0, 0.0, 0.0, -v, 0.0])  # already moving at the closing speed
    dvx = []
    for y_next in ys:
        dv = approach.cw_targeting_dv(x, (0.0, y_next, 0.0), n, dt)
        dvx.append(dv[0])
        x = _arrive(x, dv, n, dt)
        np.testing.assert_allclose(x[:3], [0.0, y_next, 0.0], atol=POS_TOL_M)
    rate = np.mean(dvx[1:]) / dt  # the first burn is also the start transient
    # Fehse 2003 sec. 3.4: x'' = 3 n^2 x + 2 n y' + a_x = 0 at x = 0, y' = -v: a_x = 2 n v
    expected = 2.0 * n * v
    assert rate == pytest.approx(expected, rel=RATE_REL_TOL)


def test_ei_orbit_state_is_an_hcw_solution_and_never_crosses_the_vbar():
    n = 1e-3
    phase0 = 0.3
    x0 = approach.ei_orbit_state(-500.0, 40.0, 40.0, phase0, n)
    t = np.linspace(0, 2 * 2 * np.pi / n, 400)
    X = np.einsum("tij,j->ti", cw_stm(n, t), x0)
    np.testing.assert_allclose(
        X, approach.ei_orbit_state(-500.0, 40.0, 40.0, phase0 + n * t, n), atol=1e-9
    )
    # safety circle: the (radial, cross-track) projection keeps its radius
    np.testing.assert_allclose(np.hypot(X[:, 0], X[:, 2]), 40.0, rtol=1e-12)


def test_ei_spiral_drift_offset_gives_the_drift_rate():
    # Fehse eq. 3.28: a radial offset x_c drifts the centre at -3/2 n x_c.
    n = 1.13e-3
    start = (-10000.0, 300.0, 300.0, 0.0)
    end = (-1000.0, 300.0, 300.0, 0.0)  # constant amplitudes: the path is a free HCW arc
    t, nodes, final = approach.ei_spiral_nodes(start, end, 0.0, 18000.0, 6, n)
    assert t.size == 7
    assert nodes.shape == (7, 3)
    assert final.shape == (6,)
    x_c = -2.0 * (9000.0 / 18000.0) / (3.0 * n)
    # the free arc through node 1 and node 2 with the drift offset
    dv_x1 = nodes[1]
    state1 = np.array(
        [
            *dv_x1,
            300.0 * n * np.sin(n * t[1]),
            2 * 300.0 * n * np.cos(n * t[1]) - 1.5 * n * x_c,
            300.0 * n * np.cos(n * t[1]),
        ]
    )
    X2 = cw_stm(n, t[2] - t[1]) @ state1
    np.testing.assert_allclose(X2[:3], nodes[2], atol=1e-6)
    np.testing.assert_allclose(
        final, approach.ei_orbit_state(-1000.0, 300.0, 300.0, n * 18000.0, n), atol=1e-12
    )
    with pytest.raises(ConfigError, match="n_maneuvers"):
        approach.ei_spiral_nodes(start, end, 0.0, 18000.0, 0, n)


def test_targeting_rejects_non_positive_time():
    with pytest.raises(ConfigError, match="transfer time"):
        approach.cw_targeting_dv(np.zeros(6), np.zeros(3), N_MARS_479KM, 0.0)
