"""Total collision probability: hand-computed 3-epoch examples (Goggin eq. 11-12, Breger
eq. 20-22), first-order agreement of the two combinations for small P_F, windows."""

import math

import numpy as np
import pytest

from rvops.errors import ConfigError, InputError
from rvops.safety.risk import goggin_window, total_collision_probability

# hand-computed values below are exact decimal arithmetic; only float rounding remains
HAND_TOL = 1e-12

PC3 = np.array([0.5, 0.2, 1.0])


def test_three_epoch_example_uniform_fault_probability():
    # P_F = 0.1: survive = 1, 0.9, 0.81 -> first fault 0.1, 0.09, 0.081
    # P_ct = 0.05, 0.018, 0.081 (eq. 11)
    r = total_collision_probability(PC3, 0.1)
    np.testing.assert_allclose(r.p_ct, [0.05, 0.018, 0.081], atol=HAND_TOL)
    assert r.breger_exact == pytest.approx(0.149, abs=HAND_TOL)  # eq. 20
    # eq. 12: 1 - 0.95 * 0.982 * 0.919 = 1 - 0.8573351
    assert r.goggin_total == pytest.approx(0.1426649, abs=HAND_TOL)
    assert r.breger_overbound == pytest.approx(0.271, abs=HAND_TOL)  # eq. 22: 0.1 + 0.09 + 0.081
    np.testing.assert_allclose(r.cumulative_breger, [0.05, 0.068, 0.149], atol=HAND_TOL)
    np.testing.assert_allclose(
        r.cumulative_goggin, [0.05, 1 - 0.95 * 0.982, 0.1426649], atol=HAND_TOL
    )


def test_three_epoch_example_with_a_manoeuvre_epoch():
    # P_F = 0.1, 0.3 (manoeuvre, 3x), 0.1: survive 1, 0.9, 0.63; first fault 0.1, 0.27, 0.063
    r = total_collision_probability(PC3, 0.1, [False, True, False], 0.3)
    np.testing.assert_allclose(r.p_fault, [0.1, 0.3, 0.1])
    np.testing.assert_allclose(r.p_ct, [0.05, 0.054, 0.063], atol=HAND_TOL)
    assert r.breger_exact == pytest.approx(0.167, abs=HAND_TOL)
    assert r.goggin_total == pytest.approx(1 - 0.95 * 0.946 * 0.937, abs=HAND_TOL)
    assert r.goggin_total == pytest.approx(0.1579181, abs=HAND_TOL)


def test_formulas_agree_to_first_order_for_small_fault_probability():
    rng = np.random.default_rng(2)
    pc = rng.uniform(0, 1, 20)
    gaps = []
    for pf in (1e-4, 1e-5):  # sum p ~ 1e-3: third-order terms ~ 0.1 % of the gap
        r = total_collision_probability(pc, pf)
        gap = r.breger_exact - r.goggin_total
        # sum p - (1 - prod(1 - p)) lies in [0, (sum p)^2 / 2]
        assert 0.0 <= gap <= 0.5 * r.breger_exact**2 * (1 + 1e-9)
        assert r.goggin_total <= r.breger_exact <= r.breger_overbound
        gaps.append(gap)
    # second order: ten times smaller P_F, a hundred times smaller gap
    assert gaps[0] / gaps[1] == pytest.approx(100.0, rel=0.02)


def test_window_and_goggin_counting_rule():
    pc = np.array([0.9, 0.1, 0.2, 0.3, 0.4])
    r = total_collision_probability(pc, 0.5, start=1, end=3)
    # counted epochs 1, 2: first fault 0.5, 0.25 -> P_ct 0.05, 0.05
    np.testing.assert_allclose(r.p_ct, [0, 0.05, 0.05, 0, 0], atol=HAND_TOL)
    win = goggin_window([False, False, False, True, True], first_maneuver_index=1)
    np.testing.assert_array_equal(win, [False, True, True, False, False])
    r2 = total_collision_probability(pc, 0.5, mask=win)
    np.testing.assert_allclose(r2.p_ct, r.p_ct, atol=HAND_TOL)


def test_certain_collision_saturates():
    r = total_collision_probability([1.0, 1.0], 1.0)
    assert r.goggin_total == 1.0
    assert r.breger_exact == 1.0


def test_bad_inputs_raise():
    with pytest.raises(InputError, match="probabilities in"):
        total_collision_probability([0.1, 1.5], 0.1)
    with pytest.raises(ConfigError, match="fault probabilities"):
        total_collision_probability([0.1], 2.0)
    with pytest.raises(ConfigError, match="without p_fault_per_maneuver"):
        total_collision_probability([0.1], 0.1, [True])
    with pytest.raises(InputError, match="mask must have shape"):
        total_collision_probability([0.1, 0.2], 0.1, mask=[True])


def test_a_pass_without_risk_totals_zero_not_minus_zero():
    # 1 - prod(1 - 0) came out as -expm1(0) = -0.0: "total_collision_probability": -0.0 in the
    # summary of a pass whose every Pc was 0
    r = total_collision_probability(np.zeros(5), 1e-3)
    assert math.copysign(1.0, r.goggin_total) == 1.0
    assert not np.signbit(r.cumulative_goggin).any()
    empty = total_collision_probability(np.zeros(0), 1e-3)
    assert math.copysign(1.0, empty.goggin_total) == 1.0
