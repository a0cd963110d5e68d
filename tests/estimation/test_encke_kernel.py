"""The compiled Encke RK4 (rvops.estimation.encke_kernel) against its numpy reference
(relative_dynamics.propagate_relative_states(compiled=False): the same equations, so rounding only)
and both against DOP853 (rvops.dynamics.orbit.propagate_relative, rtol 1e-12)."""

from functools import partial

import numpy as np
import pytest

from rvops.bodies import EARTH, MARS, ChiefOrbit
from rvops.dynamics.orbit import DragModel, chief_state_at, propagate_relative
from rvops.estimation.relative_dynamics import DecayingAcceleration, propagate_relative_states

reference = partial(propagate_relative_states, compiled=False)

# the Encke differences of 6.8e6 m states round at ~1e-9 m; relative to a 1 km state,
# two orderings of the same sums differ by ~1e-11
ROUNDING_RTOL = 1e-10
DRAG = DragModel(3e-12, 400e3, 60e3, 0.01, 0.03)
ECCENTRIC = ChiefOrbit(EARTH, 6878e3, 0.01, 0.9, 0.3, 0.2, 0.1)


def _states(k, seed=1):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(k, 6)) * [800.0, 800.0, 200.0, 0.5, 0.5, 0.1]


def _scaled_error(a, b):
    """max |a - b| per state, relative to that state's largest position / velocity entry."""
    pos = np.abs(a - b)[:, :3].max(axis=1) / np.abs(b[:, :3]).max(axis=1)
    vel = np.abs(a - b)[:, 3:].max(axis=1) / np.abs(b[:, 3:]).max(axis=1)
    return max(pos.max(), vel.max())


@pytest.mark.parametrize(
    ("chief", "j2", "drag", "dt"),
    [
        (ECCENTRIC, True, None, 10.0),
        (ECCENTRIC, False, None, 45.0),
        (ECCENTRIC, True, DRAG, 65.0),
        (ChiefOrbit.circular(MARS, 479e3), True, None, -30.0),
    ],
)
def test_kernel_equals_numpy_reference(chief, j2, drag, dt):
    X = _states(13)
    c0 = chief_state_at(chief, 100.0, j2, drag)
    c1 = chief_state_at(chief, 100.0 + dt, j2, drag)
    fast = propagate_relative_states(chief.body, c0, c1, X, dt, j2, 20.0, drag=drag)
    ref = reference(chief.body, c0, c1, X, dt, j2, 20.0, drag=drag)
    assert _scaled_error(fast, ref) < ROUNDING_RTOL


def test_kernel_and_reference_match_dop853_with_drag():
    # RK4 at 20 s steps over 300 s: truncation ~(n h)^5 per step, < 1e-6 m at 1 km
    X = _states(3, seed=4)
    c0 = chief_state_at(ECCENTRIC, 0.0, True, DRAG)
    c1 = chief_state_at(ECCENTRIC, 300.0, True, DRAG)
    exact = propagate_relative(ECCENTRIC, X, [300.0], True, DRAG)[:, 0]
    for f in (propagate_relative_states, reference):
        got = f(EARTH, c0, c1, X, 300.0, True, 20.0, drag=DRAG)
        np.testing.assert_allclose(got[:, :3], exact[:, :3], atol=1e-5)
        np.testing.assert_allclose(got[:, 3:], exact[:, 3:], atol=1e-7)


def test_decaying_acceleration_goes_through_the_reference():
    X = _states(4)
    extra = DecayingAcceleration(np.full((4, 3), 1e-5), 200.0)
    c0, c1 = chief_state_at(ECCENTRIC, 0.0), chief_state_at(ECCENTRIC, 30.0)
    np.testing.assert_array_equal(
        propagate_relative_states(EARTH, c0, c1, X, 30.0, True, 20.0, extra),
        reference(EARTH, c0, c1, X, 30.0, True, 20.0, extra),
    )
