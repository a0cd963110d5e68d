"""The entry-rate screen's bounds against independent computations: the surface gap (dual
lower bound) against a direct minimisation over the sphere, the largest-eigenvalue bound
against LAPACK's eigvalsh, the inward-speed bound against numerical integration, the slab
and box areas against Monte Carlo on the sphere, the dual's identity on sampled sphere
points, the surface Gaussian integral against a dense quadrature; the compiled loops against
the same formulas in numpy, bit for bit."""

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import minimize

from rvops.safety.sphere_bounds import (
    box_area_bound,
    dual_value,
    ellipsoid_areas,
    inward_speed_bound,
    max_eig_sym3,
    slab_area,
    surface_dual,
    surface_gaussian_integral,
)

# The minimum of a quadratic over a sphere has no duality gap (S-lemma; the trust-region
# subproblem), so the dual bound must also be tight; the polished primal minimum is good to
# ~1e-10 relative (Nelder-Mead on the angles, xatol 1e-12).
TIGHT_REL = 1e-7


def _primal_min(m, lam, r):
    """min over |x| = r of sum (x - m)^2 / lam: the best of 20,000 sphere samples, polished."""
    rng = np.random.default_rng(0)
    u = rng.normal(size=(20_000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]

    def q(angles):
        th, ps = angles
        x = r * np.array([np.cos(th), np.sin(th) * np.cos(ps), np.sin(th) * np.sin(ps)])
        return float(np.sum((x - m) ** 2 / lam))

    vals = np.sum((r * u - m) ** 2 / lam, axis=1)
    best = np.inf
    for k in np.argsort(vals)[:2]:
        start = [np.arccos(np.clip(u[k, 0], -1, 1)), np.arctan2(u[k, 2], u[k, 1])]
        for _ in range(2):  # restart once: Nelder-Mead may stall on long valleys
            res = minimize(q, start, method="Nelder-Mead",
                           options={"xatol": 1e-12, "fatol": 1e-16, "maxiter": 4000})  # fmt: skip
            start = res.x
        best = min(best, res.fun, vals[k])
    return best


CASES = [
    # (mean, variances, radius): inside, outside, on the surface, far, needle, pancake, and the
    # hard case (no mean component on the long axis, inside: the maximum at the domain's edge)
    ([0.3, -0.2, 0.1], [4.0, 1.0, 0.25], 1.0),
    ([5.0, 3.0, -1.0], [4.0, 1.0, 0.25], 1.0),
    ([0.6, 0.8, 0.0], [1.0, 0.5, 0.1], 1.0),
    ([2e3, -50.0, 10.0], [1e4, 1e2, 1.0], 2.0),
    ([0.0, 0.02, -0.01], [1e4, 1e-3, 1e-4], 1.0),
    ([3.0, 1.0, 0.5], [1e2, 1e2, 1e-4], 0.5),
    ([0.0, 0.3, 0.2], [9.0, 1.0, 0.5], 1.5),
    ([0.0, 0.0, 0.0], [2.0, 1.0, 0.5], 1.0),
]


@pytest.mark.parametrize(("mean", "lam", "radius"), CASES)
def test_surface_gap_is_a_tight_lower_bound_of_the_sphere_minimum(mean, lam, radius):
    m, v = np.asarray(mean, float), np.asarray(lam, float)
    gap2, t = surface_dual(m[None], v[None], np.array([radius]))
    primal = _primal_min(m, v, radius)
    assert gap2[0] <= primal * (1 + 1e-12) + 1e-300
    assert gap2[0] >= primal * (1 - TIGHT_REL) - 1e-12
    assert t[0] > -1.0 / v.max()  # a dual-feasible multiplier


def test_surface_gap_over_random_cases_never_exceeds_sampled_sphere_values():
    # any surface point bounds the minimum from above: 2,000 cases x 4,000 points each
    rng = np.random.default_rng(7)
    n = 2000
    lam = 10.0 ** rng.uniform(-3, 3, (n, 3))
    m = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-2, 2, (n, 1))
    r = 10.0 ** rng.uniform(-1, 1, n)
    gap2, _ = surface_dual(m, lam, r)
    u = rng.normal(size=(4000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    sampled = np.min(np.sum((r[:, None, None] * u[None] - m[:, None]) ** 2 / lam[:, None], -1), 1)
    assert np.all(gap2 <= sampled * (1 + 1e-12))
    assert np.all(gap2 >= 0.0)


def test_largest_eigenvalue_bound_against_eigvalsh():
    rng = np.random.default_rng(3)
    X = rng.normal(size=(3000, 3, 3)) * 10.0 ** rng.uniform(-3, 3, (3000, 1, 1))
    M = [X @ np.swapaxes(X, 1, 2), 0.5 * (X + np.swapaxes(X, 1, 2))]  # PSD and indefinite
    Q, _ = np.linalg.qr(rng.normal(size=(4, 3, 3)))
    special = [np.diag([2.0, 2.0, 1.0]), np.diag([3.0, 1.0, 1.0]), np.eye(3) * 5.0,
               np.zeros((3, 3)), np.outer([1.0, 2.0, 3.0], [1.0, 2.0, 3.0])]  # fmt: skip
    M.append(np.stack([q @ s @ q.T for s in special for q in Q]))
    for mats in M:
        exact = np.linalg.eigvalsh(mats)
        bound = max_eig_sym3(mats)
        spread = exact[:, -1] - exact[:, 0] + np.abs(exact).max(1)
        assert np.all(bound >= exact[:, -1])
        assert np.all(bound <= exact[:, -1] + 2e-6 * spread + 1e-300)


def _smith_in_numpy(M):
    """max_eig_sym3's closed form (Smith 1961) and margins, as whole-array numpy."""
    q = np.trace(M, axis1=1, axis2=2) / 3.0
    off2 = M[:, 0, 1] ** 2 + M[:, 0, 2] ** 2 + M[:, 1, 2] ** 2
    diag2 = (M[:, 0, 0] - q) ** 2 + (M[:, 1, 1] - q) ** 2 + (M[:, 2, 2] - q) ** 2
    p = np.sqrt((diag2 + 2.0 * off2) / 6.0)
    B = (M - q[:, None, None] * np.eye(3)) / np.where(p > 0, p, 1.0)[:, None, None]
    det = (B[:, 0, 0] * (B[:, 1, 1] * B[:, 2, 2] - B[:, 1, 2] * B[:, 2, 1])
           - B[:, 0, 1] * (B[:, 1, 0] * B[:, 2, 2] - B[:, 1, 2] * B[:, 2, 0])
           + B[:, 0, 2] * (B[:, 1, 0] * B[:, 2, 1] - B[:, 1, 1] * B[:, 2, 0]))  # fmt: skip
    b_max = np.minimum(2.0 * np.cos(np.arccos(np.clip(0.5 * det, -1.0, 1.0)) / 3.0) + 1e-6, 2.0)
    return q + p * b_max + 1e-12 * (np.abs(q) + p)


def _awkward_matrices(rng):
    """Random 3x3 matrices over 400 decades, asymmetric ones, and NaN, inf, 0 and -0 entries."""
    X = rng.normal(size=(4000, 3, 3)) * 10.0 ** rng.uniform(-200, 200, (4000, 1, 1))
    X[:50] = np.nan
    X[50:100, 0, 1] = np.inf
    X[100:150] = 0.0
    X[150:200] = -0.0
    X[200:250, 2, 2] = -np.inf
    return [X, -X, X @ np.swapaxes(X, 1, 2), 0.5 * (X + np.swapaxes(X, 1, 2))]


def test_largest_eigenvalue_bound_is_the_numpy_closed_form():
    # to rounding: numpy's cos and arccos take SIMD paths on CPUs with AVX-512, which round
    # differently from the C library the compiled loop calls; the result q + p b_max then
    # differs by ulps of |q| + p (its own margin is 1e-12 of that). NaN and inf alike.
    with np.errstate(all="ignore"):
        for M in _awkward_matrices(np.random.default_rng(5)):
            got, want = max_eig_sym3(M), _smith_in_numpy(M)
            np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
            finite = np.isfinite(want)
            np.testing.assert_array_equal(got[~finite & ~np.isnan(want)],
                                          want[~finite & ~np.isnan(want)])  # fmt: skip
            q = np.trace(M, axis1=1, axis2=2)[finite] / 3.0
            scale = np.abs(q) + np.abs(want[finite] - q)
            assert np.all(np.abs(got[finite] - want[finite]) <= 1e-14 * scale)
    assert max_eig_sym3(np.zeros((0, 3, 3))).shape == (0,)


def test_ellipsoid_areas_are_box_area_bound_bit_for_bit():
    # the boxes bounding the ellipsoids, through box_area_bound in numpy, capped at the sphere
    rng = np.random.default_rng(6)
    n = 3000
    centre = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-3, 3, (n, 1))
    D = np.abs(rng.normal(size=(n, 3))) * 10.0 ** rng.uniform(-6, 6, (n, 1))
    radius = np.abs(rng.normal(size=n)) + 0.1
    levels = np.abs(rng.normal(size=(n, 14))) * 30.0
    centre[:30], D[30:60, 1], radius[60:90] = np.nan, 0.0, 0.0
    levels[90:120], D[120:150], centre[150:180, 0] = np.inf, np.inf, 0.0
    with np.errstate(all="ignore"):
        half = np.sqrt(levels)[:, :, None] / np.sqrt(D)[:, None, :]
        box = box_area_bound(centre[:, None] - half, centre[:, None] + half, radius[:, None])
        expected = np.minimum(box, 4.0 * np.pi * radius[:, None] ** 2)
        np.testing.assert_array_equal(ellipsoid_areas(centre, D, radius, levels), expected)
    assert np.isnan(expected).any()  # the awkward cases are there
    assert np.isinf(half).any()


def test_inward_speed_bound_against_numerical_integration():
    # E[(-X)^+] = int_0^inf y N(y; -mean, s^2) dy by adaptive quadrature (relative error
    # ~1e-12 here), over k = mean / s from -6 to 30 (where the closed form cancels)
    for s in (1e-3, 0.7, 40.0):
        for k in (-6.0, -1.0, 0.0, 0.5, 2.0, 7.9, 8.1, 15.0, 30.0):
            mean = k * s

            def f(y, mean=mean, s=s):
                return y * np.exp(-0.5 * ((y + mean) / s) ** 2) / (s * np.sqrt(2 * np.pi))

            lo = max(0.0, -mean - 12 * s)
            exact = quad(f, lo, -mean + 12 * s if -mean > 0 else 40 * s / max(k, 1.0),
                         epsabs=0, epsrel=1e-13, limit=200)[0]  # fmt: skip
            bound = inward_speed_bound(np.array(mean), np.array(s * s))
            assert bound >= exact * (1 - 1e-9)
            assert bound <= exact * (1 + 1.0 / max(k, 1.0) ** 2) + 1e-300
    assert inward_speed_bound(np.array(-0.3), np.array(0.0)) == pytest.approx(0.3)
    assert inward_speed_bound(np.array(0.3), np.array(0.0)) == 0.0


def test_slab_area_against_monte_carlo_on_the_sphere():
    # the fraction of 10^6 uniform points on the sphere inside the slab: standard error
    # sqrt(p (1 - p) / n) <= 5e-4; 5 standard errors allowed
    rng = np.random.default_rng(3)
    u = rng.normal(size=(1_000_000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    r = 1.7
    for lo, hi in ((-0.3, 0.4), (1.2, 3.0), (-5.0, -1.0), (-2.0, 2.0), (0.5, 0.5001)):
        p = np.mean((r * u[:, 1] >= lo) & (r * u[:, 1] <= hi))
        area = slab_area(np.array(lo), np.array(hi), np.array(r))
        assert area / (4 * np.pi * r**2) == pytest.approx(
            p, abs=5 * np.sqrt(p * (1 - p) / 1e6) + 1e-6
        )


def test_box_area_bound_against_monte_carlo_on_the_sphere():
    # as above (10^6 uniform points, 5 standard errors): the bound is never below the sampled
    # area, and near the value where the box is a small patch facing one axis (the projection
    # is then nearly exact) or a band (the slab is exact)
    rng = np.random.default_rng(4)
    u = rng.normal(size=(1_000_000, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    r = 2.0
    boxes = [  # (lo, hi, the largest bound / area allowed)
        ([1.8, -0.2, -0.1], [2.5, 0.2, 0.1], 1.15),  # a patch around the x pole
        ([-0.3, -3.0, -3.0], [0.3, 3.0, 3.0], 1.02),  # a band around the equator: the slab
        ([-1.0, 0.5, -2.0], [1.0, 1.9, 2.0], 1e9),
        ([0.2, 0.2, 0.2], [1.5, 1.5, 1.5], 1e9),
        ([-2.0, -2.0, -2.0], [2.0, 2.0, 2.0], 1.02),  # the whole sphere
    ]
    for lo, hi, ratio in boxes:
        lo, hi = np.array(lo), np.array(hi)
        p = np.mean(np.all((r * u >= lo) & (r * u <= hi), axis=1))
        area = 4 * np.pi * r**2 * p
        se = 4 * np.pi * r**2 * np.sqrt(p * (1 - p) / 1e6)
        bound = box_area_bound(lo, hi, np.array(r))
        assert bound >= area - 5 * se
        assert bound <= ratio * (area + 5 * se)


def test_dual_identity_holds_on_the_sphere():
    # q(x) = g(t) + (x - x_t)^T (Lambda^-1 + t I) (x - x_t) for |x| = R and any t in the domain
    rng = np.random.default_rng(21)
    u = rng.normal(size=(50, 3))
    x = 1.7 * u / np.linalg.norm(u, axis=1)[:, None]
    for _ in range(20):
        lam, m = np.exp(rng.uniform(-4, 2, 3)), rng.normal(size=3) * 2
        t = rng.uniform(-0.99 / lam.max(), 5.0)
        g = dual_value(np.array([t]), m[None], lam[None], np.array([1.7]))[0]
        x_t = m / (1 + t * lam)
        q = np.sum((x - m) ** 2 / lam, 1)
        rhs = g + np.sum((x - x_t) ** 2 * (1 / lam + t), 1)
        np.testing.assert_allclose(rhs, q, rtol=1e-10, atol=1e-10 * np.abs(q).max())


def test_surface_gaussian_integral_is_above_a_dense_quadrature():
    # Gauss-Legendre in cos(theta) x trapezoid in psi (600 x 1200 nodes) over the sphere,
    # Gaussians 0.05-3 R wide, centred inside, on and outside the sphere
    rng = np.random.default_rng(8)
    radius = 2.0
    x, w = np.polynomial.legendre.leggauss(600)
    psi = np.arange(1200) * 2 * np.pi / 1200
    ct, st = x[:, None], np.sqrt(1 - x[:, None] ** 2)
    pts = radius * np.stack([st * np.cos(psi), st * np.sin(psi), ct + 0 * psi], -1)
    near = []
    for k in range(24):
        D = 1.0 / (np.exp(rng.uniform(np.log(0.05), np.log(3.0), 3)) * radius) ** 2
        u = rng.normal(size=3)
        # the second half on the sphere, as the dual's centre lies where the bound uses it
        centre = rng.normal(size=3) * radius if k < 12 else radius * u / np.linalg.norm(u)
        s = np.sum((pts - centre) ** 2 * D, -1)
        reference = radius**2 * np.sum(np.exp(-0.5 * s).sum(1) * w) * 2 * np.pi / 1200
        bound = surface_gaussian_integral(centre[None], D[None], np.array([radius]))[0]
        assert bound >= reference * (1 - 1e-6)
        if k >= 12:
            near.append(bound / reference)
    # centred on the sphere it is within a small factor (measured 2.6-7.2 x the quadrature)
    assert max(near) < 10
