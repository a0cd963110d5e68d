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


class FilterLoop:
    """The loop of ``run_filter`` with its state carried between batches of measurements:
    ``run(batch)`` filters the next measurements (time-ordered, after the previous batch's)
    and returns their FilterHistory (``index`` of the navigation events counts from the
    pass's first measurement); ``finish()`` lists the burns never applied. ``add_burns``
    makes burns known as a stream reveals them: a burn must be known before the first
    measurement at or after its time is filtered. Batch by batch equals the whole pass.
    """

    def __init__(
        self,
        filt: SequentialFilter,
        maneuvers: Iterable[ImpulsiveManeuver] = (),
        recovery: rc.RecoveryConfig | None = None,
    ) -> None:
        self.filt = filt
        self.burns: list[ImpulsiveManeuver] = []
        self.next_burn = 0
        self.unapplied: list[float] = []
        self.previous_s = -np.inf
        self.epochs = 0  # measurements filtered so far
        self.nav = None if recovery is None else rc.Navigator(filt, self.burns, recovery)
        self.add_burns(maneuvers)

    def add_burns(self, maneuvers: Iterable[ImpulsiveManeuver]) -> None:
        """Make more burns known (any order; not before a measurement already filtered)."""
        self.burns[self.next_burn :] = sorted(
            [*self.burns[self.next_burn :], *maneuvers], key=lambda m: m.t_s
        )

    def run(self, measurements: Iterable[Measurement]) -> FilterHistory:
        """Filter the next measurements; their FilterHistory (module doc)."""
        measurements = list(measurements)
        N = len(measurements)
        t, x, P = np.empty(N), np.empty((N, 6)), np.empty((N, 6, 6))
        innovation = np.full((N, 3), np.nan)
        nis = np.full(N, np.nan)
        accepted = np.ones(N, dtype=bool)
        codes = np.zeros(N, np.int8)
        rejected: list[RejectedMeasurement] = []
        applied: list[float] = []
        events, detected = (0, 0) if self.nav is None else (
            len(self.nav.events), len(self.nav.detected)
        )  # fmt: skip
        filt, burns, nav = self.filt, self.burns, self.nav
        filt.expect_epochs(np.array([m.t_s for m in measurements]))
        for i, m in enumerate(measurements):
            k = self.epochs + i
            _check_time_order(m.t_s, self.previous_s, m, k)
            self.previous_s = m.t_s
            if nav is not None:
                nav.add_fix(k, m)
            if not filt.initialized:
                filt.initialize_from(m)
                while self.next_burn < len(burns) and burns[self.next_burn].t_s <= m.t_s:
                    self.unapplied.append(burns[self.next_burn].t_s)
                    self.next_burn += 1
            else:
                while self.next_burn < len(burns) and burns[self.next_burn].t_s <= m.t_s:
                    filt.apply_maneuver(burns[self.next_burn])
                    applied.append(burns[self.next_burn].t_s)
                    self.next_burn += 1
                nis[i], innovation[i], accepted[i] = _update(filt, m, k, nav)
                if not accepted[i]:
                    rejected.append(RejectedMeasurement(m.t_s, nis[i], m.record))
            t[i], x[i], P[i] = filt.t_s, filt.x, filt.P
            if nav is not None:
                codes[i] = nav.code
                nav.set_estimate(k, x[i], P[i])
        self.epochs += N
        history = FilterHistory(t, x, P, innovation, nis, accepted, rejected, np.array(applied))
        if nav is not None:
            history.nav_event = codes
            history.nav_events = nav.events[events:]
            history.detected_maneuvers = nav.detected[detected:]
        return history

    def finish(self) -> np.ndarray:
        """Times of the burns not applied: at or before the first fix, after the last one."""
        return np.array([*self.unapplied, *(b.t_s for b in self.burns[self.next_burn :])])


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
    caller can keep using it incrementally. One batch of ``FilterLoop``.
    """
    loop = FilterLoop(filt, maneuvers, recovery)
    history = loop.run(measurements)
    history.unapplied_maneuver_epochs_s = loop.finish()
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
    nav.accepted = ok
    nav.after_update(k, ok, nis)  # a recovery may use the fix after all
    return nis, innovation, bool(nav.accepted)
