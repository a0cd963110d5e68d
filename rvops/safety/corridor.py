"""The planned capture corridor and the capture test (docs/safety.md §6).

A final approach to capture is a collision course by design: every epoch of it has Pc ~ 1 and
the alarm rules would raise WARNING -> ABORT with an abort recommendation on every nominal
docking. Goggin counts these epochs in the total collision probability (the fault tree still
applies), but the operator's state is not an alarm while the chaser stays inside the planned
corridor: FINAL_APPROACH.

The corridor is a cone with its apex at the target's centre of mass around the approach axis
``axis_ric`` (unit vector, RIC; +y for an approach along +V-bar), of half angle
``half_angle_deg`` and length ``length_m``, widened near the target to a cylinder of radius
``radius_m`` (default: the hard-body radius), active from ``start_s`` to ``end_s`` (s since
the run epoch). An estimate is inside when its along-axis distance is in [0, length] and its
distance from the axis is at most max(along tan(half angle), radius).

A ballistic final approach (a radial hop onto the target) is an arc that arrives across the
V-bar, not along it: no cone about an axis contains it. Its corridor is a tube about the
planned arc instead: ``planned_arc`` rows [t_s, x_m, y_m, z_m, tube_m] (the planned position
and the tube's radius at t_s, times increasing), active from ``start_s`` (default: the first
row) to ``end_s`` (default: the last row). An estimate is inside when it is within tube(t) +
radius of the planned position at its own time, both interpolated linearly between rows and
held at the last row after it.

CAPTURED (terminal) needs a healthy navigation filter (an estimate that drifts into the sphere
while the filter is not checked by its fixes is no capture: the epoch keeps its other state,
NAV_DEGRADED, WARNING or ABORT) and
takes the estimate's uncertainty into account: the estimated range is below the hard-body
radius R, or, inside the corridor, the range minus ``capture_sigma`` standard deviations along
the line of sight, minus the closing distance until the next fix (range rate times the last
fix interval), is below R, so a docking whose last fix comes 10 s before contact is CAPTURED
and not left at 2.03 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import ConfigError

CORRIDOR_KEYS = (
    "start_s", "end_s", "axis_ric", "half_angle_deg", "length_m", "radius_m", "planned_arc",
)  # fmt: skip
CONE_KEYS = ("axis_ric", "half_angle_deg", "length_m")
ARC_COLUMNS = 5  # t_s, x_m, y_m, z_m, tube_m
DEFAULT_HALF_ANGLE_DEG = 10.0
DEFAULT_CAPTURE_SIGMA = 3.0
# The capture test accepts a range up to capture_sigma sigmas above R: beyond 10 it declares
# capture for chasers plainly outside the sphere (at 1e9 every corridor epoch was CAPTURED,
# which ended the counted sequence at the corridor's entrance: a total risk of 8e-22)
MAX_CAPTURE_SIGMA = 10.0


@dataclass(frozen=True)
class CaptureCorridor:
    """The planned final-approach corridor (module doc); lengths m, times s."""

    length_m: float | None = None  # a cone (None: the tube of ``planned_arc``)
    axis_ric: tuple[float, float, float] = (0.0, 1.0, 0.0)
    half_angle_deg: float = DEFAULT_HALF_ANGLE_DEG
    start_s: float | None = None  # None: 0, or the planned arc's first time
    end_s: float | None = None
    radius_m: float | None = None
    planned_arc: tuple[tuple[float, ...], ...] | None = None  # rows t_s, x, y, z, tube_m

    def __post_init__(self) -> None:
        mapping = self.as_mapping()
        if self.planned_arc is not None:  # the cone keys keep their defaults, unused
            mapping = {k: v for k, v in mapping.items() if k not in CONE_KEYS[:2]}
        problems = corridor_problems({k: v for k, v in mapping.items() if v is not None})
        if problems:
            raise ConfigError("capture corridor: " + "; ".join(f"{k}: {p}" for k, p in problems))
        axis = _unit(self.axis_ric)
        object.__setattr__(self, "axis_ric", tuple(float(v) for v in axis))
        if self.planned_arc is not None:
            rows = tuple(tuple(float(v) for v in row) for row in self.planned_arc)
            object.__setattr__(self, "planned_arc", rows)

    def as_mapping(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in CORRIDOR_KEYS}

    def window_s(self) -> tuple[float, float]:
        """(start, end) of the corridor's activity, s since the run epoch."""
        arc = self.planned_arc
        start = self.start_s if self.start_s is not None else (arc[0][0] if arc else 0.0)
        end = self.end_s if self.end_s is not None else (arc[-1][0] if arc else np.inf)
        return float(start), float(end)


def _number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


# Lengths of a corridor: the records' distance bound (rvops.telemetry.bounds.MAX_DISTANCE_M,
# which this layer does not import; a test keeps the two equal).
MAX_CORRIDOR_M = 1e8


def corridor_problems(mapping: dict[str, Any]) -> list[tuple[str, str]]:
    """(key, problem) for every bad entry of a corridor mapping (metadata or config)."""
    problems = [(k, "unknown key") for k in mapping if k not in CORRIDOR_KEYS]
    if mapping.get("planned_arc") is not None:
        problems += [(k, "not with planned_arc (a tube)") for k in CONE_KEYS if k in mapping]
        problems += arc_problems(mapping["planned_arc"])
    elif mapping.get("length_m") is None:
        problems.append(("length_m", "required (a cone), or give planned_arc (a tube)"))
    for key, low, high in (
        ("length_m", 0.0, MAX_CORRIDOR_M),
        ("half_angle_deg", 0.0, 89.0),
        ("radius_m", 0.0, MAX_CORRIDOR_M),
        ("start_s", None, None),
        ("end_s", None, None),
    ):
        value = mapping.get(key)
        if value is None:
            continue
        if not _number(value):
            problems.append((key, f"expected a finite number, got {value!r}"))
        elif (low is not None and not value > low) or (high is not None and value > high):
            bound = f"> {low:g}" if high is None else f"in ({low:g}, {high:g}]"
            problems.append((key, f"expected a number {bound}, got {value!r}"))
    axis = mapping.get("axis_ric", (0.0, 1.0, 0.0))
    ok = isinstance(axis, list | tuple) and len(axis) == 3 and all(_number(v) for v in axis)
    if not ok or not np.max(np.abs(np.asarray(axis, dtype=float))) > 0:
        problems.append(("axis_ric", f"expected 3 finite numbers, not all 0, got {axis!r}"))
    start, end = mapping.get("start_s"), mapping.get("end_s")
    arc = mapping.get("planned_arc")
    if start is None and arc is not None and not arc_problems(arc):
        start = arc[0][0]  # the tube's own start
    if isinstance(start, int | float) and isinstance(end, int | float) and not end > start:
        problems.append(("end_s", f"must be after start_s = {start}, got {end}"))
    return problems


def arc_problems(arc: object) -> list[tuple[str, str]]:
    """The problems of a ``planned_arc`` value: rows of 5 finite numbers, times increasing,
    tube radii >= 0, at least two rows."""
    rows = arc if isinstance(arc, list | tuple) else None
    if rows is None or len(rows) < 2:
        return [("planned_arc", "expected at least 2 rows [t_s, x_m, y_m, z_m, tube_m]")]
    for i, row in enumerate(rows):
        ok = isinstance(row, list | tuple) and len(row) == ARC_COLUMNS
        if not ok or not all(_number(v) for v in row):
            return [("planned_arc", f"row {i}: expected 5 finite numbers, got {row!r}")]
    a = np.asarray(rows, dtype=float)
    if not np.all(np.diff(a[:, 0]) > 0):
        return [("planned_arc", "times (column 0) must increase")]
    if np.any(a[:, 4] < 0):
        return [("planned_arc", "tube radii (column 4) must be >= 0")]
    if not np.all(np.abs(a[:, 1:]) <= MAX_CORRIDOR_M):
        return [("planned_arc", f"positions and tube radii must be within {MAX_CORRIDOR_M:g} m")]
    return []


def _unit(axis: tuple[float, float, float]) -> np.ndarray:
    """``axis`` scaled to unit length (by its largest component first: a direction given as
    [1e300, 0, 0] or [1e-320, 0, 0] is +x, not an overflow or an underflow to 0)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.max(np.abs(a))
    return a / np.linalg.norm(a)


def corridor_from_mapping(mapping: dict[str, Any]) -> CaptureCorridor:
    """A CaptureCorridor from checked values (ConfigError listing the problems)."""
    values = {k: v for k, v in mapping.items() if v is not None}
    if "axis_ric" in values:
        values["axis_ric"] = tuple(values["axis_ric"])
    if "planned_arc" in values and isinstance(values["planned_arc"], list | tuple):
        values["planned_arc"] = tuple(tuple(row) for row in values["planned_arc"])
    problems = corridor_problems(values)
    if problems:
        raise ConfigError("capture corridor: " + "; ".join(f"{k}: {p}" for k, p in problems))
    return CaptureCorridor(**values)


def in_corridor(
    t_s: ArrayLike,
    position_m: ArrayLike,
    corridor: CaptureCorridor | None,
    hardbody_radius_m: float,
) -> np.ndarray:
    """(N,) bool: the estimated position (N, 3) is inside the corridor at t_s (N,)."""
    t = np.asarray(t_s, dtype=float)
    if corridor is None:
        return np.zeros(t.shape, bool)
    r = np.asarray(position_m, dtype=float)
    radius = hardbody_radius_m if corridor.radius_m is None else corridor.radius_m
    start, end = corridor.window_s()
    active = (t >= start) & (t <= end)
    if corridor.planned_arc is not None:
        return active & _in_tube(t, r, np.asarray(corridor.planned_arc), radius)
    axis = np.asarray(corridor.axis_ric)
    along = r @ axis
    lateral = np.linalg.norm(r - along[:, None] * axis, axis=1)
    width = np.maximum(along * np.tan(np.radians(corridor.half_angle_deg)), radius)
    return active & (along >= 0.0) & (along <= corridor.length_m) & (lateral <= width)


def _in_tube(t: np.ndarray, r: np.ndarray, arc: np.ndarray, radius_m: float) -> np.ndarray:
    """Within tube(t) + radius of the planned position at t (np.interp holds the end rows)."""
    planned = np.stack([np.interp(t, arc[:, 0], arc[:, k]) for k in (1, 2, 3)], axis=-1)
    tube = np.interp(t, arc[:, 0], arc[:, 4])
    return np.linalg.norm(r - planned, axis=-1) <= tube + radius_m


def capture_flags(
    t_s: ArrayLike,
    x: ArrayLike,
    P: ArrayLike,
    hardbody_radius_m: float,
    corridor_mask: ArrayLike,
    healthy: ArrayLike,
    capture_sigma: float,
    t_previous_s: float | None = None,
) -> np.ndarray:
    """(N,) bool: the epoch satisfies the capture test (module doc); not yet terminal.

    x (N, 6), P (N, 6, 6); ``corridor_mask`` and ``healthy`` (N,) bool; ``t_previous_s`` the
    epoch before t_s[0] (a pass in batches; None: t_s[0] is the pass's first).
    """
    t = np.asarray(t_s, dtype=float)
    r = np.asarray(x, dtype=float)[:, :3]
    v = np.asarray(x, dtype=float)[:, 3:]
    rng = np.linalg.norm(r, axis=1)
    u = r / np.maximum(rng, 1e-12)[:, None]
    sigma_r = np.sqrt(np.maximum(np.einsum("ni,nij,nj->n", u, np.asarray(P)[:, :3, :3], u), 0.0))
    closing = np.maximum(-np.einsum("ni,ni->n", u, v), 0.0)
    before = t[:1] if t_previous_s is None else [t_previous_s]
    interval = np.diff(t, prepend=before) if t.size else t
    reach = rng - capture_sigma * sigma_r - closing * interval
    inside = rng < hardbody_radius_m
    corridor = np.asarray(corridor_mask, bool) & (reach < hardbody_radius_m)
    return np.asarray(healthy, bool) & (inside | corridor)
