"""J2 unscented filter: Goggin & Spencer's baseline (Exhibit 4) against a J2 truth from
rvops.dynamics.orbit.propagate_relative, plus unscented-transform and linear-limit checks.

The truth has no unmodelled acceleration, so the filter runs with a negligible process noise.
Statistical consequence of the shorter UKF Monte Carlo (50 runs over 0.15 rev instead of
60 runs over 0.5 rev for the KF): the chi2(50 d)/50 bounds are ~10 % wider and the epoch
fraction rests on ~220 epochs instead of ~1400.
"""

import numpy as np
import pytest

from rvops.bodies import MARS, ChiefOrbit
from rvops.dynamics.cw import cw_stm
from rvops.dynamics.maneuvers import ImpulsiveManeuver
from rvops.dynamics.orbit import propagate_relative
from rvops.errors import ConfigError
from rvops.estimation.consistency import nees
from rvops.estimation.filtering import run_filter
from rvops.estimation.kalman import CWKalmanFilter
from rvops.estimation.ukf import J2UnscentedFilter
from rvops.linalg import sigma_points, sigma_weights, unscented_moments
from tests._support.consistency import summarize
from tests._support.estimation_truth import (
    HOLD_STATE,
    MARS_ALTITUDE_M,
    MEAS_DT_S,
    SIGMA_M,
    initial_truth,
    make_measurements,
    max_position_sigma,
    noisy_positions,
    quadrature_q,
    run_monte_carlo,
    three_sigma_fraction,
)

N_RUNS = 50  # >= 50 runs for the NEES test
RUN_REV = 0.15
Q_TINY = 1e-16  # m^2/s^3: the J2 truth has no unmodelled acceleration
VEL_SIGMA = 0.01  # m/s
MIN_FRACTION_INSIDE = 0.85  # as in test_kalman.py (correlated epochs, one seed)
MIN_3SIGMA_FRACTION = 0.99
CONVERGED_3SIGMA_M = 0.3
CONVERGENCE_REV = 0.05
# The UT reproduces moments of linear maps exactly; rounding only, but alpha = 1e-3 has
# weights ~1e6 of both signs, so cancellation costs ~1e6 eps.
UT_RTOL = 1e-8
# UKF (two-body + J2, 50 m) vs CW across a 10-min gap: nonlinearity ~ rho / r = 1e-5 and J2
# ~ 2e-3 of the relative dynamics change the propagated covariance by well under 1 %.
GAP_COV_RTOL = 1e-2
# UKF with J2 off vs the CW KF over 0.05 rev at 50 m: both filters see the same fixes; the
# estimates may differ only by the two-body vs CW model difference, a tiny fraction of sigma.
LINEAR_LIMIT_SIGMA_FRACTION = 0.02

CHIEF = ChiefOrbit.circular(MARS, MARS_ALTITUDE_M)
PERIOD = CHIEF.period_s


def make_ukf(**kw):
    return J2UnscentedFilter(CHIEF, q_m2_s3=Q_TINY, initial_velocity_sigma_mps=VEL_SIGMA, **kw)


@pytest.fixture(scope="module")
def hold_mc():
    rng = np.random.default_rng(31415)
    t = np.arange(0.0, RUN_REV * PERIOD, MEAS_DT_S)
    x0 = initial_truth(HOLD_STATE, VEL_SIGMA, N_RUNS, rng)
    truth = propagate_relative(CHIEF, x0, t, j2=True)  # all runs in one stacked integration
    Z = noisy_positions(truth, SIGMA_M, rng)
    x, P, nis, hist = run_monte_carlo(make_ukf, t, Z, SIGMA_M)
    return t, truth, x, P, nis, hist


@pytest.mark.slow
def test_ukf_nees_and_nis_inside_chi2_bounds(hold_mc):
    t, truth, x, P, nis, _ = hold_mc
    s = summarize(nees(x - truth, P), dof=6)
    assert s.fraction_inside >= MIN_FRACTION_INSIDE, s
    assert s.lower <= s.time_average <= s.upper
    s = summarize(nis[:, 1:], dof=3)
    assert s.fraction_inside >= MIN_FRACTION_INSIDE, s
    assert s.lower <= s.time_average <= s.upper


@pytest.mark.slow
def test_ukf_position_error_inside_3_sigma_and_converges(hold_mc):
    t, truth, x, P, _, _ = hold_mc
    assert three_sigma_fraction(x[..., :3] - truth[..., :3], P) >= MIN_3SIGMA_FRACTION
    bound = 3.0 * max_position_sigma(P)
    first = np.argmax(bound < CONVERGED_3SIGMA_M, axis=1)
    assert np.all(t[first] <= t[0] + CONVERGENCE_REV * PERIOD)
    assert np.all(bound[:, 2:] < CONVERGED_3SIGMA_M)


def test_sigma_points_reproduce_moments_of_linear_maps():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((6, 6))
    P = A @ A.T + np.eye(6)
    x = rng.standard_normal(6)
    F = rng.standard_normal((4, 6))
    for alpha, beta, kappa in [(1.0, 2.0, 0.0), (1e-3, 2.0, 0.0), (0.5, 2.0, 1.0)]:
        lam, Wm, Wc = sigma_weights(6, alpha, beta, kappa)
        assert Wm.sum() == pytest.approx(1.0, rel=UT_RTOL)
        X = sigma_points(x, P, lam)
        mean, cov = unscented_moments(X @ F.T, Wm, Wc)
        np.testing.assert_allclose(mean, F @ x, rtol=UT_RTOL, atol=1e-8)
        # beta enters only Wc_0, whose point sits at the mean: the linear covariance is exact
        np.testing.assert_allclose(cov, F @ P @ F.T, rtol=UT_RTOL, atol=1e-8)


def test_sigma_points_give_exact_mean_of_a_quadratic():
    # E[x_0^2] = mu^2 + sigma^2 for a Gaussian; the UT is exact to second order
    P = np.diag([4.0, 1, 1, 1, 1, 1])
    x = np.array([3.0, 0, 0, 0, 0, 0])
    lam, Wm, Wc = sigma_weights(6, 1.0, 2.0, 0.0)
    X = sigma_points(x, P, lam)
    assert Wm @ X[:, 0] ** 2 == pytest.approx(9.0 + 4.0, rel=1e-12)


def test_bad_sigma_point_scaling_is_a_config_error():
    with pytest.raises(ConfigError, match="alpha"):
        sigma_weights(6, 1.0, 2.0, -6.0)


def test_ukf_gap_matches_linear_propagation():
    P0 = np.diag([0.01, 0.01, 0.01, 1e-6, 1e-6, 1e-6])
    f = make_ukf()
    f.initialize(100.0, HOLD_STATE, P0)
    f.predict(100.0 + 600.0)
    Phi = cw_stm(CHIEF.mean_motion_rad_s, 600.0)
    expected = Phi @ P0 @ Phi.T + quadrature_q(CHIEF.mean_motion_rad_s, 600.0, Q_TINY)
    assert np.max(np.abs(f.P - expected)) <= GAP_COV_RTOL * np.max(np.abs(expected))


def test_ukf_without_j2_agrees_with_cw_kf_in_the_linear_limit():
    rng = np.random.default_rng(11)
    t = np.arange(0.0, 0.05 * PERIOD, MEAS_DT_S)
    truth = propagate_relative(CHIEF, HOLD_STATE, t, j2=False)
    z = noisy_positions(truth[None], SIGMA_M, rng)[0]
    ms = make_measurements(t, z, SIGMA_M)
    hu = run_filter(make_ukf(j2=False), ms)
    hk = run_filter(
        CWKalmanFilter(CHIEF.mean_motion_rad_s, Q_TINY, initial_velocity_sigma_mps=VEL_SIGMA), ms
    )
    sigma = np.sqrt(np.diagonal(hk.P, axis1=1, axis2=2))
    assert np.max(np.abs(hu.x - hk.x) / sigma) < LINEAR_LIMIT_SIGMA_FRACTION
    scale = sigma[:, :, None] * sigma[:, None, :]  # compare covariances in units of sigma_i sigma_j
    assert np.max(np.abs(hu.P - hk.P) / scale) < LINEAR_LIMIT_SIGMA_FRACTION


def test_ukf_burn_adds_dv_and_execution_covariance():
    f = make_ukf()
    f.initialize(0.0, HOLD_STATE, np.diag([0.01] * 3 + [1e-6] * 3))
    burn = ImpulsiveManeuver(42.0, np.array([0.01, 0.0, 0.0]))
    f.predict(burn.t_s)
    x_before, P_before = f.x.copy(), f.P.copy()
    f.apply_maneuver(burn)
    np.testing.assert_allclose(f.x - x_before, [0, 0, 0, 0.01, 0, 0], atol=1e-15)
    d = 0.01 * 0.015
    np.testing.assert_allclose(f.P - P_before, np.diag([0, 0, 0, d * d, d * d, d * d]), atol=1e-20)


def test_ukf_rejects_and_reports_20_sigma_outliers():
    rng = np.random.default_rng(23)
    t = np.arange(0.0, 0.05 * PERIOD, MEAS_DT_S)
    truth = propagate_relative(CHIEF, HOLD_STATE, t, j2=True)
    z = noisy_positions(truth[None], SIGMA_M, rng)[0]
    bad = np.array([1, 20, 40, 60])
    z[bad, 1] += 20.0 * SIGMA_M
    h = run_filter(make_ukf(), make_measurements(t, z, SIGMA_M, "ukf outliers"))
    assert set(bad) <= set(np.flatnonzero(~h.accepted))
    assert h.n_rejected - bad.size <= 1  # 73 good fixes, 99.9 % gate: 0.07 expected
    assert all(r.nis > make_ukf().gate for r in h.rejected)
    assert np.all(np.abs(h.x[-1, :3] - truth[-1, :3]) <= 3.0 * h.position_sigma_m[-1])


HOP_RUNS = 30  # fewer than the baseline's 50: chi2(30 d)/30 bounds, ~30 % wider than for 60
# After the burn the error is dominated by the (persistent) execution error, so the averaged
# NEES at neighbouring epochs is almost fully correlated and its per-epoch fraction inside the
# bounds scatters widely between seeds (0.68-1.0 over seeds 77-81 with 30 runs; its time
# average stayed inside the bounds, 5.4-7.0 vs [4.9, 7.3]). The time average is the sharp
# test here: the CW KF on the same J2 truth gives 7.4-8.2 and fails it.
MIN_FRACTION_AFTER_BURN = 0.6
HOP_DY_M = -40.0  # radial-impulse hop +50 m -> +10 m on V-bar


@pytest.mark.slow
def test_ukf_consistent_through_a_radial_hop_with_execution_errors():
    from rvops.dynamics.cw import radial_hop_dv
    from rvops.dynamics.maneuvers import sample_executed_dv

    rng = np.random.default_rng(77)
    t = np.arange(0.0, 0.12 * PERIOD, MEAS_DT_S)
    t_burn = t[20] + 2.0  # between two fixes
    dv = np.array([float(radial_hop_dv(HOP_DY_M, CHIEF.mean_motion_rad_s)), 0.0, 0.0])
    executed = sample_executed_dv(dv, 0.015, 0.015, rng, size=HOP_RUNS)
    x0 = initial_truth(HOLD_STATE, VEL_SIGMA, HOP_RUNS, rng)
    # truth: J2 propagation to the burn, each run's executed dv, J2 propagation on (stacked)
    before, after = t[t <= t_burn], t[t > t_burn]
    seg1 = propagate_relative(CHIEF, x0, np.append(before, t_burn), j2=True)
    x_burn = seg1[:, -1].copy()
    x_burn[:, 3:] += executed
    seg2 = propagate_relative(CHIEF, x_burn, after, j2=True, t0_s=t_burn)
    truth = np.concatenate([seg1[:, :-1], seg2], axis=1)
    Z = noisy_positions(truth, SIGMA_M, rng)
    burn = ImpulsiveManeuver(t_burn, dv, 0.015, 0.015)
    x, P, nis, hist = run_monte_carlo(make_ukf, t, Z, SIGMA_M, [[burn]] * HOP_RUNS)
    assert all(h.maneuver_epochs_s.tolist() == [t_burn] for h in hist)
    post = t > t_burn
    s = summarize(nees(x - truth, P)[:, post], dof=6)
    assert s.fraction_inside >= MIN_FRACTION_AFTER_BURN, s
    assert s.lower <= s.time_average <= s.upper
    s = summarize(nis[:, post], dof=3)
    assert s.fraction_inside >= MIN_FRACTION_INSIDE, s
