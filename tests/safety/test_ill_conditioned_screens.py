"""The screens built on the closed-form 3x3 invariants stay rigorous for needle-shaped
covariances (km along-track, cm-dm transverse: angles-only navigation), where det C by plain
cofactor expansion loses every digit (relative error ~ eps (s1^2 / (s2 s3))^2).

Oracles: mpmath for M^2, an eigen-decomposition (numpy LAPACK) for the ellipsoid distance
(secular equation solved by scipy's brentq in the principal frame), the needle quadrature of
tests/_support/oracles.py for one Pc, and pc_sphere (checked against that quadrature on
needles) for the sweep."""

from __future__ import annotations

import mpmath
import numpy as np
from scipy import optimize
from scipy.spatial.transform import Rotation

from rvops.safety.ellipsoid import K_3SIGMA_3D as K
from rvops.safety.ellipsoid_bounds import ellipsoid_distance_bounds, min_ellipsoid_distance
from rvops.safety.indicators import Arc, grid_bounds, grid_max_pc
from rvops.safety.pc_bounds import fisher_slab_bound, pc_upper_bound
from rvops.safety.probability import pc_sphere
from tests._support.oracles import needle_quad_pc


def _needle(rng, sigmas):
    Q = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
    cov = Q @ np.diag(np.square(sigmas)) @ Q.T
    return 0.5 * (cov + cov.T)


def _m2_exact(mean, cov):
    """rho^T C^-1 rho of the stored doubles in 40-digit arithmetic (eigh loses eps
    lambda_max / lambda_min of it)."""
    with mpmath.workdps(40):
        m = mpmath.matrix(mean.tolist())
        return float((m.T * mpmath.lu_solve(mpmath.matrix(cov.tolist()), m))[0])


def _distance_eigh(point, cov, k):
    """Signed distance from ``point`` (relative to the centre) to {x: x^T C^-1 x = k}: nearest
    point x_i = a_i^2 y_i / (t + a_i^2) in the principal frame, t the root of
    sum (a_i y_i / (t + a_i^2))^2 = 1 (monotone on t > -min a_i^2)."""
    lam, vec = np.linalg.eigh(cov)
    a2 = k * lam
    y = vec.T @ point
    g = lambda t: np.sum((np.sqrt(a2) * y / (t + a2)) ** 2) - 1.0  # noqa: E731
    lo = -a2.min() * (1.0 - 1e-15)
    hi = np.sqrt(a2.max()) * np.linalg.norm(y) + 1.0
    t = optimize.brentq(g, lo, hi, xtol=1e-300, rtol=1e-15, maxiter=500) if g(lo) > 0 else lo
    x = a2 * y / (t + a2)
    return float(np.linalg.norm(x - y) * np.sign(t))


def test_grid_check_keeps_the_needle_maximum():
    # sigmas 0.136, 0.139, 3070 m, R = 1 m, 10 sigma off the axis: plain cofactors put the Pc
    # bound 100x below Pc (det rounded negative)
    rng = np.random.default_rng(19)
    cov1 = _needle(rng, (0.136, 0.139, 3070.0))
    lam, vec = np.linalg.eigh(cov1)
    mean1 = vec @ np.array([-0.2, 1.35, 0.1])
    truth = needle_quad_pc(mean1, cov1, 1.0, epsrel=1e-9)
    assert truth > 1e-8
    assert pc_upper_bound(mean1, cov1, 1.0) >= truth
    assert fisher_slab_bound(mean1, cov1, 1.0) >= truth
    mean0, cov0 = np.array([3.6, 0.0, 0.0]), 0.25 * np.eye(3)  # an ordinary point, Pc << truth
    p0 = float(pc_sphere(mean0, cov0, 1.0))
    assert p0 < 0.5 * truth
    arc = Arc.from_covs(np.array([[mean0, mean1]]), np.array([[cov0, cov1]]))
    pc, idx, upper, _ = grid_max_pc(arc, 1.0, [p0], [0], floor=1e-15)
    assert idx[0] == 1
    np.testing.assert_allclose(pc[0], truth, rtol=1e-5)
    assert upper[0] >= truth


def test_pc_bounds_stay_above_pc_on_rotated_needles():
    rng = np.random.default_rng(20261218)
    n = 160
    means, covs, radii = [], [], []
    for _ in range(n):
        s3 = 10 ** rng.uniform(-2.5, 0.0)
        ratio = 10 ** rng.uniform(3.0, 6.0)
        s2 = s3 * 10 ** rng.uniform(0.0, 1.0)
        cov = _needle(rng, (s3, s2, s3 * ratio))
        lam, vec = np.linalg.eigh(cov)
        R = s2 * 10 ** rng.uniform(0.3, 1.5)
        y = rng.normal(size=3) * np.sqrt(lam) * np.array([1.5, 1.5, 0.5])
        means.append(vec @ y)
        covs.append(cov)
        radii.append(R)
    for mean, cov, R in zip(means, covs, radii):
        pc = float(pc_sphere(mean, cov, R))
        assert float(pc_upper_bound(mean, cov, R)) >= pc * (1.0 - 1e-7)
        assert float(fisher_slab_bound(mean, cov, R)) >= pc * (1.0 - 1e-7)
        arc = Arc.from_covs(mean[None, None], cov[None, None])
        assert float(grid_bounds(arc, R, np.array([0.0]))[0, 0]) >= pc * (1.0 - 1e-7)


def test_min_ellipsoid_distance_on_needle_arcs():
    rng = np.random.default_rng(2)
    G = 41
    for _ in range(16):
        lr = rng.uniform(2.5, 4.5)
        s3 = 10 ** rng.uniform(-2.0, 1.0)
        cov = _needle(rng, (s3, s3 * 10 ** rng.uniform(0.0, lr), s3 * 10**lr))
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        surface = np.sqrt(K / (u @ np.linalg.solve(cov, u)))
        # near the surface of a long ellipsoid: |rho| >> |d|, where M^2's error matters most
        mean = u * surface * (1.0 + 10 ** rng.uniform(-5.0, -1.0))
        t = np.linspace(-1.0, 1.0, G)[:, None]
        side = np.cross(mean, rng.normal(size=3))
        side /= np.linalg.norm(side)
        scale = np.linalg.norm(mean)
        means = mean * (1.0 + 0.2 * t * t) + 0.02 * scale * t * side
        exact = np.array([_distance_eigh(-m, cov, K) for m in means])
        arc = Arc.from_covs(means[None], np.broadcast_to(cov, (1, G, 3, 3)))
        dmin, idx, hit = min_ellipsoid_distance(arc, K, 1.0)
        assert np.isfinite(dmin[0])
        tol = 1e-7 * (np.abs(exact).max() + np.sqrt(K * np.trace(cov)))
        assert abs(dmin[0] - exact.min()) <= tol
        assert abs(exact[idx[0]] - exact.min()) <= tol
        lower, upper, _ = ellipsoid_distance_bounds(-means, cov, K)
        assert np.all(lower <= exact + tol)
        assert np.all(upper >= exact - tol)


def test_hit_flag_matches_exact_m2_on_needles():
    rng = np.random.default_rng(11)
    n = 400
    means, covs, m2 = [], [], []
    while len(means) < n:
        s3 = 10 ** rng.uniform(-3.0, 1.0)
        lr = rng.uniform(4.0, 6.0)
        cov = _needle(rng, (s3 * 10**lr, s3 * 10 ** (rng.uniform() * 2.0), s3))
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        mean = u * np.sqrt(K / (u @ np.linalg.solve(cov, u))) * 10 ** rng.uniform(-0.5, 0.5)
        exact = _m2_exact(mean, cov)
        if abs(exact / K - 1.0) < 1e-9:
            continue
        means.append(mean)
        covs.append(cov)
        m2.append(exact)
    arc = Arc.from_covs(np.array(means)[:, None], np.array(covs)[:, None])
    dmin, _, hit = min_ellipsoid_distance(arc, K, 1.0)
    np.testing.assert_array_equal(hit, np.array(m2) <= K)
    assert np.all(np.isfinite(dmin))
    np.testing.assert_allclose(arc.scan(1.0, K).mahalanobis2[:, 0], m2, rtol=1e-7)
