"""The report's figures (matplotlib, Agg canvas, no pyplot global state), as PNG bytes.

- ``risk_figure``: range and instantaneous max Pc versus time, safety-state bands shaded;
- ``trajectory_figure``: the estimated path in the RIC radial/in-track and in-track/cross-track
  planes with 3σ ellipses at a few epochs and the hard-body circle;
- ``trends_figure``: worst total collision probability and worst peak Pc per night.
"""

from __future__ import annotations

import io

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Patch
from matplotlib.ticker import FuncFormatter, LogLocator

from rvops.replay.state_style import state_color
from rvops.report.covariance import ellipse_outline
from rvops.safety.ellipsoid import K_3SIGMA_3D

PC_FLOOR = 1e-20  # Pc below this (underflow to 0 included) is drawn at the floor of the log axis
ELLIPSE_EPOCHS = 5  # 3σ ellipses drawn along the path (the peak-Pc epoch is added)
DPI = 100


def _log_ticks(ax) -> None:
    """Decade ticks as plain 1e-5 text: mathtext tick labels cost most of a figure's time."""
    ax.yaxis.set_major_locator(LogLocator(base=10.0, numticks=8))
    ax.yaxis.set_major_formatter(
        FuncFormatter(lambda v, _: f"1e{round(np.log10(v)):d}" if v > 0 else "")
    )
    ax.yaxis.set_minor_formatter(FuncFormatter(lambda v, _: ""))


def png_bytes(fig: Figure) -> bytes:
    """Render on an Agg canvas; no timestamp or version metadata, so same figure, same bytes."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


def state_segments(states: np.ndarray) -> list[tuple[int, int, str]]:
    """Runs of equal state as (first index, one past the last index, state)."""
    if states.size == 0:
        return []
    starts = np.flatnonzero(np.r_[True, states[1:] != states[:-1]])
    stops = np.r_[starts[1:], states.size]
    return [(int(a), int(b), str(states[a])) for a, b in zip(starts, stops, strict=True)]


def _shade_states(ax, t_min: np.ndarray, states: np.ndarray) -> None:
    end = t_min[-1] + (np.median(np.diff(t_min)) if t_min.size > 1 else 0.0)
    edges = np.r_[t_min, end]
    for a, b, s in state_segments(states):
        ax.axvspan(edges[a], edges[b], color=state_color(s), alpha=0.18, lw=0)


def risk_figure(t_s, range_m, pc_max, states, summary: dict) -> bytes:
    """Range (m) and max Pc (log) versus mission elapsed time (min), states shaded."""
    t_min = np.asarray(t_s, float) / 60.0
    states = np.asarray(states).astype(str)
    fig = Figure(figsize=(9.0, 5.0))
    fig.subplots_adjust(left=0.11, right=0.98, top=0.97, bottom=0.1, hspace=0.08)
    ax_r, ax_p = fig.subplots(2, 1, sharex=True)
    for ax in (ax_r, ax_p):
        _shade_states(ax, t_min, states)
        ax.grid(True, alpha=0.3)
    ax_r.plot(t_min, range_m, color="black", lw=1.2)
    ax_r.set_ylabel("range [m]")
    ax_p.semilogy(
        t_min, np.maximum(np.nan_to_num(pc_max, nan=0.0), PC_FLOOR), color="black", lw=1.2
    )
    cfg = summary.get("config", {})
    if cfg.get("warning_threshold"):
        ax_p.axhline(
            cfg["warning_threshold"],
            color=state_color("WARNING"),
            ls="--",
            lw=1,
            label=f"warning threshold {cfg['warning_threshold']:g}",
        )
    if summary.get("peak_pc_time_s") is not None and summary.get("peak_pc"):
        ax_p.plot(
            summary["peak_pc_time_s"] / 60.0,
            max(summary["peak_pc"], PC_FLOOR),
            "v",
            color="#d62728",
            ms=8,
            label="peak Pc",
        )
    ax_p.set_ylim(PC_FLOOR / 3, 3.0)
    _log_ticks(ax_p)
    ax_p.set_ylabel(f"max Pc over horizon\n(< {PC_FLOOR:g} drawn at {PC_FLOOR:g})")
    ax_p.set_xlabel("mission elapsed time [min]")
    present = dict.fromkeys(s for _, _, s in state_segments(states))
    handles = [Patch(color=state_color(s), alpha=0.35, label=s) for s in present]
    # Above the axes, not over the range curve (which starts at the top of the plot).
    ax_r.legend(handles=handles, loc="lower right", bbox_to_anchor=(1.0, 1.0), fontsize=8,
                ncols=len(handles) or 1, frameon=False, borderaxespad=0.2)  # fmt: skip
    if ax_p.get_legend_handles_labels()[0]:
        ax_p.legend(loc="lower right", fontsize=8)
    return png_bytes(fig)


def ellipse_epochs(n: int, peak_index: int | None, count: int = ELLIPSE_EPOCHS) -> np.ndarray:
    """A few evenly spaced epoch indices, plus the peak-Pc epoch, sorted and unique."""
    if n == 0:
        return np.zeros(0, np.int64)
    idx = np.linspace(0, n - 1, min(count, n)).round().astype(np.int64)
    if peak_index is not None:
        idx = np.r_[idx, peak_index]
    return np.unique(idx)


# (horizontal axis, vertical axis, title): V-bar left-right, R-bar up-down as in Goggin/Breger.
PLANES = ((1, 0, "radial / in-track plane"), (1, 2, "in-track / cross-track plane"))
AXIS_LABEL = ("radial x [m]", "in-track y [m]", "cross-track z [m]")


def trajectory_figure(pos_m, ellipse_idx, M, hardbody_radius_m: float, note: str = "") -> bytes:
    """Estimated path (N, 3) in two RIC planes; ``M`` (K, 3, 3) = k C at ``ellipse_idx``."""
    pos_m = np.asarray(pos_m, float)
    fig = Figure(figsize=(9.0, 4.2))
    fig.subplots_adjust(left=0.08, right=0.98, top=0.9, bottom=0.12, wspace=0.25)
    axes = fig.subplots(1, 2)
    for ax, (h, v, title) in zip(axes, PLANES, strict=True):
        ax.plot(pos_m[:, h], pos_m[:, v], color="black", lw=1.0, label="estimated path")
        if pos_m.size:
            ax.plot(pos_m[0, h], pos_m[0, v], "o", color="#2ca02c", ms=5, label="start")
            ax.plot(pos_m[-1, h], pos_m[-1, v], "s", color="#1f77b4", ms=5, label="end")
        if M is not None and len(ellipse_idx):
            block = M[:, [h, v]][:, :, [h, v]]
            outline = ellipse_outline(pos_m[ellipse_idx][:, [h, v]], block)
            for k, o in enumerate(outline):
                ax.plot(
                    o[:, 0],
                    o[:, 1],
                    color="#9467bd",
                    lw=0.9,
                    label=f"3σ ellipsoid (k = {K_3SIGMA_3D}) shadow" if k == 0 else None,
                )
        ax.add_patch(
            Circle(
                (0.0, 0.0),
                hardbody_radius_m,
                fc="#d62728",
                ec="#d62728",
                alpha=0.35,
                label=f"hard body R = {hardbody_radius_m:g} m",
            )
        )
        ax.plot(0.0, 0.0, "+", color="#d62728")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel(AXIS_LABEL[h])
        ax.set_ylabel(AXIS_LABEL[v])
        ax.set_title(title, fontsize=10)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7, loc="best")
    if note:
        fig.suptitle(note, fontsize=8)
    return png_bytes(fig)


def trends_figure(dates: list[str], worst_total, worst_peak) -> bytes:
    """Per night: the worst total collision probability and the worst peak Pc (log scale)."""
    fig = Figure(figsize=(9.0, 3.4))
    fig.subplots_adjust(left=0.08, right=0.98, top=0.95, bottom=0.16)
    ax = fig.subplots()
    x = np.arange(len(dates))
    for values, label, marker in (
        (worst_total, "worst total collision probability", "o"),
        (worst_peak, "worst peak Pc", "s"),
    ):
        y = np.array([np.nan if v is None else max(v, PC_FLOOR) for v in values], float)
        ax.semilogy(x, y, marker=marker, lw=1.2, label=label)
    _log_ticks(ax)
    ax.set_xticks(x, dates, rotation=30 if len(dates) > 6 else 0, fontsize=8)
    ax.set_ylabel("probability")
    ax.set_xlabel("night")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return png_bytes(fig)
