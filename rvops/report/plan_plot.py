"""Fig. 5/6-like picture of a plan (Breger & How): the nominal trajectory, the abort
trajectories, the target region, the line-of-sight cone and the docking (terminal) box, in the
in-track / radial plane and the in-track / cross-track plane, with a legend beside the plots."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch, Polygon, Rectangle

from rvops.atomic import atomic_path
from rvops.guidance.safe_lp import PlanResult
from rvops.guidance.safe_metrics import PASSIVE, abort_positions, nominal_positions

PLANES = ((1, 0, "in-track y (m)", "radial x (m)"), (1, 2, "in-track y (m)", "cross-track z (m)"))
COLOR_NOMINAL = "tab:blue"
COLOR_ABORT_SAFE = "tab:orange"
COLOR_ABORT_HIT = "tab:red"
COLOR_TARGET = "0.35"
COLOR_TERMINAL = "tab:green"
COLOR_LOS = "tab:purple"


def los_cone_outline(apex, axis, half_angle_rad: float, length_m: float, i: int, j: int):
    """The cone's two edges in the (i, j) plane: (3, 2) points apex, edge 1 end, edge 2 end.

    The cone's section by the plane through its axis; the axis projected on the plane."""
    a = np.array([axis[i], axis[j]], dtype=float)
    if np.linalg.norm(a) < 1e-12:  # axis normal to the plane: the cone shows as a point
        return None
    a /= np.linalg.norm(a)
    c, s = np.cos(half_angle_rad), np.sin(half_angle_rad)
    left = np.array([c * a[0] - s * a[1], s * a[0] + c * a[1]])
    right = np.array([c * a[0] + s * a[1], -s * a[0] + c * a[1]])
    p0 = np.array([apex[i], apex[j]], dtype=float)
    return np.array([p0, p0 + length_m * left / c, p0 + length_m * right / c])


def _box(ax, box, i, j, **style) -> None:
    c, h = box.center_m, box.half_extents_m
    ax.add_patch(Rectangle((c[i] - h[i], c[j] - h[j]), 2 * h[i], 2 * h[j], **style))


def _draw_plane(ax, p, nominal, aborts, hits, i, j, xl, yl) -> None:
    for traj, hit in zip(aborts, hits, strict=True):
        color = COLOR_ABORT_HIT if hit else COLOR_ABORT_SAFE
        ax.plot(traj[:, i], traj[:, j], color=color, lw=0.7)
        ax.plot(traj[:: p.check_substeps, i], traj[:: p.check_substeps, j], "x", ms=3, color=color)
    ax.plot(nominal[:, i], nominal[:, j], color=COLOR_NOMINAL, lw=1.5)
    ax.plot(nominal[:: p.check_substeps, i], nominal[:: p.check_substeps, j], "o", ms=4,
            color=COLOR_NOMINAL)  # fmt: skip
    length = float(np.max(np.abs(nominal[:, [i, j]] - p.los_apex_m[[i, j]]))) or 1.0
    cone = los_cone_outline(p.los_apex_m, p.los_axis, p.los_half_angle_rad, length, i, j)
    if cone is not None:
        ax.add_patch(Polygon(cone, closed=True, color=COLOR_LOS, alpha=0.10, lw=0))
        ax.plot(cone[[1, 0, 2], 0], cone[[1, 0, 2], 1], color=COLOR_LOS, lw=1.0, ls="--")
    _box(ax, p.target, i, j, color=COLOR_TARGET, alpha=0.45)
    _box(ax, p.terminal, i, j, fill=False, ec=COLOR_TERMINAL, lw=2.0, zorder=5)
    ax.set_xlabel(xl)
    ax.set_ylabel(yl)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)


def legend_handles(cone_half_angle_deg: float) -> list:
    return [
        Line2D(
            [], [], color=COLOR_NOMINAL, marker="o", ms=4, lw=1.5, label="nominal (dots: steps)"
        ),
        Line2D(
            [],
            [],
            color=COLOR_ABORT_SAFE,
            marker="x",
            ms=4,
            lw=0.7,
            label="abort after a failure, safe",
        ),  # fmt: skip
        Line2D(
            [],
            [],
            color=COLOR_ABORT_HIT,
            marker="x",
            ms=4,
            lw=0.7,
            label="abort that enters the target",
        ),  # fmt: skip
        Patch(color=COLOR_TARGET, alpha=0.45, label="target region"),
        Patch(fill=False, ec=COLOR_TERMINAL, lw=1.5, label="docking (terminal) box"),
        Patch(color=COLOR_LOS, alpha=0.25, label=f"line-of-sight cone (±{cone_half_angle_deg:g}°)"),
    ]


def plot_plan(result: PlanResult, path) -> None:
    """Write a PNG: per abort sequence a row with the two planes, and the legend beside."""
    p = result.problem
    s = result.signed_mmps
    nominal, _ = nominal_positions(p, s, p.check_substeps)
    seqs = result.sequences or [PASSIVE]
    fig, axes = plt.subplots(len(seqs), 2, figsize=(13.5, 4.2 * len(seqs)), squeeze=False)
    for row, seq in enumerate(seqs):
        aborts, _ = abort_positions(p, result.mode_spec, seq, s, list(p.failure_steps))
        hits = p.target.contains(aborts).any(axis=1)
        for ax, (i, j, xl, yl) in zip(axes[row], PLANES, strict=True):
            _draw_plane(ax, p, nominal, aborts, hits, i, j, xl, yl)
        axes[row][0].set_title(
            f"{result.mode} [{seq.name}]: nominal {result.nominal_cost_mmps:.2f} mm/s, "
            f"{int(hits.sum())} of {len(hits)} aborts hit the target",
            loc="left",
            fontsize=10,
        )
    fig.legend(handles=legend_handles(float(np.degrees(p.los_half_angle_rad))),
               loc="upper left", bbox_to_anchor=(0.80, 0.98), fontsize="small", frameon=False)  # fmt: skip
    fig.tight_layout(rect=(0.0, 0.0, 0.80, 1.0))
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
