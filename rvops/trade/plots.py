"""PNG plots of a trade (``rvops trade --plot DIR``), in the style of Goggin Exhibits 7, 10, 11:
one figure per metric and swept parameter: the per-point mean over the Monte Carlo seeds
against the parameter, one line per combination of the other swept parameters (Exhibit 7's
1x / 10x manoeuvre fault probability), with the spread over seeds (±1 std error bars, min–max
band) and the minimum marked (Exhibit 11). Axes are logarithmic where the values span more
than a decade; the legend sits beside the plot, never over the data; every line has its own
colour and line style. matplotlib's Agg backend: no display needed.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import polars as pl

from rvops.trade.spec import TradeSpec

LOG_DECADES = 1.0  # an axis whose positive values span this many decades or more is log
COLORBAR_FROM = 11  # more lines than this, coloured by a numeric parameter: a colour bar
FIGSIZE_IN = (6.4, 4.2)
LEGEND_WIDTH_IN = 2.6  # added to the figure's width for a legend beside the axes
DPI = 120
# 10 colours x 3 line styles: 30 distinct lines before a style repeats.
COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown",
          "tab:pink", "tab:gray", "tab:olive", "tab:cyan")  # fmt: skip
LINESTYLES = ("-", "--", ":")
MARKERS = ("o", "s", "^")


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name)


def plotted_metrics(spec: TradeSpec, points: pl.DataFrame) -> list[str]:
    """Every metric of the trade that has a numeric per-point mean."""
    if spec.mode == "fault_validation":
        return ["pc_at_fault"]
    numeric = [m for m in spec.metrics if points.schema.get(f"{m}_mean", pl.Null).is_numeric()]
    return numeric or list(spec.metrics[:1])


def line_style(i: int) -> dict:
    """Colour, line style and marker of the i-th line: distinct for the first 30."""
    return {
        "color": COLORS[i % len(COLORS)],
        "ls": LINESTYLES[(i // len(COLORS)) % len(LINESTYLES)],
        "marker": MARKERS[(i // len(COLORS)) % len(MARKERS)],
    }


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

    series = list(_series(points, spec, key))
    by_value = colour_parameter(spec, points, key, len(series))
    legend = by_value is None and (len(series) > 1 or len(spec.parameter_keys) == 1)
    width = FIGSIZE_IN[0] + (LEGEND_WIDTH_IN if legend else 0.0)
    fig, ax = plt.subplots(figsize=(width, FIGSIZE_IN[1]), dpi=DPI)
    try:
        if by_value is not None:
            _plot_by_value(fig, ax, points, key, metric, by_value, series)
        for i, (label, rows) in enumerate([] if by_value else series):
            x = rows[key].to_numpy()
            mean = rows[f"{metric}_mean"].to_numpy().astype(float)
            std = np.nan_to_num(rows[f"{metric}_std"].to_numpy().astype(float))
            lo = rows[f"{metric}_min"].to_numpy().astype(float)
            hi = rows[f"{metric}_max"].to_numpy().astype(float)
            style = line_style(i)
            ax.errorbar(x, mean, yerr=std, ms=4, capsize=3, label=label or None, **style)
            ax.fill_between(x, lo, hi, color=style["color"], alpha=0.12, lw=0)
        if spec.parameters and len(spec.parameters) == 1:
            x_min, y_min = minimum_point(points, key, metric)
            ax.plot([x_min], [y_min], "kv", ms=8, label=f"minimum at {key} = {x_min:g}")
        _log_if_decades(ax.yaxis, ax.set_yscale, points[f"{metric}_mean"].to_numpy().astype(float))
        if points.schema[key].is_numeric():
            _log_if_decades(ax.xaxis, ax.set_xscale, points[key].to_numpy().astype(float))
        n_seeds = len(spec.seeds)
        ax.set_xlabel(key)
        ax.set_ylabel(metric)
        ax.set_title(
            f"{spec.name}: {metric} vs {key}\nmean over {n_seeds} seeds, bars ±1σ, band min–max",
            fontsize="medium",
        )
        ax.grid(True, which="both", alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize="small", loc="upper left", bbox_to_anchor=(1.02, 1.0),
                      borderaxespad=0.0, frameon=False)  # fmt: skip
        fig.tight_layout()
        fig.savefig(path)
    finally:
        plt.close(fig)
    return path


def spans_decades(values: np.ndarray) -> bool:
    """True when the values are all positive and span more than LOG_DECADES decades."""
    finite = values[np.isfinite(values)]
    if finite.size < 2 or np.any(finite <= 0):
        return False
    return bool(np.log10(finite.max() / finite.min()) >= LOG_DECADES * (1 - 1e-9))


def colour_parameter(spec: TradeSpec, points: pl.DataFrame, key: str, n_lines: int):
    """The other swept parameter to colour the lines by (a colour bar, not a legend), when
    there are too many lines for a legend and exactly one numeric other parameter."""
    others = [k for k in spec.parameter_keys if k != key]
    if n_lines < COLORBAR_FROM or len(others) != 1 or not points.schema[others[0]].is_numeric():
        return None
    return others[0]


def _plot_by_value(fig, ax, points, key, metric, other, series) -> None:
    """One line per value of ``other``, its colour from a sequential map, a colour bar."""
    from matplotlib import colormaps
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import LogNorm, Normalize

    values = points[other].to_numpy().astype(float)
    norm = (LogNorm if spans_decades(values) else Normalize)(values.min(), values.max())
    cmap = colormaps["viridis"]
    for _, rows in series:
        v = float(rows[other][0])
        x = rows[key].to_numpy()
        mean = rows[f"{metric}_mean"].to_numpy().astype(float)
        std = np.nan_to_num(rows[f"{metric}_std"].to_numpy().astype(float))
        ax.errorbar(x, mean, yerr=std, ms=3, capsize=2, marker="o", color=cmap(norm(v)), lw=1)
    bar = fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, pad=0.02)
    bar.set_label(other)


def _log_if_decades(axis, set_scale, values: np.ndarray) -> None:
    """Log scale with plain tick numbers (0.001, 10) when the values span decades."""
    from matplotlib.ticker import LogFormatterSciNotation

    if spans_decades(values):
        set_scale("log")
        axis.set_major_formatter(LogFormatterSciNotation(labelOnlyBase=False))


def plot_trade(
    spec: TradeSpec, points: pl.DataFrame, tasks: pl.DataFrame, folder: Path
) -> list[Path]:
    """One PNG per metric and swept parameter in ``folder``; returns the paths written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for metric in plotted_metrics(spec, points):
        for key in spec.parameter_keys:
            path = folder / f"{_safe(spec.name)}_{_safe(metric)}_vs_{_safe(key)}.png"
            written.append(plot_parameter(spec, points, key, metric, path))
    return written
