"""Review aids logged into the recording beside the data: the pass description, the RIC axes
and a scale bar, the current ellipsoid at a display scale, burns and abort Δv as arrows.

Entity paths are listed in docs/recording-layout.md; sizes come from the ``ReviewFrame``.
"""

from __future__ import annotations

import numpy as np
import rerun as rr

from rvops.replay.result import AnalysisResult, utc_iso
from rvops.replay.review import ReviewFrame

E_ABOUT = "about"
E_AXES = "world/reference/ric_axes"
E_SCALE_BAR = "world/reference/scale_bar"
E_COV_DISPLAY = "world/chaser/estimate/cov3sigma_display"
E_BURNS = "world/maneuvers/executed"
E_ABORTS = "world/maneuvers/abort_recommended"

COLOR_AXES = np.array([[229, 57, 53], [67, 160, 71], [30, 136, 229]], dtype=np.uint8)  # R I C
COLOR_SCALE_BAR = [224, 224, 224]
COLOR_COV_DISPLAY = [33, 150, 243, 90]
COLOR_BURN = [206, 147, 216]  # light purple: apart from the blue path
COLOR_ABORT = [211, 47, 47]


def log_review_aids(
    rec: rr.RecordingStream, result: AnalysisResult, frame: ReviewFrame, description: str
) -> None:
    rec.log(E_ABOUT, rr.TextDocument(description, media_type=rr.MediaType.MARKDOWN), static=True)
    log_reference(rec, frame)
    log_arrows(rec, result, frame)


def log_reference(rec: rr.RecordingStream, frame: ReviewFrame) -> None:
    """R, I, C axes and a labelled scale bar in a corner of the scene, below and before the
    path (static), away from the target's labels."""
    length = frame.scale_bar_m
    lo, hi = frame.scene_lo_m, frame.scene_hi_m
    corner = np.array([lo[0] - 0.1 * frame.extent_m, lo[1], 0.5 * (lo[2] + hi[2])])
    rec.log(
        E_AXES,
        rr.Arrows3D(
            origins=np.tile(corner, (3, 1)),
            vectors=np.eye(3) * length,
            colors=COLOR_AXES,
            labels=["R radial", "I in-track", "C cross-track"],
            show_labels=True,
        ),
        static=True,
    )
    start = corner - [0.06 * frame.extent_m, 0.0, 0.0]
    rec.log(
        E_SCALE_BAR,
        rr.LineStrips3D(
            [[start, start + [0.0, length, 0.0]]],
            colors=[COLOR_SCALE_BAR],
            labels=[f"{length:g} m"],
            show_labels=True,
        ),
        static=True,
    )


def _positions_at(result: AnalysisResult, t_s: np.ndarray) -> np.ndarray:
    """The estimated position at ``t_s`` (linear interpolation between epochs)."""
    e = result.epochs
    if len(e) == 0:
        return np.zeros((t_s.size, 3))
    return np.stack([np.interp(t_s, e.t_s, e.x[:, i]) for i in range(3)], axis=-1)


def log_arrows(rec: rr.RecordingStream, result: AnalysisResult, frame: ReviewFrame) -> None:
    """Executed burns and recommended abort Δv as arrows at the chaser's position at their
    epochs (static: every burn stays visible); length = Δv × ``frame.arrow_scale_s``."""
    burns = result.maneuvers
    if len(burns):
        rec.log(
            E_BURNS,
            rr.Arrows3D(
                origins=_positions_at(result, burns.t_s),
                vectors=burns.dv_ric_mps * frame.arrow_scale_s,
                colors=[COLOR_BURN],
                radii=[0.0015 * frame.extent_m],
                labels=[
                    _dv_label("burn", t, dv, result) for t, dv in zip(burns.t_s, burns.dv_ric_mps)
                ],
                show_labels=False,
            ),
            static=True,
        )
    aborts = [a for a in result.aborts if a.found]
    if aborts:
        t = np.array([a.t_s for a in aborts])
        dv = np.array([a.dv_ric_mps for a in aborts], dtype=float).reshape(-1, 3)
        rec.log(
            E_ABORTS,
            rr.Arrows3D(
                origins=_positions_at(result, t),
                vectors=dv * frame.arrow_scale_s,
                colors=[COLOR_ABORT],
                radii=[0.003 * frame.extent_m],
                labels=[f"abort {a.candidate} {1000 * a.dv_mps:.0f} mm/s" for a in aborts],
                show_labels=True,
            ),
            static=True,
        )


def _dv_label(kind: str, t_s: float, dv: np.ndarray, result: AnalysisResult) -> str:
    when = utc_iso(result.epoch_utc_ns + round(float(t_s) * 1e9), "s")
    return f"{kind} {1000 * float(np.linalg.norm(dv)):.1f} mm/s at {when}"
