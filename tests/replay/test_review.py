"""The review layout: the time window that matters, display scales, the pass description, the
RIC axes, scale bar and delta-v arrows, state colours; read back from a written recording."""

from __future__ import annotations

import numpy as np
import pytest

from rvops.replay import recording_layout, rerun_log, rerun_review, review, state_style, tables
from rvops.replay.result import ManeuverSeries
from rvops.safety import states
from tests._support import rrd_read

THRESHOLD = 1e-5


def window(**kw):
    args = dict(
        t_first_s=0.0, t_last_s=20_000.0, first_warning_s=None, abort_s=None, captured_s=None,
        peak_pc=None, peak_pc_time_s=None, warning_threshold=THRESHOLD,
    )  # fmt: skip
    return review.focus_window_s(**(args | kw))


def test_nothing_happened_opens_on_the_whole_pass():
    assert window() == (0.0, 20_000.0)
    # a peak under the threshold is not an event
    assert window(peak_pc=1e-7, peak_pc_time_s=500.0) == (0.0, 20_000.0)


def test_the_window_spans_warning_to_capture_with_margins():
    lo, hi = window(first_warning_s=18_320.0, abort_s=18_340.0, captured_s=18_470.0)
    span = 18_470.0 - 18_320.0
    margin = max(review.FOCUS_MARGIN_FRACTION * span, review.FOCUS_MIN_MARGIN_S)
    assert (lo, hi) == (18_320.0 - margin, min(20_000.0, 18_470.0 + margin))


def test_a_start_up_peak_before_the_first_warning_does_not_widen_the_window():
    with_peak = window(first_warning_s=18_320.0, peak_pc=0.02, peak_pc_time_s=40.0)
    assert with_peak == window(first_warning_s=18_320.0)
    # ... but a peak over the threshold alone is the event
    lo, hi = window(peak_pc=1e-3, peak_pc_time_s=9_000.0)
    assert lo < 9_000.0 < hi
    assert hi - lo == 2 * review.FOCUS_MIN_MARGIN_S


def test_the_window_is_clipped_to_the_pass():
    assert window(first_warning_s=10.0, captured_s=19_990.0)[0] == 0.0


@pytest.mark.parametrize(
    ("x", "nice"), [(0.07, 0.05), (1.0, 1.0), (3.3, 2.0), (7.9, 5.0), (10.4, 10.0), (190.0, 100.0)]
)
def test_nice_number_is_the_1_2_5_step_at_or_below(x, nice):
    assert review.nice_number(x) == pytest.approx(nice)


def test_display_scale_makes_a_small_ellipsoid_visible_and_never_shrinks():
    # 6.5 cm semi-axis in a 52 m scene: x20 makes it 1.3 m = 2.5 % of the scene
    assert review.display_scale(52.0, 0.065, 0.02) == 10.0
    assert review.display_scale(52.0, 5.0, 0.02) == 1.0


def test_log_pc_axis_shows_the_decades_around_the_threshold():
    assert review.log10_pc_range(1e-5, 1.0) == (-10.0, 0.5)
    assert review.log10_pc_range(1e-5, 1e-12) == (-13.0, 0.5)
    assert review.log10_pc_range(1e-5, 1e-300)[0] == review.LOG10_PC_LOWEST


def test_every_state_has_its_own_colour_and_a_new_state_gets_one(monkeypatch):
    colours = [state_style.state_color(s) for s in states.STATE_NAMES]
    assert len(set(colours)) == len(colours)
    monkeypatch.setattr(state_style, "STATE_NAMES", (*states.STATE_NAMES, "DRIFTING_AWAY"))
    new = state_style.state_color("DRIFTING_AWAY")
    assert new not in colours
    assert state_style.state_label("DRIFTING_AWAY") == "Drifting away"
    rgba = state_style.state_colors_rgba(("NOMINAL",))
    assert rgba.dtype == np.uint32
    assert rgba[0] == 0x4CAF50FF


@pytest.fixture
def reviewed(tmp_path, synth):
    synth.maneuvers = ManeuverSeries(
        np.array([100.0, 1000.0]), np.array([[0.01, 0, 0], [0, -0.02, 0]])
    )
    path = tmp_path / "r.rrd"
    rerun_log.write_recording(synth, path)
    return path, synth, review.review_frame(synth, tables.summary(synth))


def test_the_recording_describes_the_pass_and_how_to_read_it(reviewed):
    path, r, frame = reviewed
    (text,) = rrd_read.static_values(path, "/about", "TextDocument:text")
    text = text[0]
    assert text.startswith(f"# {r.run_id}")
    assert f"drawn ×{frame.ellipsoid_scale:g}" in text
    assert f"{frame.scale_bar_m:g} m long" in text
    assert "CAPTURED" in text


def test_axes_scale_bar_and_arrows_are_logged_with_labels(reviewed):
    path, r, frame = reviewed
    (labels,) = rrd_read.static_values(path, "/world/reference/ric_axes", "Arrows3D:labels")
    assert labels == ["R radial", "I in-track", "C cross-track"]
    (vectors,) = rrd_read.static_values(path, "/world/reference/ric_axes", "Arrows3D:vectors")
    np.testing.assert_allclose(vectors, np.eye(3) * frame.scale_bar_m, rtol=1e-6)
    (bar,) = rrd_read.static_values(path, "/world/reference/scale_bar", "LineStrips3D:labels")
    assert bar == [f"{frame.scale_bar_m:g} m"]
    (burns,) = rrd_read.static_values(path, "/world/maneuvers/executed", "Arrows3D:vectors")
    np.testing.assert_allclose(burns, r.maneuvers.dv_ric_mps * frame.arrow_scale_s, rtol=1e-6)
    (origins,) = rrd_read.static_values(path, "/world/maneuvers/executed", "Arrows3D:origins")
    expected = np.stack(
        [np.interp(r.maneuvers.t_s, r.epochs.t_s, r.epochs.x[:, i]) for i in range(3)], -1
    )
    np.testing.assert_allclose(origins, expected, rtol=1e-5)
    (aborts,) = rrd_read.static_values(
        path, "/world/maneuvers/abort_recommended", "Arrows3D:labels"
    )
    assert aborts == ["abort radial+ 50 mm/s"]
    # the largest arrow is ARROW_SCREEN_FRACTION of the scene
    longest = max(np.linalg.norm(burns, axis=1).max(), 0.05 * frame.arrow_scale_s)
    assert longest == pytest.approx(review.ARROW_SCREEN_FRACTION * frame.extent_m)


def test_the_display_ellipsoid_is_the_true_one_times_the_documented_scale(reviewed):
    path, r, frame = reviewed
    true = np.array(
        rrd_read.component_rows(path, recording_layout.E_COV, "Ellipsoids3D:half_sizes")
    )
    shown = np.array(
        rrd_read.component_rows(path, rerun_review.E_COV_DISPLAY, "Ellipsoids3D:half_sizes")
    )
    np.testing.assert_allclose(shown, frame.ellipsoid_scale * true, rtol=1e-6)
    (label,) = rrd_read.static_values(path, rerun_review.E_COV_DISPLAY, "Ellipsoids3D:labels")
    assert label == [f"3σ ×{frame.ellipsoid_scale:g} (display scale)"]


def test_the_blueprint_opens_on_the_window_and_scales_the_log_pc_axis(reviewed):
    _, r, frame = reviewed
    s = tables.summary(r)
    assert frame.focus_s == review.focus_window_s(
        frame.t_first_s, frame.t_last_s, s["first_warning_time_s"], s["abort_time_s"],
        s["captured_time_s"], s["peak_pc"], s["peak_pc_time_s"], r.config["warning_threshold"],
    )  # fmt: skip
    assert frame.focus_s != (frame.t_first_s, frame.t_last_s)
    names = [str(v.name) for v in rrd_read.blueprint_views(rerun_log.blueprint(r).root_container)]
    assert "Safety state, whole pass" in names
    assert "Safety state, around the events" in names
    assert "log10 Pc, around the events" in names
    assert "About this pass" in names
    assert frame.log10_pc_range[0] > recording_layout.LOG10_PC_FLOOR
