"""The fused arc scan (numba) against the numpy reference implementations it fuses.

The numpy functions (``ArcInvariants``, ``projection_from``, ``mad_from``,
``ellipsoid_bounds_from``, the stage-0 grid bound) are themselves tested against independent
references in test_indicators.py / test_assess.py; here the compiled loop must give the same
numbers, including at the degenerate points (zero mean, singular and zero covariances).
"""

from __future__ import annotations

import numpy as np
import pytest

from rvops.safety.arc_scan import (
    mad_pc_from_t,
    scan_arc,
    supporting_planes_at,
)
from rvops.safety.eberly import ellipsoid_distance_at
from rvops.safety.ellipsoid import K_3SIGMA_3D, ellipsoid_distance
from rvops.safety.ellipsoid_bounds import ellipsoid_bounds_from, supporting_planes
from rvops.safety.indicators import (
    Arc,
    grid_bounds,
    grid_bounds_reference,
    mad_from,
    projection_from,
)
from rvops.safety.invariants import ArcInvariants
from rvops.safety.pc.hermite import HERMITE_RULES
from rvops.safety.pc.kernels import hermite_expectation
from rvops.safety.pc.quadrature import interval_mass
from rvops.safety.pc_bounds import BOUND_INFLATION

# Same formulas in a different evaluation order (fused scalar code vs whole-array temporaries,
# cbrt via pow): agreement to a few ulps of the operands, relative.
REL = 1e-11
K = K_3SIGMA_3D


def hermite_expectation_numpy(m: np.ndarray, s: np.ndarray, r: np.ndarray, rule) -> np.ndarray:
    """E[D1(sqrt(r^2 - x0^2 - x1^2))] over independent x0, x1 by a tensor Gauss-Hermite rule;
    D1(h) = P(|x2| <= h) in closed form (principal frame: the three axes are independent).
    The numpy form of the compiled ``kernels.hermite_expectation``."""
    z, w = rule
    x0 = m[:, 0, None] + s[:, 0, None] * z
    x1 = m[:, 1, None] + s[:, 1, None] * z
    h = np.sqrt(np.maximum(r[:, None, None] ** 2 - x0[:, :, None] ** 2 - x1[:, None, :] ** 2, 0.0))
    d1 = interval_mass(m[:, 2, None, None], s[:, 2, None, None], h)
    return np.einsum("i,j,bij->b", w, w, d1)


def _random_arc(rng, B=7, G=300):
    means = rng.normal(0, 1, (B, G, 3)) * 10 ** rng.uniform(-2, 3, (B, G, 1))
    L = rng.normal(size=(B, G, 3, 3)) * 10 ** rng.uniform(-3, 2, (B, G, 1, 1))
    covs = L @ np.swapaxes(L, -1, -2)
    # degenerate points: zero mean, rank-1 and rank-0 covariances, a huge condition number
    means[0, :5] = 0.0
    v = rng.normal(size=3)
    covs[1, :5] = np.outer(v, v)
    covs[2, :5] = 0.0
    covs[3, :5] = np.diag([1e-8, 1.0, 1e4])
    return Arc.from_covs(means, covs)


def _same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    assert np.array_equal(np.isnan(a), np.isnan(b))
    assert np.array_equal(np.isinf(a), np.isinf(b))
    ok = np.isfinite(a)
    np.testing.assert_allclose(a[ok], b[ok], rtol=REL, atol=1e-300)


@pytest.mark.parametrize("radius", [0.5, 2.0, 50.0])
def test_scan_matches_numpy_reference(radius):
    arc = _random_arc(np.random.default_rng(int(radius * 10)))
    inv = ArcInvariants.build(arc.means, *(arc.cov6[:, k] for k in range(6)))
    with np.errstate(all="ignore"):
        scan = scan_arc(arc.means, arc.cov6, radius, K, BOUND_INFLATION)
        _same(scan.projection, projection_from(inv))
        _same(scan.mahalanobis2, inv.M2)
        _same(mad_pc_from_t(scan.mad_t), mad_from(inv, radius))
        _same(scan.range_m, np.sqrt(inv.rho2))
        lower, upper, _ = ellipsoid_bounds_from(inv, K)
        _same(scan.ellipsoid_lower, lower)
        _same(scan.ellipsoid_upper, upper)
        M = np.sqrt(inv.M2)
        z = M - radius * inv.wn / M
        fac = inv.pc_factor()  # inf: the invariants are not trusted, no bound
        usable = np.isfinite(fac)
        bound = np.where(z > 0, 0.5 * np.exp(-0.5 * z * z), 1.0) * BOUND_INFLATION
        bound = np.where(usable, bound * np.where(usable, fac, 1.0) + 1e-300, 1.0 + 1e-9)
        _same(scan.pc_bound, np.where(np.isfinite(bound), bound, 1.0))


def test_scan_on_strided_views_and_empty_arcs():
    # predictor returns means as a view of (B, G, 6); the scan must read strided input
    rng = np.random.default_rng(3)
    arc = _random_arc(rng, B=5, G=50)
    six = np.concatenate([arc.means, np.zeros_like(arc.means)], axis=-1)
    strided = scan_arc(six[..., :3], arc.cov6, 2.0, K, BOUND_INFLATION)
    dense = scan_arc(np.ascontiguousarray(arc.means), arc.cov6, 2.0, K, BOUND_INFLATION)
    np.testing.assert_array_equal(strided.mad_t, dense.mad_t)
    empty = scan_arc(np.zeros((0, 10, 3)), np.zeros((0, 6, 10)), 2.0, K, BOUND_INFLATION)
    assert empty.mad_t.shape == (0, 10)


def test_arc_scan_cache_follows_radius_and_k():
    arc = _random_arc(np.random.default_rng(4), B=5, G=20)
    first = arc.scan(2.0, K, with_bound=True)
    assert arc.scan(2.0) is first  # indicator callers do not care about k
    assert arc.scan(3.0) is not first
    assert arc.scan(3.0, 9.0).k == 9.0


def test_supporting_planes_at_matches_numpy_reference():
    arc = _random_arc(np.random.default_rng(9))
    B, G = arc.shape
    bi, gi = np.nonzero(np.random.default_rng(1).random((B, G)) < 0.3)
    bi, gi = (
        np.r_[bi, np.arange(5) * 0 + 1, np.zeros(5, int)],
        np.r_[gi, np.arange(5), np.arange(5)],
    )
    with np.errstate(all="ignore"):
        ref = supporting_planes(ArcInvariants.of(arc.mean_at(bi, gi), arc.cov_at(bi, gi)), K)
        _same(supporting_planes_at(arc.means, arc.cov6, bi, gi, K), ref)


def test_compiled_eberly_matches_ellipsoid_distance():
    # Same algorithm as ellipsoid.ellipsoid_distance (itself tested against brute-force
    # minimisation over the surface in test_ellipsoid.py), compiled; eigenvectors may differ by
    # sign or within coincident eigenvalues, the distance may not.
    arc = _random_arc(np.random.default_rng(12))
    B, G = arc.shape
    bi, gi = np.nonzero(np.random.default_rng(2).random((B, G)) < 0.2)
    bi = np.r_[bi, np.zeros(5, int), np.ones(5, int), np.full(5, 2), np.full(5, 3)]
    gi = np.r_[gi, np.arange(5), np.arange(5), np.arange(5), np.arange(5)]  # degenerate points
    means, covs = arc.mean_at(bi, gi), arc.cov_at(bi, gi)
    ref = ellipsoid_distance(np.zeros(3), means, covs, K)
    got = ellipsoid_distance_at(arc.means, arc.cov6, bi, gi, K)
    scale = np.maximum(np.linalg.norm(means, axis=1), np.sqrt(K * np.trace(covs, axis1=1, axis2=2)))
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12 * scale.max())
    assert np.array_equal(np.sign(got), np.sign(ref))


def test_compiled_hermite_expectation_matches_numpy_reference():
    rng = np.random.default_rng(21)
    n = 300
    s = np.sort(10 ** rng.uniform(-3, 2, (n, 3)), axis=1)
    s[:5, 2] = 0.0  # a point-mass long axis (indicator D1)
    m = rng.normal(0, 1, (n, 3)) * s * 3
    r = 10 ** rng.uniform(-1, 1, n)
    for rule in HERMITE_RULES:
        with np.errstate(all="ignore"):
            ref = hermite_expectation_numpy(m, s, r, rule)
        got = hermite_expectation(m, s, r, *rule)
        np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-300)


def test_scan_without_the_bound_is_recomputed_when_the_grid_check_needs_it():
    arc = _random_arc(np.random.default_rng(5), B=5, G=20)
    light = arc.scan(2.0, K)
    assert light.pc_bound is None
    full = arc.scan(2.0, with_bound=True)
    assert full.pc_bound is not None
    assert full.k == K
    np.testing.assert_array_equal(full.mad_t, light.mad_t)


@pytest.mark.parametrize("radius", [0.5, 2.0, 50.0])
def test_compiled_bound_cascade_matches_numpy_reference(radius):
    """grid_bounds (stages 1-2 compiled) against grid_bounds_reference (pc_bounds in numpy)
    on random arcs with degenerate points, at thresholds that send points to every stage."""
    arc = _random_arc(np.random.default_rng(int(radius * 7)))
    for above in (1e-12, 1e-4, 0.3):
        level = np.full(arc.shape[0], above)
        with np.errstate(all="ignore"):
            got, ref = grid_bounds(arc, radius, level), grid_bounds_reference(arc, radius, level)
        # the slab differences cancel: agreement well inside BOUND_INFLATION - 1 = 1e-9
        assert np.array_equal(np.isnan(got), np.isnan(ref))
        ok = np.isfinite(ref)
        np.testing.assert_allclose(got[ok], ref[ok], rtol=1e-10, atol=1e-300)
        assert (ref < 1.0).sum() > 0.1 * ref.size  # the stages ran (not all clipped at 1)
