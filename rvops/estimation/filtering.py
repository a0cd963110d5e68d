"""Run a filter over a time-ordered measurement stream with impulsive manoeuvres.

``run_filter`` is the loop the replay pipeline uses; its per-epoch record (FilterHistory) is
stored in preallocated arrays. Order of events at a measurement epoch t_k:

1. every manoeuvre with t_burn <= t_k not yet applied: predict to t_burn, apply it;
2. predict to t_k (one call, whatever the gap);
3. gated update (rejections are recorded with their time, NIS and record label).

The first measurement initialises the filter (position from the fix, velocity prior, see
rvops.estimation.base) unless the filter was initialised by the caller; manoeuvres at or
before that first fix are taken as already contained in the velocity prior and are listed
in ``unapplied_maneuver_epochs_s``, as are burns after the last measurement.

With a ``RecoveryConfig`` the loop also watches its own innovations after every update and
re-acquires after a lock-out, detects unknown manoeuvres, follows burn sequences or inflates
the covariance (``rvops.estimation.recovery``); what it did is in ``nav_event`` /
``nav_events`` and ``detected_maneuvers``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np

from rvops.dynamics.maneuvers import ImpulsiveManeuver
from rvops.errors import TimeOrderError
from rvops.estimation import recovery as rc
from rvops.estimation.base import SequentialFilter
from rvops.estimation.measurements import Measurement


@dataclass(frozen=True)
class RejectedMeasurement:
    t_s: float
    nis: float
    record: str


@dataclass
class FilterHistory:
    """Per-measurement filter record (N epochs): posterior x (N, 6) and P (N, 6, 6) in RIC,
    innovation (N, 3) (units of the measurement; NaN at the initialising fix), NIS (N,),
    accepted (N,) bool (False = rejected by the gate)."""

    t_s: np.ndarray
    x: np.ndarray
    P: np.ndarray
    innovation: np.ndarray
    nis: np.ndarray
    accepted: np.ndarray
    rejected: list[RejectedMeasurement] = field(default_factory=list)
    maneuver_epochs_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    unapplied_maneuver_epochs_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    nav_event: np.ndarray | None = None  # (N,) int8: recovery.EVENT_NAMES code per epoch
    nav_events: list[rc.NavigationEvent] = field(default_factory=list)
    detected_maneuvers: list[rc.DetectedManeuver] = field(default_factory=list)

    @property
    def n_rejected(self) -> int:
        return len(self.rejected)

    @property
    def position_sigma_m(self) -> np.ndarray:
        """1-sigma position uncertainty per RIC axis (N, 3), m."""
        return np.sqrt(np.diagonal(self.P[:, :3, :3], axis1=1, axis2=2))


def _check_time_order(t_s: float, previous_s: float, measurement: Measurement, index: int) -> None:
    if t_s < previous_s:
        label = measurement.record or f"measurement #{index}"
        raise TimeOrderError(
            f"{label}: t={t_s} s is before the previous measurement at t={previous_s} s "
            f"(time went backwards)"
        )


def run_filter(
    filt: SequentialFilter,
    measurements: Iterable[Measurement],
    maneuvers: Iterable[ImpulsiveManeuver] = (),
    recovery: rc.RecoveryConfig | None = None,
) -> FilterHistory:
    """Filter ``measurements`` (time-ordered; equal times allowed) with ``maneuvers``
    (ImpulsiveManeuver, any order) and return the per-epoch FilterHistory (module doc).
    ``recovery``: watch the innovations and recover (``rvops.estimation.recovery``).

    ``filt`` is a CWKalmanFilter or J2UnscentedFilter; it is left at the last epoch, so the
    caller can keep using it incrementally.
    """
    measurements = list(measurements)
    N = len(measurements)
    t = np.empty(N)
    x = np.empty((N, 6))
    P = np.empty((N, 6, 6))
    innovation = np.full((N, 3), np.nan)
    nis = np.full(N, np.nan)
    accepted = np.ones(N, dtype=bool)
    rejected: list[RejectedMeasurement] = []
    burns = sorted(maneuvers, key=lambda m: m.t_s)
    applied: list[float] = []
    unapplied: list[float] = []
    b = 0
    previous = -np.inf
    nav = None
    if recovery is not None:
        nav = rc.Navigator(filt, measurements, burns, recovery, x, P, accepted)
    for k, m in enumerate(measurements):
        _check_time_order(m.t_s, previous, m, k)
        previous = m.t_s
        if not filt.initialized:
            filt.initialize_from(m)
            while b < len(burns) and burns[b].t_s <= m.t_s:
                unapplied.append(burns[b].t_s)
                b += 1
        else:
            while b < len(burns) and burns[b].t_s <= m.t_s:
                filt.apply_maneuver(burns[b])
                applied.append(burns[b].t_s)
                b += 1
            nis[k], innovation[k], accepted[k] = _update(filt, m, k, nav)
            if not accepted[k]:
                rejected.append(RejectedMeasurement(m.t_s, nis[k], m.record))
        t[k] = filt.t_s
        x[k] = filt.x
        P[k] = filt.P
    unapplied.extend(burn.t_s for burn in burns[b:])
    history = FilterHistory(
        t, x, P, innovation, nis, accepted, rejected, np.array(applied), np.array(unapplied)
    )
    if nav is not None:
        history.nav_event, history.nav_events = nav.codes, nav.events
        history.detected_maneuvers = nav.detected
    return history


def _update(
    filt: SequentialFilter, m: Measurement, k: int, nav: rc.Navigator | None
) -> tuple[float, np.ndarray, bool]:
    """Predict to the fix and update, with the navigator's checks: (NIS, innovation, used)."""
    filt.predict(m.t_s, m.record)
    if nav is not None:
        nav.before_update(k)
    ok, nis = filt.update(m)
    innovation = filt.last_innovation
    if nav is None:
        return nis, innovation, ok
    nav.accepted[k] = ok
    nav.after_update(k, ok, nis)  # a recovery may use the fix after all
    return nis, innovation, bool(nav.accepted[k])
