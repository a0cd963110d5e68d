"""Two-body propagation and the linearised relative STM on eccentric chiefs, against the HCW
closed form (e = 0), scipy's DOP853 integration of the nonlinear two-body relative motion
(``orbit.propagate_relative``) and conservation laws; the chain-rule STM against complex-step
differentiation of the propagation; the Kepler solve's early stop at a fixed point against every
Newton step taken."""

import numpy as np
import pytest

from rvops.bodies import EARTH, ChiefOrbit
from rvops.dynamics.cw import cw_stm
from rvops.dynamics.kepler import (
    _NEWTON_STEPS,
    _real_delta_e,
    inertial_stm,
    kepler_propagate,
    kepler_relative_stm,
)
from rvops.dynamics.orbit import propagate_inertial, propagate_relative
from rvops.errors import InputError

MU = EARTH.mu_m3_s2
# e = 0: the linearised two-body relative motion IS the HCW system, so only rounding remains
# (the STM has entries up to ~6 n t ~ 40 at 1.5 revs; complex step is exact to rounding).
CW_ABS = 1e-8
# Against the nonlinear integration (rtol 1e-12) at 1 cm-scale offsets: the neglected
# second-order terms are ~ |rho|^2 / r_perigee ~ 1e-11 m, the integrator's ~1e-8 m.
LINEAR_REL = 1e-6
MOLNIYA = ChiefOrbit(EARTH, 26_553e3, 0.74, np.radians(63.4), 0.3, np.radians(270.0), 2.5)
GEO_ECC = ChiefOrbit(EARTH, 41_382e3, 0.0119, np.pi, 0.0, 0.0, -3.1)  # Alfano 1-4: retrograde


def test_circular_chief_gives_the_hcw_matrix():
    chief = ChiefOrbit.circular(EARTH, 500e3, np.radians(51.6), 0.4, 0.2)
    tau = np.linspace(-3000.0, 8500.0, 9)
    phi = kepler_relative_stm(MU, chief.inertial_state(), tau)
    np.testing.assert_allclose(phi, cw_stm(chief.mean_motion_rad_s, tau), rtol=0, atol=CW_ABS)


@pytest.mark.parametrize("chief", [MOLNIYA, GEO_ECC], ids=["molniya", "geo-e0.012-retrograde"])
def test_relative_stm_matches_nonlinear_integration(chief):
    tau = np.linspace(0.0, 1.2 * chief.period_s, 7)
    phi = kepler_relative_stm(MU, chief.inertial_state(), tau)
    rng = np.random.default_rng(3)
    offsets = rng.normal(size=(4, 6)) * [1e-2, 1e-2, 1e-2, 1e-5, 1e-5, 1e-5]
    # central differences of the nonlinear two-body relative motion: the independent reference
    plus = propagate_relative(chief, offsets, tau, j2=False)
    minus = propagate_relative(chief, -offsets, tau, j2=False)
    reference = 0.5 * (plus - minus)
    ours = np.einsum("tij,kj->kti", phi, offsets)
    for block in (slice(0, 3), slice(3, 6)):  # positions, velocities: each to its own scale
        scale = np.abs(reference[..., block]).max()
        np.testing.assert_allclose(ours[..., block], reference[..., block], rtol=0,
                                   atol=LINEAR_REL * scale)  # fmt: skip


def complex_step_stm(mu, state0, dt):
    """d x(t) / d x0 (..., 6, 6) as Im x(x0 + i h e_j) / h (Squire & Trapp 1998): no
    subtraction, so exact to rounding for any tiny h; each column costs a complex solve."""
    scale = np.repeat([np.linalg.norm(state0[:3]), np.linalg.norm(state0[3:])], 3)
    h = 1e-30 * scale
    perturbed = state0 + 1j * h[:, None] * np.eye(6)  # (6 columns, 6)
    states = kepler_propagate(mu, perturbed, np.asarray(dt)[..., None])  # (..., 6 columns, 6)
    return np.swapaxes(np.imag(states) / h[:, None], -1, -2)


@pytest.mark.parametrize("e", [0.0, 0.012, 0.3, 0.74, 0.9, 0.99])
def test_chain_rule_stm_equals_complex_step_differentiation(e):
    rng = np.random.default_rng(int(e * 1000))
    a = 2.1e7
    period = 2 * np.pi * np.sqrt(a**3 / MU)
    dt = np.linspace(-2.3, 3.7, 41) * period  # both directions, several revolutions
    for nu0 in rng.uniform(-np.pi, np.pi, 3):
        i, raan, argp = rng.uniform(0.0, np.pi), *rng.uniform(-np.pi, np.pi, 2)
        s0 = ChiefOrbit(EARTH, a, e, i, raan, argp, nu0).inertial_state()
        states, phi = inertial_stm(MU, s0, dt)
        reference = complex_step_stm(MU, s0, dt)
        # both are exact to rounding; Phi's entries span ~1e4 (in s and 1/s), so each
        # matrix is compared at its own largest entry, the rounding of the sums in it
        scale = np.abs(reference).max(axis=(-1, -2), keepdims=True)
        np.testing.assert_array_less(np.abs(phi - reference) / scale, 1e-13)
        np.testing.assert_allclose(states, kepler_propagate(MU, s0, dt), rtol=0, atol=0)


def test_backwards_and_forwards_agree_and_compose():
    s0 = MOLNIYA.inertial_state()
    mid = kepler_propagate(MU, s0, 7000.0)
    np.testing.assert_allclose(kepler_propagate(MU, mid, -7000.0), s0, rtol=1e-12, atol=1e-6)
    phi_a = kepler_relative_stm(MU, s0, np.array([7000.0]))[0]
    phi_b = kepler_relative_stm(MU, mid, np.array([5000.0]))[0]
    phi_ab = kepler_relative_stm(MU, s0, np.array([12000.0]))[0]
    np.testing.assert_allclose(phi_b @ phi_a, phi_ab, rtol=1e-9, atol=1e-9 * np.abs(phi_ab).max())


def test_kepler_propagate_matches_numerical_two_body_over_several_revs():
    s0 = MOLNIYA.inertial_state()
    t = np.linspace(0.0, 3.5 * MOLNIYA.period_s, 11)
    reference = propagate_inertial(EARTH, s0[None], t, j2=False)[0]
    ours = kepler_propagate(MU, s0[None], t)
    # DOP853 at rtol 1e-12 drifts by a few 1e-9 of the orbit over 3.5 revs of e = 0.74
    np.testing.assert_allclose(ours, reference, rtol=2e-8, atol=0)


def test_hyperbolic_state_is_rejected():
    s0 = np.array([7e6, 0.0, 0.0, 0.0, 11_000.0, 0.0])
    with pytest.raises(InputError, match="not elliptic"):
        kepler_propagate(MU, s0, 100.0)


def test_kepler_solve_stops_at_a_fixed_point_with_the_bits_of_every_step():
    # _real_delta_e steps each element until its last value is known (a fixed point, or two
    # values alternating under rounding); the full _NEWTON_STEPS steps from Danby's start must
    # give the same bits, for e from 0 to 0.99 and several revolutions, and near perigee at
    # high e, where some elements still wander over several values after all the steps
    rng = np.random.default_rng(9)
    n, n_perigee = 4000, 1000
    a = 7e6 * 10.0 ** rng.uniform(0, 1, n + n_perigee)
    e = np.concatenate(
        [np.zeros(10), rng.uniform(0, 0.99, n - 10), rng.uniform(0.85, 0.99, n_perigee)]
    )
    E0 = rng.uniform(-np.pi, np.pi, n + n_perigee)
    rn = a * (1 - e * np.cos(E0))
    sigma0 = e * np.sin(E0) * np.sqrt(a)
    mean_motion = np.sqrt(MU / a**3)
    revs = rng.uniform(-5, 5, n + n_perigee)
    # the perigee population's mean anomaly at dt: within 0.05 rad of a whole revolution
    M0 = E0 - e * np.sin(E0)
    revs[n:] = np.round(revs[n:]) + (rng.uniform(-0.05, 0.05, n_perigee) - M0[n:]) / (2 * np.pi)
    dt = revs * 2 * np.pi / mean_motion
    ecos0, esin0 = 1.0 - rn / a, sigma0 / np.sqrt(a)
    ecc, E_start = np.hypot(ecos0, esin0), np.arctan2(esin0, ecos0)
    M = E_start - esin0 + mean_motion * dt
    turns = np.floor(M / (2 * np.pi))
    m = M - 2 * np.pi * turns
    steps = [m + 0.85 * ecc * np.sign(np.sin(m))]
    for _ in range(_NEWTON_STEPS):
        E = steps[-1]
        steps.append(E - (E - ecc * np.sin(E) - m) / (1.0 - ecc * np.cos(E)))
    expected = steps[-1] + 2 * np.pi * turns - E_start
    alternating = np.flatnonzero((steps[-1] != steps[-2]) & (steps[-1] == steps[-3]))
    wandering = np.flatnonzero((steps[-1] != steps[-2]) & (steps[-1] != steps[-3]))
    assert alternating.size >= 20
    assert wandering.size >= 5
    singles = [slice(k, k + 1) for k in (0, 20, *alternating[:6], *wandering[:6])]
    for k in (slice(None), slice(n, None), *singles):  # all at once and one at a time
        got = _real_delta_e(MU, a[k], rn[k], sigma0[k], dt[k])
        np.testing.assert_array_equal(got, expected[k])
