"""The two-body ("kepler") free-drift prediction: equal to HCW on a circular chief, and to the
relative STM about the chief's own state at each epoch on an eccentric one."""

import numpy as np

from rvops.bodies import EARTH, ChiefOrbit
from rvops.dynamics.kepler import chief_two_body_state, kepler_relative_stm
from rvops.safety.predictor import predict, prediction_grid

X = np.array([[1.0, 40.0, -2.0, 0.01, -0.002, 0.003], [-3.0, 10.0, 0.5, 0.0, 0.001, -0.001]])
P = np.stack([np.diag([0.1, 0.5, 0.1, 1e-4, 1e-4, 1e-4]) ** 2] * 2)


def test_kepler_prediction_is_hcw_on_a_circular_chief():
    chief = ChiefOrbit.circular(EARTH, 500e3, 0.5)
    grid = prediction_grid(chief, 1.0, 50)
    t0 = np.array([0.0, 1234.0])
    m_k, c_k = predict(t0, X, P, chief, grid, "kepler")
    m_c, c_c = predict(t0, X, P, chief, grid, "cw")
    np.testing.assert_allclose(m_k, m_c, rtol=0, atol=1e-8 * np.abs(m_c).max())
    np.testing.assert_allclose(c_k, c_c, rtol=0, atol=1e-8 * np.abs(c_c).max())


def test_kepler_prediction_uses_each_epochs_chief_state():
    chief = ChiefOrbit(EARTH, 8.0e6, 0.2, 0.7, 0.1, 0.4, 1.0)
    grid = prediction_grid(chief, 0.5, 20)
    t0 = np.array([100.0, 3000.0])
    means, covs = predict(t0, X, P, chief, grid, "kepler")
    for b in range(2):
        phi = kepler_relative_stm(EARTH.mu_m3_s2, chief_two_body_state(chief, t0[b]), grid.tau_s)
        np.testing.assert_allclose(means[b], phi @ X[b], rtol=1e-12, atol=1e-12)
        expected = phi[:, :3] @ P[b] @ np.swapaxes(phi[:, :3], -1, -2)
        np.testing.assert_allclose(covs[b], expected, rtol=1e-10, atol=1e-14)
