"""Batch least squares of position fixes through CW (rvops.estimation.batch) against the
Kalman filter on the same data (q = 0, a prior: the same estimate, Tapley et al. 2004 sec. 4.7)
and against Monte Carlo (the covariance is the spread of the estimates; the cost is
chi-square)."""

import numpy as np
import pytest
from scipy.stats import chi2

from rvops.bodies import MARS, ChiefOrbit
from rvops.dynamics.cw import cw_stm
from rvops.dynamics.maneuvers import ImpulsiveManeuver
from rvops.estimation.batch import fit_window
from rvops.estimation.kalman import CWKalmanFilter
from rvops.estimation.measurements import PositionMeasurement

CHIEF = ChiefOrbit.circular(MARS, 479e3)
N = CHIEF.mean_motion_rad_s
SIGMA_M = 0.1
DT_S = 10.0
K_FIXES = 8
TRUE_X = np.array([0.5, 30.0, -0.3, 0.002, -0.001, 0.0015])
RUNS = 400
# Monte Carlo tolerances: a sample mean of RUNS chi-square values with d dof has standard
# error sqrt(2 d / RUNS); 4 standard errors.
MEAN_TOL_SE = 4.0
KF_AGREEMENT = 1e-6  # relative: the same estimate by two algorithms, rounding only


def truth_at(t_s, x_ref, t_ref_s, burns=()):
    """States (K, 6) at t_s of the trajectory through x_ref at t_ref (burns: (t, dv))."""
    out = []
    for t in t_s:
        x = x_ref.copy()
        tb_sorted = sorted((b for b in burns if t < b[0] <= t_ref_s), key=lambda b: -b[0])
        t_now = t_ref_s
        for tb, dv in tb_sorted:  # backwards across each burn
            x = cw_stm(N, tb - t_now) @ x
            x[3:] -= dv
            t_now = tb
        out.append(cw_stm(N, t - t_now) @ x)
    return np.array(out)


def noisy(t_s, x_ref, t_ref_s, rng, burns=()):
    z = truth_at(t_s, x_ref, t_ref_s, burns)[:, :3] + rng.normal(0.0, SIGMA_M, (t_s.size, 3))
    return z, np.tile(np.eye(3) * SIGMA_M**2, (t_s.size, 1, 1))


def test_fit_equals_the_kalman_filter_with_the_same_prior_and_no_process_noise():
    rng = np.random.default_rng(3)
    t = np.arange(K_FIXES) * DT_S
    z, R = noisy(t, TRUE_X, t[-1], rng)
    kf = CWKalmanFilter(N, q_m2_s3=0.0, gate_probability=None, initial_velocity_sigma_mps=0.05)
    fixes = [PositionMeasurement(tk, zk, Rk) for tk, zk, Rk in zip(t, z, R, strict=True)]
    kf.initialize_from(fixes[0])
    x0, P0 = kf.x.copy(), kf.P.copy()
    for m in fixes[1:]:
        kf.step(m)
    # the KF's prior at t0 is a measurement of x(t0): the fit gets it as a prior at t_ref
    Phi = cw_stm(N, t[-1] - t[0])
    prior = (Phi @ x0, Phi @ P0 @ Phi.T)
    fit = fit_window(t[-1], t[1:], z[1:], R[1:], N, prior=prior)
    np.testing.assert_allclose(fit.x, kf.x, rtol=KF_AGREEMENT, atol=1e-9)
    np.testing.assert_allclose(fit.P, kf.P, rtol=KF_AGREEMENT, atol=1e-14)


def test_fit_is_unbiased_with_the_covariance_and_cost_it_claims():
    rng = np.random.default_rng(5)
    t = np.arange(K_FIXES) * DT_S
    nees, cost = [], []
    for _ in range(RUNS):
        z, R = noisy(t, TRUE_X, t[-1], rng)
        fit = fit_window(t[-1], t, z, R, N)
        e = fit.x - TRUE_X
        nees.append(e @ np.linalg.solve(fit.P, e))
        cost.append(fit.cost)
    dof = 3 * K_FIXES - 6
    assert fit.dof == dof
    assert abs(np.mean(nees) - 6) < MEAN_TOL_SE * np.sqrt(12 / RUNS)
    assert abs(np.mean(cost) - dof) < MEAN_TOL_SE * np.sqrt(2 * dof / RUNS)


def test_known_burns_inside_the_window_are_taken_into_account():
    rng = np.random.default_rng(7)
    t = np.arange(K_FIXES) * DT_S
    burn = ImpulsiveManeuver(35.0, np.array([0.03, -0.05, 0.02]), 0.0, 0.0)
    z, R = noisy(t, TRUE_X, t[-1], rng, [(burn.t_s, burn.dv_ric_mps)])
    with_burn = fit_window(t[-1], t, z, R, N, burns=[burn])
    without = fit_window(t[-1], t, z, R, N)
    e = with_burn.x - TRUE_X
    assert e @ np.linalg.solve(with_burn.P, e) < chi2.ppf(0.999, 6)
    assert with_burn.cost < chi2.ppf(0.999, with_burn.dof) < without.cost


def test_an_unknown_impulse_is_estimated_within_its_covariance():
    rng = np.random.default_rng(9)
    t = np.arange(12) * DT_S
    dv = np.array([0.003, 0.0, -0.002])
    t_burn = 45.0
    # the prior describes the state without the impulse: x_ref - Phi(t_ref - t_burn) B dv
    x_before = TRUE_X - cw_stm(N, t[-1] - t_burn)[:, 3:] @ dv
    prior_P = np.diag([0.01, 0.01, 0.01, 1e-8, 1e-8, 1e-8])
    d2 = []
    for _ in range(RUNS // 4):
        z, R = noisy(t, TRUE_X, t[-1], rng, [(t_burn, dv)])
        x_prior = x_before + rng.multivariate_normal(np.zeros(6), prior_P)
        fit = fit_window(t[-1], t, z, R, N, prior=(x_prior, prior_P), burn_t_s=t_burn)
        e = fit.dv_mps - dv
        d2.append(e @ np.linalg.solve(fit.dv_cov, e))
    assert abs(np.mean(d2) - 3) < MEAN_TOL_SE * np.sqrt(6 / len(d2))


def test_one_outlier_is_dropped_and_too_few_fixes_give_none():
    rng = np.random.default_rng(11)
    t = np.arange(K_FIXES) * DT_S
    z, R = noisy(t, TRUE_X, t[-1], rng)
    z[3] += [3.0, -2.0, 1.0]  # ~38 sigma
    fit = fit_window(t[-1], t, z, R, N, outlier_nis=chi2.ppf(0.999, 3))
    assert fit.used.tolist() == [True, True, True, False, True, True, True, True]
    assert fit.cost < chi2.ppf(0.999, fit.dof)
    assert fit_window(t[0], t[:1], z[:1], R[:1], N) is None


@pytest.mark.parametrize("k", [2, 3])
def test_two_fixes_determine_position_and_velocity(k):
    t = np.arange(k) * DT_S
    z = truth_at(t, TRUE_X, t[-1])[:, :3]
    fit = fit_window(t[-1], t, z, np.tile(np.eye(3) * SIGMA_M**2, (k, 1, 1)), N)
    np.testing.assert_allclose(fit.x, TRUE_X, atol=1e-9)
    assert fit.dof == 3 * k - 6
