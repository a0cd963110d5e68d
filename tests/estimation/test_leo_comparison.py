"""LEO, 400 km, i = 85 deg, ~1 km separation, J2, 3 revolutions: the UKF's error is
consistent, the CW-model KF's is measurably worse.

Truth: rvops.dynamics.orbit.propagate_relative with J2, 10 runs stacked in one integration.
Relative orbit: CW-bounded ellipse (200 m radial, 400 m in-track) centred 1 km ahead on
V-bar, with 300 m cross-track oscillation, so the J2 differential effects (in-plane frequency
and cross-track drift) the CW model lacks matter. Fixes: 0.1 m per axis every 60 s.

Numbers for this seed (docs/filters.md quotes them): position RMS after the first half rev
UKF 0.027 m (NEES time average 5.8); CW KF with the matched q = 1e-16 diverges to ~50 m and
gates nearly everything out; the CW KF's best q of a sweep (1e-8) gives 0.13 m, NEES 3.9.
The statistical consequence of 10 runs: chi2(60)/10 bounds [3.9, 8.4] instead of [5.2, 6.9].
"""

import numpy as np
import pytest

from rvops.bodies import EARTH, ChiefOrbit
from rvops.dynamics.orbit import propagate_relative
from rvops.estimation.consistency import nees
from rvops.estimation.kalman import CWKalmanFilter
from rvops.estimation.ukf import J2UnscentedFilter
from tests._support.consistency import summarize
from tests._support.estimation_truth import (
    initial_truth,
    noisy_positions,
    run_monte_carlo,
    three_sigma_fraction,
)

N_RUNS = 10
DT_S = 60.0
SIGMA = 0.1
Q_TINY = 1e-16  # truth has no unmodelled acceleration
Q_KF_TUNED = 1e-8  # best CW-KF RMS of q in {1e-9, 3e-9, 1e-8, 3e-8} for this case
VEL_SIGMA = 0.01
MIN_FRACTION_INSIDE = 0.85  # as in test_kalman.py
MIN_3SIGMA_FRACTION = 0.99
# "Measurably worse": the tuned CW KF's RMS error is at least 3x the UKF's (observed ~5x), and
# the matched-q CW KF's NEES exceeds the chi2 upper bound ten-fold (observed > 100-fold).
MIN_RMS_RATIO = 3.0
MIN_NEES_EXCESS = 10.0

CHIEF = ChiefOrbit.circular(EARTH, 400e3, np.radians(85.0))
N = CHIEF.mean_motion_rad_s
NOMINAL = np.array([200.0, 1000.0, 0.0, 0.0, -2.0 * N * 200.0, N * 300.0])


def rms_position_error(x, truth, t):
    settled = t > 0.5 * CHIEF.period_s
    e = x[:, settled, :3] - truth[:, settled, :3]
    return float(np.sqrt(np.mean(np.sum(e**2, axis=-1))))


@pytest.fixture(scope="module")
def leo():
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 3.0 * CHIEF.period_s, DT_S)
    truth = propagate_relative(CHIEF, initial_truth(NOMINAL, VEL_SIGMA, N_RUNS, rng), t, j2=True)
    Z = noisy_positions(truth, SIGMA, rng)
    prior = {"initial_velocity_mps": NOMINAL[3:], "initial_velocity_sigma_mps": VEL_SIGMA}
    out = {"t": t, "truth": truth}
    out["ukf"] = run_monte_carlo(lambda: J2UnscentedFilter(CHIEF, Q_TINY, **prior), t, Z, SIGMA)
    out["kf"] = run_monte_carlo(lambda: CWKalmanFilter(N, Q_TINY, **prior), t, Z, SIGMA)
    out["kf_tuned"] = run_monte_carlo(lambda: CWKalmanFilter(N, Q_KF_TUNED, **prior), t, Z, SIGMA)
    return out


def test_ukf_is_consistent_in_leo_with_j2(leo):
    x, P, _, _ = leo["ukf"]
    s = summarize(nees(x - leo["truth"], P), dof=6)
    assert s.fraction_inside >= MIN_FRACTION_INSIDE, s
    assert s.lower <= s.time_average <= s.upper
    assert three_sigma_fraction(x[..., :3] - leo["truth"][..., :3], P) >= MIN_3SIGMA_FRACTION


def test_cw_kf_is_measurably_worse_in_leo(leo):
    t, truth = leo["t"], leo["truth"]
    rms_ukf = rms_position_error(leo["ukf"][0], truth, t)
    rms_kf = rms_position_error(leo["kf"][0], truth, t)
    rms_kf_tuned = rms_position_error(leo["kf_tuned"][0], truth, t)
    print(
        f"LEO RMS position error: UKF {rms_ukf:.4f} m, CW KF {rms_kf:.3f} m, "
        f"CW KF (q={Q_KF_TUNED:g}) {rms_kf_tuned:.4f} m"
    )
    assert rms_kf_tuned >= MIN_RMS_RATIO * rms_ukf
    assert rms_kf >= MIN_RMS_RATIO * rms_ukf
    x, P, _, _ = leo["kf"]
    s = summarize(nees(x - truth, P), dof=6)
    assert s.time_average >= MIN_NEES_EXCESS * s.upper
