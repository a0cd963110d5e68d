"""The guidance phases of a scenario (``[[phase]]``, docs/scenario-format.md): their types and
the strict reading of each kind from the file."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rvops.config.limits import MAX_PHASE_BURNS
from rvops.config.table import TableReader
from rvops.telemetry.bounds import MAX_AFTER_EPOCH_S, MAX_DISTANCE_M, MAX_SPEED_MPS

PHASE_TYPES = ("hold", "radial_hop", "vbar_hops", "straight_line", "two_impulse", "ei_spiral")

# Relative positions and velocities of a scenario: the bounds of the records it writes.
DISTANCE = {"min_value": -MAX_DISTANCE_M, "max_value": MAX_DISTANCE_M}
SPEED = {"min_value": -MAX_SPEED_MPS, "max_value": MAX_SPEED_MPS}


@dataclass(frozen=True)
class HoldPhase:
    name: str
    duration_s: float


@dataclass(frozen=True)
class RadialHopPhase:
    name: str
    to_m: float


@dataclass(frozen=True)
class VbarHopsPhase:
    name: str
    n: int
    to_m: float
    from_m: float | None  # None: the nominal start point of the phase
    hop_duration_s: float | None  # None: half a revolution


@dataclass(frozen=True)
class StraightLinePhase:
    name: str
    to_m: float
    from_m: float | None
    speed_mps: float | None
    duration_s: float | None
    impulse_spacing_s: float
    corridor_half_angle_deg: float = 10.0  # of the capture corridor of an approach to 0 m


@dataclass(frozen=True)
class TwoImpulsePhase:
    name: str
    to_ric_m: np.ndarray
    duration_s: float
    arrive_velocity_mps: np.ndarray


@dataclass(frozen=True)
class EiSpiralPhase:
    name: str
    to_along_track_m: float
    to_radial_amplitude_m: float
    to_cross_track_amplitude_m: float
    duration_s: float
    n_maneuvers: int


Phase = (
    HoldPhase | RadialHopPhase | VbarHopsPhase | StraightLinePhase | TwoImpulsePhase | EiSpiralPhase
)


def duration(r: TableReader, seconds: str, revs: str, period_s: float, required=True):
    """The one of ``seconds`` / ``revs`` given, in seconds (None when neither and optional),
    at most the span of a pass (MAX_AFTER_EPOCH_S)."""
    key = r.one_of((seconds, revs), required=required)
    if key is None:
        return None
    limit = MAX_AFTER_EPOCH_S if key == seconds else MAX_AFTER_EPOCH_S / period_s
    value = r.number(key, positive=True, max_value=limit)
    return value * period_s if key == revs else value


def read_phases(top: TableReader, period_s: float) -> tuple[Phase, ...]:
    """Every ``[[phase]]`` table of the scenario, in order, with unique names."""
    phases, names = [], set()
    for k, r in enumerate(top.elements("phase")):
        kind = r.string("type", choices=PHASE_TYPES)
        name = r.string("name", f"{kind}{k}")
        if name in names:
            r.fail("name", f"duplicate phase name {name!r}")
        names.add(name)
        phases.append(_PHASE_READERS[kind](r, name, period_s))
        r.finish()
    return tuple(phases)


def _hold(r, name, period_s):
    return HoldPhase(name, duration(r, "duration_s", "duration_revs", period_s))


def _radial_hop(r, name, period_s):
    return RadialHopPhase(name, r.number("to_m", 0.0, **DISTANCE))


def _vbar_hops(r, name, period_s):
    return VbarHopsPhase(
        name,
        r.integer("n", min_value=1, max_value=MAX_PHASE_BURNS),
        r.number("to_m", 0.0, **DISTANCE),
        r.number("from_m", None, **DISTANCE),
        duration(r, "hop_duration_s", "hop_duration_revs", period_s, False),
    )


def _straight_line(r, name, period_s):
    key = r.one_of(("speed_mps", "duration_s"))
    speed = r.number(key, positive=True)
    return StraightLinePhase(
        name,
        r.number("to_m", 0.0, **DISTANCE),
        r.number("from_m", None, **DISTANCE),
        speed if key == "speed_mps" else None,
        speed if key == "duration_s" else None,
        r.number("impulse_spacing_s", 10.0, positive=True),
        r.number("corridor_half_angle_deg", 10.0, positive=True, max_value=89.0),
    )


def _two_impulse(r, name, period_s):
    return TwoImpulsePhase(
        name,
        r.vector("to_ric_m", 3, **DISTANCE),
        duration(r, "duration_s", "duration_revs", period_s),
        r.vector("arrive_velocity_mps", 3, [0.0, 0.0, 0.0], **SPEED),
    )


def _ei_spiral(r, name, period_s):
    return EiSpiralPhase(
        name,
        r.number("to_along_track_m", **DISTANCE),
        r.number("to_radial_amplitude_m", min_value=0.0, max_value=MAX_DISTANCE_M),
        r.number("to_cross_track_amplitude_m", min_value=0.0, max_value=MAX_DISTANCE_M),
        duration(r, "duration_s", "duration_revs", period_s),
        r.integer("n_maneuvers", min_value=1, max_value=MAX_PHASE_BURNS),
    )


_PHASE_READERS = {
    "hold": _hold,
    "radial_hop": _radial_hop,
    "vbar_hops": _vbar_hops,
    "straight_line": _straight_line,
    "two_impulse": _two_impulse,
    "ei_spiral": _ei_spiral,
}
