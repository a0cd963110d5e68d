"""What the records of a pass may hold (docs/mcap-schema.md §2-§4 state the same bounds).

Values outside the ``MAX_*`` bounds cannot be physical, or cannot be represented (UTC in
integer nanoseconds ends in 2262): the readers reject the record, naming it. Values past the
``WARN_*`` bounds are odd but possible: the record is analysed and ``OddInputs`` counts it
for a one-line warning. Every function returns a problem text (or None) and raises nothing,
so that each reader raises its own error class with its own record label.
"""

from __future__ import annotations

import datetime as dt
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass, field

from rvops.telemetry import schema as sch

# UTC instants as integer ns since 1970-01-01T00:00:00Z (POSIX, no leap seconds).
EARLIEST_UTC = "1970-01-01T00:00:00Z"  # MCAP log_time counts unsigned ns from here
EARLIEST_UTC_NS = 0
LATEST_UTC_NS = 2**63 - 1  # 2262-04-11T23:47:16.854775807Z: the end of int64 ns (datetime64[ns])
LATEST_UTC = "2262-04-11T23:47:16.854775807Z"

MAX_BEFORE_EPOCH_S = 86_400.0  # a record up to a day before the run epoch is odd; more: wrong epoch
MAX_AFTER_EPOCH_S = 366 * 86_400.0  # a pass spans at most a year after its run epoch
MAX_DISTANCE_M = 1e8  # |position component|: beyond any orbit of Earth or Mars (GEO 4.2e7 m)
MAX_SPEED_MPS = 1e5  # |velocity component|: beyond any relative speed of two orbiting bodies
MAX_SIGMA_M = 1e8  # a position sigma larger than any orbit says nothing
MAX_SIGMA_MPS = 1e5
# A position fix's sigma along any axis: relative-navigation sensors measure to millimetres
# at best, and below that the covariance-form filters lose the positive definiteness of their
# covariance (the safety-circle hold's onboard filter at 1e-4 m, Goggin's ballistic pass's
# analysis at 1e-7 m).
MIN_SIGMA_M = 1e-3
# A fix's smallest principal sigma relative to sqrt(trace): below 1e-5 (a condition number
# ~1e10) the filter's update rounds its covariance indefinite (measured from ~1e13).
MIN_SIGMA_RATIO = 1e-5
MIN_VELOCITY_SIGMA_MPS = 1e-9  # a velocity prior's sigma: no prior is tighter than 1 nm/s
MAX_DV_MPS = 1e4  # one impulsive manoeuvre: beyond any chemical stage
MAX_MAGNITUDE_SIGMA_FRAC = 1.0  # a burn's 1-sigma magnitude error of 100 %
MAX_POINTING_SIGMA_RAD = math.pi
MAX_ACCEL_MPS2 = 1e3  # an unmodelled acceleration of 100 g: beyond any spacecraft's thrust
MAX_ACCEL_PSD_M2_S3 = MAX_ACCEL_MPS2**2  # white acceleration of that RMS over one second
WARN_SIGMA_M = 1e4  # a fix with a 10 km sigma is odd for proximity operations, not impossible

_UTC_RE = re.compile(r"^(\d{4})-(\d{2})-(\d{2})T(\d{2}):(\d{2}):(\d{2})(?:\.(\d{1,9}))?Z$")


def sigma_ratio_problem(sigmas_m: Sequence[float]) -> str | None:
    """Why a fix's per-axis sigmas are too ill-conditioned (``MIN_SIGMA_RATIO``), or None."""
    norm = math.sqrt(sum(s * s for s in sigmas_m))
    if min(sigmas_m) > MIN_SIGMA_RATIO * norm:
        return None
    return (
        f"the smallest sigma must be above {MIN_SIGMA_RATIO:g} x their root sum of squares (the "
        f"filter's update would lose its covariance's positive definiteness), got {list(sigmas_m)}"
    )


def parse_utc_ns(text: str) -> int:
    """Exact integer ns of 'YYYY-MM-DDTHH:MM:SS[.f, up to 9 digits]Z' (ValueError saying why)."""
    m = _UTC_RE.match(text) if isinstance(text, str) else None
    if m is None:
        raise ValueError("expected ISO-8601 UTC like '2030-01-01T00:00:00Z' (ending in Z)")
    year, month, day, hour, minute, second = (int(g) for g in m.groups()[:6])
    when = dt.datetime(year, month, day, hour, minute, second)  # ValueError for 2030-02-30
    seconds = (when - dt.datetime(1970, 1, 1)) // dt.timedelta(seconds=1)
    return seconds * 10**9 + int((m.group(7) or "").ljust(9, "0"))


def utc_problem(ns: int) -> str | None:
    """Why an absolute instant cannot be a spacecraft's, or None."""
    if ns < EARLIEST_UTC_NS:
        return f"before {EARLIEST_UTC} (MCAP log_time is unsigned ns since then)"
    if ns > LATEST_UTC_NS:
        return f"after {LATEST_UTC} (the last instant of UTC in int64 ns)"
    return None


def record_time_problem(log_time_ns: int, epoch_ns: int) -> str | None:
    """Why a record at ``log_time_ns`` cannot belong to a pass whose run epoch is ``epoch_ns``."""
    problem = utc_problem(log_time_ns)
    if problem:
        return f"log_time {log_time_ns} ns is {problem}"
    t_s = (log_time_ns - epoch_ns) / 1e9
    if t_s < -MAX_BEFORE_EPOCH_S:
        return (
            f"t = {t_s:.6g} s is more than {MAX_BEFORE_EPOCH_S:.0f} s before the run epoch "
            "(is epoch_utc the epoch of this pass?)"
        )
    if t_s > MAX_AFTER_EPOCH_S:
        return (
            f"t = {t_s:.6g} s is more than {MAX_AFTER_EPOCH_S:.0f} s (366 days) after the run "
            "epoch (is epoch_utc the epoch of this pass?)"
        )
    return None


def vector_problem(name: str, values: Sequence[float], limit: float, unit: str) -> str | None:
    """Why a vector (or a one-value list) has a component beyond ``limit`` (or a NaN), or None."""
    worst = _largest_magnitude(values)
    if not worst <= limit:
        u = f" {unit}" if unit else ""
        return f"{name} has a component of {worst:.9g}{u}, beyond {limit:g}{u}"
    return None


def covariance_problem(
    name: str, entries: Sequence[float], n: int, sigma_limits: Sequence[float]
) -> str | None:
    """Why a row-major n x n covariance has entries no physical sigma gives (before the
    positive-definiteness test, whose products they would overflow)."""
    for i in range(n):
        variance = float(entries[i * n + i])
        if not variance <= sigma_limits[i] ** 2:
            return (
                f"{name}[{i}][{i}] = {variance:.6g} is a sigma beyond {sigma_limits[i]:g} "
                "(larger than any orbit)"
            )
    worst = _largest_magnitude(entries)
    largest = max(sigma_limits) ** 2
    if not worst <= largest:
        return f"{name} has an entry of {worst:.6g}, beyond {largest:g}"
    return None


def _largest_magnitude(values: Sequence[float]) -> float:
    """max |v|, NaN if any v is NaN (Python's max skips a NaN that is not first; their sum
    does not)."""
    magnitudes = list(map(abs, map(float, values)))
    total = sum(magnitudes)
    return max(magnitudes, default=0.0) if total == total else math.nan


def state_limits(n: int) -> list[float]:
    """Per-axis sigma limits of an n-vector state [position (m), velocity (m/s)]."""
    return [MAX_SIGMA_M] * 3 + [MAX_SIGMA_MPS] * (n - 3)


def state_problem(state: Sequence[float], prefix: str = "") -> str | None:
    """Why a state [position (m), velocity (m/s)] holds a component no spacecraft has (NaN
    included), or None; the problem names ``prefix`` + "position" or "velocity"."""
    return vector_problem(f"{prefix}position", state[:3], MAX_DISTANCE_M, "m") or vector_problem(
        f"{prefix}velocity", state[3:], MAX_SPEED_MPS, "m/s"
    )


def message_problem(topic: str, msg: dict) -> str | None:
    """Why a schema-valid message of ``topic`` holds values no spacecraft gives, or None."""
    if topic == sch.TOPIC_RELATIVE_POSITION:
        checks = [vector_problem("position_m", msg["position_m"], MAX_DISTANCE_M, "m")]
        if "sigma_m" in msg:
            checks.append(vector_problem("sigma_m", msg["sigma_m"], MAX_SIGMA_M, "m"))
    elif topic == sch.TOPIC_MANEUVER:
        checks = [
            vector_problem(key, msg[key], MAX_DV_MPS, "m/s")
            for key in ("dv_mps", "executed_dv_mps")
            if key in msg
        ]
        checks += [
            vector_problem(
                "magnitude_sigma_frac", [msg["magnitude_sigma_frac"]], MAX_MAGNITUDE_SIGMA_FRAC, ""
            ),
            vector_problem(
                "pointing_sigma_rad", [msg["pointing_sigma_rad"]], MAX_POINTING_SIGMA_RAD, "rad"
            ),
        ]
    elif topic in (sch.TOPIC_TRUTH, sch.TOPIC_ONBOARD_ESTIMATE):
        checks = [state_problem(msg["state"] if topic == sch.TOPIC_TRUTH else msg["x"])]
    else:
        checks = []
    return next((c for c in checks if c), None)


@dataclass
class OddInputs:
    """Counts of odd-but-possible records (kind -> count) and the first of each kind."""

    counts: dict[str, int] = field(default_factory=dict)
    first: dict[str, str] = field(default_factory=dict)

    def note(self, kind: str, where: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1
        self.first.setdefault(kind, where)

    def note_record(self, record) -> None:
        """Count ``record`` (an rvops record) in every odd kind it belongs to."""
        if record.t_s < 0:
            self.note("before_epoch", f"{record.record} at t = {record.t_s:g} s")
        cov = getattr(record, "covariance_m2", None)
        if cov is not None:
            sigma = math.sqrt(max(float(cov[i, i]) for i in range(3)))
            if sigma > WARN_SIGMA_M:
                self.note("large_sigma", f"{record.record} with a sigma of {sigma:.3g} m")

    def lines(self) -> list[str]:
        """One line per kind: what it is, how many, the first one."""
        what = {
            "before_epoch": "records before the run epoch",
            "large_sigma": f"fixes with a sigma over {WARN_SIGMA_M:g} m",
        }
        return [
            f"{n} {what.get(kind, kind)} (first: {self.first[kind]})"
            for kind, n in sorted(self.counts.items())
        ]
