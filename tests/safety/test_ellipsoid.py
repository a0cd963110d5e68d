"""Error ellipsoid and Eberly's signed distance (Posch §4.2) against brute-force minimisation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from rvops.errors import CovarianceError, InputError
from rvops.safety.ellipsoid import K_3SIGMA_3D, ellipsoid_distance, error_ellipsoid
from tests._support.oracles import brute_force_ellipsoid_distance

# Brute force: 150 x 300 grid, 3 starts, + Nelder-Mead (xatol 1e-13) reaches ~1e-12 m on these sizes.
DIST_ABS_TOL = 1e-9
# Exact geometric cases are computed in closed form: rounding only.
EXACT_TOL = 1e-12


def _random_cov(rng, coincident=False):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    lam = 10 ** rng.uniform(-2, 1, 3)
    if coincident:
        lam[1] = lam[2]
    cov = q @ np.diag(lam) @ q.T
    return 0.5 * (cov + cov.T)


def test_k_is_the_3d_three_sigma_level():
    # Posch §4.2.1 (Maybeck 1979): k = 14.157 holds 99.7 % of a 3D Gaussian.
    assert chi2.cdf(K_3SIGMA_3D, 3) == pytest.approx(0.9973, abs=1e-4)


def test_error_ellipsoid_axes_and_rotation():
    rng = np.random.default_rng(0)
    covs = np.array([_random_cov(rng) for _ in range(10)])
    half, rot = error_ellipsoid(covs)
    assert np.allclose(np.linalg.det(rot), 1.0)
    assert np.all(np.diff(half, axis=-1) <= 0)
    for c, h, r in zip(covs, half, rot, strict=True):
        lam = h**2 / K_3SIGMA_3D
        np.testing.assert_allclose(c @ r, r * lam, atol=1e-12 * lam.max())


@pytest.mark.parametrize("case", ["outside", "inside", "principal_plane", "axis", "coincident"])
def test_distance_against_brute_force(case):
    rng = np.random.default_rng(
        ["outside", "inside", "principal_plane", "axis", "coincident"].index(case)
    )
    for _ in range(6):
        cov = _random_cov(rng, coincident=case == "coincident")
        center = rng.normal(size=3)
        half, rot = error_ellipsoid(cov)
        u = rng.normal(size=3)
        u = u / np.linalg.norm(u / half)  # on the surface in ellipsoid axes
        u *= {"outside": rng.uniform(1.05, 3.0), "inside": rng.uniform(0.05, 0.95)}.get(
            case, rng.uniform(0.1, 2.0)
        )
        if case == "principal_plane":
            u[rng.integers(3)] = 0.0  # y_i = 0 (incl. the smallest axis: Eberly's reduction)
        if case == "axis":
            u[[i for i in range(3) if i != rng.integers(3)]] = 0.0
        if case == "coincident":
            u[2] = 0.0
        point = center + rot @ u
        ref = brute_force_ellipsoid_distance(point, center, half, rot)
        assert float(ellipsoid_distance(point, center, cov)) == pytest.approx(ref, abs=DIST_ABS_TOL)


def test_exact_cases():
    k = K_3SIGMA_3D
    # Prolate spheroid, extents (2, 1, 1): centre -> -1 (nearest along a minor axis).
    cov = np.diag([4.0, 1.0, 1.0]) / k
    assert ellipsoid_distance([0, 0, 0], [0, 0, 0], cov) == pytest.approx(-1.0, abs=EXACT_TOL)
    # On the long axis inside at 0.5: Eberly's off-axis foot point, x0 = 4*0.5/3.
    x0 = 4 * 0.5 / 3
    expected = -np.hypot(x0 - 0.5, np.sqrt(1 - (x0 / 2) ** 2))
    assert ellipsoid_distance([0.5, 0, 0], [0, 0, 0], cov) == pytest.approx(expected, abs=EXACT_TOL)
    # Outside on the long axis: |y0| - e0.
    assert ellipsoid_distance([3.0, 0, 0], [0, 0, 0], cov) == pytest.approx(1.0, abs=EXACT_TOL)
    # Sphere of radius 2: |p - c| - 2 everywhere.
    sph = np.eye(3) * 4.0 / k
    p = np.array([[0.3, -0.4, 0.1], [3.0, 1.0, -2.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(
        ellipsoid_distance(p, [0, 0, 0], sph), np.linalg.norm(p, axis=1) - 2.0, atol=EXACT_TOL
    )
    # On the surface: 0.
    assert abs(ellipsoid_distance([0, 1.0, 0], [0, 0, 0], cov)) <= EXACT_TOL


def test_vectorised_matches_elementwise():
    rng = np.random.default_rng(9)
    covs = np.array([_random_cov(rng) for _ in range(8)]).reshape(2, 4, 3, 3)
    pts = rng.normal(size=(2, 4, 3)) * 3
    d = ellipsoid_distance(pts, np.zeros(3), covs)
    assert d.shape == (2, 4)
    for i in range(2):
        for j in range(4):
            assert d[i, j] == pytest.approx(
                float(ellipsoid_distance(pts[i, j], np.zeros(3), covs[i, j])), abs=1e-14
            )


def test_bad_inputs_raise():
    with pytest.raises(CovarianceError, match="shape"):
        error_ellipsoid(np.eye(2))
    with pytest.raises(CovarianceError, match="positive semi-definite"):
        error_ellipsoid(np.diag([1.0, -1.0, 1.0]))
    with pytest.raises(InputError, match="k must be"):
        error_ellipsoid(np.eye(3), k=0.0)
    with pytest.raises(InputError, match="point and center"):
        ellipsoid_distance([0.0, 0.0], [0.0, 0.0, 0.0], np.eye(3))


@pytest.mark.parametrize("epochs", [7, 40_000])  # 16-bit radix keys, and 64-bit ones
def test_order_by_epoch_equals_lexsort_with_ties_infinities_and_nan(epochs):
    """The branch and bound's sort (two stable sorts) vs np.lexsort, the order it replaces:
    the same permutation, ties kept in input order."""
    from rvops.safety.ellipsoid_bounds import order_by_epoch, rank_in_epoch

    rng = np.random.default_rng(3)
    epoch = np.sort(rng.integers(0, epochs, 5000))
    values = rng.normal(size=epoch.size).round(1)  # many ties
    values[::37], values[::53], values[::91] = -np.inf, np.nan, -0.0
    order = order_by_epoch(epoch, values, epochs)
    np.testing.assert_array_equal(order, np.lexsort((values, epoch)))
    ranks = rank_in_epoch(epoch)
    np.testing.assert_array_equal(ranks, np.arange(epoch.size) - np.searchsorted(epoch, epoch))
    assert rank_in_epoch(np.zeros(0, np.int64)).size == 0
