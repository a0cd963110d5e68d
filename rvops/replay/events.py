"""The operator's text log: state changes, rejected measurements, abort recommendations."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from rvops.replay.result import EpochArrays, Event, MeasurementSeries

if TYPE_CHECKING:
    from rvops.safety.monitor import AbortRecommendation

STATE_LEVEL = {
    "NOMINAL": "INFO",
    "CAUTION": "WARN",
    "WARNING": "WARN",
    "ABORT": "ERROR",
    "CAPTURED": "INFO",
    "NAV_DEGRADED": "ERROR",
    "FINAL_APPROACH": "INFO",
}
# The reason an epoch has its state (epoch table ``state_reason``); NAV_DEGRADED names the
# failed integrity tests with their values (rvops.estimation.integrity.describe).
STATE_REASON = {
    "NOMINAL": "",
    "CAUTION": "the 3-sigma ellipsoid reaches the target",
    "WARNING": "Pc at or above the warning threshold",
    "ABORT": "Pc at or above the warning threshold on consecutive epochs",
    "CAPTURED": (
        "captured: the estimate (with its uncertainty) reached the hard-body sphere while the "
        "navigation was healthy"
    ),
    "FINAL_APPROACH": "inside the planned capture corridor: collision course expected",
}
UNARMED_REASON = "alarm-level Pc before the monitor is armed (filter converging)"


def state_reasons(e: EpochArrays, ellipsoid_hit, window_fixes: int) -> np.ndarray:
    """(N,) str: why each epoch has its state (``STATE_REASON``, integrity details)."""
    from rvops.estimation.integrity import describe

    state = e.state.astype(str)
    out = np.array([STATE_REASON.get(s, "") for s in state], dtype=object)
    unarmed = (state == "CAUTION") & ~np.asarray(ellipsoid_hit, bool)
    out[unarmed] = UNARMED_REASON
    for k in np.flatnonzero(state == "NAV_DEGRADED"):
        out[k] = "navigation not healthy: " + describe(e.navigation, int(k), window_fixes)
    return out


def navigation_notes(nav_events) -> list[Event]:
    """Event-log lines of the filter loop's recoveries (re-acquisition, detected manoeuvre,
    covariance inflation)."""
    return [Event(float(ev.t_s), "WARN", f"navigation: {ev.text}") for ev in nav_events]


def state_change_events(e: EpochArrays, previous: str | None = None) -> list[Event]:
    """One event per change of safety state (the first epoch's state included); ``previous``:
    the state before the first epoch (a batch of a pass; None: the pass's start)."""
    if len(e) == 0:
        return []
    first = previous is None or str(e.state[0]) != previous
    idx = np.flatnonzero(np.r_[first, e.state[1:] != e.state[:-1]])
    out = []
    for i in idx:
        s = str(e.state[i])
        before = "start" if previous is None else previous
        prev = str(e.state[i - 1]) if i > 0 else before
        out.append(
            Event(
                float(e.t_s[i]),
                STATE_LEVEL.get(s, "INFO"),
                f"state {prev} -> {s} at t = {e.t_s[i]:.1f} s: max Pc {e.pc_max[i]:.3g}, "
                f"range {e.range_m[i]:.2f} m, ellipsoid distance {e.ellipsoid_distance_m[i]:.2f} m"
                + (f" ({e.state_reason[i]})" if e.state_reason[i] else ""),
            )
        )
    return out


def rejected_measurement_events(m: MeasurementSeries) -> list[Event]:
    return [
        Event(
            float(m.t_s[i]),
            "WARN",
            f"measurement rejected at t = {m.t_s[i]:.1f} s: NIS {m.nis[i]:.1f}",
        )
        for i in np.flatnonzero(~m.accepted)
    ]


def abort_events(aborts: list[AbortRecommendation]) -> list[Event]:
    out = []
    for a in aborts:
        dv = np.asarray(a.dv_ric_mps, dtype=float)
        kind = a.candidate if a.found else f"{a.candidate} (no safe candidate found; lowest Pc)"
        out.append(
            Event(
                float(a.t_s),
                "ERROR",
                f"ABORT recommended at t = {a.t_s:.1f} s: {kind} dv = "
                f"[{dv[0]:+.4f}, {dv[1]:+.4f}, {dv[2]:+.4f}] m/s RIC (|dv| = {np.linalg.norm(dv):.4f} m/s), "
                f"predicted Pc after {a.predicted_pc_max:.2e}",
            )
        )
    return out


def build_events(
    e: EpochArrays, m: MeasurementSeries, aborts: list[AbortRecommendation], notes: list[Event]
) -> list[Event]:
    """All events in time order; ``notes`` are extra lines (skipped records, recovery)."""
    return pass_events(notes, [batch_events(e, m, aborts)])


def batch_events(
    e: EpochArrays,
    m: MeasurementSeries,
    aborts: list[AbortRecommendation],
    previous_state: str | None = None,
) -> tuple[list[Event], list[Event], list[Event]]:
    """The events of a batch of epochs by kind: state changes, rejections, aborts."""
    return (
        state_change_events(e, previous_state),
        rejected_measurement_events(m),
        abort_events(aborts),
    )


def pass_events(notes: list[Event], batches: list[tuple]) -> list[Event]:
    """A pass's events in time order from its notes and its batches' ``batch_events`` (at
    equal times: notes, state changes, rejections, aborts)."""
    events = [*notes, *(ev for kind in range(3) for b in batches for ev in b[kind])]
    return sorted(events, key=lambda ev: ev.t_s)
