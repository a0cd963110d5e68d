"""Van Loan process noise against adaptive quadrature of its defining integral, and the
white-acceleration closed form in the n -> 0 limit (double integrator)."""

import numpy as np
import pytest

from rvops.dynamics.cw import cw_stm
from rvops.estimation.process_noise import cw_transition, white_acceleration_q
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
