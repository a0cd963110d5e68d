"""The physical bounds of ``rvops.telemetry.bounds``: NaN anywhere in a vector or a covariance
is beyond them (Python's max would skip a NaN that is not the first entry)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rvops.telemetry import bounds


@pytest.mark.parametrize("where", [0, 1, 2])
def test_a_nan_component_is_beyond_the_bound_wherever_it_is(where):
    position = [1.0, 2.0, 3.0]
    position[where] = math.nan
    assert bounds.vector_problem("position", position, 1e8, "m") == (
        "position has a component of nan m, beyond 1e+08 m"
    )
    state = [1.0, 2.0, 3.0, 0.1, 0.2, 0.3]
    state[3 + where] = math.nan
    assert bounds.state_problem(state, "state ") == (
        "state velocity has a component of nan m/s, beyond 100000 m/s"
    )


def test_a_nan_off_the_diagonal_is_beyond_the_bound():
    cov = np.eye(3)
    cov[0, 2] = cov[2, 0] = math.nan
    assert bounds.covariance_problem("covariance", cov.ravel().tolist(), 3, [1e8] * 3) == (
        "covariance has an entry of nan, beyond 1e+16"
    )


def test_values_within_the_bounds_pass():
    assert bounds.vector_problem("position", [-1e8, 0.0, 1e8], 1e8, "m") is None
    assert bounds.covariance_problem("c", np.eye(3).ravel().tolist(), 3, [1e8] * 3) is None
