"""Nonlinear two-body + J2 + drag propagation (Goggin's high-fidelity model) against
conservation laws, HCW in the small-separation limit, the secular J2 nodal rate and the
Gauss decay rate under drag."""

import dataclasses

import numpy as np
import pytest

from rvops.bodies import EARTH, MARS, ChiefOrbit
from rvops.dynamics.cw import propagate_state
from rvops.dynamics.maneuvers import ImpulsiveManeuver
from rvops.dynamics.orbit import (
    MAX_DRAG_ACCEL_MPS2,
    DragModel,
    acceleration,
    chief_state_at,
    drag_problem,
    perigee_drag_bound_mps2,
    propagate_inertial,
    propagate_relative,
)
from rvops.errors import ConfigError, InputError
from rvops.frames import inertial_to_kepler, kepler_to_inertial

CONSERVATION_REL = 1e-10  # required conservation (DOP853 at rtol 1e-12)
# Secular nodal rate from osculating samples taken once per revolution at the same argument
# of latitude: short-period terms cancel, leaving O(J2) errors of the first-order formula
# (osculating vs mean a and i), ~ J2 (R/a)^2 ~ 1e-3 relative.
NODAL_RATE_REL = 5e-3
# Gauss da/dt = 2 a_T / n for a circular orbit, one revolution: density changes by
# da / H ~ 1e-4 and the orbit stays circular to ~1e-5, so 0.5 % is generous.
DRAG_DECAY_REL = 5e-3
CONSISTENCY_M = 1e-5  # same ODE, different step sequences at rtol 1e-12 (km separations)

LEO = ChiefOrbit.circular(EARTH, 400e3, i_rad=np.radians(51.6), raan_rad=0.4, u0_rad=0.2)
MARS_LOW = ChiefOrbit.circular(MARS, 479e3, i_rad=np.radians(25.0))


def _energy_with_j2(body, s, j2):
    r = np.linalg.norm(s[..., :3], axis=-1)
    energy = 0.5 * np.sum(s[..., 3:] ** 2, axis=-1) - body.mu_m3_s2 / r
    if j2:  # J2 potential term (Vallado 2013, eq. 8-13)
        sin_lat2 = (s[..., 2] / r) ** 2
        energy += body.mu_m3_s2 * body.j2 * body.radius_m**2 / (2 * r**3) * (3 * sin_lat2 - 1)
    return energy


def test_two_body_conserves_energy_and_angular_momentum_over_10_revs():
    s0 = kepler_to_inertial(EARTH.mu_m3_s2, 8.0e6, 0.15, 0.9, 0.3, 1.0, 0.5)
    period = 2 * np.pi * np.sqrt(8.0e6**3 / EARTH.mu_m3_s2)
    traj = propagate_inertial(EARTH, s0[None], np.linspace(0, 10 * period, 101), j2=False)[0]
    energy = _energy_with_j2(EARTH, traj, j2=False)
    h = np.cross(traj[:, :3], traj[:, 3:])
    np.testing.assert_allclose(energy, energy[0], rtol=CONSERVATION_REL)
    np.testing.assert_allclose(h, np.broadcast_to(h[0], h.shape), rtol=0,
                               atol=CONSERVATION_REL * np.linalg.norm(h[0]))  # fmt: skip


def test_j2_conserves_energy_and_polar_angular_momentum():
    # The J2 field is axisymmetric and static in the inertial frame: E and h_z are integrals.
    traj = propagate_inertial(
        EARTH, LEO.inertial_state()[None], np.linspace(0, 5 * LEO.period_s, 51)
    )[0]
    energy = _energy_with_j2(EARTH, traj, j2=True)
    hz = np.cross(traj[:, :3], traj[:, 3:])[:, 2]
    np.testing.assert_allclose(energy, energy[0], rtol=CONSERVATION_REL)
    np.testing.assert_allclose(hz, hz[0], rtol=CONSERVATION_REL)
    # and the full angular momentum is NOT conserved (the test can tell J2 is on)
    h = np.cross(traj[:, :3], traj[:, 3:])
    assert np.max(np.abs(h[:, 0] - h[0, 0])) > 1e-4 * np.linalg.norm(h[0])


def test_j2_nodal_regression_matches_secular_rate():
    chief = ChiefOrbit.circular(EARTH, 700e3, i_rad=np.radians(60.0))
    revs = np.arange(0, 11)
    traj = chief_state_at(chief, revs * chief.period_s, j2=True)
    raan = np.unwrap(inertial_to_kepler(EARTH.mu_m3_s2, traj)["raan"])
    rate = np.polyfit(revs * chief.period_s, raan, 1)[0]
    n, p = chief.mean_motion_rad_s, chief.a_m
    expected = -1.5 * EARTH.j2 * (EARTH.radius_m / p) ** 2 * n * np.cos(chief.i_rad)  # Vallado 9-41
    assert rate == pytest.approx(expected, rel=NODAL_RATE_REL)


@pytest.mark.parametrize("rotating", [False, True])
def test_drag_decays_semi_major_axis_at_gauss_rate(rotating):
    body = EARTH if rotating else dataclasses.replace(EARTH, rotation_rate_rad_s=0.0)
    chief = ChiefOrbit.circular(body, 300e3, i_rad=np.radians(40.0))
    drag = DragModel(rho0_kg_m3=2e-11, h0_m=300e3, scale_height_m=50e3,
                     ballistic_coeff_chief_m2_kg=0.02, ballistic_coeff_deputy_m2_kg=0.0)  # fmt: skip
    s = propagate_inertial(
        body, chief.inertial_state()[None], [0.0, chief.period_s], j2=False, drag=drag
    )[0]
    a = inertial_to_kepler(body.mu_m3_s2, s)["a"]
    r, n = chief.a_m, chief.mean_motion_rad_s
    v_along = r * (n - body.rotation_rate_rad_s * np.cos(chief.i_rad))  # air speed, along-track
    a_t = -0.5 * 0.02 * 2e-11 * v_along**2
    expected = 2 * a_t / n * chief.period_s  # Gauss: da/dt = 2 a_T / n (circular)
    assert a[1] - a[0] == pytest.approx(expected, rel=DRAG_DECAY_REL)


@pytest.mark.parametrize("e", [0.0, 0.1])
@pytest.mark.parametrize("rotating", [False, True])
def test_perigee_drag_bound_against_the_models_deceleration(e, rotating):
    """The bound against the model's own drag acceleration at the perigee: equal without the
    air's rotation, above it (by at most the ratio of the speeds squared) with it."""
    body = EARTH if rotating else dataclasses.replace(EARTH, rotation_rate_rad_s=0.0)
    a_m = (body.radius_m + 400e3) / (1.0 - e)
    chief = ChiefOrbit(body, a_m, e, np.radians(51.6), 0.4, 0.0, 0.0)  # at perigee
    drag = DragModel(3.7e-12, 400e3, 58e3, 0.005, 1.0)
    r, v = chief.inertial_state()[:3], chief.inertial_state()[3:]
    drag_accel = acceleration(body, r, v, False, drag, 1.0) - acceleration(body, r, v, False)
    model = float(np.linalg.norm(drag_accel))
    bound = perigee_drag_bound_mps2(drag, chief)
    if not rotating:
        assert bound == pytest.approx(model, rel=1e-9)
        return
    air = body.rotation_rate_rad_s * np.linalg.norm(r)
    speed = np.linalg.norm(v)
    assert model < bound <= model * ((speed + air) / (speed - air)) ** 2


def test_drag_problem_flags_a_bound_above_the_limit_only():
    chief = ChiefOrbit.circular(EARTH, 400e3)
    unit = perigee_drag_bound_mps2(DragModel(3.7e-12, 400e3, 58e3, 0.0, 1.0), chief)
    at = MAX_DRAG_ACCEL_MPS2 / unit  # the deputy's B at the limit

    def problem(b_deputy):
        return drag_problem(DragModel(3.7e-12, 400e3, 58e3, 0.005, b_deputy), chief)

    assert problem(0.999 * at) is None
    assert "(400 km) is up to 0.01 m/s^2" in problem(1.001 * at)
    assert problem(0.0) is None
    overflow = drag_problem(DragModel(3.7e-12, 900e3, 1.0, 0.01, 0.01), chief)
    assert overflow
    assert "more than 1e300 m/s^2" in overflow


def _bounded_cw_state(n, sep):
    # HCW relative ellipse (vy = -2 n x: no drift), plus cross-track motion
    return np.array([sep, 0.0, 0.5 * sep, 0.0, -2.0 * n * sep, 0.3 * n * sep])


def test_small_separation_matches_cw_with_quadratic_error():
    n = MARS_LOW.mean_motion_rad_s
    t = np.linspace(0.0, 2 * MARS_LOW.period_s, 41)
    errors = []
    for sep in (1000.0, 316.0, 100.0):
        x0 = _bounded_cw_state(n, sep)
        rel = propagate_relative(MARS_LOW, x0, t, j2=False)
        errors.append(np.max(np.linalg.norm(rel[:, :3] - propagate_state(x0, n, t)[:, :3], axis=1)))
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    # separation shrinks by ~3.16: second-order (nonlinear) error shrinks by ~10
    print(f"max |nonlinear - CW| position errors {errors} m, ratios {ratios}")
    np.testing.assert_allclose(ratios, 10.0, rtol=0.1)
    assert errors[0] < 1e-2 * 1000.0  # and it is small: second order in sep / a


def test_radial_impulse_hop_matches_cw_for_short_hop():
    n = MARS_LOW.mean_motion_rad_s
    dvx = 0.02
    burn = ImpulsiveManeuver(t_s=300.0, dv_ric_mps=[dvx, 0.0, 0.0])
    # start at the origin, the only exact nonlinear equilibrium (a V-bar point off the origin
    # drifts by curvature: y^2 / 2a radial offset in rectilinear RIC)
    x0 = np.zeros(6)
    t = np.array([0.0, 300.0, 300.0 + np.pi / n])
    rel = propagate_relative(MARS_LOW, x0, t, j2=False, impulses=[burn])
    coast = propagate_relative(MARS_LOW, x0, t[:2], j2=False)
    np.testing.assert_allclose(rel[1, 3:] - coast[1, 3:], [dvx, 0.0, 0.0], atol=1e-12)  # post-burn
    # Fehse: -4 dvx / n in-track after half a revolution; nonlinear error ~ (4 dvx/n)^2 / a
    hop = rel[2, 1] - rel[1, 1]
    assert hop == pytest.approx(-4 * dvx / n, rel=1e-4)


def test_impulse_splitting_equals_two_calls():
    x0 = np.array([50.0, -1500.0, 20.0, 0.01, 0.0, -0.02])
    burn = ImpulsiveManeuver(t_s=1234.5, dv_ric_mps=[0.05, -0.1, 0.02])
    t = np.linspace(0.0, 4000.0, 9)
    one = propagate_relative(LEO, x0, t, impulses=[burn])
    before = propagate_relative(LEO, x0, np.array([burn.t_s]))[0]
    after = before + np.concatenate([np.zeros(3), burn.dv_ric_mps])
    two = propagate_relative(LEO, after, t[t >= burn.t_s], t0_s=burn.t_s)
    np.testing.assert_allclose(one[t >= burn.t_s], two, atol=CONSISTENCY_M)
    no_burn = propagate_relative(LEO, x0, t)
    np.testing.assert_allclose(one[t < burn.t_s], no_burn[t < burn.t_s], atol=CONSISTENCY_M)


def test_stacked_deputies_equal_separate_propagation_with_drag():
    drag = DragModel(3e-12, 400e3, 60e3, 0.01, 0.02)
    X = np.array([[0, -1e3, 0, 0, 0, 0], [100, 0, 50, 0, -0.2, 0.1], [-30, 500, 0, 0.05, 0, 0]])
    t = np.linspace(100.0, 3000.0, 5)
    stacked = propagate_relative(LEO, X, t, drag=drag, t0_s=100.0)
    assert stacked.shape == (3, 5, 6)
    for k in range(3):
        np.testing.assert_allclose(
            stacked[k], propagate_relative(LEO, X[k], t, drag=drag, t0_s=100.0), atol=CONSISTENCY_M
        )
    np.testing.assert_allclose(stacked[:, 0], X, atol=1e-9)


def test_chief_state_at_matches_direct_integration():
    t = np.array([0.3, 2.7, 5.1]) * LEO.period_s
    direct = propagate_inertial(EARTH, LEO.inertial_state()[None], np.concatenate([[0.0], t]))[
        0, 1:
    ]
    np.testing.assert_allclose(chief_state_at(LEO, t), direct, rtol=0, atol=1e-3)
    assert chief_state_at(LEO, t.reshape(3, 1)).shape == (3, 1, 6)


def test_j2_acceleration_over_the_pole_has_closed_form():
    r = np.array([0.0, 0.0, 7e6])
    a_j2 = acceleration(EARTH, r, np.zeros(3), j2=True) - acceleration(
        EARTH, r, np.zeros(3), j2=False
    )
    # over the pole: a_z = -3/2 J2 mu R^2 / r^4 * (3 - 5) = +3 J2 mu R^2 / r^4 (weaker pull)
    np.testing.assert_allclose(
        a_j2,
        [0, 0, 3 * EARTH.j2 * EARTH.mu_m3_s2 * EARTH.radius_m**2 / 7e6**4],
        rtol=1e-12,  # J2 part recovered by subtracting 8 m/s^2 terms: ~4e-14 rounding
    )


def test_bad_inputs_raise():
    with pytest.raises(InputError, match="t_grid must be non-decreasing"):
        propagate_relative(LEO, np.zeros(6), [10.0, 5.0])
    with pytest.raises(InputError, match="start at or after t0_s"):
        propagate_relative(LEO, np.zeros(6), [0.0, 5.0], t0_s=1.0)
    with pytest.raises(InputError, match=r"rel0_ric must be finite \(6,\) or \(K, 6\)"):
        propagate_relative(LEO, np.zeros(5), [0.0])
    with pytest.raises(ConfigError, match="scale_height_m must be > 0"):
        DragModel(1e-12, 400e3, 0.0, 0.01, 0.01)
