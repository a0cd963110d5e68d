"""CW Kalman filter on Goggin & Spencer's baseline (Exhibit 4) against an independent CW truth.

Truth: closed-form HCW + discrete process noise from quadrature (estimation_truth.py); the
filter uses the same q through its own Van Loan Q, so a consistent filter has NEES ~ chi2(6)
and NIS ~ chi2(3). 60 Monte Carlo runs over half a revolution (Goggin's hold) at one fix per
5 s, with a 10-minute measurement gap in the middle.
"""

import numpy as np
import pytest

from rvops.bodies import MARS, ChiefOrbit
from rvops.dynamics.cw import cw_stm, radial_hop_dv
from rvops.dynamics.maneuvers import ImpulsiveManeuver, sample_executed_dv
from rvops.estimation.consistency import nees
from rvops.estimation.kalman import CWKalmanFilter
from rvops.estimation.measurements import PositionMeasurement
from tests._support.consistency import summarize
from tests._support.estimation_truth import (
    HOLD_STATE,
    MARS_ALTITUDE_M,
    MEAS_DT_S,
    SIGMA_M,
    cw_truth,
    initial_truth,
    make_measurements,
    max_position_sigma,
    noisy_positions,
    quadrature_q,
    run_monte_carlo,
    three_sigma_fraction,
)

N_RUNS = 60  # >= 50 runs for the NEES test; bounds chi2(60 d)/60
Q_PSD = 1e-12  # m^2/s^3, truth and filter
VEL_SIGMA = 0.01  # m/s, the filter's default velocity prior, also used to draw the truth
GAP_S = 600.0
# Per-epoch 95 % bounds: a consistent filter has 95 % of epochs inside on average, but the
# averaged NEES at neighbouring epochs is strongly correlated (the same 60 error histories),
# so the fraction over one seed scatters by several percent; 0.85 still fails a filter whose
# covariance is off by 20 % (checked: scaling P by 1.2 or 0.8 drops it below 0.5).
MIN_FRACTION_INSIDE = 0.85
MIN_3SIGMA_FRACTION = 0.99  # required; expected 0.9973 per axis for a Gaussian
CONVERGED_3SIGMA_M = 0.3  # Exhibit 6: converged within 0.05 rev
CONVERGENCE_REV = 0.05
GAP_RTOL = 1e-9  # Van Loan vs quadrature Q and one step vs many: rounding only
BURN_COV_RTOL = 1e-12  # closed-form execution covariance: rounding only
# After a burn the error is dominated by the persistent execution error, so neighbouring
# epochs' averaged NEES are almost fully correlated and the per-epoch fraction scatters widely
# between seeds (this seed: 0.85); the time average inside the bounds is the sharp test
# (without the execution covariance it is 23 against an upper bound of 6.9).
MIN_FRACTION_AFTER_BURN = 0.6
EXEC_SAMPLES = 20000
EXEC_COV_RTOL = 0.05  # sample variance rel. std. err. sqrt(2/20000) = 1 %, 5 sigma

CHIEF = ChiefOrbit.circular(MARS, MARS_ALTITUDE_M)
N_MOTION = CHIEF.mean_motion_rad_s
PERIOD = CHIEF.period_s


def hold_grid():
    first = np.arange(0.0, 0.25 * PERIOD, MEAS_DT_S)
    second = np.arange(first[-1] + GAP_S, 0.5 * PERIOD, MEAS_DT_S)
    return np.concatenate([first, second])


def make_kf():
    return CWKalmanFilter(N_MOTION, q_m2_s3=Q_PSD, initial_velocity_sigma_mps=VEL_SIGMA)


@pytest.fixture(scope="module")
def hold_mc():
    rng = np.random.default_rng(20260312)
    t = hold_grid()
    truth = cw_truth(N_MOTION, initial_truth(HOLD_STATE, VEL_SIGMA, N_RUNS, rng), t, Q_PSD, rng)
    Z = noisy_positions(truth, SIGMA_M, rng)
    x, P, nis, hist = run_monte_carlo(make_kf, t, Z, SIGMA_M)
    return t, truth, x, P, nis, hist


def test_hold_nees_inside_chi2_bounds(hold_mc):
    t, truth, x, P, _, _ = hold_mc
    s = summarize(nees(x - truth, P), dof=6)
    assert s.fraction_inside >= MIN_FRACTION_INSIDE, s
    assert s.lower <= s.time_average <= s.upper


def test_hold_nis_inside_chi2_bounds(hold_mc):
    *_, nis, _ = hold_mc
    s = summarize(nis[:, 1:], dof=3)  # the first fix initialises: no innovation
    assert s.fraction_inside >= MIN_FRACTION_INSIDE, s
    assert s.lower <= s.time_average <= s.upper


def test_hold_position_error_inside_3_sigma(hold_mc):
    t, truth, x, P, _, _ = hold_mc
    assert three_sigma_fraction(x[..., :3] - truth[..., :3], P) >= MIN_3SIGMA_FRACTION


def test_hold_converges_within_005_rev(hold_mc):
    t, _, _, P, _, _ = hold_mc
    bound = 3.0 * max_position_sigma(P)  # (M, N)
    window = t <= t[0] + CONVERGENCE_REV * PERIOD
    # converged at some epoch inside the window, and stays converged for the rest of the hold
    # except just after the 10-minute gap (checked separately below)
    first = np.argmax(bound < CONVERGED_3SIGMA_M, axis=1)
    assert np.all(window[first])
    after_gap = np.flatnonzero(np.diff(t) > MEAS_DT_S + 1.0)[0] + 1
    assert np.all(bound[:, 2:after_gap] < CONVERGED_3SIGMA_M)


def test_gap_is_bridged_in_one_step_with_grown_covariance(hold_mc):
    t, _, _, P, nis, hist = hold_mc
    gap_end = np.flatnonzero(np.diff(t) > MEAS_DT_S + 1.0)[0] + 1
    dt = t[gap_end] - t[gap_end - 1]
    assert dt == pytest.approx(GAP_S, abs=MEAS_DT_S)
    # the prior across the gap is Phi P Phi^T + Q with Q from quadrature (independent)
    kf = make_kf()
    kf.initialize(t[gap_end - 1], hist[0].x[gap_end - 1], hist[0].P[gap_end - 1])
    kf.predict(t[gap_end])
    Phi = cw_stm(N_MOTION, dt)
    expected = Phi @ hist[0].P[gap_end - 1] @ Phi.T + quadrature_q(N_MOTION, dt, Q_PSD)
    np.testing.assert_allclose(kf.P, expected, rtol=GAP_RTOL, atol=1e-18)
    assert np.trace(kf.P[:3, :3]) > 5.0 * np.trace(hist[0].P[gap_end - 1][:3, :3])
    # and every run accepted its first fix after the gap
    assert all(h.accepted[gap_end] for h in hist)


def test_one_long_prediction_equals_many_short_ones():
    x0, P0 = HOLD_STATE.copy(), np.diag([0.01] * 3 + [1e-4] * 3)
    one, many = make_kf(), make_kf()
    one.initialize(0.0, x0, P0)
    many.initialize(0.0, x0, P0)
    one.predict(GAP_S)
    for t in np.arange(MEAS_DT_S, GAP_S + 1e-9, MEAS_DT_S):
        many.predict(t)
    np.testing.assert_allclose(many.P, one.P, rtol=GAP_RTOL, atol=1e-18)
    np.testing.assert_allclose(many.x, one.x, rtol=GAP_RTOL, atol=1e-12)


def test_outliers_are_rejected_counted_and_reported():
    rng = np.random.default_rng(7)
    t = np.arange(0.0, 0.1 * PERIOD, MEAS_DT_S)
    truth = cw_truth(N_MOTION, initial_truth(HOLD_STATE, VEL_SIGMA, 1, rng), t, Q_PSD, rng)
    Z = noisy_positions(truth, SIGMA_M, rng)[0]
    bad = np.array([1, 30, 31, 60, 90, 120, 140])  # includes the 2nd fix, before convergence
    axes = rng.integers(0, 3, bad.size)
    Z[bad, axes] += 20.0 * SIGMA_M * rng.choice([-1.0, 1.0], bad.size)
    from rvops.estimation.filtering import run_filter

    h = run_filter(make_kf(), make_measurements(t, Z, SIGMA_M, "outlier run"))
    rejected = np.flatnonzero(~h.accepted)
    assert set(bad) <= set(rejected)
    assert len(rejected) - len(bad) <= 2  # gate at 99.9 %: ~0.15 false rejections expected
    assert h.n_rejected == len(rejected)
    assert [r.t_s for r in h.rejected] == list(t[rejected])
    assert all(r.nis > make_kf().gate for r in h.rejected)
    assert h.rejected[0].record == f"outlier run #{rejected[0]}"
    # the state was not pulled by the outliers: error at the end inside 3 sigma
    err = h.x[-1, :3] - truth[0, -1, :3]
    assert np.all(np.abs(err) <= 3.0 * h.position_sigma_m[-1])


# ---- radial-impulse hop with execution errors ----------------------------------------------

HOP_DY_M = -40.0  # +50 m -> +10 m on V-bar in half a revolution
HOP_T_S = 0.1 * PERIOD


@pytest.fixture(scope="module")
def hop_mc():
    rng = np.random.default_rng(99)
    t = np.arange(0.0, HOP_T_S + 0.25 * PERIOD, MEAS_DT_S)
    t_burn = t[np.searchsorted(t, HOP_T_S)] - 2.0  # between two fixes
    dv = np.array([float(radial_hop_dv(HOP_DY_M, N_MOTION)), 0.0, 0.0])
    burn = ImpulsiveManeuver(t_burn, dv, 0.015, 0.015)
    executed = sample_executed_dv(dv, 0.015, 0.015, rng, size=N_RUNS)
    x0 = initial_truth(HOLD_STATE, VEL_SIGMA, N_RUNS, rng)
    truth = cw_truth(N_MOTION, x0, t, Q_PSD, rng, burns=[(t_burn, executed)])
    Z = noisy_positions(truth, SIGMA_M, rng)
    x, P, nis, hist = run_monte_carlo(make_kf, t, Z, SIGMA_M, [[burn]] * N_RUNS)
    return t, burn, truth, x, P, nis, hist


def test_covariance_grows_at_burn_by_execution_error_model(hop_mc):
    t, burn, _, _, _, _, hist = hop_mc
    k = np.searchsorted(t, burn.t_s) - 1  # last fix before the burn
    kf = make_kf()
    kf.initialize(t[k], hist[0].x[k], hist[0].P[k])
    kf.predict(burn.t_s)
    before = kf.P.copy()
    kf.apply_maneuver(burn)
    # closed form for a purely radial dv of magnitude d: velocity covariance grows by
    # diag((d s_mag)^2, (d s_point)^2, (d s_point)^2) (magnitude along R, pointing across)
    d = abs(burn.dv_ric_mps[0])
    expected = before.copy()
    expected[3:, 3:] += np.diag([(d * 0.015) ** 2, (d * 0.015) ** 2, (d * 0.015) ** 2])
    np.testing.assert_allclose(kf.P, expected, rtol=BURN_COV_RTOL, atol=1e-20)
    assert hist[0].maneuver_epochs_s.tolist() == [burn.t_s]
    # the sampled executions the truth used have that covariance (error bar in constants)
    samples = sample_executed_dv(burn.dv_ric_mps, 0.015, 0.015, 5, size=EXEC_SAMPLES)
    emp = np.cov((samples - burn.dv_ric_mps).T)
    np.testing.assert_allclose(np.diag(emp), np.diag(expected - before)[3:], rtol=EXEC_COV_RTOL)


def test_filter_consistent_after_the_burn(hop_mc):
    t, burn, truth, x, P, nis, _ = hop_mc
    after = t > burn.t_s
    s = summarize(nees(x - truth, P)[:, after], dof=6)
    assert s.fraction_inside >= MIN_FRACTION_AFTER_BURN, s
    assert s.lower <= s.time_average <= s.upper
    s = summarize(nis[:, after], dof=3)
    assert s.fraction_inside >= MIN_FRACTION_INSIDE, s
    assert (
        three_sigma_fraction(x[:, after, :3] - truth[:, after, :3], P[:, after])
        >= MIN_3SIGMA_FRACTION
    )


def test_position_measurement_in_lvlh_is_used_in_ric():
    kf = make_kf()
    kf.initialize(0.0, HOLD_STATE, np.diag([1.0] * 3 + [1e-4] * 3))
    # LVLH (x = V-bar, y = -H-bar, z = -R-bar): RIC (0, 50, 0) is LVLH (50, 0, 0)
    m = PositionMeasurement(0.0, [50.0, 0.0, 0.0], np.diag([0.01, 0.04, 0.09]), frame="LVLH")
    ok, nis = kf.update(m)
    assert ok
    assert nis == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(m.R, np.diag([0.09, 0.01, 0.04]))
