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

CAPTURED (terminal) takes the estimate's uncertainty into account: the estimated range is below
the hard-body radius R, or, inside the corridor with a healthy navigation filter, the range
minus ``capture_sigma`` standard deviations along the line of sight, minus the closing
distance until the next fix (range rate times the last fix interval), is below R, so a
docking whose last fix comes 10 s before contact is CAPTURED and not left at 2.03 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import ConfigError

CORRIDOR_KEYS = ("start_s", "end_s", "axis_ric", "half_angle_deg", "length_m", "radius_m")
DEFAULT_HALF_ANGLE_DEG = 10.0
DEFAULT_CAPTURE_SIGMA = 3.0


@dataclass(frozen=True)
class CaptureCorridor:
    """The planned final-approach corridor (module doc); lengths m, times s."""

    length_m: float
    axis_ric: tuple[float, float, float] = (0.0, 1.0, 0.0)
    half_angle_deg: float = DEFAULT_HALF_ANGLE_DEG
    start_s: float = 0.0
    end_s: float | None = None
    radius_m: float | None = None

    def __post_init__(self) -> None:
        problems = corridor_problems(self.as_mapping())
        if problems:
            raise ConfigError("capture corridor: " + "; ".join(f"{k}: {p}" for k, p in problems))
        axis = np.asarray(self.axis_ric, dtype=float)
        object.__setattr__(self, "axis_ric", tuple(float(v) for v in axis / np.linalg.norm(axis)))

    def as_mapping(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in CORRIDOR_KEYS}


def _number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def corridor_problems(mapping: dict[str, Any]) -> list[tuple[str, str]]:
    """(key, problem) for every bad entry of a corridor mapping (metadata or config)."""
    problems = [(k, "unknown key") for k in mapping if k not in CORRIDOR_KEYS]
    if mapping.get("length_m") is None:
        problems.append(("length_m", "required"))
    for key, low, high in (
        ("length_m", 0.0, None),
        ("half_angle_deg", 0.0, 89.0),
        ("radius_m", 0.0, None),
        ("start_s", None, None),
        ("end_s", None, None),
    ):
        value = mapping.get(key)
        if value is None:
            continue
        if not _number(value):
            problems.append((key, f"expected a finite number, got {value!r}"))
        elif (low is not None and not value > low) or (high is not None and value > high):
            bound = f"> {low}" if high is None else f"in ({low}, {high}]"
            problems.append((key, f"expected a number {bound}, got {value!r}"))
    axis = mapping.get("axis_ric", (0.0, 1.0, 0.0))
    ok = isinstance(axis, list | tuple) and len(axis) == 3 and all(_number(v) for v in axis)
    if not ok or not np.linalg.norm(np.asarray(axis, dtype=float)) > 0:
        problems.append(("axis_ric", f"expected 3 finite numbers, not all 0, got {axis!r}"))
    start, end = mapping.get("start_s"), mapping.get("end_s")
    if isinstance(start, int | float) and isinstance(end, int | float) and not end > start:
        problems.append(("end_s", f"must be after start_s = {start}, got {end}"))
    return problems


def corridor_from_mapping(mapping: dict[str, Any]) -> CaptureCorridor:
    """A CaptureCorridor from checked values (ConfigError listing the problems)."""
    values = {k: v for k, v in mapping.items() if v is not None}
    if "axis_ric" in values:
        values["axis_ric"] = tuple(values["axis_ric"])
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
    axis = np.asarray(corridor.axis_ric)
    along = r @ axis
    lateral = np.linalg.norm(r - along[:, None] * axis, axis=1)
    radius = hardbody_radius_m if corridor.radius_m is None else corridor.radius_m
    width = np.maximum(along * np.tan(np.radians(corridor.half_angle_deg)), radius)
    end = np.inf if corridor.end_s is None else corridor.end_s
    active = (t >= corridor.start_s) & (t <= end)
    return active & (along >= 0.0) & (along <= corridor.length_m) & (lateral <= width)


def capture_flags(
    t_s: ArrayLike,
    x: ArrayLike,
    P: ArrayLike,
    hardbody_radius_m: float,
    corridor_mask: ArrayLike,
    healthy: ArrayLike,
    capture_sigma: float,
) -> np.ndarray:
    """(N,) bool: the epoch satisfies the capture test (module doc); not yet terminal.

    x (N, 6), P (N, 6, 6); ``corridor_mask`` and ``healthy`` (N,) bool.
    """
    t = np.asarray(t_s, dtype=float)
    r = np.asarray(x, dtype=float)[:, :3]
    v = np.asarray(x, dtype=float)[:, 3:]
    rng = np.linalg.norm(r, axis=1)
    u = r / np.maximum(rng, 1e-12)[:, None]
    sigma_r = np.sqrt(np.maximum(np.einsum("ni,nij,nj->n", u, np.asarray(P)[:, :3, :3], u), 0.0))
    closing = np.maximum(-np.einsum("ni,ni->n", u, v), 0.0)
    interval = np.diff(t, prepend=t[:1]) if t.size else t
    reach = rng - capture_sigma * sigma_r - closing * interval
    inside = rng < hardbody_radius_m
    return inside | (
        np.asarray(corridor_mask, bool) & np.asarray(healthy, bool) & (reach < hardbody_radius_m)
    )
