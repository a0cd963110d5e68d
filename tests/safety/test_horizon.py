"""Horizon (any-time) probability: MC over the CW grid with chord detection vs an independent
brute-force MC on a ten-times finer grid built from the matrix exponential."""

import numpy as np
import pytest
from scipy.linalg import expm

from rvops.bodies import MARS, ChiefOrbit
from rvops.dynamics.cw import cw_matrix, radial_hop_dv
from rvops.errors import ConfigError
from rvops.safety.horizon import entered_sphere, horizon_probability
from rvops.safety.predictor import prediction_grid
from rvops.safety.probability import pc_sphere

CHIEF = ChiefOrbit.circular(MARS, 480e3)
N_RAD_S = CHIEF.mean_motion_rad_s
SAMPLES = 4000
# two independent binomial estimates: |p1 - p2| <= 4 sqrt(se1^2 + se2^2)
N_SE = 4.0


def _fine_reference(x, P, radius_m, horizon_s, points, samples, seed):
    rng = np.random.default_rng(seed)
    tau = np.linspace(0, horizon_s, points)
    phi = np.stack([expm(cw_matrix(N_RAD_S) * t)[:3] for t in tau])
    s = rng.multivariate_normal(x, P, samples)
    pos = np.einsum("gij,sj->sgi", phi, s)
    p = (np.linalg.norm(pos, axis=2) <= radius_m).any(1).mean()
    return p, np.sqrt(p * (1 - p) / samples)


def test_horizon_probability_matches_fine_grid_reference():
    x = np.array([0.0, 15.0, 0.0, radial_hop_dv(-12.0, N_RAD_S), 0.0, 0.0])
    P = np.diag([0.1, 0.1, 0.1, 5e-5, 5e-5, 5e-5]) ** 2
    grid = prediction_grid(CHIEF, 0.75, 60)  # coarse: the chord test has to do the work
    p, se = horizon_probability(x, P, grid, 2.0, SAMPLES, 1)
    ref, ref_se = _fine_reference(x, P, 2.0, grid.tau_s[-1], 800, SAMPLES, 2)
    assert 0.05 < ref < 0.95  # a case where the estimate is informative
    assert abs(p[0] - ref) <= N_SE * np.hypot(se[0], ref_se)
    # union over time >= any single instant
    from rvops.safety.predictor import predict_cw

    m, c = predict_cw(x[None], P[None], prediction_grid(CHIEF, 0.75, 500))
    assert p[0] + N_SE * se[0] >= pc_sphere(m[0, :, :3], c[0], 2.0).max()


def test_chord_detects_an_entry_between_grid_points():
    track = np.array([[[-10.0, 0.5, 0.0], [10.0, 0.5, 0.0]]])
    assert entered_sphere(track, 1.0)[0]
    assert not entered_sphere(track, 0.4)[0]


def test_same_seed_same_result_and_bad_samples():
    x = np.array([0.0, 15.0, 0.0, radial_hop_dv(-12.0, N_RAD_S), 0.0, 0.0])
    P = np.diag([0.1] * 3 + [5e-5] * 3) ** 2
    grid = prediction_grid(CHIEF, 0.75, 60)
    a = horizon_probability(x, P, grid, 2.0, 500, 9)
    b = horizon_probability(x, P, grid, 2.0, 500, 9)
    assert a[0][0] == b[0][0]
    with pytest.raises(ConfigError, match="n_samples"):
        horizon_probability(x, P, grid, 2.0, 0, 9)
