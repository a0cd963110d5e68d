"""What a reviewer needs to read a recording: the time window that matters, display scales for
things too small to see, and a written description of the pass.

Everything here is computed from run-level scalars (the summary's times, the scene's bounding
box, typical sizes), never from a pass held whole in memory, so a writer that logs in batches
can compute it from running values. Lengths in metres, times in s since the run epoch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rvops.replay.result import AnalysisResult, utc_iso

# The window opens this much before the first event and after the last one: half the events'
# span, and never less than FOCUS_MIN_MARGIN_S.
FOCUS_MARGIN_FRACTION = 0.5
FOCUS_MIN_MARGIN_S = 60.0
# A displayed ellipsoid is scaled up until its typical semi-axis is this fraction of the scene.
ELLIPSOID_SCREEN_FRACTION = 0.02
# The largest delta-v arrow is this fraction of the scene.
ARROW_SCREEN_FRACTION = 0.15
# The scale bar and the RIC axes are about this fraction of the scene.
SCALE_BAR_FRACTION = 0.2
LOG10_PC_DECADES_BELOW = 5  # the log-Pc plots show the threshold and this many decades under it
LOG10_PC_LOWEST = -20.0


def nice_number(x: float) -> float:
    """The 1-2-5 number (…, 0.5, 1, 2, 5, 10, …) nearest below-or-at ``x`` (> 0)."""
    if not (x > 0 and math.isfinite(x)):
        return 1.0
    exp = math.floor(math.log10(x))
    for step in (5.0, 2.0, 1.0):
        if step * 10.0**exp <= x * (1 + 1e-9):
            return step * 10.0**exp
    return 10.0**exp


def display_scale(scene_extent_m: float, typical_size_m: float, fraction: float) -> float:
    """A 1-2-5 factor (>= 1) that makes ``typical_size_m`` about ``fraction`` of the scene."""
    if not (typical_size_m > 0 and scene_extent_m > 0):
        return 1.0
    return max(1.0, nice_number(fraction * scene_extent_m / typical_size_m))


def focus_window_s(
    t_first_s: float,
    t_last_s: float,
    first_warning_s: float | None,
    abort_s: float | None,
    captured_s: float | None,
    peak_pc: float | None,
    peak_pc_time_s: float | None,
    warning_threshold: float,
) -> tuple[float, float]:
    """The time range a reviewer opens on: from before the first warning (or a peak Pc over
    the threshold) to after the capture or abort, with margins; the whole pass when nothing
    happened."""
    events = [t for t in (first_warning_s, abort_s, captured_s) if t is not None]
    peak_counts = peak_pc is not None and peak_pc >= warning_threshold
    if peak_counts and peak_pc_time_s is not None and (not events or peak_pc_time_s >= min(events)):
        events.append(peak_pc_time_s)
    if not events:
        return float(t_first_s), float(t_last_s)
    start, end = min(events), max(events)
    margin = max(FOCUS_MARGIN_FRACTION * (end - start), FOCUS_MIN_MARGIN_S)
    return max(float(t_first_s), start - margin), min(float(t_last_s), end + margin)


def log10_pc_range(warning_threshold: float, peak_pc: float | None) -> tuple[float, float]:
    """y range of the log-Pc plots: the decades around the threshold, down to the peak."""
    top = math.log10(warning_threshold)
    low = top - LOG10_PC_DECADES_BELOW
    if peak_pc is not None and peak_pc > 0:
        low = min(low, math.floor(math.log10(peak_pc)) - 1)
    return max(low, LOG10_PC_LOWEST), 0.5


@dataclass(frozen=True)
class ReviewFrame:
    """Run-level values the layout and the review aids are drawn from."""

    epoch_utc_ns: int
    t_first_s: float
    t_last_s: float
    focus_s: tuple[float, float]
    scene_lo_m: np.ndarray  # (3,) bounding box of the estimated path and the target
    scene_hi_m: np.ndarray  # (3,)
    ellipsoid_scale: float  # the current-estimate ellipsoid is drawn this many times larger
    arrow_scale_s: float  # delta-v arrow length = delta-v (m/s) x this (s)
    scale_bar_m: float
    log10_pc_range: tuple[float, float]
    linear_pc_top: float
    close_up_extent_m: float  # size of the scene around the target during the focus window

    @property
    def extent_m(self) -> float:
        return float(np.max(self.scene_hi_m - self.scene_lo_m))


def review_frame(
    result: AnalysisResult, summary: dict, position_trace_m2: np.ndarray | None = None
) -> ReviewFrame:
    """The ReviewFrame of a pass from its summary and the scene's size; ``position_trace_m2``
    (N,) the epochs' trace of P[:3, :3] (default: from ``result.epochs.P``)."""
    e = result.epochs
    thr = float(result.config["warning_threshold"])
    t_first, t_last = (float(e.t_s[0]), float(e.t_s[-1])) if len(e) else (0.0, 1.0)
    lo, hi = scene_box(e.x[:, :3] if len(e) else np.zeros((1, 3)), result.hardbody_radius_m)
    extent = float(np.max(hi - lo))
    k = float(result.config["ellipsoid_k"])
    if position_trace_m2 is None:
        position_trace_m2 = np.trace(e.P[:, :3, :3], axis1=1, axis2=2)
    typical = math.sqrt(k * float(np.median(position_trace_m2)) / 3) if len(e) else 0.0
    dv = [float(np.linalg.norm(v)) for v in result.maneuvers.dv_ric_mps]
    dv += [float(a.dv_mps) for a in result.aborts if a.found]
    dv_max = max(dv, default=0.0)
    peak = summary.get("peak_pc")
    focus = focus_window_s(
        t_first, t_last, summary.get("first_warning_time_s"), summary.get("abort_time_s"),
        summary.get("captured_time_s"), peak, summary.get("peak_pc_time_s"), thr,
    )  # fmt: skip
    return ReviewFrame(
        epoch_utc_ns=int(result.epoch_utc_ns),
        t_first_s=t_first,
        t_last_s=t_last,
        focus_s=focus,
        scene_lo_m=lo,
        scene_hi_m=hi,
        ellipsoid_scale=display_scale(extent, typical, ELLIPSOID_SCREEN_FRACTION),
        arrow_scale_s=(ARROW_SCREEN_FRACTION * extent / dv_max) if dv_max > 0 else 1.0,
        scale_bar_m=nice_number(SCALE_BAR_FRACTION * extent),
        log10_pc_range=log10_pc_range(thr, peak),
        linear_pc_top=min(1.0, 1.1 * peak) if peak else 10 * thr,
        close_up_extent_m=close_up_extent(e.t_s, e.range_m, focus, result.hardbody_radius_m),
    )


def close_up_extent(t_s, range_m, focus_s, hardbody_radius_m: float) -> float:
    """Twice the largest range during the focus window, at least 6 hard-body radii."""
    inside = (t_s >= focus_s[0]) & (t_s <= focus_s[1])
    far = float(np.nanmax(range_m[inside])) if np.any(inside) else 0.0
    return max(2.0 * far, 6.0 * hardbody_radius_m)


def scene_box(positions_m: np.ndarray, hardbody_radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box of the path and the target (with its hard-body sphere)."""
    lo = np.minimum(np.nanmin(positions_m, axis=0), -hardbody_radius_m)
    hi = np.maximum(np.nanmax(positions_m, axis=0), hardbody_radius_m)
    return lo, hi


def _t(frame: ReviewFrame, t_s: float | None) -> str:
    if t_s is None:
        return "–"
    return f"{utc_iso(frame.epoch_utc_ns + round(t_s * 1e9), 's')} (MET {t_s:,.0f} s)"


def _p(p: float | None) -> str:
    return "–" if p is None else f"{p:.3g}"


def pass_description(result: AnalysisResult, summary: dict, frame: ReviewFrame) -> str:
    """The recording's TextDocument (markdown): what happened and how to read the views."""
    s, cfg = summary, result.config
    recs = [a for a in result.aborts]
    abort_lines = "".join(
        f"\n  - {_t(frame, a.t_s)}: {a.candidate}, Δv {1000 * a.dv_mps:.1f} mm/s"
        f"{'' if a.found else ' (no safe candidate found)'}, predicted max Pc after it "
        f"{_p(a.predicted_pc_max)}"
        for a in recs
    )
    lo, hi = frame.focus_s
    return f"""# {result.run_id or result.scenario}

**{s.get("scenario", "")}** · model *{result.model}* · {s.get("central_body", "")} ·
run epoch {s.get("epoch_utc", "")} · {len(result.epochs):,} epochs

## Verdict

| | |
|---|---|
| final state | **{s.get("final_state") or "–"}** |
| first warning (Pc > {cfg["warning_threshold"]:g}) | {_t(frame, s.get("first_warning_time_s"))} |
| abort | {_t(frame, s.get("abort_time_s"))} |
| captured (within R = {result.hardbody_radius_m:g} m; in the corridor with its uncertainty) | {_t(frame, s.get("captured_time_s"))} |
| peak Pc | {_p(s.get("peak_pc"))} at {_t(frame, s.get("peak_pc_time_s"))} |
| total collision probability (Goggin eq. 12) | {_p(s.get("total_collision_probability"))} |
| burns executed · abort recommendations | {len(result.maneuvers)} · {len(recs)} |
| measurements rejected by the NIS gate | {s.get("rejected_measurements", 0)} of {s.get("measurements", 0)} |

Abort recommendations:{abort_lines or " none."}

## How to read this recording

- **Time.** The plots marked *around the events* open on {_t(frame, lo)} –
  {_t(frame, hi)}: the first warning, the peak Pc, the abort and the capture (the whole pass
  when nothing happened). The time panel's selection marks the same window; drag the cursor
  to move the 3D view in time.
- **Safety state** (lanes): green NOMINAL, yellow CAUTION (the 3σ ellipsoid test hits),
  orange WARNING (max Pc over the next {cfg["horizon_revs"]:g} rev above
  {cfg["warning_threshold"]:g}), red ABORT ({cfg["consecutive_warnings"]} warnings in a row),
  blue CAPTURED. The top lane is the whole pass, the second the window above.
- **3D view** (RIC, target at the origin): up = R (radial), right = I (in-track, V-bar),
  into the screen = C (cross-track). The arrows at the target are the R, I, C axes; the bar
  below the path is {frame.scale_bar_m:g} m long. Red sphere: combined hard body,
  R = {result.hardbody_radius_m:g} m.
- **Ellipsoids.** Blue: the current estimate's 3σ ellipsoid (k = {cfg["ellipsoid_k"]:g},
  99.73 % in 3D) **drawn ×{frame.ellipsoid_scale:g}** so that it can be seen; the true-size one
  is drawn too. Red: the predicted 3σ ellipsoid at the instant of maximum Pc, and yellow ones
  along the orange predicted free-drift arc, at **true size** (their overlap with the
  hard-body sphere is what the Pc measures).
- **Arrows.** Blue: executed burns at their epochs; red: recommended abort Δv. Length =
  Δv × {frame.arrow_scale_s:.3g} s (hover for the value).
- **log10 Pc** plots show the threshold line and {LOG10_PC_DECADES_BELOW} decades below it;
  a Pc under the plot is smaller than that (0 is plotted at −30).
"""
