"""The recording's default layout (Rerun blueprint), made for reviewing a pass.

Left: the 3D scene in RIC and, in tabs, the pass description and the event log. Right, top
to bottom: the safety-state lane over the whole pass and over the window that matters, log10
Pc and linear Pc over that window, the running total, and the secondary series in tabs.
Built from a ``ReviewFrame`` (run-level scalars: docs/recording-layout.md, "Blueprint").
"""

from __future__ import annotations

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from rvops.replay.review import ReviewFrame

WHOLE = rrb.TimeRange(start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())


def _utc_ns(frame: ReviewFrame, t_s: float) -> int:
    return int(frame.epoch_utc_ns + round(t_s * 1e9))


def focus_range(frame: ReviewFrame) -> rrb.TimeRange:
    lo, hi = frame.focus_s
    return rrb.TimeRange(
        start=rrb.TimeRangeBoundary.absolute(nanos=_utc_ns(frame, lo)),
        end=rrb.TimeRangeBoundary.absolute(nanos=_utc_ns(frame, hi)),
    )


def eye(centre: np.ndarray, extent_m: float) -> rrb.EyeControls3D:
    """Look from -cross-track, a little above and behind, at ``centre``: the V-bar runs
    left-right, R-bar up-down; ``extent_m`` fills the view."""
    d = max(0.9 * extent_m, 1.0)
    return rrb.EyeControls3D(
        position=(centre + np.array([0.3 * d, -0.15 * d, -d])).tolist(),
        look_target=centre.tolist(),
        eye_up=[1.0, 0.0, 0.0],
    )


def _plot(
    name: str, origin: str, time_range, y_range=None, legend: str | None = "RightBottom"
) -> rrb.TimeSeriesView:
    """A time plot; ``legend`` None hides the legend (one series, named by the title)."""
    return rrb.TimeSeriesView(
        name=name,
        origin=origin,
        axis_x=rrb.TimeAxis(view_range=time_range),
        axis_y=None if y_range is None else rrb.ScalarAxis(range=y_range),
        plot_legend=rrb.PlotLegend(visible=False)
        if legend is None
        else rrb.PlotLegend(corner=legend),
    )


def _lane(name: str, time_range) -> rrb.StateTimelineView:
    return rrb.StateTimelineView(
        origin="/status", name=name, time_view=rrb.TimeAxis(view_range=time_range)
    )


def review_blueprint(frame: ReviewFrame) -> rrb.Blueprint:
    """The review layout: the scene left, the metrics right, time selected on the focus."""
    lo, hi = frame.focus_s
    return rrb.Blueprint(
        rrb.Horizontal(_scene_column(frame), _metrics_column(frame), column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(
            timeline="utc",
            play_state="paused",
            state="collapsed",
            time_selection=rr.encodings.AbsoluteTimeRange(_utc_ns(frame, lo), _utc_ns(frame, hi)),
        ),
    )


def _scene_column(frame: ReviewFrame) -> rrb.Vertical:
    """The 3D views (whole scene, close-up) above the pass description and the event log."""
    centre = 0.5 * (frame.scene_lo_m + frame.scene_hi_m)
    return rrb.Vertical(
        rrb.Horizontal(
            rrb.Spatial3DView(
                origin="/world",
                name="Relative motion, RIC (R up, I right, C into the screen)",
                eye_controls=eye(centre, 1.5 * frame.extent_m),
            ),
            rrb.Spatial3DView(
                origin="/world",
                name="Close-up around the target",
                eye_controls=eye(np.zeros(3), frame.close_up_extent_m),
            ),
            column_shares=[3, 2],
        ),
        rrb.Tabs(
            rrb.TextDocumentView(origin="/about", name="About this pass"),
            rrb.TextLogView(origin="/events", name="Events"),
        ),
        row_shares=[3, 1.6],
    )


def _metrics_column(frame: ReviewFrame) -> rrb.Vertical:
    """State lanes and time series: around the events (the focus) and over the whole pass."""
    focus = focus_range(frame)
    return rrb.Vertical(
        _lane("Safety state, whole pass", WHOLE),
        _lane("Safety state, around the events", focus),
        _plot("log10 Pc, around the events", "/metrics/log10_pc", focus, frame.log10_pc_range),
        _plot(
            "max Pc (linear), around the events",
            "/metrics/pc/max",
            focus,
            (0.0, frame.linear_pc_top),
            legend=None,
        ),
        _plot("log10 Pc, whole pass", "/metrics/log10_pc", WHOLE, frame.log10_pc_range),
        _plot(
            "Total collision probability so far (Goggin eq. 12)",
            "/metrics/pc/total_cumulative",
            WHOLE,
            legend=None,
        ),
        rrb.Tabs(
            _plot("Range & ellipsoid distance [m]", "/metrics/distance", WHOLE),
            _plot("Projection & Mahalanobis distance [σ]", "/metrics/sigma", WHOLE),
            _plot("NIS", "/metrics/statistics", WHOLE),
            _plot("Position error vs truth [m]", "/metrics/filter", WHOLE),
        ),
        row_shares=[0.8, 0.8, 2.2, 1.6, 1.6, 1.4, 1.8],
    )
