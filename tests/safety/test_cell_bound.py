"""The cell upper bound on Pc (``pc_bounds.cell_bound``): rigorous against independent oracles
(the isotropic closed form, adaptive quadrature, Monte Carlo with its error bar), tight where
the whole-grid check uses it, and the compiled cell sum equal to a numpy one written here."""

import numpy as np
import pytest
from scipy.special import erfc

from rvops.safety.pc.kernels import CELL_D_LEVELS
from rvops.safety.pc_bounds import (
    CELL_SLACK,
    CELL_WINDOW_SIGMAS,
    CELLS_PER_AXIS,
    cell_bound,
    pc_upper_bound,
)
from rvops.safety.probability import pc_sphere
from tests._support.oracles import isotropic_pc, needle_quad_pc, polar_quad_pc

# The bound may sit below the exact Pc only by rounding (its inflation is 1 + 1e-9); the
# adaptive oracles are good to ~1e-10 relative.
ORACLE_RTOL = 1e-9


def _random_cases(rng, n, cond_max=1e4):
    """Means, covariances and radii from round blobs to needles, near and inside the sphere."""
    Q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    log_s = rng.uniform(-1.3, 0.7, (n, 1)) - rng.uniform(0, np.log10(cond_max) / 2, (n, 3))
    cov = np.einsum("nij,nj,nkj->nik", Q, (10.0**log_s) ** 2, Q)
    direction = rng.normal(size=(n, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    R = 10.0 ** rng.uniform(-0.5, 0.5, n)
    mean = direction * (R * rng.uniform(0.0, 2.0, n))[:, None]
    return mean, cov, R


def test_cell_bound_above_the_isotropic_closed_form():
    """r ~ N(mu, s^2 I): the closed form (tests/_support/oracles.isotropic_pc) is exact."""
    cases = [
        (s, d, R) for s in (0.05, 0.3, 1.0, 4.0) for d in (0.0, 0.5, 1.9, 3.0) for R in (1.0, 2.0)
    ]
    for s, d, R in cases:
        exact = isotropic_pc(s, d, R)
        got = cell_bound(np.array([d, 0.0, 0.0]), np.eye(3) * s * s, R)
        assert got >= exact * (1 - ORACLE_RTOL), (s, d, R)
        if exact > 1e-3:  # informative (16 cells across the sphere: a staircase within 30 %)
            assert got <= exact * 1.3, (s, d, R)


def test_cell_bound_above_adaptive_quadrature_oracles():
    """Random anisotropic cases against the adaptive oracles (polar for sigma_2 >= R / 10,
    the needle oracle below): the bound is never under the exact value."""
    rng = np.random.default_rng(3)
    mean, cov, R = _random_cases(rng, 40)
    checked = 0
    for i in range(len(R)):
        lam = np.linalg.eigvalsh(cov[i])
        oracle = polar_quad_pc if np.sqrt(lam[1]) >= 0.1 * R[i] else needle_quad_pc
        exact = oracle(mean[i], cov[i], R[i])
        if exact < 1e-12:
            continue
        got = float(cell_bound(mean[i], cov[i], R[i]))
        assert got >= exact * (1 - ORACLE_RTOL), (i, got, exact)
        checked += 1
    assert checked >= 25


def test_cell_bound_above_monte_carlo():
    """A needle grazing the sphere and a pancake through it: the bound is above the Monte
    Carlo estimate minus 5 standard errors (and, being tight, below it plus 15 % + 5 errors)."""
    rng = np.random.default_rng(5)
    cases = [
        (np.array([0.3, 1.6, 0.0]), np.diag([9.0, 0.01, 0.02])),
        (np.array([0.0, 0.5, 1.2]), np.diag([2.0, 1.5, 0.04])),
    ]
    n = 2_000_000
    for mean, cov in cases:
        x = rng.multivariate_normal(mean, cov, size=n)
        hit = np.sum(x * x, axis=1) <= 4.0
        p, se = hit.mean(), hit.std() / np.sqrt(n)
        got = float(cell_bound(mean, cov, 2.0))
        assert got >= p - 5 * se
        assert got <= 1.15 * p + 5 * se


def test_cell_bound_is_tighter_than_the_slab_bounds_where_the_check_needs_it():
    """Bulk cases (Pc > 1e-3) of blobs comparable to the sphere: the slab bounds
    (``pc_upper_bound``) are loose there, the cell bound typically within 20 % of pc_sphere (a few % on needles like the risky grid points)."""
    rng = np.random.default_rng(9)
    mean, cov, R = _random_cases(rng, 400, cond_max=1e3)
    pc = pc_sphere(mean, cov, R)
    bulk = (pc > 1e-3) & (pc < 0.9)  # not on a plateau, where every bound is ~1
    assert bulk.sum() > 50
    cells = np.array([cell_bound(mean[i], cov[i], R[i]) for i in np.nonzero(bulk)[0]])
    slabs = np.array([pc_upper_bound(mean[i], cov[i], R[i]) for i in np.nonzero(bulk)[0]])
    assert np.all(cells >= pc[bulk] * (1 - 1e-6))  # pc_sphere is good to 1e-6
    assert np.median(cells / pc[bulk]) < 1.2
    assert np.mean(cells < slabs) > 0.7


def _numpy_cell_sum(m, s, R, levels=None, n=CELLS_PER_AXIS, K=CELL_WINDOW_SIGMAS):
    """The cell sum of one principal-frame case, whole arrays (no slack); D at the cell's
    h_max, or at the next of ``levels`` levels of h^2 above it (as the compiled sum)."""

    def q(z):
        return 0.5 * erfc(np.abs(z) / np.sqrt(2.0))

    def mass(za, zb):
        return np.where(za >= 0, q(za) - q(zb), np.where(zb <= 0, q(zb) - q(za), 1 - q(za) - q(zb)))

    total, masses, lows = 0.0, [], []
    for ax in (0, 1):
        lo = min(max(-R, m[ax] - K * s[ax]), R)
        hi = max(min(R, m[ax] + K * s[ax]), lo)
        e = lo + (hi - lo) * np.arange(n + 1) / n
        z = (e - m[ax]) / s[ax]
        masses.append(np.maximum(mass(z[:-1], z[1:]), 0.0))
        lows.append(
            np.where((e[:-1] <= 0) & (e[1:] >= 0), 0.0, np.minimum(abs(e[:-1]), abs(e[1:])))
        )
        total += mass((-R - m[ax]) / s[ax], z[0]) + mass(z[-1], (R - m[ax]) / s[ax])
    h2 = R * R - lows[0][:, None] ** 2 - lows[1][None, :] ** 2
    if levels is not None:
        step = R * R / levels
        h2 = np.where(h2 > 0, np.minimum(np.ceil(h2 / step), levels) * step, h2)
    h = np.sqrt(np.maximum(h2, 0.0))
    a, b = (abs(m[2]) - h) / s[2], (abs(m[2]) + h) / s[2]
    d = np.where(h2 > 0, np.where(a >= 0, q(a) - q(b), 1 - q(a) - q(b)), 0.0)
    return total + float(masses[0] @ d @ masses[1])


def test_compiled_cell_sum_equals_numpy():
    """Equal to the numpy sum with D on the same h^2 levels, and above the sum with D at
    each cell's own h_max (rounding h^2 up to a level only loosens the bound)."""
    rng = np.random.default_rng(13)
    mean, cov, R = _random_cases(rng, 60)
    for i in range(len(R)):
        lam, vec = np.linalg.eigh(cov[i])
        m, s = vec.T @ mean[i], np.sqrt(lam)
        ref = _numpy_cell_sum(m, s, R[i], levels=CELL_D_LEVELS)
        got = float(cell_bound(mean[i], cov[i], R[i]))
        assert got == pytest.approx(min(ref * (1 + 1e-9) + 1e-300, 1.0), rel=1e-11, abs=1e-300)
        assert ref >= _numpy_cell_sum(m, s, R[i]) * (1 - 1e-13)


def test_slack_loosens_the_bound_by_at_most_its_share_of_the_level():
    rng = np.random.default_rng(17)
    mean, cov, R = _random_cases(rng, 200)
    exact = cell_bound(mean, cov, R[0])
    level = 10.0 ** rng.uniform(-12, 0, 200)
    loose = cell_bound(mean, cov, R[0], level)
    assert np.all(loose >= exact * (1 - 1e-12))
    assert np.all(loose <= exact + CELL_SLACK * level * (1 + 1e-9))
    assert np.any(loose > exact)  # the slack was used somewhere


def test_degenerate_cell_axis_gives_no_bound():
    """A zero sigma on a cell axis (rank-deficient covariance): 1, never a wrong number."""
    got = cell_bound(np.zeros(3), np.diag([0.0, 1.0, 4.0]), 2.0)
    assert got == 1.0
