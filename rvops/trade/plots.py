"""PNG plots of a trade (``rvops trade --plot DIR``), in the style of Goggin Exhibits 7, 10, 11:
the total collision probability (per-point mean over the Monte Carlo seeds) against each
swept parameter, one line per combination of the other swept parameters (Exhibit 7's 1x /
10x manoeuvre fault probability), with the spread over seeds (±1 std error bars, min–max
band) and the minimum marked (Exhibit 11). matplotlib's Agg backend: no display needed.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import polars as pl

from rvops.trade.spec import TradeSpec

PLOTTED_METRIC = "total_collision_probability"
LOG_DECADES = 2.0  # a y range wider than this many decades is drawn on a log axis
FIGSIZE_IN = (6.4, 4.2)
DPI = 120


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def _metric(spec: TradeSpec) -> str:
    if spec.mode == "fault_validation":
        return "pc_at_fault"
    return PLOTTED_METRIC if PLOTTED_METRIC in spec.metrics else spec.metrics[0]


def _series(points: pl.DataFrame, spec: TradeSpec, key: str):
    """(label, rows sorted by ``key``) per combination of the other swept parameters."""
    others = [k for k in spec.parameter_keys if k != key]
    if not others:
        yield "", points.sort(key)
        return
    for combo, group in points.sort(others).partition_by(others, as_dict=True).items():
        label = ", ".join(f"{k} = {v}" for k, v in zip(others, combo))
        yield label, group.sort(key)


def minimum_point(points: pl.DataFrame, key: str, metric: str) -> tuple[float, float]:
    """(parameter value, mean metric) at the smallest per-point mean (Exhibit 11's minimum)."""
    row = (
        points.filter(pl.col(f"{metric}_mean").is_not_null())
        .sort(f"{metric}_mean")
        .row(0, named=True)
    )
    return row[key], row[f"{metric}_mean"]


def plot_parameter(
    spec: TradeSpec, points: pl.DataFrame, key: str, metric: str, path: Path
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=FIGSIZE_IN, dpi=DPI)
    try:
        for label, rows in _series(points, spec, key):
            x = rows[key].to_numpy()
            mean = rows[f"{metric}_mean"].to_numpy().astype(float)
            std = np.nan_to_num(rows[f"{metric}_std"].to_numpy().astype(float))
            lo = rows[f"{metric}_min"].to_numpy().astype(float)
            hi = rows[f"{metric}_max"].to_numpy().astype(float)
            line = ax.errorbar(x, mean, yerr=std, marker="o", ms=4, capsize=3, label=label or None)
            ax.fill_between(x, lo, hi, color=line[0].get_color(), alpha=0.15, lw=0)
        if spec.parameters and len(spec.parameters) == 1:
            x_min, y_min = minimum_point(points, key, metric)
            ax.plot([x_min], [y_min], "kv", ms=8, label=f"minimum at {key} = {x_min:g}")
        _y_scale(ax, points[f"{metric}_mean"].to_numpy().astype(float))
        n_seeds = len(spec.seeds)
        ax.set_xlabel(key)
        ax.set_ylabel(metric)
        ax.set_title(
            f"{spec.name}: {metric} vs {key}\nmean over {n_seeds} seeds, bars ±1σ, band min–max",
            fontsize="medium",
        )
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize="small")
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)
    return path


def _y_scale(ax, values: np.ndarray) -> None:
    positive = values[np.isfinite(values) & (values > 0)]
    if positive.size >= 2 and np.log10(positive.max() / positive.min()) > LOG_DECADES:
        ax.set_yscale("log")


def plot_trade(
    spec: TradeSpec, points: pl.DataFrame, tasks: pl.DataFrame, folder: Path
) -> list[Path]:
    """One PNG per swept parameter in ``folder``; returns the paths written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    metric = _metric(spec)
    written = []
    for key in spec.parameter_keys:
        path = folder / f"{_safe(spec.name)}_{_safe(metric)}_vs_{_safe(key)}.png"
        written.append(plot_parameter(spec, points, key, metric, path))
    return written
