"""``entry_rate_kernel.inward_speed`` (E[(-X)^+], X ~ N(mean, var), compiled) against an
independent numerical integration over the whole range of k = mean / s until exp underflows."""

import math

import numba
import numpy as np
import pytest
from scipy.integrate import quad

from rvops.safety.entry_rate_kernel import inward_speed


@numba.njit(cache=False)
def _compiled(mean, var):
    out = np.empty(mean.size)
    for i in range(mean.size):
        out[i] = inward_speed(mean[i], var[i])
    return out


def _reference(k: float) -> float:
    """E[(-Z - k)^+] for Z ~ N(0, 1) by quad: phi(k) int_0^inf w exp(-k w - w^2 / 2) dw for
    k > 0 (the scaled form: no cancellation, no underflow), int_0^inf w phi(k + w) dw split at w = -k else."""
    if k > 0:
        val, _ = quad(lambda w: w * math.exp(-k * w - 0.5 * w * w), 0, np.inf,
                      epsabs=0, epsrel=1e-13, limit=200)  # fmt: skip
        return math.exp(-0.5 * k * k) / math.sqrt(2 * math.pi) * val

    def f(w):
        return w * math.exp(-0.5 * (k + w) ** 2) / math.sqrt(2 * math.pi)

    opts = {"epsabs": 0, "epsrel": 1e-13, "limit": 200}
    val = quad(f, 0, -k, **opts)[0] + quad(f, -k, np.inf, **opts)[0]  # split at the peak
    return val


K_GRID = np.r_[np.linspace(-40.0, 38.0, 157), 4.0 + 1e-12, 7.9, 8.0, 8.1, 10.0]


@pytest.mark.parametrize("s", [1.0, 3e-3, 250.0])
def test_matches_the_integral_to_1e_12_for_every_k(s):
    ref = np.array([_reference(k) for k in K_GRID])
    got = _compiled(K_GRID * s, np.full(K_GRID.size, s * s))
    assert np.all(ref > 0)  # exp(-38^2 / 2) ~ 1e-314: still a (subnormal) number
    normal = ref * s > 1e-300  # below it the reference's last digits are subnormal too
    np.testing.assert_allclose(got[normal], s * ref[normal], rtol=1e-12, atol=0)
    np.testing.assert_allclose(got[~normal], s * ref[~normal], rtol=1e-6, atol=0)


def test_the_deterministic_limit():
    """s -> 0: max(-mean, 0) (Coppola eq. 39), continuously and at var = 0 exactly."""
    mean = np.array([-0.3, -0.3, 0.3, 0.3, -2.0, 0.0])
    var = np.array([0.0, 1e-30, 0.0, 1e-30, 1e-320, 0.0])
    got = _compiled(mean, var)
    np.testing.assert_allclose(got, [0.3, 0.3, 0.0, 0.0, 2.0, 0.0], rtol=1e-14, atol=0)
    assert np.all(np.isfinite(_compiled(np.array([1e300, -1e300]), np.array([1e-300, 1e-300]))))


def test_zero_where_the_gaussian_tail_underflows():
    """k beyond ~38.6: exp(-k^2 / 2) is 0 in double, so is the outward-flow rate (to all digits
    the reference has: its value is below the smallest subnormal)."""
    k = np.array([38.7, 50.0, 1e4, np.inf])
    assert math.exp(-0.5 * 38.7**2) == 0.0
    np.testing.assert_array_equal(_compiled(k * 2.0, np.full(k.size, 4.0)), 0.0)
    assert _compiled(np.array([37.0 * 2.0]), np.array([4.0]))[0] > 0.0  # a number below it
