"""The monitor and the total-risk accumulation of a pass in batches (``monitor_batch``,
``total_collision_probability(carry=...)``, ``goggin_window_batch``: what the streaming
analysis runs) equal the whole pass bit for bit, for batch boundaries anywhere, including
inside a run of warnings, at the capture and at the first manoeuvre."""

from types import SimpleNamespace

import numpy as np
import pytest

from rvops.bodies import MARS, ChiefOrbit
from rvops.safety.assess import AssessmentConfig
from rvops.safety.monitor import MonitorCarry, monitor_batch, run_monitor
from rvops.safety.risk import goggin_window, goggin_window_batch, total_collision_probability

CHIEF = ChiefOrbit.circular(MARS, 479e3, 0.0)
N = 120


def series(seed: int = 4):
    """Epochs with runs of alarm-level Pc, ellipsoid hits, a capture near the end."""
    rng = np.random.default_rng(seed)
    t = np.arange(N) * 2.0
    pc = np.where(rng.random(N) < 0.4, 10 ** rng.uniform(-4, -2, N), 10 ** rng.uniform(-12, -6, N))
    pc[30:45] = 1e-3  # a run of warnings longer than consecutive_warnings
    hit = rng.random(N) < 0.3
    x = np.zeros((N, 6))
    x[:, 1] = np.linspace(60.0, 0.5, N)  # range below the 1 m hard body at the end
    x[:, 4] = -0.25
    P = np.broadcast_to(np.eye(6) * 0.01, (N, 6, 6)).copy()
    return t, x, P, SimpleNamespace(pc_max=pc, ellipsoid_hit=hit)


def pieces(sizes):
    out, start, i = [], 0, 0
    while start < N:
        stop = min(N, start + sizes[i % len(sizes)])
        out.append(slice(start, stop))
        start, i = stop, i + 1
    return out


@pytest.mark.parametrize("sizes", [[1], [5, 11, 2], [35], [N]])
def test_the_monitor_in_batches_equals_the_whole_pass(sizes):
    t, x, P, a = series()
    cfg = AssessmentConfig(hardbody_radius_m=1.0, consecutive_warnings=3, arm_after_s=20.0)
    degraded = np.zeros(N, bool)
    degraded[50:53] = True
    whole = run_monitor(t, x, P, a, CHIEF, cfg, recommend=False, nav_degraded=degraded)
    assert {"ABORT", "CAPTURED", "NAV_DEGRADED", "WARNING"} <= set(whole.state_names)
    carry, states, transitions = MonitorCarry(), [], []
    for sl in pieces(sizes):
        part = SimpleNamespace(pc_max=a.pc_max[sl], ellipsoid_hit=a.ellipsoid_hit[sl])
        r, carry = monitor_batch(t[sl], x[sl], P[sl], part, CHIEF, cfg, False, degraded[sl], carry)
        states.append(r.states)
        transitions += r.transitions
    np.testing.assert_array_equal(np.concatenate(states), whole.states)
    assert transitions == whole.transitions


@pytest.mark.parametrize("sizes", [[1], [7, 3], [40], [N]])
@pytest.mark.parametrize("first_maneuver", [None, 0, 17, 40])
def test_the_risk_window_and_totals_in_batches_equal_the_whole_pass(sizes, first_maneuver):
    t, x, _, a = series(9)
    captured = np.maximum.accumulate(np.linalg.norm(x[:, :3], axis=1) < 1.0)
    is_man = np.zeros(N, bool)
    if first_maneuver is not None:
        is_man[[first_maneuver, first_maneuver + 30]] = True
    window = goggin_window(captured, first_maneuver)
    whole = total_collision_probability(a.pc_max, 1e-3, is_man, 1e-2, mask=window)
    carry, wcarry, parts = None, None, []
    for sl in pieces(sizes):
        w, wcarry = goggin_window_batch(
            captured[sl], is_man[sl], first_maneuver is not None, wcarry
        )
        r = total_collision_probability(a.pc_max[sl], 1e-3, is_man[sl], 1e-2, mask=w, carry=carry)
        carry = r.carry
        parts.append((w, r))
    np.testing.assert_array_equal(np.concatenate([w for w, _ in parts]), window)
    for name in ("p_ct", "p_fault", "cumulative_goggin", "cumulative_breger", "counted"):
        got = np.concatenate([getattr(r, name) for _, r in parts])
        np.testing.assert_array_equal(got, getattr(whole, name), err_msg=name)
    last = parts[-1][1]
    assert (last.goggin_total, last.breger_exact, last.breger_overbound) == (
        whole.goggin_total, whole.breger_exact, whole.breger_overbound,
    )  # fmt: skip
    assert whole.goggin_total > 0
