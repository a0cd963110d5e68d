"""Free-drift predictor: CW means/covariances vs an independent Monte Carlo of the HCW ODE
(matrix exponential of the system matrix, not the closed-form STM), batch consistency, and
the unscented re-evaluation vs the nonlinear integrator (orbit.py)."""

import numpy as np
import pytest
from scipy.linalg import expm

from rvops.bodies import EARTH, MARS, ChiefOrbit
from rvops.dynamics.cw import cw_matrix
from rvops.dynamics.orbit import propagate_relative
from rvops.errors import ConfigError
from rvops.linalg import sigma_points, sigma_weights
from rvops.safety.predictor import (
    predict,
    predict_cw,
    prediction_grid,
    unscented_positions_epochs,
    unscented_states,
)

MC_SAMPLES = 20_000
# Sample mean error is sigma / sqrt(S); 5 standard errors leaves a 1e-6 false-alarm rate.
MEAN_TOL_SE = 5.0
# Sample covariance entries have relative standard error ~ sqrt(2 / S) = 1 %; allow 5 %.
COV_REL_TOL = 0.05
# CW vs nonlinear two-body at ~50 m: the second-order semi-major-axis offset
# delta_a ~ a (rho / a)^2 ~ 0.7 mm drifts 3 pi delta_a ~ 6 mm in-track per rev; 3 cm still
# catches a wrong frame, sign or time origin (those give metres).
UT_VS_CW_POS_TOL_M = 3e-2
UT_VS_CW_COV_REL_TOL = 1e-3

CHIEF = ChiefOrbit.circular(MARS, 480e3)
X0 = np.array([1.0, 50.0, -2.0, 0.002, -0.001, 0.0015])
P0 = np.diag([0.1, 0.2, 0.1, 1e-4, 2e-4, 1e-4]) ** 2
P0[0, 4] = P0[4, 0] = 0.3 * 0.1 * 2e-4


def unscented_positions(*args, **kwargs):
    """The position block of ``unscented_states``."""
    m, c = unscented_states(*args, **kwargs)
    return m[:, :3], c[:, :3, :3]


def test_cw_prediction_matches_independent_monte_carlo():
    grid = prediction_grid(CHIEF, 1.0, 7)
    means, covs = predict_cw(X0[None], P0[None], grid)
    rng = np.random.default_rng(3)
    samples = rng.multivariate_normal(X0, P0, MC_SAMPLES)
    A = cw_matrix(CHIEF.mean_motion_rad_s)
    for g, tau in enumerate(grid.tau_s):
        pos = samples @ expm(A * tau)[:3].T
        mc_mean, mc_cov = pos.mean(0), np.cov(pos.T)
        se = np.sqrt(np.diag(mc_cov) / MC_SAMPLES)
        assert np.all(np.abs(means[0, g, :3] - mc_mean) <= MEAN_TOL_SE * se)
        scale = np.sqrt(np.outer(np.diag(mc_cov), np.diag(mc_cov)))
        assert np.all(np.abs(covs[0, g] - mc_cov) <= COV_REL_TOL * scale)


def test_batched_prediction_equals_per_epoch_calls():
    rng = np.random.default_rng(0)
    x = X0 + rng.normal(size=(4, 6)) * [1, 1, 1, 1e-3, 1e-3, 1e-3]
    P = np.stack([P0 * s for s in (1.0, 2.0, 0.5, 3.0)])
    grid = prediction_grid(CHIEF, 8.0, 50)
    m, c = predict(np.zeros(4), x, P, CHIEF, grid, "cw")
    for b in range(4):
        mb, cb = predict_cw(x[b : b + 1], P[b : b + 1], grid)
        np.testing.assert_allclose(m[b], mb[0], rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(c[b], cb[0], rtol=1e-12, atol=1e-18)
    assert grid.tau_s[-1] == pytest.approx(8.0 * CHIEF.period_s)


def test_grid_is_cached_per_configuration():
    assert prediction_grid(CHIEF, 1.0, 1000) is prediction_grid(CHIEF, 1.0, 1000)


def test_roe_model_agrees_with_cw_on_a_circular_unperturbed_case():
    """Without J2 and drag the ROE solution is the HCW solution (D'Amico 2010): same means."""
    from rvops.dynamics.roe import roe_predict

    chief = ChiefOrbit.circular(EARTH, 400e3, i_rad=0.3)
    grid = prediction_grid(chief, 1.0, 20)
    x = np.array([5.0, -200.0, 3.0, 0.01, -0.0114, 0.02])
    m_cw, _ = predict_cw(x[None], P0[None], grid)
    m_roe, _ = roe_predict(x, P0, chief, grid.tau_s, 0.0, j2=False)
    np.testing.assert_allclose(m_roe[:, :3], m_cw[0, :, :3], atol=0.05)


def test_sigma_points_reproduce_mean_and_covariance():
    lam, w, _ = sigma_weights(6, 1.0, 0.0, 0.0)  # the UT re-evaluation's weights
    chi = sigma_points(X0, P0, lam)
    np.testing.assert_allclose(w @ chi, X0, atol=1e-15)
    d = chi - X0
    np.testing.assert_allclose(np.einsum("s,si,sj->ij", w, d, d), P0, rtol=1e-12, atol=1e-20)


def test_unscented_reevaluation_matches_cw_without_j2():
    tau = np.array([0.25, 0.5, 1.0]) * CHIEF.period_s
    m, c = unscented_positions(0.0, X0, P0, CHIEF, tau, j2=False)
    grid = prediction_grid(CHIEF, 1.0, 5)  # 0, 1/4, 1/2, 3/4, 1 rev
    m_cw, c_cw = predict_cw(X0[None], P0[None], grid)
    sel = [1, 2, 4]
    np.testing.assert_allclose(m, m_cw[0, sel, :3], atol=UT_VS_CW_POS_TOL_M)
    scale = np.sqrt(np.einsum("kii,kjj->kij", c_cw[0, sel], c_cw[0, sel]))
    assert np.all(np.abs(c - c_cw[0, sel]) <= UT_VS_CW_COV_REL_TOL * scale)


def test_unscented_reevaluation_with_j2_matches_monte_carlo_through_orbit_py():
    """UT (13 sigma points) vs 400 samples through the same nonlinear J2 integrator."""
    S = 400
    tau = np.array([0.5 * CHIEF.period_s])
    m, c = unscented_positions(100.0, X0, P0, CHIEF, tau, j2=True)
    rng = np.random.default_rng(5)
    samples = rng.multivariate_normal(X0, P0, S)
    out = propagate_relative(CHIEF, samples, 100.0 + np.array([0.0, tau[0]]), j2=True, t0_s=100.0)
    pos = out[:, -1, :3]
    se = np.sqrt(np.diag(np.cov(pos.T)) / S)
    assert np.all(np.abs(m[0] - pos.mean(0)) <= MEAN_TOL_SE * se)
    # sample variances: relative standard error sqrt(2/S) = 7 %; 5 of them = 35 %
    np.testing.assert_allclose(np.diag(c[0]), np.diag(np.cov(pos.T)), rtol=5 * np.sqrt(2 / S))


def test_bad_grid_configuration_raises():
    with pytest.raises(ConfigError, match="horizon_revs"):
        prediction_grid(CHIEF, 0.0, 100)
    with pytest.raises(ConfigError, match="grid_points"):
        prediction_grid(CHIEF, 1.0, 1)
    with pytest.raises(ConfigError, match="unknown prediction model"):
        predict(np.zeros(1), X0[None], P0[None], CHIEF, prediction_grid(CHIEF, 1.0, 3), "sgp4")


def test_arc_layout_equals_full_covariances_from_matrix_exponential():
    """predict_cw_arc's single-GEMM covariance entries vs Phi P Phi^T with Phi = expm(A tau)
    (independent of cw_stm and of the weight matrix)."""
    from rvops.safety.invariants import COV_PAIRS
    from rvops.safety.predictor import predict_cw_arc

    grid = prediction_grid(CHIEF, 1.0, 9)
    x = np.stack([X0, 2 * X0])
    P = np.stack([P0, 3 * P0])
    means, cov6 = predict_cw_arc(x, P, grid)
    for g, tau in enumerate(grid.tau_s):
        phi = expm(cw_matrix(CHIEF.mean_motion_rad_s) * tau)
        for b in range(2):
            ref = phi[:3] @ P[b] @ phi[:3].T
            got = [cov6[b, p, g] for p in range(6)]
            want = [ref[i, j] for i, j in COV_PAIRS]
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
            np.testing.assert_allclose(means[b, g], phi[:3] @ x[b], rtol=1e-9, atol=1e-9)


def test_arc_layout_equals_predict_cw_for_random_covariances():
    """The per-entry products (only the nonzero weights kept) vs predict_cw's dense
    Phi_r P Phi_r^T on random full covariances: every dropped weight was an exact zero."""
    from rvops.safety.invariants import COV_PAIRS
    from rvops.safety.predictor import predict_cw, predict_cw_arc

    rng = np.random.default_rng(5)
    grid = prediction_grid(CHIEF, 1.3, 257)
    L = rng.normal(size=(7, 6, 6))
    P = L @ np.swapaxes(L, 1, 2) + 0.1 * np.eye(6)
    x = rng.normal(size=(7, 6)) * 30.0
    means, cov6 = predict_cw_arc(x, P, grid)
    ref_means, ref_cov = predict_cw(x, P, grid)
    assert sum(entries.size for entries, _ in grid.cov_blocks) == 42  # HCW: z decoupled
    np.testing.assert_allclose(means, ref_means[..., :3], rtol=1e-13, atol=1e-10)
    for p, (i, j) in enumerate(COV_PAIRS):
        scale = np.sqrt(ref_cov[..., i, i] * ref_cov[..., j, j])
        np.testing.assert_allclose(cov6[:, p], ref_cov[..., i, j], rtol=0, atol=1e-13 * scale.max())


# Several epochs in one stacked integration vs one integration per epoch: the same DOP853 at
# rtol 1e-12, only the step sequence differs (the error norm spans every epoch's states).
EPOCHS_VS_SINGLE_POS_TOL_M = 1e-6
EPOCHS_VS_SINGLE_COV_REL_TOL = 1e-6


def test_unscented_positions_of_several_epochs_equal_one_epoch_at_a_time():
    rng = np.random.default_rng(11)
    E = 5
    t0 = np.array([0.0, 100.0, 1234.5, 5000.0, 9000.0])
    x = X0 + rng.normal(size=(E, 6)) * [5.0, 20.0, 2.0, 0.01, 0.01, 0.005]
    P = np.stack([P0 * f for f in (1.0, 2.0, 0.5, 4.0, 1.5)])
    tau = np.array([0.1, 0.37, 0.5, 0.99]) * CHIEF.period_s
    m, c = unscented_positions_epochs(t0, x, P, CHIEF, tau, j2=True)
    assert m.shape == (E, 4, 3)
    assert c.shape == (E, 4, 3, 3)
    for e in range(E):
        m1, c1 = unscented_positions(t0[e], x[e], P[e], CHIEF, tau, j2=True)
        np.testing.assert_allclose(m[e], m1, rtol=0, atol=EPOCHS_VS_SINGLE_POS_TOL_M)
        scale = np.sqrt(np.einsum("kii,kjj->kij", c1, c1))
        assert np.all(np.abs(c[e] - c1) <= EPOCHS_VS_SINGLE_COV_REL_TOL * scale)
