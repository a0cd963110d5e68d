"""Quasi-nonsingular ROE (Posch eq. 1-4, D'Amico 2010, Koenig et al. 2017): maps against
their definition through Keplerian elements, the unperturbed solution against HCW, secular
J2 rates against the classical nodal/apsidal rates, and J2 + drag prediction against the
nonlinear propagator (orbit.py) over one day in LEO."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rvops.bodies import EARTH, MARS, ChiefOrbit
from rvops.dynamics.cw import propagate_covariance, propagate_state
from rvops.dynamics.orbit import DragModel, chief_state_at, propagate_relative
from rvops.dynamics.roe import (
    chief_mean_density,
    drag_offset,
    ric_to_roe,
    ric_to_roe_exact,
    ric_to_roe_matrix,
    roe_predict,
    roe_stm,
    roe_to_ric,
    roe_to_ric_exact,
    roe_to_ric_matrix,
)
from rvops.errors import ConfigError, InputError
from rvops.frames import kepler_to_inertial

ROUND_TRIP = 1e-12  # acceptance criterion (dimensionless ROE of size <= 1e-2)
CW_REL = 1e-10  # same linear solution written two ways: rounding only
# Exact (element) ROE vs the linear map: the map is first order, so the residual is second
# order: ~ |roe|^2 a (m). For |roe| = 1e-4 (700 m in LEO) that is ~0.07 m; bound 0.5 m.
LINEARISATION_M = 0.5

LEO_85 = ChiefOrbit.circular(EARTH, 400e3, i_rad=np.radians(85.0))
MARS_LOW = ChiefOrbit.circular(MARS, 479e3, i_rad=np.radians(25.0), u0_rad=0.4)
DRAG = DragModel(rho0_kg_m3=3e-12, h0_m=400e3, scale_height_m=60e3,
                 ballistic_coeff_chief_m2_kg=0.01, ballistic_coeff_deputy_m2_kg=0.015)  # fmt: skip

roe_vectors = st.lists(st.floats(-1e-2, 1e-2), min_size=6, max_size=6)


@settings(max_examples=200, deadline=None)
@given(roe_vectors, st.floats(-10.0, 10.0))
def test_roe_ric_roe_round_trip(roe, u):
    roe = np.array(roe)
    a, n = LEO_85.a_m, LEO_85.mean_motion_rad_s
    back = ric_to_roe(roe_to_ric(roe, a, u, n), a, u, n)
    np.testing.assert_allclose(back, roe, rtol=0, atol=ROUND_TRIP)


def test_jacobians_are_inverse_and_broadcast():
    u = np.linspace(0, 7, 13)
    J = roe_to_ric_matrix(MARS_LOW.a_m, u, MARS_LOW.mean_motion_rad_s)
    T = ric_to_roe_matrix(MARS_LOW.a_m, u, MARS_LOW.mean_motion_rad_s)
    assert J.shape == T.shape == (13, 6, 6)
    np.testing.assert_allclose(T @ J, np.broadcast_to(np.eye(6), J.shape), atol=1e-12)


def test_linear_map_is_first_order_of_the_element_definition():
    # ROE from their definition (Keplerian elements of both spacecraft) converge to the
    # linear map quadratically: halving the separation quarters the residual.
    chief = kepler_to_inertial(EARTH.mu_m3_s2, LEO_85.a_m, 0.0, LEO_85.i_rad, 0.3, 0.0, 1.1)
    a, n, u = LEO_85.a_m, LEO_85.mean_motion_rad_s, 1.1
    direction = np.array([0.3, -1.0, 0.2, 0.5, -0.4, 0.6]) * 1e-4
    residuals = []
    for scale in (1.0, 0.5, 0.25):
        roe = direction * scale
        exact = roe_to_ric_exact(roe, chief, EARTH.mu_m3_s2)
        linear = roe_to_ric(roe, a, u, n)
        residuals.append(np.max(np.abs(exact[:3] - linear[:3])))
        np.testing.assert_allclose(ric_to_roe_exact(exact, chief, EARTH.mu_m3_s2), roe, atol=1e-13)
    assert residuals[0] < LINEARISATION_M
    np.testing.assert_allclose(np.array(residuals[:-1]) / residuals[1:], 4.0, rtol=0.05)


@pytest.mark.parametrize("chief", [LEO_85, MARS_LOW])
def test_unperturbed_roe_prediction_equals_cw(chief):
    n = chief.mean_motion_rad_s
    x0 = np.array([30.0, -400.0, 15.0, 0.02, -0.01, 0.03])
    A = np.random.default_rng(2).standard_normal((6, 6)) * [1, 1, 1, 1e-3, 1e-3, 1e-3]
    P0 = A @ A.T
    t0 = 1000.0
    t = t0 + np.linspace(0.0, 3 * chief.period_s, 50)
    means, covs = roe_predict(x0, P0, chief, t, t0, j2=False, drag=None)
    cw_means = propagate_state(x0, n, t - t0)
    scale = np.max(np.abs(cw_means), axis=0)
    np.testing.assert_allclose(means / scale, cw_means / scale, rtol=0, atol=CW_REL)
    cw_covs = propagate_covariance(P0, n, t - t0)
    cscale = np.sqrt(np.einsum("...ii->...i", cw_covs))
    np.testing.assert_allclose(covs / (cscale[..., :, None] * cscale[..., None, :]),
                               cw_covs / (cscale[..., :, None] * cscale[..., None, :]), atol=CW_REL)  # fmt: skip


def test_secular_j2_rates_equal_differences_of_classical_rates():
    # d(diy)/dt = sin i d(Omega_dot)/di dix, de rotates at omega_dot, and the dix -> dl
    # coupling is d(M_dot + w_dot)/di + cos i d(Omega_dot)/di: check by finite differences of
    # the classical first-order secular rates (Vallado 2013, eq. 9-41), e = 0.
    chief = LEO_85
    J2, R, a, n, i = EARTH.j2, EARTH.radius_m, chief.a_m, chief.mean_motion_rad_s, chief.i_rad
    k = 0.75 * J2 * (R / a) ** 2 * n

    def rates(inc):
        c2 = np.cos(inc) ** 2
        return -2 * k * np.cos(inc), k * (5 * c2 - 1), k * (3 * c2 - 1)  # O_dot, w_dot, M_dot

    h = 1e-6
    dO, dw, dM = [(p - m) / (2 * h) for p, m in zip(rates(i + h), rates(i - h))]
    dt = 3600.0
    Phi = roe_stm(chief, dt)
    assert Phi[5, 4] == pytest.approx(np.sin(i) * dO * dt, rel=1e-6)
    assert Phi[1, 4] == pytest.approx((dM + dw + np.cos(i) * dO) * dt, rel=1e-6)
    angle = rates(i)[1] * dt
    np.testing.assert_allclose(Phi[2:4, 2:4], [[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]], rtol=1e-12)  # fmt: skip


def test_drag_offset_equals_gauss_integral():
    # constant differential along-track acceleration f: da/dt = 2 f / (n a) (Gauss), and
    # dl/dt = -3/2 n da  ->  dl = -3/4 n (2 f / (n a)) t^2 (no J2)
    chief = LEO_85
    a, n = chief.a_m, chief.mean_motion_rad_s
    v = a * (n - EARTH.rotation_rate_rad_s * np.cos(chief.i_rad))
    f = -0.5 * 0.005 * DRAG.density(400e3) * v**2
    t = np.array([600.0, 86400.0])
    off = drag_offset(chief, t, DRAG)
    np.testing.assert_allclose(off[:, 0], 2 * f / (n * a) * t, rtol=1e-12)
    np.testing.assert_allclose(off[:, 1], -0.75 * n * 2 * f / (n * a) * t**2, rtol=1e-12)
    np.testing.assert_array_equal(off[:, 2:], 0.0)


def _errors_vs_nonlinear(separations, j2, drag, mapping, t_grid, ei_fraction=0.3):
    """|truth - ROE prediction| (S, T) m for deputies `sep` behind the chief; all S deputies
    are integrated in one stacked call of the nonlinear propagator."""
    a, n = LEO_85.a_m, LEO_85.mean_motion_rad_s
    sep = np.asarray(separations, dtype=float)[:, None]
    # Posch's far-range formation: servicer behind the client, e/i separated
    roe0 = np.array([0.0, -1.0, 0.0, ei_fraction, 0.0, ei_fraction]) * sep / a
    x0 = roe_to_ric(roe0, a, 0.0, n)
    truth = propagate_relative(LEO_85, x0, t_grid, j2=j2, drag=drag)
    errors = []
    for k in range(sep.shape[0]):
        means, _ = roe_predict(
            x0[k], np.eye(6), LEO_85, t_grid, 0.0, j2=j2, drag=drag, mapping=mapping
        )
        errors.append(np.linalg.norm(truth[k, :, :3] - means[:, :3], axis=1))
    return np.array(errors)


ONE_DAY = np.linspace(0.0, 86400.0, 49)
SEPARATIONS_M = (1e3, 3e3, 10e3)


def test_j2_prediction_over_one_day_in_leo_agrees_with_nonlinear_propagation():
    # First-order secular theory: the residual is the differential short-period J2 motion
    # that secular ROE leave out (and the osculating-vs-mean offset of the initial ROE it
    # causes), of relative size ~ J2 (R/a)^2 * O(1) ~ 1e-3 of the separation: measured
    # 0.5 % within the first revolution and 0.6-0.7 % over one day (16 revs), i.e. it is
    # proportional to the separation and, over a day, mostly periodic rather than secular.
    # Bound: 1.5 % of the separation.
    err = _errors_vs_nonlinear(SEPARATIONS_M, True, None, "exact", ONE_DAY)
    print("J2, exact map: max error (m) per separation", err.max(axis=1))
    np.testing.assert_array_less(err.max(axis=1), 0.015 * np.array(SEPARATIONS_M))
    # the trend: proportional to the separation (ratios of the separations: 3 and 10/3)
    ratio = err.max(axis=1)[1:] / err.max(axis=1)[:-1]
    np.testing.assert_allclose(ratio, [3.0, 10 / 3], rtol=0.25)


def test_j2_and_drag_prediction_over_one_day_in_leo():
    # Adds differential drag (dB = 0.005 m^2/kg, rho = 3e-12 kg/m^3): ~5 km of along-track
    # drift in a day. With the density averaged over the integrated chief's orbit (its mean
    # radius is ~5 km below a under J2: +9 % density vs rho(a - R)), the drag residual is
    # measured at ~0.6 % of the drag drift (remaining: chief decay of ~0.1 km/day, the
    # density gradient across the e/i ellipse, second-order J2-drag coupling). Bound: the J2
    # part above + 2 % of the drag drift. With rho(a - R) it would be ~9 % (450 m).
    err = _errors_vs_nonlinear(SEPARATIONS_M, True, DRAG, "exact", ONE_DAY)
    drag_drift = np.abs(drag_offset(LEO_85, ONE_DAY[-1], DRAG)[1]) * LEO_85.a_m
    print("J2 + drag, exact map: max error (m)", err.max(axis=1), "drag drift (m)", drag_drift)
    bound = 0.015 * np.array(SEPARATIONS_M) + 0.02 * drag_drift
    np.testing.assert_array_less(err.max(axis=1), bound)
    # at 1 km the drag part dominates and grows with time (quadratically, like the drift)
    assert err[0, :13].max() < err[0, 36:].max()


def test_linear_map_error_is_the_curvature_of_rectilinear_ric():
    # The linear map (Posch eq. 1) treats along-track separation as a straight line. A
    # deputy at rest y behind in rectilinear RIC is at radius a + y^2/2a with speed
    # n sqrt(a^2 + y^2): its energy gives da = 2 y^2 / a, so it drifts -3/2 n da t =
    # -3 n y^2 t / a relative to the linear prediction (4.3 % of y per day at 1 km in LEO).
    err = _errors_vs_nonlinear((1e3, 3e3), False, None, "linear", ONE_DAY, ei_fraction=0.0)
    n, a = LEO_85.mean_motion_rad_s, LEO_85.a_m
    predicted = 3 * n * np.array([1e3, 3e3]) ** 2 * ONE_DAY[-1] / a
    print("Keplerian, linear map: final error (m)", err[:, -1], "curvature estimate", predicted)
    np.testing.assert_allclose(err[:, -1], predicted, rtol=0.02)


def test_chief_mean_density_is_near_the_density_at_the_chief_altitude():
    rho = chief_mean_density(LEO_85, True, DRAG)
    assert rho == pytest.approx(DRAG.density(400e3), rel=0.15)  # ~9 % above: see drag test


def test_roe_covariance_to_10000_grid_times_is_one_vectorised_call():
    A = np.random.default_rng(5).standard_normal((6, 6)) * [10, 10, 10, 0.01, 0.01, 0.01]
    P0 = A @ A.T
    x0 = np.array([0.0, -500.0, 0.0, 0.0, 0.0, 0.0])
    t = np.linspace(0.0, 2 * MARS_LOW.period_s, 10_000)
    means, covs = roe_predict(x0, P0, MARS_LOW, t, 0.0, j2=True)
    assert means.shape == (10_000, 6)
    assert covs.shape == (10_000, 6, 6)
    for k in (0, 4321, 9999):
        _, one = roe_predict(x0, P0, MARS_LOW, t[k : k + 1], 0.0, j2=True)
        np.testing.assert_allclose(covs[k], one[0], rtol=1e-12, atol=1e-15)


def test_position_block_is_the_full_covariance_block():
    # the position rows' products only, to the bit of the full covariance's block
    A = np.random.default_rng(6).standard_normal((6, 6)) * [10, 10, 10, 0.01, 0.01, 0.01]
    P0 = A @ A.T
    x0 = np.array([3.0, -500.0, 20.0, 0.01, 0.0, -0.02])
    t = np.linspace(1000.0, 1000.0 + MARS_LOW.period_s, 777)
    means, covs = roe_predict(x0, P0, MARS_LOW, t, 1000.0, j2=True)
    m3, c3 = roe_predict(x0, P0, MARS_LOW, t, 1000.0, j2=True, position_block=True)
    np.testing.assert_array_equal(m3, means)
    assert c3.shape == (777, 3, 3)
    np.testing.assert_array_equal(c3, covs[:, :3, :3])


def test_bad_inputs_raise():
    with pytest.raises(InputError, match=r"expected x0 \(6,\) and P0 \(6, 6\)"):
        roe_predict(np.zeros(5), np.eye(6), LEO_85, [0.0], 0.0)
    with pytest.raises(ConfigError, match="mapping must be 'linear' or 'exact'"):
        roe_predict(np.zeros(6), np.eye(6), LEO_85, [0.0], 0.0, mapping="nonlinear")
    equatorial = ChiefOrbit.circular(EARTH, 400e3, i_rad=0.0)
    with pytest.raises(ConfigError, match="is equatorial"):
        roe_predict(np.ones(6), np.eye(6), equatorial, [0.0, 10.0], 0.0, j2=False, mapping="exact")


def test_chief_phase_is_that_of_the_integrated_chief():
    # the mean phase used by roe_predict follows the integrated (osculating) chief over a day
    # to within its J2 short-period oscillation (~1e-3 rad in LEO); bound 2e-3 rad. The
    # first-order analytic rate alone would be off by ~0.13 rad after a day (checked below).
    from rvops.dynamics.roe import argument_of_latitude_rate, chief_argument_of_latitude
    from rvops.frames import inertial_to_kepler

    t = np.linspace(0, 86400.0, 289)  # 300 s: dense enough to unwrap u
    el = inertial_to_kepler(EARTH.mu_m3_s2, chief_state_at(LEO_85, t, True, None))
    u_true = np.unwrap(el["argp"] + el["nu"])
    np.testing.assert_allclose(chief_argument_of_latitude(LEO_85, t, True), u_true, atol=2e-3)
    analytic = argument_of_latitude_rate(LEO_85, True) * t
    assert np.max(np.abs(analytic - u_true)) > 0.1
