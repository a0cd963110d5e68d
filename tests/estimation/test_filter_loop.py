"""The filter loop in batches (``FilterLoop``, the streaming analysis' filter stage) equals the
whole pass at once, bit for bit, through re-acquisition, manoeuvre detection, burn
absorption and known burns, for any batch boundaries; burns made known as a stream reveals
them give the same history as burns known up front."""

import numpy as np
import pytest

from rvops.dynamics.maneuvers import ImpulsiveManeuver
from rvops.estimation.filtering import FilterLoop, run_filter
from rvops.estimation.kalman import CWKalmanFilter
from rvops.estimation.recovery import MANEUVER_DETECTED, REACQUIRED, RecoveryConfig
from tests.estimation.test_recovery import (
    CIRCLE,
    HOP_DV,
    HOP_T_S,
    N_RAD_S,
    TIGHT_PRIOR_MPS,
    fixes,
    trajectory,
)


def batched(make_filter, meas, burns, recovery, sizes, reveal_burns=False):
    """Filter ``meas`` in batches of the given sizes (cycled); the histories concatenated.
    ``reveal_burns``: each burn is made known just before the batch that first reaches its
    time (as a time-ordered stream shows it), the later ones at the end."""
    loop = FilterLoop(make_filter(), () if reveal_burns else burns, recovery)
    shown = -np.inf
    parts, start, i = [], 0, 0
    while start < len(meas):
        stop = min(len(meas), start + sizes[i % len(sizes)])
        if reveal_burns:
            upto = meas[stop - 1].t_s
            loop.add_burns(b for b in burns if shown < b.t_s <= upto)
            shown = upto
        parts.append(loop.run(meas[start:stop]))
        start, i = stop, i + 1
    if reveal_burns:
        loop.add_burns(b for b in burns if b.t_s > shown)
    return parts, loop.finish()


def assert_same(whole, parts, unapplied):
    for name in ("t_s", "x", "P", "innovation", "nis", "accepted", "nav_event"):
        joined = np.concatenate([getattr(p, name) for p in parts])
        np.testing.assert_array_equal(joined, getattr(whole, name), err_msg=name)
    assert [e for p in parts for e in p.nav_events] == whole.nav_events
    got = [d.t_s for p in parts for d in p.detected_maneuvers]
    assert got == [d.t_s for d in whole.detected_maneuvers]
    np.testing.assert_array_equal(np.concatenate([p.maneuver_epochs_s for p in parts]),
                                  whole.maneuver_epochs_s)  # fmt: skip
    np.testing.assert_array_equal(unapplied, whole.unapplied_maneuver_epochs_s)
    assert [r for p in parts for r in p.rejected] == whole.rejected


@pytest.mark.parametrize("sizes", [[1], [7, 1, 30], [250]])
def test_a_lock_out_and_its_reacquisition_in_batches_equal_the_whole_pass(sizes):
    meas = fixes(trajectory(CIRCLE, 400), np.random.default_rng(2))

    def make():
        return CWKalmanFilter(N_RAD_S, initial_velocity_sigma_mps=TIGHT_PRIOR_MPS)

    whole = run_filter(make(), meas, recovery=RecoveryConfig())
    assert REACQUIRED in [e.kind for e in whole.nav_events]
    parts, unapplied = batched(make, meas, (), RecoveryConfig(), sizes)
    assert_same(whole, parts, unapplied)


@pytest.mark.parametrize("sizes", [[1], [13, 2], [150]])
def test_a_detected_manoeuvre_in_batches_equals_the_whole_pass(sizes):
    hold = np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0])
    meas = fixes(trajectory(hold, 200, [(HOP_T_S, HOP_DV)]), np.random.default_rng(8))
    cfg = RecoveryConfig(detect_maneuvers=True)
    whole = run_filter(CWKalmanFilter(N_RAD_S), meas, recovery=cfg)
    assert MANEUVER_DETECTED in [e.kind for e in whole.nav_events]
    parts, unapplied = batched(lambda: CWKalmanFilter(N_RAD_S), meas, (), cfg, sizes)
    assert_same(whole, parts, unapplied)


@pytest.mark.parametrize("reveal", [False, True])
def test_known_burns_in_batches_equal_the_whole_pass(reveal):
    hold = np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0])
    meas = fixes(trajectory(hold, 120, [(HOP_T_S, HOP_DV)]), np.random.default_rng(3))
    # one burn before the first fix, one on a fix's instant, one after the last fix
    burns = [ImpulsiveManeuver(t, HOP_DV) for t in (-5.0, HOP_T_S, 600.0, 5000.0)]
    whole = run_filter(CWKalmanFilter(N_RAD_S), meas, burns, RecoveryConfig())
    assert whole.maneuver_epochs_s.size == 2
    assert whole.unapplied_maneuver_epochs_s.size == 2
    parts, unapplied = batched(
        lambda: CWKalmanFilter(N_RAD_S), meas, burns, RecoveryConfig(), [1, 60], reveal
    )
    assert_same(whole, parts, unapplied)
