"""Collision probability: pc_sphere against closed forms, scipy ncx2, gx2 Ruben, adaptive
nested / polar / needle quadratures, Gauss-Hermite and Monte Carlo; the fast exits' bounds and
their agreement with the full quadrature across the thresholds; batched == scalar; MAD's
agreement and breakdown; MC and box estimates."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import roots_hermitenorm
from scipy.stats import ncx2, norm

from rvops.errors import CovarianceError, InputError
from rvops.safety.pc.exits import (
    CERTAIN_BOUND,
    NEGLIGIBLE_BOUND,
    chi2_3_sf,
    mahalanobis_gap_squared,
)
from rvops.safety.pc.hermite import HERMITE_MARGIN_SIGMAS, transverse_hermite
from rvops.safety.pc.needle import needle_hermite, needle_split
from rvops.safety.pc.quadrature import principal
from rvops.safety.pc.sphere import full_quadrature
from rvops.safety.probability import (
    pc_box,
    pc_mad,
    pc_monte_carlo,
    pc_sphere,
)
from tests._support.oracles import (
    isotropic_pc,
    needle_quad_pc,
    nested_quad_pc,
    polar_quad_pc,
    ruben_pc,
)

# pc_sphere's specification: relative error <= 1e-6 where Pc >= 1e-12, absolute <= 1e-15 below.
REL_TOL = 1e-6
ABS_TOL_TINY = 1e-15
TINY = 1e-12
# pc-references.md gives 13 significant digits.
TABLE_REL_TOL = 1e-11
# ncx2 (Ding/series in scipy) is itself good to ~1e-9 relative in the moderate range used here.
NCX2_REL_TOL = 1e-6
# Log-space comparison for tiny P (1e-20 .. 1e-90): relative 1e-6 in P = 1e-6 in log P / log P.
LOG_REL_TOL = 1e-6
# Monte Carlo agreement: 4 standard errors (computed from the predicted P).
MC_SIGMAS = 4.0
# MAD is an approximation: within 5 % of the accurate Pc for near-isotropic covariances, means
# within 3 sigma (measured worst 3.6 %).
MAD_ISOTROPIC_REL = 0.05
# The polar and nested oracles are both adaptive (epsrel 1e-11); they agree to ~1e-13 on the
# cases where both are well resolved.
ORACLE_AGREEMENT = 1e-9
# Batched vs scalar: same rules, only summation order of zero-padded pieces may differ.
BATCH_SCALAR_REL = 1e-12


def _check(value, ref):
    value, ref = np.asarray(value, float), np.asarray(ref, float)
    big = ref >= TINY
    rel = np.abs(value - ref) / np.where(big, ref, 1.0)
    assert np.all(np.where(big, rel <= REL_TOL, np.abs(value - ref) <= ABS_TOL_TINY)), (
        f"worst rel {np.max(np.where(big, rel, 0.0)):.3g}, worst abs tiny {np.max(np.where(big, 0.0, np.abs(value - ref))):.3g}"
    )


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.diag(r))


@pytest.mark.parametrize(
    ("sigma", "d", "radius", "expected"),
    [
        (1, 0, 1, 1.987480430988e-01),
        (1, 0, 2, 7.385358700509e-01),
        (1, 3, 1, 4.766081943872e-03),
        (10, 20, 5, 4.602888356920e-03),
        (100, 50, 10, 2.340658165549e-04),
    ],
)
def test_reference_table(sigma, d, radius, expected):
    # Table "Isotropic closed form" of the project note pc-references.md; mean along a
    # skew direction so the frame logic is exercised.
    u = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
    p = pc_sphere(d * u, sigma**2 * np.eye(3), radius)
    assert abs(p / expected - 1) <= TABLE_REL_TOL * 10  # table rounded to 13 digits


def test_isotropic_against_closed_form_all_regimes():
    # sigma in [1e-3 R, 1e3 R], means up to 40 sigma outside the sphere, random directions.
    rng = np.random.default_rng(11)
    n = 300
    sigma = 10 ** rng.uniform(-3, 3, n)
    k = rng.uniform(0, 40, n)
    d = np.where(rng.random(n) < 0.5, 1 + k * sigma, rng.uniform(0, 1, n) * (1 + k * sigma))
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    p = pc_sphere(d[:, None] * u, sigma[:, None, None] ** 2 * np.eye(3), 1.0)
    _check(p, [isotropic_pc(s, dd, 1.0) for s, dd in zip(sigma, d, strict=True)])


def test_isotropic_against_scipy_ncx2():
    sig, dist, rad = np.meshgrid(
        [0.3, 1.0, 3.0, 10.0], [0.0, 0.5, 2.0, 6.0], [0.5, 1.0, 4.0], indexing="ij"
    )
    sig, dist, rad = sig.ravel(), dist.ravel(), rad.ravel()
    ref = ncx2.cdf(rad**2 / sig**2, 3, np.maximum(dist**2 / sig**2, 1e-300))
    p = pc_sphere(
        np.stack([dist, 0 * dist, 0 * dist], -1), sig[:, None, None] ** 2 * np.eye(3), rad
    )
    # scipy's ncx2 underflows to 0 in the deep tail (it returns 0 where P = 1.8e-76): compare
    # those points with the closed form instead.
    ok = ref > 1e-30
    np.testing.assert_allclose(p[ok], ref[ok], rtol=NCX2_REL_TOL)
    _check(
        p[~ok],
        [isotropic_pc(s, d, r) for s, d, r in zip(sig[~ok], dist[~ok], rad[~ok], strict=True)],
    )


def test_sigma_much_smaller_and_larger_than_radius():
    for sigma, d in [
        (1e-3, 0.9995),
        (1e-3, 1.002),
        (1e-3, 0.3),
        (1e3, 0.0),
        (1e3, 2e3),
        (1e3, 4e4),
    ]:
        p = pc_sphere([0.0, d, 0.0], sigma**2 * np.eye(3), 1.0)
        _check(p, isotropic_pc(sigma, d, 1.0))


def test_tiny_probability_in_log_space():
    # P between the negligible-exit threshold and 1e-12 (outside the relative-accuracy range,
    # but still computed): compare log P against the closed form.
    for sigma, d, radius in [(1.0, 8.5, 1.0), (0.1, 1.75, 1.0), (1.0, 37.0, 30.0)]:
        ref = isotropic_pc(sigma, d, radius)
        p = float(pc_sphere([d / np.sqrt(2), 0.0, -d / np.sqrt(2)], sigma**2 * np.eye(3), radius))
        assert 1e-16 < ref < 2e-12
        assert abs(np.log(p) / np.log(ref) - 1) <= LOG_REL_TOL
    # Deeper (P ~ 1e-20 .. 1e-90, and 40 sigma): the negligible exit returns exactly 0, which
    # is within the 1e-15 absolute specification.
    for sigma, d, radius in [
        (1.0, 40.0, 30.0),
        (1.0, 45.0, 30.0),
        (0.1, 2.8, 1.0),
        (3.0, 60.0, 6.0),
    ]:
        ref = isotropic_pc(sigma, d, radius)
        p = float(pc_sphere([d / np.sqrt(2), 0.0, -d / np.sqrt(2)], sigma**2 * np.eye(3), radius))
        assert 0 < ref < NEGLIGIBLE_BOUND
        assert p == 0.0
    assert pc_sphere([41.0, 0, 0], np.eye(3), 1.0) == 0.0


def test_radius_limits():
    cov = np.diag([2.0, 1.0, 0.5])
    assert pc_sphere([0.1, 0.2, 0.3], cov, 0.0) == 0.0
    assert pc_sphere([0.1, 0.2, 0.3], cov, np.inf) == 1.0
    # Zero covariance: the position is the mean.
    assert pc_sphere([0.5, 0, 0], np.zeros((3, 3)), 1.0) == 1.0
    assert pc_sphere([1.5, 0, 0], np.zeros((3, 3)), 1.0) == 0.0


def test_anisotropic_against_gx2_ruben():
    # Mild anisotropy (cond <= 30) where Ruben's positive series converges; includes tiny P.
    rng = np.random.default_rng(3)
    means, covs, refs = [], [], []
    for _ in range(30):
        lam = 10 ** rng.uniform(-1, 0.5, 3)
        q = _rotation(rng)
        cov = q @ np.diag(lam) @ q.T
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        mean = u * rng.uniform(0, 1.0 + 8.0 * np.sqrt(lam.max()))
        means.append(mean)
        covs.append(cov)
        ref = ruben_pc(mean, cov, 1.0)
        # gx2's Ruben returns NaN when its 1000-term series does not converge (tiny P): the
        # adaptive nested quadrature stands in there.
        refs.append(ref if np.isfinite(ref) else nested_quad_pc(mean, cov, 1.0))
    _check(pc_sphere(np.array(means), np.array(covs), 1.0), refs)


@pytest.mark.parametrize(
    ("lam", "mean"),
    [
        ([4.0, 1.0, 0.25], [0.3, 0.4, 0.5]),
        ([1e-2, 1e-4, 1e-6], [0.8, 0.2, 0.55]),  # cond 1e4, sigma << R, crossing the surface
        ([100.0, 1e-2, 1e-6], [0.1, 0.2, 0.3]),  # cond 1e8, sigma_max >> R
        ([1e-4, 1e-8, 1e-12], [0.577, 0.803, 0.183]),  # cond 1e8 needle across the surface
        ([2e-2, 5e-5, 4e-7], [0.165, 0.136, 1.022]),  # cond 5e4, just outside
    ],
)
def test_anisotropic_against_nested_quadrature(lam, mean):
    q = _rotation(np.random.default_rng(int(1e6 * lam[1]) % 97))
    cov = q @ np.diag(lam) @ q.T
    cov = 0.5 * (cov + cov.T)
    mean = q @ np.array(mean)
    _check(pc_sphere(mean, cov, 1.0), nested_quad_pc(mean, cov, 1.0))


def test_rank_deficient_covariances():
    rng = np.random.default_rng(8)
    q = _rotation(rng)
    sigma = 0.4
    # Rank 2: x3' fixed at m3, the rest a 2D isotropic disc problem of radius sqrt(R^2 - m3^2).
    m = np.array([0.3, -0.2, 0.6])
    cov = q @ np.diag([sigma**2, sigma**2, 0.0]) @ q.T
    r2 = 1.0 - m[2] ** 2
    ref = ncx2.cdf(r2 / sigma**2, 2, (m[0] ** 2 + m[1] ** 2) / sigma**2)
    _check(pc_sphere(q @ m, cov, 1.0), ref)
    # Rank 1: a segment; P = P(|m1 + sigma z| <= sqrt(R^2 - m2^2 - m3^2)).
    cov1 = q @ np.diag([sigma**2, 0.0, 0.0]) @ q.T
    half = np.sqrt(1.0 - m[1] ** 2 - m[2] ** 2)
    ref1 = norm.cdf((half - m[0]) / sigma) - norm.cdf((-half - m[0]) / sigma)
    _check(pc_sphere(q @ m, cov1, 1.0), ref1)


def test_against_monte_carlo_200_cases():
    # >= 200 random cases spanning sigma 1e-3..1e3 R, offsets to 40 sigma, cond to 1e8; 1e6
    # samples each (independent sampler: Cholesky of the eigen-decomposition).
    rng = np.random.default_rng(2026)
    n_cases, n_samples = 200, 1_000_000
    means, covs = [], []
    for i in range(n_cases):
        smax = 10 ** rng.uniform(-3, 3)
        logcond = rng.uniform(0, 8)
        lam = smax**2 * 10 ** (-logcond * np.array([0.0, rng.uniform(), 1.0]))
        q = _rotation(rng)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        cov = q @ np.diag(lam) @ q.T
        cov = 0.5 * (cov + cov.T)
        k = rng.uniform(0, 40) if i % 4 == 0 else rng.uniform(0, 4)
        d = 1.0 + k * np.sqrt(u @ cov @ u) if i % 2 else rng.uniform(0, 1.0)
        means.append(d * u)
        covs.append(cov)
    p = pc_sphere(np.array(means), np.array(covs), 1.0)
    # One pool of standard normals serves every case (common random numbers: each case's
    # estimate is still an unbiased 1e6-sample MC estimate; only the cases are correlated),
    # which keeps the test inside its runtime budget.
    z = rng.standard_normal((3, n_samples), dtype=np.float32)  # float32: bias < 1e-7
    for i in range(n_cases):
        # |x|^2 is rotation invariant: sample in the principal frame.
        lam, vec = np.linalg.eigh(covs[i])
        m = vec.T @ means[i]
        r2 = sum((m[j] + np.sqrt(max(lam[j], 0.0)) * z[j]) ** 2 for j in range(3))
        est = np.count_nonzero(r2 <= 1.0) / n_samples
        se = np.sqrt(max(p[i] * (1 - p[i]), 1.0 / n_samples) / n_samples)
        assert abs(est - p[i]) <= MC_SIGMAS * se, (i, est, p[i], se)


def test_broadcasting_over_leading_axes():
    rng = np.random.default_rng(1)
    means = rng.normal(size=(4, 5, 3))
    cov = np.diag([1.0, 0.5, 0.2])
    radii = np.linspace(0.5, 2.0, 5)
    p = pc_sphere(means, cov, radii)
    assert p.shape == (4, 5)
    assert p[2, 3] == pytest.approx(pc_sphere(means[2, 3], cov, radii[3]), rel=1e-14)


def test_bad_inputs_raise():
    with pytest.raises(CovarianceError, match="shape"):
        pc_sphere([0, 0, 0], np.eye(2), 1.0)
    with pytest.raises(CovarianceError, match="symmetric"):
        pc_sphere([0, 0, 0], np.array([[1, 0.5, 0], [0, 1, 0], [0, 0, 1.0]]), 1.0)
    with pytest.raises(CovarianceError, match="positive semi-definite"):
        pc_sphere([0, 0, 0], np.diag([1.0, -1.0, 1.0]), 1.0)
    with pytest.raises(InputError, match="radius_m"):
        pc_sphere([0, 0, 0], np.eye(3), -1.0)
    with pytest.raises(InputError, match="non-finite"):
        pc_sphere([np.nan, 0, 0], np.eye(3), 1.0)


def test_mad_agrees_for_near_isotropic():
    rng = np.random.default_rng(4)
    for _ in range(20):
        lam = 0.3**2 * rng.uniform(0.8, 1.25, 3)
        q = _rotation(rng)
        mean = q @ (rng.normal(size=3) * 0.3)
        cov = q @ np.diag(lam) @ q.T
        p, mad = pc_sphere(mean, cov, 1.0), pc_mad(mean, cov, 1.0)
        assert abs(mad / p - 1) <= MAD_ISOTROPIC_REL


def test_mad_breaks_for_elongated_covariances():
    # Documented numbers (R = 1, sigma = 0.3 * (ratio, 1, 1), mean offset along a minor axis):
    #   ratio 80, offset 0      -> MAD / Pc = 2.65 (too high)
    #   ratio 80, offset 5 sig  -> MAD / Pc = 52   (too high)
    #   ratio 3,  offset 5 sig  -> MAD / Pc = 1.9e-7 (far too low)
    # Chan's approximation in Orekit's own tests is a factor 3 low at sigma ratio ~81 in 2D;
    # the failure here is the same kind: the three-moment chi-square fit is poor.
    def ratio(r, off):
        sig = np.array([r, 1.0, 1.0]) * 0.3
        mean = [0.0, off * 0.3, 0.0]
        return pc_mad(mean, np.diag(sig**2), 1.0) / pc_sphere(mean, np.diag(sig**2), 1.0)

    assert ratio(1, 0) == pytest.approx(1.0, rel=1e-3)
    assert 2.3 < ratio(80, 0) < 3.0
    assert ratio(80, 5) > 20
    assert ratio(3, 5) < 1e-5


def test_monte_carlo_estimator_and_error_bar():
    rng = np.random.default_rng(5)
    est, se = pc_monte_carlo(np.array([[0.0, 0, 0], [2.0, 0, 0]]), np.eye(3), 1.0, 400_000, rng)
    ref = np.array([isotropic_pc(1, 0, 1), isotropic_pc(1, 2, 1)])
    np.testing.assert_allclose(se, np.sqrt(est * (1 - est) / 400_000))
    assert np.all(np.abs(est - ref) <= MC_SIGMAS * np.sqrt(ref * (1 - ref) / 400_000))
    # More samples than one chunk: still consistent.
    est2, _ = pc_monte_carlo([0.5, 0, 0], np.diag([1.0, 2.0, 0.0]), 1.0, 2_500_000, rng)
    ref2 = float(pc_sphere([0.5, 0, 0], np.diag([1.0, 2.0, 0.0]), 1.0))
    assert abs(est2 - ref2) <= MC_SIGMAS * np.sqrt(ref2 * (1 - ref2) / 2_500_000)
    with pytest.raises(InputError, match="n_samples"):
        pc_monte_carlo([0, 0, 0], np.eye(3), 1.0, 0, rng)


def test_box_against_product_and_monte_carlo():
    # Diagonal covariance: the box integral is a product of 1D normal masses (exact).
    mean, var, half = (
        np.array([0.5, 0.2, -0.1]),
        np.array([1.0, 2.0, 3.0]),
        np.array([1.0, 0.5, 2.0]),
    )
    exact = np.prod(
        norm.cdf((half - mean) / np.sqrt(var)) - norm.cdf((-half - mean) / np.sqrt(var))
    )
    assert pc_box(mean, np.diag(var), half) == pytest.approx(exact, abs=1e-7)
    # Correlated covariance: Monte Carlo with 2e6 samples, agreement within 4 standard errors
    # (se ~ 2.7e-4 here).
    rng = np.random.default_rng(6)
    cov = np.array([[1.0, 0.6, 0.2], [0.6, 2.0, -0.4], [0.2, -0.4, 1.5]])
    n = 2_000_000
    x = rng.multivariate_normal(mean, cov, size=n)
    est = np.mean(np.all(np.abs(x) <= half, axis=1))
    p = pc_box(mean, cov, half)
    assert abs(p - est) <= MC_SIGMAS * np.sqrt(est * (1 - est) / n)
    assert pc_box(np.stack([mean, mean]), cov, half).shape == (2,)
    with pytest.raises(InputError, match="half_extents_m"):
        pc_box(mean, cov, [1.0, -1.0, 1.0])


# pc_box vs an adaptive 2D quadrature (scipy dblquad, x3 | x1, x2 in closed form): the
# fixed-node Genz rule is measured to ~7e-6 absolute / 5e-4 relative on such random cases,
# ample for a comparison with the 1e-5 warning threshold (Posch sec. 4.3).
BOX_ABS_TOL = 2e-5
BOX_REL_TOL = 2e-3


def _box_dblquad(m, C, h):
    from scipy import integrate
    from scipy.special import ndtr

    S11, S12 = C[:2, :2], C[2, :2]
    S11_inv = np.linalg.inv(S11)
    k = S12 @ S11_inv
    s = np.sqrt(C[2, 2] - k @ S12)
    norm2 = 2.0 * np.pi * np.sqrt(np.linalg.det(S11))

    def f(x2, x1):
        d = np.array([x1, x2]) - m[:2]
        mu = m[2] + k @ d
        return (
            np.exp(-0.5 * d @ S11_inv @ d)
            / norm2
            * (ndtr((h[2] - mu) / s) - ndtr((-h[2] - mu) / s))
        )

    return integrate.dblquad(f, -h[0], h[0], -h[1], h[1], epsabs=1e-13, epsrel=1e-10)[0]


@pytest.mark.slow
def test_box_against_adaptive_quadrature_on_correlated_cases():
    rng = np.random.default_rng(11)
    means, covs, halves = [], [], []
    for _ in range(20):
        A = rng.normal(size=(3, 3)) * 10 ** rng.uniform(-1.5, 1.5, size=3)
        covs.append(A @ A.T + 1e-6 * np.eye(3))
        means.append(rng.normal(size=3) * 10 ** rng.uniform(-1, 1.5))
        halves.append(np.array([1.5, 1.0, 0.8]) * 10 ** rng.uniform(-0.5, 0.5))
    got = pc_box(np.array(means), np.array(covs), np.array(halves))
    for p, m, C, h in zip(got, means, covs, halves, strict=True):
        ref = _box_dblquad(m, C, h)
        assert abs(p - ref) <= max(BOX_ABS_TOL, BOX_REL_TOL * ref)
        if ref < 1e-6:
            assert abs(p - ref) <= BOX_REL_TOL * ref + 1e-12


# --- Regimes handled by the polar branch, against the polar oracle ---
# Cases given in principal coordinates (sigmas, mean), then rotated at random.
POLAR_REGIME_CASES = [
    ((7.1, 1.8, 0.009), (0.3, 0.2, 0.1)),  # pancake, mean inside
    ((3.0, 1.0, 0.01), (0.5, 0.1, 0.3)),  # pancake inside
    ((50.0, 20.0, 0.005), (0.1, 0.1, -0.5)),  # cond 1e8, sigma >> R
    ((2.0, 0.5, 0.002), (0.9, 0.1, 0.2)),  # cond 1e6, mean near the surface
    ((5.0, 5.0, 0.001), (0.0, 0.0, 0.99)),  # thin axis radial, mean just inside
    ((5.0, 2.0, 0.01), (0.0, 0.0, 1.02)),  # thin axis radial, mean outside (P ~ 8e-6)
    ((3.0, 0.5, 3e-4), (0.2, 0.3, 0.4)),  # cond 1e8, sigma_max >~ R, inside
    ((10.0, 0.3, 0.01), (0.5, 0.5, 1.2)),  # cond 1e6, outside
    ((30.0, 0.12, 0.12), (0.4, 0.9, 0.3)),  # needle, sigma_max >> R, outside
    ((0.3, 0.15, 3e-5), (0.2, 0.4, 1.01)),  # small pancake, cond 1e8, outside
]


def _rotated(sig, mean, rng):
    q = _rotation(rng)
    cov = q @ np.diag(np.square(sig)) @ q.T
    return q @ np.array(mean, float), 0.5 * (cov + cov.T)


@pytest.mark.parametrize(("sig", "mean"), POLAR_REGIME_CASES)
def test_pancakes_and_ill_conditioned_against_polar_oracle(sig, mean):
    mean, cov = _rotated(sig, mean, np.random.default_rng(int(1e3 * sig[0]) % 89))
    _check(pc_sphere(mean, cov, 1.0), polar_quad_pc(mean, cov, 1.0))


@pytest.mark.slow
def test_polar_oracle_agrees_with_nested_oracle():
    # The two oracles integrate in different coordinates (Cartesian x1-x2 vs polar rho-theta);
    # on the well-behaved cases they must agree, so neither carries a shared error.
    for sig, mean in POLAR_REGIME_CASES[:3] + POLAR_REGIME_CASES[4:6]:
        mean, cov = _rotated(sig, mean, np.random.default_rng(0))
        a, b = polar_quad_pc(mean, cov, 1.0), nested_quad_pc(mean, cov, 1.0)
        assert abs(a / b - 1) <= ORACLE_AGREEMENT


def test_random_polar_regime_against_polar_oracle():
    # sigma_2 from 0.1 R to 1e3 R, sigma_1/sigma_2 to 100, sigma_3 down to 1e-4 sigma_1
    # (condition to 1e8), means inside or up to 9 Mahalanobis units outside.
    rng = np.random.default_rng(77)
    means, covs = [], []
    for _ in range(40):
        s2 = 10 ** rng.uniform(-1, 3)
        s1 = s2 * 10 ** rng.uniform(0, 2)
        s3 = max(min(s2 * 10 ** -rng.uniform(0, 4), s2), s1 * 1e-4)
        sig = np.array([s3, s2, s1])
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        k = rng.uniform(0, 9)
        mean = u * rng.uniform(0, 1) if rng.random() < 0.3 else u * (1 + k * np.sqrt(u**2 @ sig**2))
        m, c = _rotated(sig, mean, rng)
        means.append(m)
        covs.append(c)
    p = pc_sphere(np.array(means), np.array(covs), 1.0)
    _check(p, [polar_quad_pc(m, c, 1.0) for m, c in zip(means, covs, strict=True)])


def test_polar_with_the_long_axis_in_closed_form_against_polar_oracle():
    """Needles whose two thin axes are both >= POLAR_MIN_SIGMA R (the sample pass's risky
    grid points): polar_pc puts the long axis in closed form (a nearly round plane, about
    half the nodes); both planes agree with the adaptive oracle."""
    from rvops.safety.pc.polar import polar_pc, polar_plane_pc
    from rvops.safety.pc.quadrature import principal

    rng = np.random.default_rng(41)
    means, covs = [], []
    for _ in range(30):
        thin = 10 ** rng.uniform(-1, -0.3)
        sig = np.array([thin, thin * 10 ** rng.uniform(0, 0.3), 10 ** rng.uniform(0.5, 2.5)])
        u = rng.normal(size=3)
        mean = u / np.linalg.norm(u) * rng.uniform(0, 1.5)
        m, c = _rotated(sig, mean, rng)
        means.append(m)
        covs.append(c)
    means, covs = np.array(means), np.array(covs)
    ref = [polar_quad_pc(m, c, 1.0) for m, c in zip(means, covs, strict=True)]
    _check(pc_sphere(means, covs, 1.0), ref)
    m, lam = principal(means, covs)
    r = np.ones(len(m))
    _check(polar_plane_pc(m, lam, r), ref)  # the thinnest axis in closed form
    _check(polar_plane_pc(m[:, [2, 0, 1]], lam[:, [2, 0, 1]], r), ref)  # the longest
    np.testing.assert_allclose(
        polar_pc(m, lam, r), polar_plane_pc(m[:, [2, 0, 1]], lam[:, [2, 0, 1]], r), rtol=1e-13
    )  # the cheaper plane was chosen


# --- Fast exits: rigorous bounds, and agreement with the full quadrature across thresholds ---


def test_mahalanobis_gap_bound_is_below_brute_force_minimum():
    # The dual bound on d_M^2 must not exceed the minimum over a dense sample of the ball's
    # surface (the minimum over the ball is on the surface when the mean is outside).
    rng = np.random.default_rng(21)
    u = rng.normal(size=(200_000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    for _ in range(20):
        lam = 10 ** rng.uniform(-3, 1, 3)
        m = rng.normal(size=3) * 3
        m *= max(1.5, np.linalg.norm(m)) / np.linalg.norm(m)
        brute = np.min(np.sum((u - m) ** 2 / lam, axis=1))
        bound = float(mahalanobis_gap_squared(m[None], lam[None], np.ones(1))[0])
        assert bound <= brute * (1 + 1e-12)
        # Tight: the exact minimum from the Lagrange point x = m / (1 + t lam), |x| = 1, with t
        # found by bisection in log t (|x(t)| decreases monotonically).
        lo, hi = -60.0, 60.0
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if np.linalg.norm(m / (1 + np.exp(mid) * lam)) > 1 else (lo, mid)
        x = m / (1 + np.exp(lo) * lam)
        exact = np.sum((x - m) ** 2 / lam)
        assert bound >= exact * (1 - 1e-9)


def test_exit_bounds_hold_against_closed_form_and_oracle():
    # P <= P(chi2_3 >= d_M^2) and 1 - P <= P(chi2_3 >= D^2), checked against independent values.
    rng = np.random.default_rng(22)
    for _ in range(200):
        sigma, d = 10 ** rng.uniform(-2, 1), rng.uniform(0, 12)
        mean, lam = np.array([[d, 0.0, 0.0]]), np.full((1, 3), sigma**2)
        ref = isotropic_pc(sigma, d, 1.0)
        upper = chi2_3_sf(mahalanobis_gap_squared(mean, lam, np.ones(1)))[0]
        assert ref <= upper * (1 + 1e-12)
        depth = (1.0 - d) / sigma
        if depth > 0:
            assert 1.0 - ref <= chi2_3_sf(depth**2) * (1 + 1e-9) + 1e-15
    for sig, mean in POLAR_REGIME_CASES[:6]:
        mean, cov = _rotated(sig, mean, rng)
        lam, vec = np.linalg.eigh(cov)
        m = vec.T @ mean
        upper = chi2_3_sf(mahalanobis_gap_squared(m[None], lam[None], np.ones(1)))[0]
        assert polar_quad_pc(mean, cov, 1.0) <= upper


@pytest.mark.parametrize("sigma", [0.05, 0.3, 2.0])
def test_negligible_exit_agrees_with_quadrature_across_threshold(sigma):
    # Scan the mean outward so the bound crosses NEGLIGIBLE_BOUND; on both sides pc_sphere must
    # agree with the closed form and with the full quadrature (forced, no exits) to spec.
    d_m = np.linspace(7.0, 10.0, 31)  # Mahalanobis gap; chi2_3 tail = 1e-16 near d_M = 8.7
    d = 1.0 + d_m * sigma
    mean = np.stack([d, 0 * d, 0 * d], -1)
    lam = np.full((len(d), 3), sigma**2)
    bound = chi2_3_sf(mahalanobis_gap_squared(mean, lam, np.ones(len(d))))
    assert np.any(bound < NEGLIGIBLE_BOUND)
    assert np.any(bound > NEGLIGIBLE_BOUND)
    p = pc_sphere(mean, sigma**2 * np.eye(3), 1.0)
    full = full_quadrature(mean, lam, np.ones(len(d)))
    _check(p, [isotropic_pc(sigma, x, 1.0) for x in d])
    _check(p, full)


@pytest.mark.parametrize("sigma", [1e-3, 0.02, 0.1])
def test_certain_exit_agrees_with_quadrature_across_threshold(sigma):
    # Means moving towards the surface so the outside-mass bound crosses CERTAIN_BOUND.
    depth = np.linspace(4.5, 6.5, 21)  # chi2_3 tail = 2e-7 near D = 5.6
    d = 1.0 - depth * sigma
    mean = np.stack([0 * d, d, 0 * d], -1)
    lam = np.full((len(d), 3), sigma**2)
    outside = chi2_3_sf(depth**2)
    assert np.any(outside < CERTAIN_BOUND)
    assert np.any(outside > CERTAIN_BOUND)
    p = pc_sphere(mean, sigma**2 * np.eye(3), 1.0)
    _check(p, [isotropic_pc(sigma, x, 1.0) for x in d])
    _check(p, full_quadrature(mean, lam, np.ones(len(d))))


def test_vectorised_equals_scalar_across_branches():
    # One batch mixing every branch (negligible, certain, polar, Cartesian quadrature).
    rng = np.random.default_rng(31)
    means, covs = [], []
    for sig, mean in POLAR_REGIME_CASES + [
        ((0.01, 0.02, 0.03), (0.0, 0.0, 0.1)),  # certain
        ((0.01, 0.02, 0.03), (0.0, 0.0, 2.0)),  # negligible
        ((0.01, 0.02, 0.03), (0.0, 0.05, 1.01)),  # Cartesian (sigma_2 < POLAR_MIN_SIGMA R)
        ((0.02, 0.03, 1.0), (0.5, 0.9, 0.2)),  # needle
        ((1e-3, 1e-3, 1e-3), (0.3, 0.3, 0.88)),
    ]:
        m, c = _rotated(sig, mean, rng)
        means.append(m)
        covs.append(c)
    batch = pc_sphere(np.array(means), np.array(covs), 1.0)
    scalar = [float(pc_sphere(m, c, 1.0)) for m, c in zip(means, covs, strict=True)]
    np.testing.assert_allclose(batch, scalar, rtol=BATCH_SCALAR_REL, atol=1e-300)


# --- Needles (sigma_2 < 0.1 R <~ sigma_1), against the needle oracle ---
NEEDLE_CASES = [
    # principal sigmas (small, middle, long) and principal-frame mean, R = 1
    ((0.0299, 0.0299, 63.5), (0.088, -0.0016, -5.49)),  # sample-pass needle (R = 2 scaled)
    ((0.0101, 0.0198, 0.573), (-0.905, -0.410, -0.128)),  # blob at the chord edge
    ((2.2e-3, 2.4e-3, 314.7), (4.2e-3, -9.2e-5, -5.7e-3)),  # through the centre
    ((1e-3, 3e-3, 2.0), (0.2, 0.97, 0.1)),  # crossing the surface
    ((1e-4, 0.05, 30.0), (0.3, 0.9, 5.0)),  # flat needle, cond 1e11, near the edge
    ((0.02, 0.03, 1.0), (0.5, 0.9, 0.2)),  # outside, P small
]


@pytest.mark.parametrize(("sig", "mean"), NEEDLE_CASES)
def test_needles_against_needle_oracle(sig, mean):
    mean, cov = _rotated(sig, mean, np.random.default_rng(int(1e4 * sig[0]) % 83))
    _check(pc_sphere(mean, cov, 1.0), needle_quad_pc(mean, cov, 1.0))


def test_needle_through_centre_against_gauss_hermite():
    # Blob far from the cross-section's edge: P = E[D1(sqrt(R^2 - x2^2 - x3^2))] with D1 the
    # long axis' interval mass, a smooth integrand; 60 x 60 Gauss-Hermite is exact to ~1e-15.
    sig, m = np.array([2.2e-3, 2.4e-3, 314.7]), np.array([4.2e-3, -9.2e-5, -5.7e-3])
    x, w = roots_hermitenorm(60)
    w = w / w.sum()
    x3, x2 = m[0] + sig[0] * x[:, None], m[1] + sig[1] * x[None, :]
    h = np.sqrt(1.0 - x3**2 - x2**2)
    d1 = norm.cdf((h - m[2]) / sig[2]) - norm.cdf((-h - m[2]) / sig[2])
    ref = np.sum(w[:, None] * w[None, :] * d1)
    _check(pc_sphere(m, np.diag(sig**2), 1.0), ref)


def test_random_needles_against_needle_oracle():
    rng = np.random.default_rng(78)
    means, covs = [], []
    while len(means) < 12:
        s2 = 10 ** rng.uniform(-3, -1)
        sig = np.array([s2 * 10 ** -rng.uniform(0, 2), s2, 10 ** rng.uniform(-0.45, 3)])
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        k = rng.uniform(0, 8)
        mean = u * rng.uniform(0, 1) if rng.random() < 0.4 else u * (1 + k * np.sqrt(u**2 @ sig**2))
        m, c = _rotated(sig, mean, rng)
        p = float(pc_sphere(m, c, 1.0))
        if 0.0 < p < 1.0 - CERTAIN_BOUND:  # keep quadrature cases only
            means.append(m)
            covs.append(c)
    p = pc_sphere(np.array(means), np.array(covs), 1.0)
    _check(p, [needle_quad_pc(m, c, 1.0) for m, c in zip(means, covs, strict=True)])


def _hermite_region_cases(rng, count: int):
    """Random cases inside the transverse Gauss-Hermite branch's gate: needles (long axis
    0.35..1e3 R) and small blobs / thin pancakes (long axis 0.02..0.3 R, smallest down to
    1e-4 of the middle), transverse blob centred well inside the chord disc, the mean along
    the long axis from the centre to ~8 long sigmas beyond the surface."""
    means, covs = [], []
    while len(means) < count:
        s_mid = 10 ** rng.uniform(-3, -1.2)
        s_long = (
            10 ** rng.uniform(-0.45, 3) if rng.random() < 0.5 else s_mid * 10 ** rng.uniform(0.1, 1)
        )
        sig = np.array([s_mid * 10 ** -rng.uniform(0, 4), s_mid, s_long])
        perp = rng.uniform(0, 1.0 - 7 * s_mid) * np.array(
            [np.cos(t := rng.uniform(0, 6.3)), np.sin(t)]
        )
        along = rng.uniform(0, 1.0 + 8 * s_long) * rng.choice([-1, 1])
        m, c = _rotated(sig, np.array([perp[0], perp[1], along]), rng)
        p = float(pc_sphere(m, c, 1.0))
        if 1e-14 < p < 1.0 - CERTAIN_BOUND:
            means.append(m)
            covs.append(c)
    return np.array(means), np.array(covs)


@pytest.mark.slow
def test_hermite_branch_against_adaptive_oracles():
    # The fast branch must be the one answering (accepted), and agree with the adaptive
    # oracles: the needle oracle where the long axis is >~ R, the nested one for small blobs.
    # Measured: <= 5e-12 relative against both, thin pancakes of this region included.
    means, covs = _hermite_region_cases(np.random.default_rng(2026), 24)
    m, lam = principal(means, covs)
    _, accepted = transverse_hermite(m, lam, np.ones(len(m)))
    assert accepted.mean() > 0.9, f"only {accepted.mean():.0%} accepted: the test misses the branch"
    ref = [
        needle_quad_pc(mu, c, 1.0) if np.sqrt(lam_i[2]) >= 1 / 3 else nested_quad_pc(mu, c, 1.0)
        for mu, c, lam_i in zip(means, covs, lam, strict=True)
    ]
    _check(pc_sphere(means, covs, 1.0), ref)


def test_hermite_check_rejects_a_sharp_long_axis_and_falls_back():
    # A small blob on the sphere surface near the silhouette (principal frame, sigmas
    # (0.0035, 0.005, 0.005) R, mean (0, 0.94, 0.34) R): inside the gate, but the long axis is
    # short compared with the chord's variation across the blob (|m_perp| / h ~ 2.8 times the
    # transverse sigma), so D1 is a step across it. The Gauss-Hermite value is ~5e-4 off
    # (measured); the order-8/12 rules disagree, the case is rejected and the split
    # quadrature answers, matching the nested oracle.
    mp = 0.94
    m = np.array([[0.0, mp, np.sqrt(1.0 - mp**2)]])
    lam = np.array([[0.5 * 0.005**2, 0.005**2, 0.005**2]])
    assert 1.0 - mp - HERMITE_MARGIN_SIGMAS * 0.005 > 0  # the gate lets it through
    hermite, accepted = transverse_hermite(m, lam, np.ones(1))
    assert not accepted[0]
    ref = nested_quad_pc(m[0], np.diag(lam[0]), 1.0)
    assert abs(hermite[0] - ref) / ref > 10 * REL_TOL  # the check is what protects accuracy
    _check(pc_sphere(m[0], np.diag(lam[0]), 1.0), ref)


def _silhouette_needles(rng, count: int, thinness: float, offsets: tuple[float, float]):
    """Principal-frame needles (m (n, 3), lam (n, 3)) whose blob straddles the silhouette
    circle: middle sigma 3e-3..0.09 R, smallest up to 10^thinness times thinner, long axis
    0.35..100 R; the blob centre offsets[0]..offsets[1] middle sigmas from |m_perp| = R.
    Only cases that reach quadrature are kept."""
    m, lam = [], []
    while len(m) < count:
        s_mid = 10 ** rng.uniform(-2.5, -1.05)
        sig = np.array(
            [s_mid * 10 ** -rng.uniform(0, thinness), s_mid, 10 ** rng.uniform(-0.45, 2)]
        )
        t = rng.uniform(0, 2 * np.pi)
        rho = 1.0 + rng.uniform(*offsets) * s_mid
        mu = np.array([rho * np.cos(t), rho * np.sin(t), rng.uniform(-1, 1) * (1 + 3 * sig[2])])
        if 1e-12 < float(pc_sphere(mu, np.diag(sig**2), 1.0)) < 1.0 - CERTAIN_BOUND:
            m.append(mu)
            lam.append(sig**2)
    return np.array(m), np.array(lam)


@pytest.mark.slow
def test_needle_hermite_on_silhouette_needles_against_needle_oracle():
    # Needles whose blob straddles the silhouette circle (|m_perp| ~ R, rejected by the
    # transverse branch): the outer-Hermite needle rule must answer most of them and agree
    # with the adaptive needle oracle (measured <= 5e-11 relative).
    m, lam = _silhouette_needles(np.random.default_rng(515), 16, thinness=1.0, offsets=(-4, 3))
    _, transverse = transverse_hermite(m, lam, np.ones(len(m)))
    assert not transverse.any()  # these are the cases the fast transverse branch cannot take
    p, accepted = needle_hermite(m, lam, np.ones(len(m)))
    # measured: 50 % of these randomly tilted blobs (the check rejects strongly tilted ones,
    # which go on to the split rule), 97 % of the benchmark's hop needles
    assert accepted.mean() >= 0.4, f"only {accepted.mean():.0%} accepted"
    ref = [needle_quad_pc(mu, np.diag(li), 1.0) for mu, li in zip(m, lam, strict=True)]
    _check(p[accepted], np.array(ref)[accepted])
    _check(pc_sphere(m, lam[:, None, :] * np.eye(3), 1.0), ref)


@pytest.mark.slow
def test_split_needle_rule_on_tilted_silhouette_needles():
    # Blobs tilted against the radial direction and straddling the silhouette circle, mean
    # often just outside it (P from the conditional tail at the chord end): the cases the split
    # rule's inner tail cuts and 16 outer nodes are for (measured <= 1.1e-8 on 80 such cases);
    # checked directly, without the Hermite path.
    m, lam = _silhouette_needles(np.random.default_rng(7), 20, thinness=1.5, offsets=(-5, 4))
    ref = [needle_quad_pc(mu, np.diag(li), 1.0) for mu, li in zip(m, lam, strict=True)]
    _check(needle_split(m, lam, np.ones(len(m))), ref)


@pytest.mark.slow
def test_thin_pancakes_near_the_surface_against_nested_oracle():
    # Small thin pancakes (sigma_3 = 1e-3 R and <= 0.2 sigma_2, sigma_2 < 0.1 R, sigma_1 < R/3)
    # whose mean is near the sphere surface: a Cartesian product rule is off by up to 3.4e-4
    # on such cases, the needle rule answers them (measured <= 2.6e-9 against the nested
    # oracle).
    rng = np.random.default_rng(99)
    means, covs = [], []
    while len(means) < 12:
        s2 = 10 ** rng.uniform(-2, -1.05)
        sig = np.array([1e-3, s2, s2 * 10 ** rng.uniform(0, 0.8)])
        sig[2] = min(sig[2], 0.3)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        m, c = _rotated(sig, u * rng.uniform(0.85, 1.1), rng)
        p = float(pc_sphere(m, c, 1.0))
        if 1e-12 < p < 1.0 - CERTAIN_BOUND:
            means.append(m)
            covs.append(c)
    _check(
        pc_sphere(np.array(means), np.array(covs), 1.0),
        [nested_quad_pc(m, c, 1.0) for m, c in zip(means, covs, strict=True)],
    )


@pytest.mark.slow
def test_small_anisotropic_blobs_near_the_surface_against_oracles():
    # Small blobs (sigma 1e-3..0.2 R) within 6 sigma of the surface: a Cartesian product rule
    # is off by up to 1.7e-4 on 2 of 40 such cases, the needle rule answers the anisotropic
    # ones (measured <= 1.4e-8 against the closer of the nested and needle oracles, which
    # agree with each other to 3e-12 here).
    rng = np.random.default_rng(1)
    means, covs = [], []
    while len(means) < 40:
        sig = np.sort(10 ** rng.uniform(-3, -0.7, 3))
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        m, c = u * (1 + rng.uniform(-6, 6) * sig.mean()), np.diag(sig**2)
        if 1e-12 < float(pc_sphere(m, c, 1.0)) < 1.0 - CERTAIN_BOUND:
            means.append(m)
            covs.append(c)
    ref = [nested_quad_pc(m, c, 1.0) for m, c in zip(means, covs, strict=True)]
    _check(pc_sphere(np.array(means), np.array(covs), 1.0), ref)
