"""The world time update (rvops.estimation.world_dynamics): the propagation and its Jacobian
against an independent DOP853 integration (its own two-body + J2 + drag forces and RIC
frame), the HCW world against the closed form, both filters' time updates, the zero budget
and the configuration errors."""

from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rvops.bodies import EARTH, MARS, ChiefOrbit
from rvops.dynamics.cw import cw_stm, propagate_state
from rvops.dynamics.orbit import DragModel
from rvops.errors import ConfigError
from rvops.estimation.acceleration_budget import CW, Dynamics
from rvops.estimation.navigation import make_navigation_filter, process_noise_for
from rvops.estimation.world_dynamics import WorldPropagation
from rvops.replay.config import AnalysisConfig

LEO = ChiefOrbit.circular(EARTH, 400e3, np.radians(85.0), np.radians(30.0))
MARS_CHIEF = ChiefOrbit.circular(MARS, 479e3)
ECCENTRIC = ChiefOrbit(EARTH, 8.0e6, 0.05)  # beyond the CW filter's circular limit
DRAG = DragModel(3.7e-12, 400e3, 58e3, 0.005, 0.010)  # leo_far_range_ei_spiral's
LEO_WORLD = Dynamics("nonlinear", j2=True, drag=DRAG)
MARS_WORLD = Dynamics("nonlinear", j2=True)  # no drag
J2_WORLD = MARS_WORLD
STATES = np.array(
    [[200.0, -9000.0, 100.0, 0.1, 0.4, -0.3], [-500.0, 1000.0, 300.0, 0.02, -0.05, 0.01]]
)
# RK4 at h <= 20 s against DOP853 at rtol 1e-13 (observed < 0.1 mm over 3000 s in LEO)
POS_TOL_M = 1e-3
VEL_TOL_MPS = 1e-6


def _accel(body, r, v, drag, bc):
    """Two-body + J2 (Vallado 2013, eq. 8-30) + co-rotating exponential-atmosphere drag."""
    rn = np.linalg.norm(r, axis=-1, keepdims=True)
    mu, R = body.mu_m3_s2, body.radius_m
    zr2 = (r[..., 2:3] / rn) ** 2
    k = -1.5 * body.j2 * mu * R**2 / rn**5
    a = -mu * r / rn**3 + k * r * np.concatenate([1 - 5 * zr2, 1 - 5 * zr2, 3 - 5 * zr2], -1)
    if drag is not None:
        w = body.rotation_rate_rad_s
        v_rel = v - np.cross([0.0, 0.0, w], r)
        rho = drag.rho0_kg_m3 * np.exp(-(rn - R - drag.h0_m) / drag.scale_height_m)
        a = (
            a
            - 0.5 * np.asarray(bc)[:, None] * rho * np.linalg.norm(v_rel, axis=-1)[:, None] * v_rel
        )
    return a


def _ric_basis(chief, accel):
    """RIC rows C and the frame's angular velocity [r a_h / h, 0, h / r^2] (Schaub & Junkins
    2018, sec. 14.2)."""
    r, v = chief[:3], chief[3:]
    h = np.cross(r, v)
    x, z = r / np.linalg.norm(r), h / np.linalg.norm(h)
    C = np.stack([x, np.cross(z, x), z])
    hn, rn = np.linalg.norm(h), np.linalg.norm(r)
    return C, np.array([rn * (z @ accel) / hn, 0.0, hn / rn**2])


def _reference(chief, world, rel0, t0, dt):
    """DOP853 (rtol 1e-13) of the chief and the deputies' inertial differences, in RIC at t0 + dt."""
    body, drag = chief.body, world.drag
    c0 = WorldPropagation(chief, world).chief_state(t0)
    K = len(rel0)
    bc = (
        None
        if drag is None
        else np.r_[drag.ballistic_coeff_chief_m2_kg, [drag.ballistic_coeff_deputy_m2_kg] * K]
    )

    def frame(c):
        return _ric_basis(
            c, _accel(body, c[None, :3], c[None, 3:], drag, None if bc is None else bc[:1])[0]
        )

    C, w = frame(c0)
    d0 = np.concatenate([rel0[:, :3] @ C, (rel0[:, 3:] + np.cross(w, rel0[:, :3])) @ C], axis=1)

    def rhs(_t, y):
        c, d = y[:6], y[6:].reshape(K, 6)
        r = np.vstack([c[:3], c[:3] + d[:, :3]])
        v = np.vstack([c[3:], c[3:] + d[:, 3:]])
        a = _accel(body, r, v, drag, bc)
        return np.concatenate([c[3:], a[0], np.hstack([d[:, 3:], a[1:] - a[0]]).ravel()])

    sol = solve_ivp(rhs, (0, dt), np.r_[c0, d0.ravel()], method="DOP853", rtol=1e-13, atol=1e-9)
    y = sol.y[:, -1]
    c1, d1 = y[:6], y[6:].reshape(K, 6)
    C, w = frame(c1)
    rho = d1[:, :3] @ C.T
    return np.hstack([rho, d1[:, 3:] @ C.T - np.cross(w, rho)])


def _propagate(chief, world, rel0, t0, dt):
    wp = WorldPropagation(chief, world)
    return wp.propagate(rel0, dt, wp.chief_state(t0), wp.chief_state(t0 + dt))


@pytest.mark.parametrize(
    ("chief", "world", "dt"),
    [
        (LEO, LEO_WORLD, 600.0),
        (LEO, LEO_WORLD, 3000.0),
        (MARS_CHIEF, MARS_WORLD, 3000.0),
        (ECCENTRIC, J2_WORLD, 3000.0),
    ],
)
def test_world_propagation_matches_dop853(chief, world, dt):
    got = _propagate(chief, world, STATES, 1234.0, dt)
    ref = _reference(chief, world, STATES, 1234.0, dt)
    assert np.max(np.abs(got[:, :3] - ref[:, :3])) < POS_TOL_M
    assert np.max(np.abs(got[:, 3:] - ref[:, 3:])) < VEL_TOL_MPS


def test_drag_is_in_the_propagation():
    # without drag the LEO world's states differ by far more than the tolerance
    no_drag = _propagate(LEO, J2_WORLD, STATES, 1234.0, 3000.0)
    ref = _reference(LEO, LEO_WORLD, STATES, 1234.0, 3000.0)
    assert np.max(np.abs(no_drag[:, :3] - ref[:, :3])) > 100 * POS_TOL_M


@pytest.mark.parametrize(("chief", "world"), [(LEO, LEO_WORLD), (MARS_CHIEF, MARS_WORLD)])
def test_jacobian_matches_dop853_central_differences(chief, world):
    x, t0, dt = STATES[0], 500.0, 60.0
    wp = WorldPropagation(chief, world)
    mean, Phi = wp.transition(x, dt, wp.chief_state(t0), wp.chief_state(t0 + dt))
    step = np.array([10.0, 10.0, 10.0, 0.01, 0.01, 0.01])
    X = np.vstack([x, x + np.diag(step), x - np.diag(step)])
    Y = _reference(chief, world, X, t0, dt)
    Phi_ref = ((Y[1:7] - Y[7:]) / (2 * step[:, None])).T
    np.testing.assert_allclose(mean, Y[0], atol=1e-6)
    # columns scaled by their steps: the state change of a 10 m / 1 cm/s perturbation, m and m/s
    err = (Phi - Phi_ref) * step
    assert np.max(np.abs(err[:3])) < 1e-6
    assert np.max(np.abs(err[3:])) < 1e-9
    hcw = (cw_stm(chief.mean_motion_rad_s, dt) - Phi_ref) * step
    assert np.max(np.abs(hcw[:3])) > 100 * 1e-6 or np.max(np.abs(hcw[3:])) > 100 * 1e-9


def test_hcw_world_is_the_closed_form():
    wp = WorldPropagation(MARS_CHIEF, CW)
    n = MARS_CHIEF.mean_motion_rad_s
    mean, Phi = wp.transition(STATES[1], 600.0, None, None)
    np.testing.assert_array_equal(Phi, cw_stm(n, 600.0))
    np.testing.assert_allclose(
        wp.propagate(STATES, 600.0, None, None), propagate_state(STATES, n, 600.0), atol=1e-9
    )
    np.testing.assert_allclose(mean, Phi @ STATES[1], rtol=1e-15)


def test_extended_kf_time_update_is_mean_through_world_and_covariance_through_jacobian():
    f = make_navigation_filter("kf", LEO, LEO_WORLD, time_update="world")
    P0 = np.diag([4.0, 4.0, 4.0, 1e-4, 1e-4, 1e-4])
    f.initialize(100.0, STATES[0], P0)
    f.predict(160.0)
    step = np.array([10.0, 10.0, 10.0, 0.01, 0.01, 0.01])
    X = np.vstack([STATES[0], STATES[0] + np.diag(step), STATES[0] - np.diag(step)])
    Y = _reference(LEO, LEO_WORLD, X, 100.0, 60.0)
    Phi_ref = ((Y[1:7] - Y[7:]) / (2 * step[:, None])).T
    np.testing.assert_allclose(f.x, Y[0], atol=1e-6)
    P_ref = Phi_ref @ P0 @ Phi_ref.T
    sd = np.sqrt(np.diag(P_ref))
    assert np.max(np.abs(f.P - P_ref) / np.outer(sd, sd)) < 1e-6  # relative to the sigmas


def test_ukf_in_an_hcw_world_propagates_exactly_with_cw():
    # the unscented transform is exact for a linear map: x and P follow Phi exactly
    f = make_navigation_filter("ukf", MARS_CHIEF, CW, time_update="world")
    P0 = np.diag([1.0, 2.0, 3.0, 1e-4, 2e-4, 3e-4])
    f.initialize(0.0, STATES[1], P0)
    f.predict(600.0)
    Phi = cw_stm(MARS_CHIEF.mean_motion_rad_s, 600.0)
    np.testing.assert_allclose(f.x, Phi @ STATES[1], atol=1e-9)
    np.testing.assert_allclose(f.P, Phi @ P0 @ Phi.T, rtol=1e-9, atol=1e-15)


def test_world_budget_against_itself_is_the_configured_term_only():
    extra = (1e-8, 2e-8, 3e-8)
    for kind in ("kf", "ukf"):
        for world in (LEO_WORLD, CW):
            noise = process_noise_for(kind, LEO, world, None, extra, time_update="world")
            np.testing.assert_allclose(noise.budget.sigma_mps2(STATES[0]), extra, rtol=1e-12)
    # against the filter's own model the LEO CW budget is large
    own = process_noise_for("kf", LEO, LEO_WORLD, time_update="model")
    assert own.budget.sigma_mps2(STATES[0])[0] > 1e-6


def test_bad_time_update_is_a_config_error():
    with pytest.raises(ConfigError, match="time_update must be one of"):
        make_navigation_filter("kf", LEO, LEO_WORLD, time_update="sideways")
    with pytest.raises(ConfigError, match="cannot be combined with the world time update"):
        make_navigation_filter(
            "ukf", LEO, LEO_WORLD, time_update="world", model_compensation="gauss_markov"
        )
    with pytest.raises(ConfigError, match="time_update"):
        AnalysisConfig(time_update="sideways")
    with pytest.raises(ConfigError, match="cannot be combined with time_update = 'world'"):
        AnalysisConfig(time_update="world", model_compensation="gauss_markov")


@pytest.mark.parametrize(("kind", "world"), [("ukf", MARS_WORLD), ("kf", CW)])
def test_in_the_world_of_its_own_model_the_world_update_is_the_filters_own(kind, world):
    # the UKF in a two-body + J2 world without drag, the CW KF in an HCW world: same predictions
    P0 = np.diag([1.0, 2.0, 3.0, 1e-4, 2e-4, 3e-4])
    out = []
    for time_update in ("model", "world"):
        f = make_navigation_filter(kind, MARS_CHIEF, world, time_update=time_update)
        f.initialize(300.0, STATES[1], P0)
        f.predict(900.0)
        out.append((f.x, f.P))
    np.testing.assert_allclose(out[1][0], out[0][0], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(out[1][1], out[0][1], rtol=1e-9, atol=1e-15)


def test_world_budget_gives_the_closed_form_q_at_any_state():
    # sigma = extra everywhere, so Q is the process_noise module's eq. PSD for it (white part)
    # plus its constant-acceleration part, whatever the state and phase
    from rvops.estimation.process_noise import (
        constant_acceleration_q,
        equivalent_psd,
        white_acceleration_q,
    )

    extra = np.array([1e-8, 2e-8, 3e-8])
    noise = process_noise_for("kf", LEO, LEO_WORLD, None, extra, time_update="world")
    assert noise.budget.state_independent
    assert not process_noise_for("kf", LEO, LEO_WORLD, time_update="model").budget.state_independent
    n, var, dt = LEO.mean_motion_rad_s, np.array([0.01, 0.02, 0.04]), 10.0
    expected = white_acceleration_q(n, dt, equivalent_psd(extra, var, dt))
    expected = expected + constant_acceleration_q(n, dt, extra)
    for x, t in ((STATES[0], 0.0), (STATES[1], 2345.0)):
        np.testing.assert_allclose(noise.covariance(n, dt, x, t, var, dt), expected, rtol=1e-14)


def test_expected_chief_states_equal_the_ones_asked_for_one_by_one():
    t = np.array([0.0, 10.0, 10.0, 2500.0, 9000.5])
    batch, single = WorldPropagation(LEO, LEO_WORLD), WorldPropagation(LEO, LEO_WORLD)
    batch.expect(t)
    for tk in t:
        np.testing.assert_allclose(batch.chief_state(tk), single.chief_state(tk), rtol=1e-14)
    # an epoch not announced (a burn time) is computed when asked
    np.testing.assert_array_equal(batch.chief_state(33.0), single.chief_state(33.0))


def test_the_world_time_update_is_the_default_except_with_gauss_markov():
    assert AnalysisConfig().time_update == "world"
    assert AnalysisConfig(model_compensation="gauss_markov").time_update == "model"
    with pytest.raises(ConfigError, match="cannot be combined with time_update = 'world'"):
        AnalysisConfig(model_compensation="gauss_markov", time_update="world")
    for kind in ("kf", "ukf"):
        assert make_navigation_filter(kind, LEO, LEO_WORLD).world is not None
        assert make_navigation_filter(kind, LEO, LEO_WORLD, time_update="model").world is None
        gm = make_navigation_filter(kind, LEO, LEO_WORLD, model_compensation="gauss_markov")
        assert gm.world is None
        assert gm.gauss_markov is not None


def test_the_simulated_onboard_filter_keeps_its_own_model():
    from rvops.sim.scenario import load_scenario
    from rvops.sim.simulate import make_filter

    scenarios = Path(__file__).resolve().parents[2] / "pipelines" / "scenarios"
    assert make_filter(load_scenario(scenarios / "msr_four_hops_straight_line.toml")).world is None
