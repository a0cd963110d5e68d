"""Navigation integrity statistics (rvops.estimation.integrity) against a plain per-epoch loop
written from the definitions, batch by batch against the whole pass, and the windowed NIS
test's false-alarm rate against its chi-square design on simulated consistent NIS."""

import numpy as np
import pytest
from scipy.stats import chi2

from rvops.estimation.integrity import (
    COVARIANCE_GROWTH,
    NIS_HIGH,
    NO_ACCEPTED_FIX,
    REJECTION_FRACTION,
    REJECTION_RUN,
    IntegrityConfig,
    describe,
    fix_residual_test,
    integrity_status,
)

CFG = IntegrityConfig(window_fixes=6, max_consecutive_rejections=3, max_time_since_accepted_s=35.0)
N = 400
FALSE_ALARM_P = 1e-2
FA_WINDOWS = 20_000  # independent windows: the rate's standard error sqrt(p/n) = 7e-4
FA_TOL_SE = 4.0


def reference(t, nis, accepted, trace, restart, cfg):
    """The statistics epoch by epoch, straight from the module's definitions."""
    out = {k: [] for k in ("mean", "count", "run", "fraction", "since", "growth")}
    for k in range(t.size):
        lo = max(k - cfg.window_fixes + 1, 0)
        starts = [j + 1 for j in range(lo, k + 1) if restart[j]]
        nis_lo = max([lo, *starts])
        used = [nis[j] for j in range(nis_lo, k + 1) if accepted[j] and np.isfinite(nis[j])]
        out["count"].append(len(used))
        out["mean"].append(np.mean(used) if used else np.nan)
        gated = [j for j in range(lo, k + 1) if np.isfinite(nis[j])]
        rej = [j for j in gated if not accepted[j]]
        out["fraction"].append(len(rej) / len(gated) if gated else 0.0)
        last = max([j for j in range(k + 1) if accepted[j]], default=None)
        out["run"].append(k - last if last is not None else k + 1)
        out["since"].append(t[k] - t[last] if last is not None else 0.0)
        out["growth"].append(trace[k] / trace[last] if last is not None else 1.0)
    return {k: np.array(v) for k, v in out.items()}


@pytest.fixture(scope="module")
def sequence():
    rng = np.random.default_rng(21)
    t = np.cumsum(rng.uniform(5.0, 15.0, N))
    nis = rng.chisquare(3, N) * np.where(rng.random(N) < 0.1, 8.0, 1.0)
    nis[0] = np.nan  # the initialising fix
    accepted = nis <= 16.27
    accepted[0] = True
    accepted[100:106] = False  # a lock-out
    trace = np.exp(np.cumsum(rng.normal(0.0, 0.2, N)))
    restart = rng.random(N) < 0.03
    return t, nis, accepted, trace, restart


def test_statistics_match_the_definitions(sequence):
    t, nis, accepted, trace, restart = sequence
    status, _ = integrity_status(t, nis, accepted, trace, restart, CFG)
    ref = reference(t, nis, accepted, trace, restart, CFG)
    np.testing.assert_allclose(status.nis_window_mean, ref["mean"], rtol=1e-12)
    np.testing.assert_array_equal(status.nis_window_count, ref["count"])
    np.testing.assert_array_equal(status.rejected_run, ref["run"])
    np.testing.assert_allclose(status.rejected_fraction, ref["fraction"], rtol=1e-12)
    np.testing.assert_allclose(status.time_since_accepted_s, ref["since"], rtol=1e-12)
    np.testing.assert_allclose(status.covariance_growth, ref["growth"], rtol=1e-12)
    limit = np.where(ref["count"] > 0, chi2.isf(CFG.nis_false_alarm_probability, 3 * np.maximum(ref["count"], 1)) / np.maximum(ref["count"], 1), np.inf)  # fmt: skip
    np.testing.assert_allclose(status.nis_window_limit, limit, rtol=1e-12)
    expected = (
        (ref["mean"] > limit) * NIS_HIGH
        | (ref["run"] >= 3) * REJECTION_RUN
        | (ref["fraction"] > CFG.max_rejected_fraction) * REJECTION_FRACTION
        | (ref["since"] > 35.0) * NO_ACCEPTED_FIX
        | (ref["growth"] > CFG.max_covariance_growth) * COVARIANCE_GROWTH
    )
    np.testing.assert_array_equal(status.reasons, expected)
    assert status.degraded[102:106].all()  # the lock-out


@pytest.mark.parametrize("cuts", [(1, 2, 3), (57, 58, 300), (5, 150, 399)])
def test_batches_with_the_carry_equal_the_whole_pass(sequence, cuts):
    t, nis, accepted, trace, restart = sequence
    whole, _ = integrity_status(t, nis, accepted, trace, restart, CFG)
    carry, parts = None, []
    for a, b in zip((0, *cuts), (*cuts, N), strict=True):
        part, carry = integrity_status(t[a:b], nis[a:b], accepted[a:b], trace[a:b], restart[a:b], CFG, carry)  # fmt: skip
        parts.append(part)
    for name in ("nis_window_mean", "nis_window_count", "rejected_run", "rejected_fraction",
                 "time_since_accepted_s", "covariance_growth", "reasons"):  # fmt: skip
        joined = np.concatenate([getattr(p, name) for p in parts])
        np.testing.assert_allclose(joined, getattr(whole, name), rtol=1e-12, err_msg=name)


def test_windowed_nis_false_alarm_rate_is_its_design_probability():
    rng = np.random.default_rng(4)
    W = 20
    cfg = IntegrityConfig(window_fixes=W, nis_false_alarm_probability=FALSE_ALARM_P)
    nis = rng.chisquare(3, W * FA_WINDOWS)
    n = nis.size
    status, _ = integrity_status(np.arange(n) * 10.0, nis, np.ones(n, bool), np.ones(n), None, cfg)
    full = status.nis_window_count[W - 1 :: W] == W  # non-overlapping full windows
    rate = np.mean((status.reasons[W - 1 :: W][full] & NIS_HIGH) != 0)
    assert abs(rate - FALSE_ALARM_P) < FA_TOL_SE * np.sqrt(FALSE_ALARM_P / FA_WINDOWS)


def test_description_names_each_failed_test_with_its_value(sequence):
    t, nis, accepted, trace, restart = sequence
    status, _ = integrity_status(t, nis, accepted, trace, restart, CFG)
    text = describe(status, 105, CFG.window_fixes)
    assert f"{status.rejected_run[105]} consecutive fixes rejected" in text
    assert "of the last 6 fixes rejected" in text
    assert describe(status, int(np.flatnonzero(status.reasons == 0)[0]), 6) == ""


def test_the_fix_residual_test_of_an_estimate_that_did_not_use_its_fix_is_chi2_3():
    # an estimate N(truth, P) that did not use the fix N(truth, R): the innovation test itself
    rng = np.random.default_rng(11)
    n = 4000
    A = rng.normal(size=(n, 6, 6))
    P = A @ np.swapaxes(A, 1, 2) * 0.1 + np.eye(6) * 0.01
    R = np.broadcast_to(np.diag([0.04, 0.01, 0.09]), (n, 3, 3))
    truth = rng.normal(0.0, 100.0, (n, 6))
    x = truth + np.einsum("nij,nj->ni", np.linalg.cholesky(P), rng.normal(size=(n, 6)))
    z = truth[:, :3] + rng.normal(size=(n, 3)) * np.sqrt([0.04, 0.01, 0.09])
    t = np.arange(n, dtype=float)
    gate = float(chi2.ppf(0.99, 3))
    nis, accepted = fix_residual_test(t, x, P, t, z, R, gate)
    assert abs(nis.mean() - 3.0) < 4 * np.sqrt(6.0 / n)  # chi2(3): mean 3, variance 6
    rejected = np.mean(~accepted)
    assert abs(rejected - 0.01) < 4 * np.sqrt(0.01 * 0.99 / n)


def test_the_fix_residual_test_matches_fixes_by_time_and_flags_a_lost_estimate():
    P = np.broadcast_to(np.eye(6), (4, 6, 6))
    x = np.zeros((4, 6))
    x[3, 1] = 100.0  # an estimate 100 m away from its fix: a filter that lost its fixes
    t_est = np.array([0.0, 10.0, 20.0, 30.0])
    t_fix = np.array([0.0, 10.0, 10.0, 25.0, 30.0])  # none at 20 s; two at 10 s
    z = np.array([[1.0, 0, 0], [9.0, 9.0, 9.0], [0, 2.0, 0], [5.0, 5, 5], [0, 0, 0]])
    R = np.broadcast_to(np.eye(3), (5, 3, 3))
    nis, accepted = fix_residual_test(t_est, x, P, t_fix, z, R, gate=16.27)
    # (z - r)^T (P_rr + R)^-1 (z - r) with P_rr + R = 2 I; at 10 s the later of the two fixes
    np.testing.assert_allclose(nis[[0, 1, 3]], [0.5, 2.0, 100.0**2 / 2])
    assert np.isnan(nis[2])  # no fix at 20 s: no test
    assert accepted[:3].all()
    assert not accepted[3]
