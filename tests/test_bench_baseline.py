"""The benchmark's competent numpy baseline computes what rvops computes, on the same epochs
(else its ratio means nothing): Pc within its Gauss-Legendre accuracy, the same indicator
instants, Eberly's distance to rounding."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks import baseline
from benchmarks.assessment import benchmark_epochs
from rvops.dynamics.cw import cw_stm
from rvops.safety.assess import AssessmentConfig, assess_epochs
from rvops.safety.ellipsoid import ellipsoid_distance
from rvops.safety.probability import pc_sphere

R = 2.0
GL_REL = 1e-4  # the 64 x 64 Gauss-Legendre rule's accuracy on these cases (pc_sphere: 1e-6)


@pytest.fixture(scope="module")
def epochs():
    chief, t, x, P = benchmark_epochs(6)
    tau = baseline.grid_times(chief.period_s, 1.0, 1000)
    return chief, t, x, P, tau, baseline.hcw_stm(chief.mean_motion_rad_s, tau)


def test_hcw_stm_is_rvops_cw_stm(epochs):
    chief, *_, tau, phi = epochs
    np.testing.assert_allclose(phi, cw_stm(chief.mean_motion_rad_s, tau), rtol=1e-12, atol=1e-9)


def test_pc_and_ellipsoid_distance_agree_point_by_point(epochs):
    *_, x, P, _, phi = epochs
    means, covs = baseline.predict(x, P, phi)
    pick = np.random.default_rng(0).choice(means.shape[0] * means.shape[1], 300, replace=False)
    m, c = means.reshape(-1, 3)[pick], covs.reshape(-1, 3, 3)[pick]
    ref = pc_sphere(m, c, R)
    got = baseline.pc_gl(m, c, R)
    big = ref > 1e-12
    assert big.sum() > 30
    np.testing.assert_allclose(got[big], ref[big], rtol=GL_REL)
    np.testing.assert_allclose(got[~big], ref[~big], atol=1e-15)
    lam, _, mp = baseline.principal(c, m)
    np.testing.assert_allclose(
        baseline.ellipsoid_distance(lam, mp), ellipsoid_distance(np.zeros(3), m, c), atol=1e-9
    )


def test_epoch_maxima_agree_with_assess_epochs(epochs):
    chief, t, x, P, _, phi = epochs
    full = assess_epochs(t, x, P, chief, AssessmentConfig(hardbody_radius_m=R))
    instants = assess_epochs(
        t, x, P, chief, AssessmentConfig(hardbody_radius_m=R, grid_check=False)
    )
    pc_i, dist = baseline.assess_instants(x, P, phi, R)
    pc_g, dist_g, evaluated = baseline.assess_grid(x, P, phi, R, 1e-8)
    above = full.pc_max >= 1e-8  # the whole-grid check's floor
    assert above.sum() >= 3
    np.testing.assert_allclose(pc_i, instants.pc_max, rtol=GL_REL, atol=1e-15)
    np.testing.assert_allclose(pc_g[above], full.pc_max[above], rtol=GL_REL)
    assert evaluated > 0
    np.testing.assert_allclose(dist, full.ellipsoid_distance_m, atol=1e-9)
    np.testing.assert_array_equal(dist, dist_g)
