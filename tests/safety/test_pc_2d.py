"""Foster's 2D Pc (``conjunction.pc_2d_foster``): the Gaussian over the hard-body circle,
against the isotropic closed form (the noncentral chi-square with 2 degrees of freedom) and,
for any covariance, a composite Simpson rule of 2e6 points in theta (x1 = R sin theta) over
the whole circle. Densities far narrower than the circle (R / sigma up to 1e8) are the cases
one rule over the whole circle missed: a certain collision read as Pc 0."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import ndtr
from scipy.stats import ncx2

from rvops.safety.conjunction import pc_2d_foster

V_ALONG_Z = np.array([0.0, 0.0, 7.0])  # the encounter plane is the x-y plane
ISOTROPIC_RTOL = 1e-10
SIMPSON_RTOL = 1e-9  # Simpson's own error on 2e6 points: ~4e-12 on the measured cases


def in_plane(mean2, cov2):
    cov = np.diag([0.0, 0.0, 1.0])
    cov[:2, :2] = cov2
    return np.array([*mean2, 0.0]), cov


@pytest.mark.parametrize(
    "sigma_m, miss_m, radius_m",
    [
        (1e-5, 5.05, 15.0),  # Alfano case 1 with both covariances scaled by 1e-12: was 0
        (80.0, 5.05, 1e6),  # a 1,000 km hard-body radius: was 0
        (1e-3, 0.999, 1.0),  # the mean 1 sigma inside the rim: was 4.7e-8
        (1.0, 0.5, 1.0),
        (3.0, 10.0, 2.0),
        (1e3, 50.0, 10.0),
        (0.2, 3.0, 1.0),
    ],
)
def test_isotropic_covariances_match_the_noncentral_chi_square(sigma_m, miss_m, radius_m):
    r, cov = in_plane([miss_m, 0.0], np.eye(2) * sigma_m**2)
    exact = ncx2.cdf((radius_m / sigma_m) ** 2, 2, (miss_m / sigma_m) ** 2)
    assert pc_2d_foster(r, V_ALONG_Z, cov, radius_m) == pytest.approx(exact, rel=ISOTROPIC_RTOL)


def simpson_over_the_circle(mean2, cov2, radius_m, n=2_000_001):
    lam, vec = np.linalg.eigh(cov2)
    m = vec.T @ mean2
    s_outer, s_inner = np.sqrt(lam[1]), np.sqrt(lam[0])
    theta = np.linspace(-np.pi / 2, np.pi / 2, n)
    x1, half = radius_m * np.sin(theta), radius_m * np.cos(theta)
    f = (
        np.exp(-0.5 * ((x1 - m[1]) / s_outer) ** 2) / (np.sqrt(2 * np.pi) * s_outer)
        * (ndtr((half - m[0]) / s_inner) - ndtr((-half - m[0]) / s_inner)) * half
    )  # fmt: skip
    h = theta[1] - theta[0]
    return h / 3 * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum())


def test_any_covariance_matches_a_dense_simpson_rule():
    # sigmas from 1e-3 R to 1e3 R, axis ratios to 1e3 (the dense rule resolves a density of
    # 1e-3 R with ~1,000 points across it), means to 3 R, any orientation
    rng = np.random.default_rng(20261218)
    checked = 0
    for _ in range(24):
        s_a = 10 ** rng.uniform(-3, 3)
        s_b = float(np.clip(s_a * 10 ** rng.uniform(-3, 3), 1e-3, 1e3))
        a = rng.uniform(0, np.pi)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        cov2 = rot @ np.diag([s_a**2, s_b**2]) @ rot.T
        mean2 = rng.normal(size=2) * 10 ** rng.uniform(-2, 0.5)
        expected = simpson_over_the_circle(mean2, cov2, 1.0)
        if expected < 1e-12:
            continue
        r, cov = in_plane(mean2, cov2)
        assert pc_2d_foster(r, V_ALONG_Z, cov, 1.0) == pytest.approx(expected, rel=SIMPSON_RTOL)
        checked += 1
    assert checked >= 15


def test_a_density_far_narrower_than_the_circle_keeps_its_mass():
    # sigma 1e-8 R across, 1e-2 R along the chord: P = the 1D mass inside the chord at x
    r, cov = in_plane([0.3, 0.2], np.diag([1e-4, 1e-16]))
    half_chord = np.sqrt(1.0 - 0.2**2)
    expected = ndtr((half_chord - 0.3) / 1e-2) - ndtr((-half_chord - 0.3) / 1e-2)
    assert pc_2d_foster(r, V_ALONG_Z, cov, 1.0) == pytest.approx(expected, rel=1e-9)
