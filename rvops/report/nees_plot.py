"""NEES-over-time figure of a consistency study (rvops.trade.nees_study): per filter, the
run-averaged NEES against its 95 % chi2 band, phases marked (docs/filters.md, "Consistency")."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from rvops.atomic import atomic_path
from rvops.report.plots import png_bytes
from rvops.trade.nees_study import NEES_DOF, NeesStudy

FILTER_NAMES = {"simplified": "CW Kalman filter", "hifi": "J2 unscented filter"}


def nees_figure(studies: list[NeesStudy]) -> bytes:
    """PNG bytes: one panel per study (filter), NEES average, band and the ideal dof."""
    fig = Figure(figsize=(10, 2.8 * len(studies)))
    axes = fig.subplots(len(studies), 1, sharex=True, squeeze=False)[:, 0]
    for ax, s in zip(axes, studies, strict=True):
        t_h = s.t_s / 3600.0
        shown = s.counted
        band = s.band
        ax.fill_between(
            t_h, band.lower, band.upper, where=shown, color="#c6dbef", step="mid",
            label=f"95 % band of the {len(s.seeds)}-run average",
        )  # fmt: skip
        ax.plot(t_h[shown], band.average[shown], lw=0.8, color="#08519c", label="run-averaged NEES")
        ax.axhline(NEES_DOF, color="k", lw=0.6, ls="--", label=f"ideal ({NEES_DOF})")
        for p in s.phases:
            ax.axvline(p.t_start_s / 3600.0, color="0.5", lw=0.6)
            ax.text(
                p.t_start_s / 3600.0, 0.97, f" {p.name} {100 * p.fraction_inside:.0f} %",
                transform=ax.get_xaxis_transform(), va="top", fontsize=8, color="0.3",
            )  # fmt: skip
        o = s.overall
        ax.set_title(
            f"{s.scenario}: {FILTER_NAMES.get(s.model, s.model)} — mean NEES {o.mean_nees:.2f}, "
            f"{100 * o.fraction_inside:.0f} % of epochs inside the band",
            fontsize=10,
        )
        ax.set_ylabel("NEES")
        top = np.nanpercentile(band.average[shown], 99.5) if shown.any() else 2 * NEES_DOF
        ax.set_ylim(0.0, max(2.0 * NEES_DOF, 1.1 * top))
        ax.legend(loc="lower right", fontsize=8, ncol=3)  # the phase labels run along the top
    axes[-1].set_xlabel("time since the run epoch (h)")
    fig.tight_layout()
    return png_bytes(fig)


def write_nees_figure(studies: list[NeesStudy], path) -> None:
    """Write ``nees_figure`` to ``path`` (atomically)."""
    data = nees_figure(studies)
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
