"""Posch sec. 4.1.3 adaptive stepping: the same minimum ellipsoid distance as a dense grid
with at least ten times fewer evaluations, on Posch's far-range e/i-separated drift."""

import numpy as np
import pytest

from rvops.bodies import EARTH, ChiefOrbit
from rvops.errors import ConfigError
from rvops.safety.stepping import adaptive_min_distance, cw_ellipsoid_distance_fn

CHIEF = ChiefOrbit.circular(EARTH, 400e3, i_rad=np.radians(85.0))  # Posch's LEO scenario
N = CHIEF.mean_motion_rad_s
ORBITS = 8  # Posch predicts 8 orbits
STEPS_PER_ORBIT = 200  # nominal n_sO
# the dense grid's own discretisation error: at ~0.1 m/s relative speed and a 23 s step the
# distance minimum is resolved to ~1 cm; the adaptive answer (with re-scan) must match the
# truth (a 20x denser grid) to 1 cm and never be worse than the dense grid by more than that
DIST_TOL_M = 1e-2


def _ei_drift_state():
    """e/i-separated relative orbit (radial 100 m, cross-track 100 m in quadrature) with a
    slow in-track drift (x offset -10 m -> ~94 m per orbit) from 600 m behind/ahead."""
    A, B, xc = 100.0, 100.0, -10.0
    # x = xc - A cos(nt), y = y0 + 2 A sin(nt) - 1.5 n xc t, z = B sin(nt)
    return np.array([xc - A, 600.0, 0.0, 0.0, 2 * A * N - 1.5 * N * xc, B * N])


P0 = np.diag([5.0, 20.0, 5.0, 5e-3, 5e-3, 5e-3]) ** 2


def test_adaptive_matches_dense_grid_with_ten_times_fewer_evaluations():
    fn = cw_ellipsoid_distance_fn(_ei_drift_state(), P0, N)
    horizon = ORBITS * CHIEF.period_s
    dense_n = ORBITS * STEPS_PER_ORBIT
    dense = fn(np.linspace(0, horizon, dense_n)).min()
    truth = fn(np.linspace(0, horizon, 20 * dense_n)).min()
    res = adaptive_min_distance(fn, horizon, CHIEF.period_s, STEPS_PER_ORBIT, scale_m=5.0)
    assert truth < 150.0  # the drift brings the ellipsoid close: a meaningful minimum
    assert res.min_distance_m == pytest.approx(truth, abs=DIST_TOL_M)
    assert res.min_distance_m <= dense + DIST_TOL_M
    assert res.evaluations * 10 <= dense_n
    assert fn(np.array([res.tau_min_s]))[0] == pytest.approx(res.min_distance_m, abs=1e-9)


def test_step_grows_with_kappa_and_is_bounded():
    calls = []

    def far(tau):
        calls.append(tau[0])
        return np.full(tau.shape, 1e6)

    res = adaptive_min_distance(far, 1000.0, 100.0, steps_per_orbit=10, kappa_max=4.0)
    steps = np.diff(calls[: res.coarse_evaluations])
    # nominal step t_O / n_sO = 10 s, kappa saturates at 4 -> 40 s steps (last one clipped)
    np.testing.assert_allclose(steps[:-1], 40.0)
    assert 0 < steps[-1] <= 40.0


def test_bad_settings_raise():
    with pytest.raises(ConfigError, match="kappa_min"):
        adaptive_min_distance(lambda t: t, 10.0, 10.0, kappa_min=2.0, kappa_max=1.0)
