"""How far the consistency criterion itself scatters (docs/filters.md, "Consistency"): a
perfectly consistent Kalman filter (HCW truth without process noise, the exact HCW model, the
true R) on the schedule of Goggin's +50 m V-bar hold (Mars 479 km, a 0.1 m fix every 10 s, half
a revolution), 200 independent sets of 20 runs. The 20-run average of its NEES lies inside the
95 % band on 95 % of the epochs on average, but the fraction of one set scatters widely,
because the estimation error of a run is correlated over many fixes: measured, 10 % of the sets
have fewer than 90 % of the epochs in band and 2.5 % fewer than 76 %."""

import numpy as np

from rvops.dynamics.cw import cw_stm
from rvops.estimation.consistency import epoch_band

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
