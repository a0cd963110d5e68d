"""Indicators (Goggin eq. 1-2 in their corrected forms), the rigorous Pc upper bound, and the
screened whole-grid maximum vs brute-force pc_sphere over every grid point."""

import numpy as np
import pytest

from rvops.safety.indicators import (
    INDICATOR_NAMES,
    PC_FLOOR,
    evaluate_indicators,
    mahalanobis_distance,
    projection_distance,
)
from rvops.safety.pc_bounds import fisher_slab_bound, pc_upper_bound
from rvops.safety.probability import pc_sphere

# closed forms below are exact; only float rounding remains
CLOSED_FORM_RTOL = 1e-12
# pc_sphere's specified relative accuracy: the bound must not dip below Pc by more
BOUND_SLACK_REL = 1e-6


def _random_cov(rng, n, log_sigma_range=(-1.0, 1.0), cond_max=1e6):
    A = rng.normal(size=(n, 3, 3))
    Q, _ = np.linalg.qr(A)
    log_s = rng.uniform(*log_sigma_range, size=(n, 1))
    spread = rng.uniform(0, np.log10(cond_max) / 2, size=(n, 3)) * rng.uniform(0, 1, (n, 3))
    s = 10.0 ** (log_s - spread)
    return np.einsum("nij,nj,nkj->nik", Q, s**2, Q)


def test_projection_and_mahalanobis_closed_forms():
    mean = np.array([3.0, 4.0, 0.0])  # |rho| = 5, r = (0.6, 0.8, 0)
    cov = np.diag([4.0, 1.0, 9.0])
    # r^T C r = 0.36 * 4 + 0.64 * 1 = 2.08 -> D_p = 5 / sqrt(2.08)
    assert projection_distance(mean, cov) == pytest.approx(5 / np.sqrt(2.08), rel=CLOSED_FORM_RTOL)
    # rho^T C^-1 rho = 9 / 4 + 16 / 1 = 18.25
    assert mahalanobis_distance(mean, cov) == pytest.approx(np.sqrt(18.25), rel=CLOSED_FORM_RTOL)


def test_mahalanobis_matches_linalg_solve_on_random_covariances():
    rng = np.random.default_rng(1)
    cov = _random_cov(rng, 500, cond_max=1e6)
    mean = rng.normal(size=(500, 3)) * 3
    ref = np.sqrt(np.einsum("ni,ni->n", mean, np.linalg.solve(cov, mean[..., None])[..., 0]))
    np.testing.assert_allclose(mahalanobis_distance(mean, cov), ref, rtol=1e-6)


def test_upper_bound_is_rigorous_and_informative():
    rng = np.random.default_rng(7)
    n = 200
    cov = _random_cov(rng, n, (-2.0, 1.5), cond_max=1e8)
    sig = np.sqrt(np.trace(cov, axis1=1, axis2=2))
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    mean = direction * (rng.uniform(0, 40, (n, 1)) * sig[:, None])
    R = 10.0 ** rng.uniform(-1, 1, n)
    pc = np.array([pc_sphere(mean[i], cov[i], R[i]) for i in range(n)])
    ub = np.array([pc_upper_bound(mean[i], cov[i], R[i]) for i in range(n)])
    assert np.all(ub >= pc * (1 - BOUND_SLACK_REL))
    fisher = np.array([fisher_slab_bound(mean[i], cov[i], R[i]) for i in range(n)])
    assert np.all(fisher >= pc * (1 - BOUND_SLACK_REL))  # the cascade's first stage
    # informative: far away (Mahalanobis > 10 and mean beyond 3 R) the bound is tiny
    far = (mahalanobis_distance(mean, cov) > 10) & (np.linalg.norm(mean, axis=1) > 3 * R)
    assert far.sum() > 25
    assert np.median(ub[far]) < 1e-6


def _random_arcs(rng, B, G):
    t = np.linspace(0, 1, G)
    start = rng.normal(size=(B, 1, 3)) * 8
    vel = rng.normal(size=(B, 1, 3)) * 12
    means = start + vel * t[None, :, None]
    growth = (0.2 + 3 * t)[None, :, None, None]
    cov = _random_cov(rng, B, (-0.5, 0.2), cond_max=1e4)[:, None] * growth**2
    return means, np.broadcast_to(cov, (B, G, 3, 3)).copy()


def test_screened_grid_max_equals_brute_force():
    rng = np.random.default_rng(11)
    B, G, R = 6, 100, 1.5
    means, covs = _random_arcs(rng, B, G)
    res = evaluate_indicators(means, covs, R)
    brute = pc_sphere(means, covs, R)
    ref = brute.max(1)
    big = ref > PC_FLOOR
    np.testing.assert_allclose(res.pc_max[big], ref[big], rtol=1e-12)
    assert np.all(res.pc_max[~big] <= PC_FLOOR)
    np.testing.assert_allclose(brute[np.arange(B), res.pc_max_idx][big], ref[big], rtol=1e-12)
    assert res.pc_evaluations < B * G  # the screening actually skipped points
    assert set(res.pc_max_indicator) <= set(range(len(INDICATOR_NAMES)))


def test_indicator_instants_and_names_on_a_straight_pass():
    """A straight in-plane pass with a covariance isotropic in that plane: all three indicators and
    the max Pc sit at the closest approach."""
    G = 101
    t = np.linspace(-1, 1, G)
    means = np.stack([t * 10, 0.3 + 0 * t, 0 * t], -1)[None]
    covs = np.broadcast_to(np.diag([0.2, 0.2, 0.1]), (1, G, 3, 3)).copy()
    res = evaluate_indicators(means, covs, 1.0)
    assert (
        res.projection_distance_idx[0] == res.mahalanobis_distance_idx[0] == res.pc_mad_idx[0] == 50
    )
    assert res.pc_max_idx[0] == 50
    assert INDICATOR_NAMES[res.pc_max_indicator[0]] == "projection"
    assert res.pc_max[0] == pytest.approx(pc_sphere(means[0, 50], covs[0, 50], 1.0), rel=1e-14)


def test_mad_from_invariants_equals_pc_mad_in_principal_axes():
    from rvops.safety.indicators import mad_pc
    from rvops.safety.probability import pc_mad

    rng = np.random.default_rng(4)
    cov = _random_cov(rng, 300, (-1.0, 1.0), cond_max=1e4)
    mean = rng.normal(size=(300, 3)) * 2
    ref = pc_mad(mean, cov, 1.0)
    np.testing.assert_allclose(mad_pc(mean, cov, 1.0), ref, rtol=1e-8, atol=1e-14)


# the whole-grid check's floor as AssessmentConfig derives it (1e-3 x the 1e-5 threshold)
FLOOR = 1e-8


def test_grid_max_with_floor_is_exact_above_and_bounded_below():
    """grid_max_pc with a floor: exact (vs brute force) where the grid max exceeds the floor,
    else the reported value and the brute-force max lie below the rigorous ``upper`` <= floor;
    with ``stop`` it decides "max >= stop" exactly."""
    from rvops.safety.indicators import GRID_CHECK_RTOL, Arc, grid_max_pc

    rng = np.random.default_rng(12)
    B, G, R = 24, 60, 2.0
    means, covs = _random_arcs(rng, B, G)
    means = means * rng.uniform(0.05, 1.0, (B, 1, 1))  # spread the Pc over many decades
    brute = pc_sphere(means, covs, R).max(1)
    assert (brute > FLOOR).sum() >= 4  # both sides of the floor are exercised
    assert ((brute < FLOOR) & (brute > PC_FLOOR)).sum() >= 3
    arc = Arc.from_covs(means, covs)
    pc0, idx0 = pc_sphere(means[:, 0], covs[:, 0], R), np.zeros(B, int)  # grid point 0 as start
    pc, idx, upper, _ = grid_max_pc(arc, R, pc0, idx0, floor=FLOOR)
    big = brute > FLOOR
    # exact to pc_sphere's own accuracy: the check does not refine by less than GRID_CHECK_RTOL
    assert np.all(pc[big] <= brute[big] * (1 + 1e-12))
    assert np.all(pc[big] * (1 + GRID_CHECK_RTOL) >= brute[big] * (1 - 1e-12))
    assert np.all(upper[big] >= brute[big] * (1 - 1e-12))
    np.testing.assert_allclose(upper[big], brute[big], rtol=2 * GRID_CHECK_RTOL)
    assert np.all(pc[~big] <= brute[~big] * (1 + 1e-12))
    assert np.all(brute[~big] <= upper[~big] * (1 + BOUND_SLACK_REL))
    assert np.all(upper[~big] <= FLOOR)
    thr = np.median(brute)
    pc_s, *_ = grid_max_pc(arc, R, pc0, idx0, floor=thr * (1 - 1e-12), stop=np.full(B, thr))
    np.testing.assert_array_equal(pc_s >= thr, brute >= thr)
