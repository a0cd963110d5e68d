"""How far the consistency criterion itself scatters (docs/filters.md, "Consistency"): a
perfectly consistent Kalman filter (HCW truth without process noise, the exact HCW model, the
true R) on the schedule of Goggin's +50 m V-bar hold (Mars 479 km, a 0.1 m fix every 10 s, half
a revolution), 200 independent sets of 20 runs. The 20-run average of its NEES lies inside the
95 % band on 95 % of the epochs on average, but the fraction of one set scatters widely,
because the estimation error of a run is correlated over many fixes: measured, 10 % of the sets
have fewer than 90 % of the epochs in band and 2.5 % fewer than 76 %."""

import numpy as np
import pytest

from rvops.dynamics.cw import cw_stm
from rvops.estimation.consistency import epoch_band
from rvops.trade.nees_study import run_mean_se

MARS_MU_M3_S2 = 4.282837e13
A_M = 3389.5e3 + 479e3
SETS, RUNS, FIXES, DT_S, SIGMA_M = 200, 20, 367, 10.0, 0.1


def consistent_kf_nees(rng: np.random.Generator, runs: int) -> np.ndarray:
    """(runs, FIXES) NEES of an exact linear KF; P is the same for every run (no gating)."""
    n = np.sqrt(MARS_MU_M3_S2 / A_M**3)
    Phi = cw_stm(n, DT_S)
    H = np.hstack([np.eye(3), np.zeros((3, 3))])
    R = SIGMA_M**2 * np.eye(3)
    # first fix: position from it; the truth at rest under a diffuse 1 m/s velocity prior
    P = np.diag([SIGMA_M**2] * 3 + [1.0] * 3)
    e = np.zeros((runs, 6))
    e[:, :3] = rng.normal(0.0, SIGMA_M, (runs, 3))
    out = np.empty((runs, FIXES))
    out[:, 0] = np.einsum("ri,ij,rj->r", e, np.linalg.inv(P), e)
    for k in range(1, FIXES):
        e, P = e @ Phi.T, Phi @ P @ Phi.T
        K = P @ H.T @ np.linalg.inv(H @ P @ H.T + R)
        e = e - (e @ H.T - rng.normal(0.0, SIGMA_M, (runs, 3))) @ K.T
        P = (np.eye(6) - K @ H) @ P
        out[:, k] = np.einsum("ri,ij,rj->r", e, np.linalg.inv(P), e)
    return out


def test_a_consistent_filter_misses_90_percent_in_band_on_a_tenth_of_the_20_run_sets():
    nees = consistent_kf_nees(np.random.default_rng(1), SETS * RUNS).reshape(SETS, RUNS, FIXES)
    assert abs(nees[:, :, 5:].mean() - 6.0) < 0.15  # consistent: NEES averages 6 (dof)
    fraction = np.array([epoch_band(s, 6).inside[1:].mean() for s in nees])
    assert 0.93 < fraction.mean() < 0.97  # the criterion's expectation: ~95 %
    assert 0.05 < np.mean(fraction < 0.90) < 0.2  # measured 0.10
    assert np.mean(fraction < 0.76) > 0.01  # measured 0.025


def test_the_phase_mean_with_its_run_standard_error_is_calibrated_where_the_fraction_is_not():
    """The same 200 sets: (mean - 6) / standard error from the runs' own means is close to a
    Student t with 19 dof (|t| > 2.09 on 5 % of the sets, > 2.86 on 1 %), although a run's
    epochs are strongly correlated."""
    nees = consistent_kf_nees(np.random.default_rng(1), SETS * RUNS).reshape(SETS, RUNS, FIXES)
    z = np.array([(s[:, 1:].mean() - 6.0) / run_mean_se(s[:, 1:]) for s in nees])
    assert 0.02 < np.mean(np.abs(z) > 2.09) < 0.10  # binomial 5 % of 200: 0.02-0.08 at 2 sigma
    assert np.mean(np.abs(z) > 3.5) < 0.02
    # the naive error that takes every epoch as independent is far too small
    naive = np.array([np.sqrt(12.0 / s[:, 1:].size) for s in nees])
    assert np.median(np.array([run_mean_se(s[:, 1:]) for s in nees]) / naive) > 6.0  # measured 13


def test_run_mean_se_closed_forms():
    rng = np.random.default_rng(7)
    runs, epochs = 400, 50
    independent = rng.chisquare(6, (runs, epochs))  # var 12 per sample
    assert run_mean_se(independent) == pytest.approx(np.sqrt(12.0 / (runs * epochs)), rel=0.15)
    frozen = np.repeat(rng.chisquare(6, (runs, 1)), epochs, axis=1)  # one draw per run
    assert run_mean_se(frozen) == pytest.approx(np.sqrt(12.0 / runs), rel=0.15)
    gaps = independent.copy()
    gaps[::2, 25:] = np.nan  # runs that end early count with the epochs they have
    expected = np.nanmean(gaps, axis=1).std(ddof=1) / np.sqrt(runs)
    assert run_mean_se(gaps) == pytest.approx(expected, rel=1e-12)
    assert np.isnan(run_mean_se(independent[:1]))
