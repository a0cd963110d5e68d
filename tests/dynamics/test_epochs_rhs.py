"""The compiled right-hand side of ``propagate_relative_epochs`` against the numpy reference
``orbit.acceleration``, and the stacked propagation against one ``propagate_relative`` per
epoch (its own ODE system, numpy right-hand side)."""

import numpy as np
import pytest

from rvops.bodies import MARS, ChiefOrbit
from rvops.dynamics.epochs_rhs import epochs_rhs
from rvops.dynamics.orbit import acceleration, propagate_relative, propagate_relative_epochs

CHIEF = ChiefOrbit.circular(MARS, 479e3, 0.0)


@pytest.mark.parametrize("j2", [True, False])
def test_rhs_is_the_acceleration_of_every_body(j2):
    rng = np.random.default_rng(5)
    E, K = 4, 3
    chiefs = rng.normal(size=(E, 6)) * [1e5, 1e5, 1e5, 10, 10, 10] + [3.8e6, 0, 5e5, 0, 3.4e3, 0]
    diffs = rng.normal(size=(E, K, 6)) * [50, 50, 20, 0.05, 0.05, 0.02]
    y = np.concatenate([chiefs.ravel(), diffs.ravel()])
    dy = epochs_rhs(MARS, E, K, j2)(0.0, y)
    deputies = chiefs[:, None] + diffs
    acc_c = acceleration(MARS, chiefs[:, :3], chiefs[:, 3:], j2)
    acc_d = acceleration(MARS, deputies[..., :3], deputies[..., 3:], j2)
    d_c, d_d = dy[: 6 * E].reshape(E, 6), dy[6 * E :].reshape(E, K, 6)
    np.testing.assert_array_equal(d_c[:, :3], chiefs[:, 3:])
    np.testing.assert_array_equal(d_d[..., :3], diffs[..., 3:])
    np.testing.assert_allclose(d_c[:, 3:], acc_c, rtol=1e-15, atol=0)
    # the differences of two ~3.6 m/s^2 accelerations: rounding of each, not of the difference
    np.testing.assert_allclose(d_d[..., 3:], acc_d - acc_c[:, None], rtol=0, atol=1e-14)
    assert np.abs(acc_d - acc_c[:, None]).max() > 1e-6  # a difference the check can see


def test_stacked_epochs_equal_one_propagation_per_epoch():
    rng = np.random.default_rng(6)
    E, K = 3, 5
    rel0 = rng.normal(size=(E, K, 6)) * [50, 50, 20, 0.05, 0.05, 0.02]
    t0 = np.array([0.0, 1234.5, 4000.0])
    tau = np.linspace(0.0, CHIEF.period_s, 25)
    stacked = propagate_relative_epochs(CHIEF, rel0, t0, tau)
    for e in range(E):
        alone = propagate_relative(CHIEF, rel0[e], t0[e] + tau, t0_s=t0[e])
        scale = np.array([1.0, 1.0, 1.0, 1e-3, 1e-3, 1e-3])  # m and mm/s
        np.testing.assert_allclose(stacked[e] / scale, alone / scale, rtol=0, atol=1e-6)
