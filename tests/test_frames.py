"""Frame conversions: RIC <-> Posch's LVLH, inertial <-> RIC, Keplerian <-> inertial; the cross
product against numpy's."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from rvops.bodies import EARTH, MARS
from rvops.errors import ConfigError, InputError
from rvops.frames import (
    R_LVLH_FROM_RIC,
    cross3,
    inertial_delta_to_ric,
    inertial_to_kepler,
    inertial_to_ric,
    kepler_to_inertial,
    lvlh_to_ric,
    lvlh_to_ric_cov,
    mean_to_true_anomaly,
    ric_basis,
    ric_to_inertial,
    ric_to_inertial_delta,
    ric_to_lvlh,
    ric_to_lvlh_cov,
    to_ric,
    true_to_mean_anomaly,
)

# Required accuracy. Going through absolute states, deputy = chief + dr rounds
# to half an ulp of |r|, 0.47e-9 m below 8.39e6 m (LEO and low Mars orbits), so 1e-9 m holds
# there; for higher orbits only the difference form (inertial_delta_to_ric) can keep it.
ROUND_TRIP_M = 1e-9
ROUND_TRIP_MPS = 1e-11
KEPLER_REL = 1e-10  # element recovery from a state: rounding amplified by 1/e at e ~ 1e-3
# Finite-difference check of rho_dot: 4th-order central difference with h = 0.5 s, error
# ~ h^4 |rho^(5)| ~ 1e-7 m/s for km separations in LEO.
FD_VEL_MPS = 1e-6

MU = EARTH.mu_m3_s2

elements = st.tuples(
    st.floats(6.6e6, 4.2e7),  # a, m
    st.floats(0.0, 0.7),  # e
    st.floats(0.01, np.pi - 0.01),  # i
    st.floats(0.0, 2 * np.pi),  # raan
    st.floats(0.0, 2 * np.pi),  # argp
    st.floats(0.0, 2 * np.pi),  # nu
)
low_elements = st.tuples(
    st.floats(3.5e6, 7.5e6),  # a, m: r < 8.25e6 m
    st.floats(0.0, 0.1),  # e
    st.floats(0.01, np.pi - 0.01),
    st.floats(0.0, 2 * np.pi),
    st.floats(0.0, 2 * np.pi),
    st.floats(0.0, 2 * np.pi),
)
rel_states = st.tuples(*[st.floats(-5e4, 5e4)] * 3, *[st.floats(-50.0, 50.0)] * 3)


@settings(max_examples=200, deadline=None)
@given(low_elements, rel_states)
def test_inertial_ric_inertial_round_trip_for_eccentric_chief(el, rel):
    chief = kepler_to_inertial(MU, *el)
    rel = np.array(rel)
    deputy = ric_to_inertial(chief, rel)
    back = inertial_to_ric(chief, deputy)
    np.testing.assert_allclose(back[:3], rel[:3], rtol=0, atol=ROUND_TRIP_M)
    np.testing.assert_allclose(back[3:], rel[3:], rtol=0, atol=ROUND_TRIP_MPS)
    again = ric_to_inertial(chief, back)
    np.testing.assert_allclose(again[:3], deputy[:3], rtol=0, atol=2 * ROUND_TRIP_M)


@settings(max_examples=200, deadline=None)
@given(elements, rel_states)
def test_difference_form_round_trip_for_any_chief(el, rel):
    chief = kepler_to_inertial(MU, *el)
    rel = np.array(rel)
    back = inertial_delta_to_ric(chief, ric_to_inertial_delta(chief, rel))
    np.testing.assert_allclose(back[:3], rel[:3], rtol=0, atol=ROUND_TRIP_M * 0.1)
    np.testing.assert_allclose(back[3:], rel[3:], rtol=0, atol=ROUND_TRIP_MPS)


def test_round_trip_broadcasts_and_accepts_chief_acceleration():
    rng = np.random.default_rng(0)
    chief = kepler_to_inertial(MU, 7e6, 0.01, 1.2, 0.3, 0.4, rng.uniform(0, 6, 20))
    rel = rng.normal(size=(20, 6)) * [1e3, 1e3, 1e3, 1, 1, 1]
    acc = rng.normal(size=(20, 3)) * 1e-2
    dep = ric_to_inertial(chief, rel, acc)
    np.testing.assert_allclose(inertial_to_ric(chief, dep, acc), rel, atol=ROUND_TRIP_M)


def test_ric_lvlh_is_a_proper_rotation_with_posch_axes():
    R = R_LVLH_FROM_RIC
    np.testing.assert_array_equal(R @ R.T, np.eye(3))
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-15)
    # Posch: x along V-bar (RIC +y), y along -H-bar (RIC -z), z along -R-bar (RIC -x)
    np.testing.assert_array_equal(ric_to_lvlh([0.0, 1.0, 0.0]), [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(ric_to_lvlh([0.0, 0.0, 1.0]), [0.0, -1.0, 0.0])
    np.testing.assert_array_equal(ric_to_lvlh([1.0, 0.0, 0.0]), [0.0, 0.0, -1.0])


def test_lvlh_round_trips_for_states_and_covariances():
    rng = np.random.default_rng(4)
    x = rng.normal(size=(5, 6))
    np.testing.assert_allclose(lvlh_to_ric(ric_to_lvlh(x)), x, atol=1e-15)
    A = rng.normal(size=(6, 6))
    P = A @ A.T
    P_l = ric_to_lvlh_cov(P)
    np.testing.assert_allclose(lvlh_to_ric_cov(P_l), P, atol=1e-14)
    # the covariance of mapped samples is the mapped covariance: compare one entry exactly
    np.testing.assert_allclose(P_l[2, 2], P[0, 0], atol=1e-15)  # z_L = -x_R
    np.testing.assert_array_equal(to_ric(ric_to_lvlh(x), "lvlh"), lvlh_to_ric(ric_to_lvlh(x)))


def test_bad_shapes_and_frames_raise():
    with pytest.raises(InputError, match=r"expected a \(\.\.\., 3\) vector"):
        ric_to_lvlh(np.zeros(4))
    with pytest.raises(ConfigError, match="unknown frame 'ECI'"):
        to_ric(np.zeros(3), "ECI")


@settings(max_examples=200, deadline=None)
@given(elements)
def test_kepler_inertial_kepler_round_trip(el):
    a, e, i, raan, argp, nu = el
    state = kepler_to_inertial(MU, *el)
    back = inertial_to_kepler(MU, state)
    np.testing.assert_allclose(back["a"], a, rtol=KEPLER_REL)
    np.testing.assert_allclose(back["e"], e, atol=KEPLER_REL)
    np.testing.assert_allclose(back["i"], i, atol=KEPLER_REL)
    np.testing.assert_allclose(kepler_to_inertial(MU, *(back[k] for k in ("a", "e", "i", "raan", "argp", "nu"))), state, rtol=1e-9, atol=1e-6)  # fmt: skip
    if e > 1e-6:  # argp and nu are defined only for an eccentric orbit
        d_argp = (back["argp"] - argp + np.pi) % (2 * np.pi) - np.pi
        assert abs(d_argp) < 1e-7 / e


def test_kepler_state_has_vis_viva_speed_and_periapsis_radius():
    a, e = 7.5e6, 0.1
    s = kepler_to_inertial(MARS.mu_m3_s2, a, e, 0.4, 1.0, 2.0, 0.0)
    np.testing.assert_allclose(np.linalg.norm(s[:3]), a * (1 - e), rtol=1e-14)
    v2 = MARS.mu_m3_s2 * (2 / (a * (1 - e)) - 1 / a)  # vis-viva
    np.testing.assert_allclose(np.sum(s[3:] ** 2), v2, rtol=1e-13)


def test_mean_true_anomaly_round_trip_and_kepler_equation():
    M = np.linspace(-3, 9, 101)
    for e in (0.0, 1e-4, 0.3, 0.85):
        nu = mean_to_true_anomaly(M, e)
        E = 2 * np.arctan(np.sqrt((1 - e) / (1 + e)) * np.tan(nu / 2))
        resid = (E - e * np.sin(E) - M + np.pi) % (2 * np.pi) - np.pi  # Kepler's equation
        np.testing.assert_allclose(resid, 0.0, atol=1e-12)
        back = true_to_mean_anomaly(nu, e)
        np.testing.assert_allclose((back - M + np.pi) % (2 * np.pi) - np.pi, 0.0, atol=1e-12)


def _two_body(t_grid, y0, mu):
    rhs = lambda _t, y: np.concatenate([y[3:], -mu * y[:3] / np.linalg.norm(y[:3]) ** 3])  # noqa: E731
    return solve_ivp(rhs, (t_grid[0], t_grid[-1]), y0, method="DOP853", rtol=1e-13,
                     atol=1e-9, t_eval=t_grid).y.T  # fmt: skip


def _fd_velocity(pos, h):
    # 4th-order central difference at the middle sample of 5 equally spaced samples
    return (pos[0] - 8 * pos[1] + 8 * pos[3] - pos[4]) / (12 * h)


@pytest.mark.parametrize("e", [0.0, 0.05, 0.3])
def test_ric_velocity_is_derivative_of_rotating_frame_position(e):
    chief0 = kepler_to_inertial(MU, 7.2e6, e, 0.9, 0.2, 0.7, 1.1)
    deputy0 = ric_to_inertial(chief0, np.array([800.0, -2500.0, 600.0, 0.4, -0.3, 0.8]))
    h = 0.5
    t = np.arange(-2, 3) * h + 1000.0
    t_full = np.concatenate([[0.0], t])
    chief = _two_body(t_full, chief0, MU)[1:]
    deputy = _two_body(t_full, deputy0, MU)[1:]
    rel = inertial_to_ric(chief, deputy)
    np.testing.assert_allclose(rel[2, 3:], _fd_velocity(rel[:, :3], h), atol=FD_VEL_MPS)
    # the test can tell: without the omega x rho term the error is ~ n |rho| ~ 3 m/s
    C = ric_basis(chief[2])[0]
    naive = C @ (deputy[2, 3:] - chief[2, 3:])
    assert np.max(np.abs(naive - _fd_velocity(rel[:, :3], h))) > 1.0


def test_ric_velocity_with_j2_chief_uses_radial_frame_rate():
    # Under J2 the orbit plane turns: the RIC frame rate has a radial part r a_h / h. With the
    # chief's acceleration passed in, rho_dot equals the finite difference of rho.
    from rvops.dynamics.orbit import acceleration, propagate_inertial

    chief0 = kepler_to_inertial(MU, 6.778e6, 0.0, 1.48, 0.0, 0.0, 0.3)
    deputy0 = ric_to_inertial(chief0, np.array([0.0, -10e3, 3e3, 0.0, 0.0, 0.0]))
    h = 0.5
    t = np.concatenate([[0.0], np.arange(-2, 3) * h + 900.0])
    states = propagate_inertial(EARTH, np.stack([chief0, deputy0]), t, j2=True)[:, 1:]
    acc = acceleration(EARTH, states[0, :, :3], states[0, :, 3:], j2=True)
    rel = inertial_to_ric(states[0], states[1], acc)
    fd = _fd_velocity(rel[:, :3], h)
    np.testing.assert_allclose(rel[2, 3:], fd, atol=FD_VEL_MPS)
    keplerian_frame = inertial_to_ric(states[0], states[1])
    assert np.max(np.abs(keplerian_frame[2, 3:] - fd)) > 1e-3  # the term matters (~1 cm/s)


def test_cross3_is_numpy_cross_bit_for_bit():
    rng = np.random.default_rng(4)
    a = rng.normal(size=(5, 7, 3)) * 10.0 ** rng.uniform(-100, 100, (5, 7, 1))
    b = rng.normal(size=(7, 3)) * 10.0 ** rng.uniform(-100, 100, (7, 1))
    a[0, 0], b[1] = np.nan, np.inf
    c = a + 1j * rng.normal(size=a.shape)  # complex, as in complex-step differentiation
    with np.errstate(invalid="ignore", over="ignore"):
        for x, y in (
            (a, b),
            (b, a),
            (a[0], b),
            (a[2, 3], b[4]),
            (c, b),
            (np.array([0.0, 0.0, 1.0]), a),
        ):
            expected = np.cross(x, y)
            got = cross3(x, y)
            assert got.shape == expected.shape
            np.testing.assert_array_equal(got, expected)
            assert np.array_equal(np.signbit(got.real), np.signbit(expected.real))
