"""The guidance schedule of a scenario: when each burn happens and what it targets.

All times are fixed before the run (phase durations are known); only the Delta-v of each burn
depends on the onboard estimate at its planning time (Goggin & Spencer 2018, Exhibit 1). A leg
that ends at a waypoint other than the target centre gets an arrival (velocity-match) burn
unless the next phase starts with a burn at that instant, which then merges the two.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rvops.config.limits import MAX_PHASE_BURNS
from rvops.dynamics import cw
from rvops.dynamics.maneuvers import execution_covariance_6x6
from rvops.errors import ConfigError
from rvops.guidance import approach
from rvops.sim.phases import (
    EiSpiralPhase,
    HoldPhase,
    RadialHopPhase,
    StraightLinePhase,
    TwoImpulsePhase,
    VbarHopsPhase,
)
from rvops.sim.scenario import EiOrbit, Scenario

SAME_TIME_S = 1e-9  # burns closer than this are the same instant (MCAP log_time is integer ns)


def quantize_ns(t_s):
    """Times (s) rounded to whole nanoseconds, as MCAP log_time stores them, so in-memory
    records equal the ones read back from the file (rvops.telemetry.messages.log_time_ns)."""
    return np.round(np.asarray(t_s, dtype=float) * 1e9) / 1e9


@dataclass(frozen=True)
class BurnSlot:
    """A burn at ``t_s``: ``plan(x_est (6,)) -> commanded dv (3,)`` in RIC m/s."""

    t_s: float
    phase: str
    kind: str  # radial_hop, vbar_hop, straight_line, transfer, arrival, ei_spiral, explicit
    plan: Callable[[np.ndarray], np.ndarray]
    target_m: tuple[float, float, float] | None = None  # the position this burn aims at
    arrive_s: float | None = None  # when it should get there


@dataclass(frozen=True)
class PhaseStart:
    t_s: float
    name: str
    type: str


@dataclass(frozen=True)
class Schedule:
    slots: tuple[BurnSlot, ...]
    phase_starts: tuple[PhaseStart, ...]
    sequence_end_s: float  # nominal end of the guidance sequence
    capture_corridor: dict | None = None  # planned final approach (rvops.safety.corridor keys)


def _transfer(r1, n, T):
    r1 = np.asarray(r1, dtype=float)
    return lambda x: approach.cw_targeting_dv(x, r1, n, T)


def _velocity_match(v):
    v = np.asarray(v, dtype=float)
    return lambda x: v - np.asarray(x, dtype=float)[3:]


class _Builder:
    def __init__(self, scn: Scenario):
        self.n = scn.mean_motion_rad_s
        self.execution = scn.execution
        self.t = 0.0
        self.position = np.asarray(scn.chaser_state[:3], dtype=float)
        self.orbit: EiOrbit | None = scn.chaser_orbit  # nominal e/i orbit (phase at t = 0)
        self.slots: list[BurnSlot] = []
        self.starts: list[PhaseStart] = []
        self.pending: tuple[str, np.ndarray] | None = None  # (phase, arrival velocity)
        self.corridor: dict | None = None

    def slot(self, t, phase, kind, plan, target=None, arrive=None):
        tgt = None if target is None else tuple(float(v) for v in target)
        self.slots.append(BurnSlot(float(quantize_ns(t)), phase, kind, plan, tgt, arrive))

    def flush_arrival(self, merged: bool):
        if self.pending is not None and not merged:
            phase, v = self.pending
            self.slot(self.t, phase, "arrival", _velocity_match(v))
        self.pending = None

    def arrive(self, phase, position, velocity=(0.0, 0.0, 0.0)):
        """End a transfer leg at ``position``; the target centre needs no arrival burn."""
        self.position = np.asarray(position, dtype=float)
        self.orbit = None
        if np.any(self.position != 0.0):
            self.pending = (phase, np.asarray(velocity, dtype=float))

    # -- phases -------------------------------------------------------------------------

    def hold(self, p: HoldPhase):
        self.flush_arrival(False)
        self.t += p.duration_s

    def radial_hop(self, p: RadialHopPhase):
        self.flush_arrival(True)
        T = approach.half_revolution_s(self.n)
        target = (0.0, p.to_m, 0.0)
        self.slot(self.t, p.name, "radial_hop", _transfer(target, self.n, T), target, self.t + T)
        if p.to_m == 0.0:
            self.corridor = ballistic_corridor_of(self.position, self.t, T, self.n, self.execution)
        self.t += T
        self.arrive(p.name, target)

    def vbar_hops(self, p: VbarHopsPhase):
        self.flush_arrival(True)
        T = p.hop_duration_s or approach.half_revolution_s(self.n)
        start = self.position[1] if p.from_m is None else p.from_m
        for k, y in enumerate(approach.vbar_hop_waypoints(start, p.to_m, p.n)):
            target = (0.0, float(y), 0.0)
            t0 = self.t + k * T
            self.slot(t0, p.name, "vbar_hop", _transfer(target, self.n, T), target, t0 + T)
        self.t += p.n * T
        self.arrive(p.name, (0.0, p.to_m, 0.0))

    def straight_line(self, p: StraightLinePhase):
        self.flush_arrival(True)
        start = self.position[1] if p.from_m is None else p.from_m
        duration = p.duration_s
        if duration is None:
            if start == p.to_m:
                raise ConfigError(
                    f"phase {p.name!r}: straight line of zero length (from {start} m to {p.to_m} m)"
                )
            duration = abs(start - p.to_m) / p.speed_mps
        if duration / p.impulse_spacing_s > MAX_PHASE_BURNS:
            raise ConfigError(
                f"[[phase]] ({p.name}) impulse_spacing_s: {duration:.6g} s of straight line at "
                f"{p.impulse_spacing_s:g} s spacing is more than {MAX_PHASE_BURNS} burns"
            )
        if p.to_m == 0.0:
            self.corridor = capture_corridor_of(p, start, self.t)
        times, ys = approach.straight_line_schedule(start, p.to_m, duration, p.impulse_spacing_s)
        dt = duration / times.size
        for t_rel, y in zip(times, ys, strict=True):
            target = (0.0, float(y), 0.0)
            t0 = self.t + float(t_rel)
            self.slot(t0, p.name, "straight_line", _transfer(target, self.n, dt), target, t0 + dt)
        self.t += duration
        self.arrive(p.name, (0.0, p.to_m, 0.0))

    def two_impulse(self, p: TwoImpulsePhase):
        self.flush_arrival(True)
        self.slot(
            self.t,
            p.name,
            "transfer",
            _transfer(p.to_ric_m, self.n, p.duration_s),
            p.to_ric_m,
            self.t + p.duration_s,
        )
        self.t += p.duration_s
        self.arrive(p.name, p.to_ric_m, p.arrive_velocity_mps)
        if not np.any(self.position != 0.0) and np.any(p.arrive_velocity_mps != 0.0):
            self.pending = (p.name, np.asarray(p.arrive_velocity_mps, dtype=float))

    def ei_spiral(self, p: EiSpiralPhase):
        if self.orbit is None:
            raise ConfigError(
                f"phase {p.name!r}: an ei_spiral must start from an e/i orbit "
                "(chaser type ei_separation or safety_circle, then holds)"
            )
        self.flush_arrival(True)
        o = self.orbit
        start = (
            o.along_track_m,
            o.radial_amplitude_m,
            o.cross_track_amplitude_m,
            o.phase_rad + self.n * self.t,
        )
        end = (p.to_along_track_m, p.to_radial_amplitude_m, p.to_cross_track_amplitude_m, 0.0)
        times, nodes, final = approach.ei_spiral_nodes(
            start, end, self.t, p.duration_s, p.n_maneuvers, self.n
        )
        dt = p.duration_s / p.n_maneuvers
        for j in range(p.n_maneuvers):
            target = nodes[j + 1]
            self.slot(
                times[j], p.name, "ei_spiral", _transfer(target, self.n, dt), target, times[j + 1]
            )
        self.t += p.duration_s
        self.position = final[:3]
        self.pending = (p.name, final[3:])
        # the new nominal orbit, its phase referred back to t = 0
        self.orbit = EiOrbit(
            end[0], end[1], end[2], start[3] + self.n * p.duration_s - self.n * self.t
        )


_DISPATCH = {
    HoldPhase: "hold",
    RadialHopPhase: "radial_hop",
    VbarHopsPhase: "vbar_hops",
    StraightLinePhase: "straight_line",
    TwoImpulsePhase: "two_impulse",
    EiSpiralPhase: "ei_spiral",
}


def build_schedule(scn: Scenario) -> Schedule:
    """Burn slots (time order) and phase start times of the scenario's guidance sequence."""
    b = _Builder(scn)
    for p in scn.phases:
        b.starts.append(PhaseStart(float(quantize_ns(b.t)), p.name, _DISPATCH[type(p)]))
        try:
            getattr(b, _DISPATCH[type(p)])(p)
        except ConfigError as exc:
            raise ConfigError(f"{scn.label}: {exc}") from None
    b.flush_arrival(False)
    for m in scn.maneuvers:
        dv = np.array(m.dv_ric_mps)
        b.slot(m.t_s, "maneuver", "explicit", lambda x, dv=dv: dv)
    slots = sorted(b.slots, key=lambda s: s.t_s)
    for a, c in zip(slots, slots[1:], strict=False):
        if c.t_s - a.t_s < SAME_TIME_S:
            raise ConfigError(
                f"{scn.label}: two burns at t = {a.t_s} s ({a.phase} {a.kind} and "
                f"{c.phase} {c.kind}); move the explicit [[maneuver]]"
            )
    return Schedule(tuple(slots), tuple(b.starts), float(quantize_ns(b.t)), b.corridor)


# The corridor of a straight-line approach to the target is this much longer than the line,
# so that the chaser holding at the start of the line (fix noise included) is inside it.
CORRIDOR_LENGTH_MARGIN = 1.25


def capture_corridor_of(p: StraightLinePhase, start_m: float, t_start_s: float) -> dict:
    """The capture corridor (run metadata, docs/mcap-schema.md §4) of a V-bar straight-line
    approach from ``start_m`` to the target that starts at ``t_start_s``: a cone around the
    V-bar on the side of the approach, from the phase start on."""
    return {
        "start_s": float(quantize_ns(t_start_s)),
        "axis_ric": [0.0, 1.0 if start_m >= 0 else -1.0, 0.0],
        "half_angle_deg": float(p.corridor_half_angle_deg),
        "length_m": CORRIDOR_LENGTH_MARGIN * abs(float(start_m)),
    }


# The tube of a ballistic approach: this many sigma of the burn's execution dispersion, from
# the burn to this fraction of the flight time past the planned arrival, sampled in ARC_ROWS.
ARC_TUBE_SIGMA = 3.0
ARC_END_MARGIN = 0.05
ARC_ROWS = 64


def ballistic_corridor_of(
    start_m, t_start_s: float, duration_s: float, n: float, execution
) -> dict:
    """The capture corridor of a ballistic leg onto the target centre (a radial hop): a tube
    about the planned HCW arc from ``start_m`` at rest (docs/safety.md §6), of radius
    ARC_TUBE_SIGMA times the largest position sigma that the burn's execution error
    (``execution_covariance_6x6``, the simulator's own model) gives along the arc."""
    x0 = np.concatenate([np.asarray(start_m, dtype=float), np.zeros(3)])
    dv = approach.cw_targeting_dv(x0, np.zeros(3), n, duration_s)
    tau = np.linspace(0.0, duration_s, ARC_ROWS + 1)
    planned = cw.propagate_state(x0 + np.concatenate([np.zeros(3), dv]), n, tau)[:, :3]
    P0 = execution_covariance_6x6(dv, execution.magnitude_sigma_frac, execution.pointing_sigma_rad)
    P = cw.propagate_covariance(P0, n, tau)[:, :3, :3]
    tube = ARC_TUBE_SIGMA * np.sqrt(np.maximum(np.linalg.eigvalsh(P)[:, -1], 0.0))
    planned[-1] = 0.0  # the arc ends at the target centre (HCW: to rounding)
    t = quantize_ns(t_start_s + tau)
    rows = [[float(ti), *map(float, np.round(r, 6)), round(float(w), 6)]
            for ti, r, w in zip(t, planned, tube, strict=True)]  # fmt: skip
    return {
        "end_s": float(quantize_ns(t_start_s + (1.0 + ARC_END_MARGIN) * duration_s)),
        "planned_arc": rows,
    }
