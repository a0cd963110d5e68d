"""The filter loop's recovery (rvops.estimation.recovery) on CW truth: a lock-out is left by
re-acquisition and the estimate is then consistent with the truth; an unknown impulse is
detected and estimated within its covariance; consistent data raise no detection, and the
likelihood-ratio test passes on no more windows without a burn than its false-alarm probability
says; the burn sequence absorption gives the expected NIS."""

import numpy as np
import pytest
from scipy.stats import binom, chi2

from rvops.dynamics.cw import cw_stm
from rvops.estimation.filtering import run_filter
from rvops.estimation.integrity import integrity_status
from rvops.estimation.kalman import CWKalmanFilter
from rvops.estimation.measurements import PositionMeasurement
from rvops.estimation.recovery import (
    MANEUVER_DETECTED,
    REACQUIRE_MAX_FIXES,
    REACQUIRED,
    RecoveryConfig,
    absorbing_impulse_variance,
    detect_maneuver,
    propagate_prior,
)

N_RAD_S = 0.001  # Breger's orbit
SIGMA_M = 0.1
DT_S = 10.0
# Safety circle of radius 20 m (Breger sec. IV.A): its velocity is 4 and 2 sigma of the
# 0.01 m/s prior away from zero, enough to lock a filter out.
CIRCLE = np.array([-20.0, 0.0, 0.0, 0.0, 0.04, 0.02])
TIGHT_PRIOR_MPS = 0.01
WITHIN_3SIGMA_MIN = 0.95  # required: after recovery, >= 95 % of epochs inside 3 sigma
DETECTION_RUNS = 30
HOP_DV = np.array([0.003, 0.0, 0.0])  # a V-bar hop's radial impulse (Goggin: mm/s)
HOP_T_S = 1005.0
MAX_DETECTION_DELAY_S = 300.0  # 3 mm/s at 0.1 m noise: ~15 fixes for a 1e-6 false alarm test
DV_INSIDE_MIN = 0.85  # of the runs with |dv error| inside the chi2(3) 99 % ellipsoid
FALSE_ALARM_RUNS = 20
# A long 1 Hz hold: every fix ends a window the test may run on, 60,000 of them; at the
# default 1e-6 per window that is at most 0.06 false detections expected.
QUIET_HOLD_FIXES = 10_000
QUIET_HOLD_SEEDS = range(1000, 1006)
# Measurable on 500 windows: a level where the bound can be checked, not just a zero count.
CALIBRATION_PROBABILITY = 1e-2


def fixes(truth, rng):
    z = truth[:, :3] + rng.normal(0.0, SIGMA_M, (truth.shape[0], 3))
    R = np.eye(3) * SIGMA_M**2
    return [PositionMeasurement(k * DT_S, zk, R, record=f"fix #{k}") for k, zk in enumerate(z)]


def trajectory(x0, n_fixes, burns=()):
    """CW truth (n, 6) at k DT_S with impulses [(t, dv)] applied exactly."""
    out, x, t0 = [], np.array(x0, float), 0.0
    pending = sorted(burns, key=lambda b: b[0])
    for k in range(n_fixes):
        t = k * DT_S
        while pending and pending[0][0] <= t:
            tb, dv = pending.pop(0)
            x = cw_stm(N_RAD_S, tb - t0) @ x
            x[3:] += dv
            t0 = tb
        out.append(cw_stm(N_RAD_S, t - t0) @ x)
    return np.array(out)


def inside_3sigma(h, truth):
    sd = np.sqrt(np.diagonal(h.P[:, :3, :3], axis1=1, axis2=2))
    return np.all(np.abs(h.x[:, :3] - truth[:, :3]) <= 3 * sd, axis=1)


def test_a_lock_out_is_flagged_then_left_by_reacquisition():
    rng = np.random.default_rng(2)
    truth = trajectory(CIRCLE, 600)
    meas = fixes(truth, rng)
    locked = run_filter(CWKalmanFilter(N_RAD_S, initial_velocity_sigma_mps=TIGHT_PRIOR_MPS), meas)
    run = np.diff(np.flatnonzero(np.r_[True, locked.accepted, True])).max() - 1
    assert run > 100  # the lock-out without recovery: over 100 fixes in a row rejected
    h = run_filter(
        CWKalmanFilter(N_RAD_S, initial_velocity_sigma_mps=TIGHT_PRIOR_MPS),
        meas,
        recovery=RecoveryConfig(),
    )
    kinds = [e.kind for e in h.nav_events]
    assert kinds[0] == REACQUIRED
    k = h.nav_events[0].index
    status, _ = integrity_status(h.t_s, h.nis, h.accepted, np.trace(h.P[:, :3, :3], axis1=1, axis2=2), h.nav_event != 0)  # fmt: skip
    assert status.degraded[k - 2 : k].all()  # NAV_DEGRADED while locked out
    assert inside_3sigma(h, truth)[k:].mean() >= WITHIN_3SIGMA_MIN
    assert h.n_rejected < 0.02 * len(meas)


def test_the_diffuse_default_prior_does_not_lock_out():
    rng = np.random.default_rng(2)
    truth = trajectory(CIRCLE, 600)
    h = run_filter(CWKalmanFilter(N_RAD_S), fixes(truth, rng), recovery=RecoveryConfig())
    assert h.nav_events == []
    assert inside_3sigma(h, truth).mean() >= 0.99


def test_an_unknown_impulse_is_detected_and_estimated_within_its_covariance():
    rng = np.random.default_rng(8)
    hold = np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0])
    truth = trajectory(hold, 200, [(HOP_T_S, HOP_DV)])
    cfg = RecoveryConfig(detect_maneuvers=True)
    inside, delays = 0, []
    for _ in range(DETECTION_RUNS):
        h = run_filter(CWKalmanFilter(N_RAD_S), fixes(truth, rng), recovery=cfg)
        found = [d for d in h.detected_maneuvers if d.detected_t_s > HOP_T_S]
        assert len(found) == 1, [e.text for e in h.nav_events]
        d = found[0]
        delays.append(d.detected_t_s - HOP_T_S)
        e = d.dv_ric_mps - HOP_DV
        inside += e @ np.linalg.solve(d.dv_cov, e) <= chi2.ppf(0.99, 3)
        assert [e.kind for e in h.nav_events].count(MANEUVER_DETECTED) == 1
    assert max(delays) <= MAX_DETECTION_DELAY_S
    assert inside >= DV_INSIDE_MIN * DETECTION_RUNS


def test_consistent_data_raise_no_detection():
    rng = np.random.default_rng(12)
    truth = trajectory(np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0]), 400)
    cfg = RecoveryConfig(detect_maneuvers=True)
    for _ in range(FALSE_ALARM_RUNS):
        h = run_filter(CWKalmanFilter(N_RAD_S), fixes(truth, rng), recovery=cfg)
        assert h.detected_maneuvers == []


def quiet_hold(seed, n_fixes):
    """1 Hz fixes of the CW equilibrium 50 m along V-bar: consistent with the filter's model."""
    rng = np.random.default_rng(seed)
    z = np.array([0.0, 50.0, 0.0]) + rng.normal(0.0, SIGMA_M, (n_fixes, 3))
    R = np.eye(3) * SIGMA_M**2
    return [PositionMeasurement(float(k), zk, R, record=f"fix #{k}") for k, zk in enumerate(z)]


@pytest.mark.slow
def test_a_long_quiet_hold_raises_no_detection():
    cfg = RecoveryConfig(detect_maneuvers=True)
    for seed in QUIET_HOLD_SEEDS:
        h = run_filter(CWKalmanFilter(N_RAD_S), quiet_hold(seed, QUIET_HOLD_FIXES), recovery=cfg)
        assert h.detected_maneuvers == [], (seed, [e.text for e in h.nav_events])


@pytest.mark.slow
def test_the_test_passes_on_at_most_its_probability_of_windows_without_a_burn():
    cfg = RecoveryConfig(
        detect_maneuvers=True, maneuver_false_alarm_probability=CALIBRATION_PROBABILITY
    )
    meas = quiet_hold(0, QUIET_HOLD_FIXES)
    f = CWKalmanFilter(N_RAD_S)
    h = run_filter(f, meas)  # the filter's own states: no detection acts on them
    n, w = f.mean_motion_rad_s, cfg.maneuver_window_fixes
    passed = []
    for k in range(2 * w, len(meas), w):  # disjoint windows, each with the navigator's prior
        i0 = k - w
        prior = propagate_prior(h.x[i0], h.P[i0], meas[i0].t_s, meas[k].t_s, n, f.q_m2_s3)
        found = detect_maneuver(meas[i0 + 1 : k + 1], prior, n, (), f.gate, cfg)
        passed.append(found is not None)
    # a binomial(windows, p) count exceeds this with probability <= 1 %
    assert sum(passed) <= binom.ppf(0.99, len(passed), CALIBRATION_PROBABILITY)


@pytest.mark.parametrize("target", [3.0, 1.0])
def test_the_absorbing_impulse_gives_the_target_nis(target):
    rng = np.random.default_rng(1)
    S = np.diag([0.02, 0.03, 0.015])
    nu = np.array([0.9, -0.5, 0.3])
    G_r = cw_stm(N_RAD_S, DT_S)[:3, 3:]
    s2 = absorbing_impulse_variance(nu, S, G_r, target)
    assert nu @ np.linalg.solve(S + s2 * G_r @ G_r.T, nu) == pytest.approx(target, rel=1e-9)
    small = rng.normal(0.0, 0.01, 3)
    assert absorbing_impulse_variance(small, S, G_r) == 0.0


@pytest.mark.parametrize("kind", ["kf", "ukf"])
@pytest.mark.parametrize("compensation", ["white", "gauss_markov"])
def test_an_open_burn_sequence_adds_its_noise_to_every_time_update(kind, compensation):
    """The PSD a burn sequence opens (``sequence_q_m2_s3``) reaches the filter's Q: against
    the integral of Phi(s) G q G^T Phi(s)^T over the step by adaptive quadrature."""
    from rvops.bodies import MARS, ChiefOrbit
    from rvops.estimation.acceleration_budget import Dynamics
    from rvops.estimation.navigation import make_navigation_filter

    chief = ChiefOrbit.circular(MARS, 479e3, 0.0)
    q, dt = 1e-6, 10.0

    def predicted(opened: float) -> np.ndarray:
        f = make_navigation_filter(kind, chief, Dynamics(), model_compensation=compensation)
        f.initialize(0.0, np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0]), np.eye(6) * 1e-2)
        f.fix_variance_m2, f.fix_interval_s = np.full(3, 0.01), dt  # as after a first fix
        f.sequence_q_m2_s3 = opened
        f.predict(dt)
        return f.P

    from scipy.integrate import quad_vec

    n = chief.mean_motion_rad_s
    expected, _ = quad_vec(lambda s: q * cw_stm(n, s)[:, 3:] @ cw_stm(n, s)[:, 3:].T, 0.0, dt)
    np.testing.assert_allclose(predicted(q) - predicted(0.0), expected, rtol=1e-6, atol=1e-9 * q)


def test_a_long_lock_out_is_left_from_a_fit_of_its_latest_fixes_only():
    rng = np.random.default_rng(2)
    truth = trajectory(CIRCLE, 600)
    cfg = RecoveryConfig(reacquire_after_rejections=3 * REACQUIRE_MAX_FIXES)
    h = run_filter(
        CWKalmanFilter(N_RAD_S, initial_velocity_sigma_mps=TIGHT_PRIOR_MPS), fixes(truth, rng),
        recovery=cfg,
    )  # fmt: skip
    event = next(e for e in h.nav_events if e.kind == REACQUIRED)
    assert f"after {3 * REACQUIRE_MAX_FIXES} rejected fixes" in event.text
    t_first = event.t_s - (REACQUIRE_MAX_FIXES - 1) * DT_S  # the arc: the latest fixes
    assert f"t = {t_first:.1f}-{event.t_s:.1f} s" in event.text
    later = slice(event.index, None)
    assert inside_3sigma(h, truth)[later].mean() >= WITHIN_3SIGMA_MIN
