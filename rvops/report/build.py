"""``rvops report DIR -o REPORT.html``: gather the runs, draw the figures, write HTML + JSON.

The JSON sidecar (REPORT.json) holds every number the HTML shows, unformatted, so tools and
tests read the report without parsing HTML. Both files are written together (rvops.atomic).
The report depends only on the folder's files (no clock), so the same folder gives the same bytes.
"""

from __future__ import annotations

import base64
import contextlib
import io
import json
import re
import shlex
from collections.abc import Mapping
from concurrent.futures import BrokenExecutor, Executor
from pathlib import Path

import numpy as np
import polars as pl

from rvops.atomic import atomic_group, check_outputs
from rvops.errors import InputError
from rvops.report.collect import (
    RunEntry,
    badge_state,
    collect_failures,
    collect_runs,
    default_history,
    nightly_trends,
)
from rvops.report.figure_cache import RunFigures, load_figures, save_figures
from rvops.report.history_table import read_history

REPORT_SCHEMA_VERSION = 1
_DATE_RE = re.compile(r"^\d{4}-\d{2}-\d{2}$")
_TRAJ_COLUMNS = ["t_s", "x_hat", "y_hat", "z_hat", "range_m", "pc_max", "state"]


def render_run_figures(parquet: Path, rrd: Path, summary: dict) -> RunFigures:
    """The two per-run figures (top-level and plain-data so a process pool can run it)."""
    from rvops.report.covariance import pick, read_scaled_covariances
    from rvops.report.plots import ellipse_epochs, risk_figure, trajectory_figure

    df = pl.read_parquet(parquet, columns=_TRAJ_COLUMNS)
    t = df["t_s"].to_numpy()
    pos = df.select("x_hat", "y_hat", "z_hat").to_numpy()
    risk = risk_figure(
        t, df["range_m"].to_numpy(), df["pc_max"].to_numpy(), df["state"].to_numpy(), summary
    )
    peak_t = summary.get("peak_pc_time_s")
    peak_idx = int(np.argmin(np.abs(t - peak_t))) if peak_t is not None and t.size else None
    idx = ellipse_epochs(t.size, peak_idx)
    note, M = "", None
    try:
        rec_t, rec_M = read_scaled_covariances(rrd)
        M = pick(rec_t, rec_M, t[idx]) if rec_t.size else None
    except Exception as exc:  # recording missing or unreadable: path only, say why
        note = f"no covariance ellipses: {rrd.name} unreadable ({' '.join(str(exc).split())[:120]})"
    traj = trajectory_figure(pos, idx, M, float(summary.get("hardbody_radius_m") or 0.0), note)
    return RunFigures(risk, traj, note)


def render_all_figures(
    runs: list[RunEntry],
    executor: Executor | None,
    ready: Mapping[Path, RunFigures] | None = None,
    cache: bool = False,
) -> list[RunFigures]:
    """Every run's figures, in ``executor`` when given (drawn here if one of its workers dies);
    ``ready``: figures already drawn, by the run's resolved parquet path (used as they are);
    ``cache``: take unchanged runs' figures from beside their outputs and keep the others
    there (``figure_cache``)."""
    ready = dict(ready or {})
    cached = set()
    for r in runs if cache else []:
        key = r.parquet.resolve()
        if key not in ready and (kept := load_figures(r)) is not None:
            ready[key] = kept
            cached.add(key)
    todo = [r for r in runs if r.parquet.resolve() not in ready]
    args = [(r.parquet, r.rrd, r.summary) for r in todo]
    drawn: list[RunFigures] | None = None
    if args and executor is not None:
        with contextlib.suppress(BrokenExecutor):
            drawn = list(executor.map(render_run_figures, *zip(*args, strict=True)))
    if drawn is None:
        drawn = list(map(render_run_figures, *zip(*args, strict=True))) if args else []
    ready.update({r.parquet.resolve(): f for r, f in zip(todo, drawn, strict=True)})
    figures = [ready[r.parquet.resolve()] for r in runs]
    for r, f in zip(runs, figures, strict=True):
        if cache and r.parquet.resolve() not in cached:
            save_figures(r, f)
    return figures


def render_trends(trends: list[dict], executor: Executor | None) -> bytes:
    """The nightly trends figure, in ``executor`` when given (this process then never imports
    matplotlib), else here."""
    args = (
        [t["date"] for t in trends],
        [t["worst_total_collision_probability"] for t in trends],
        [t["worst_peak_pc"] for t in trends],
    )
    if executor is not None:
        with contextlib.suppress(BrokenExecutor):
            return executor.submit(draw_trends, *args).result()
    return draw_trends(*args)


def draw_trends(dates: list, worst_total: list, worst_peak: list) -> bytes:
    """``plots.trends_figure``, importing matplotlib where it runs (a pool worker)."""
    from rvops.report.plots import trends_figure

    return trends_figure(dates, worst_total, worst_peak)


def run_numbers(run: RunEntry) -> dict:
    """The numbers one summary-table row shows, unformatted (seconds, plain probabilities)."""
    s = run.summary
    rrd = run.rrd.resolve()
    return {
        "name": run.name,
        "run_id": s.get("run_id"),
        "scenario": s.get("scenario"),
        "model": s.get("model"),
        "input": s.get("input"),
        "epochs": s.get("epochs"),
        "total_collision_probability": s.get("total_collision_probability"),
        "total_collision_probability_formulas": dict(
            s.get("total_collision_probability_formulas") or {}
        ),
        "peak_pc": s.get("peak_pc"),
        "peak_pc_time_s": s.get("peak_pc_time_s"),
        "time_on_collision_trajectory_s": s.get("time_on_collision_trajectory_s"),
        "collision_trajectory_pc": (s.get("config") or {}).get("collision_trajectory_pc"),
        "first_warning_time_s": s.get("first_warning_time_s"),
        "abort_time_s": s.get("abort_time_s"),
        "captured_time_s": s.get("captured_time_s"),
        "final_state": s.get("final_state"),
        "worst_state": badge_state(s),
        "armed_time_s": s.get("armed_time_s"),
        "nav_degraded_time_s": s.get("nav_degraded_time_s"),
        "rejected_fix_fraction": s.get("rejected_fix_fraction"),
        "nis_fraction_inside": run.nis.fraction_inside,
        "nis_samples": run.nis.samples,
        "nis_bounds": [run.nis.lower, run.nis.upper],
        "nis_dof": run.nis.dof,
        "rejected_measurements": s.get("rejected_measurements"),
        "abort_recommendations": s.get(
            "abort_recommendation_count", len(s.get("abort_recommendations") or [])
        ),
        "hardbody_radius_m": s.get("hardbody_radius_m"),
        "rrd": str(rrd),
        "view_command": f"rvops view {shlex.quote(str(rrd))}",
        "summary": str(run.summary_path.resolve()),
        "screenshot": run.screenshot is not None,
    }


def report_date(directory: Path, date: str | None) -> str:
    if date:
        return date
    return directory.name if _DATE_RE.match(directory.name) else directory.name or str(directory)


def report_data(
    directory: Path,
    runs: list[RunEntry],
    failures: list[dict],
    trends: list[dict],
    date: str | None,
) -> dict:
    rows = [run_numbers(r) for r in runs]
    totals = [
        (r["total_collision_probability"], r["name"])
        for r in rows
        if r["total_collision_probability"] is not None
    ]
    worst = max(totals, default=(None, None))
    return {
        "schema_version": REPORT_SCHEMA_VERSION,
        "date": report_date(directory, date),
        "directory": str(directory.resolve()),
        "header": {
            "passes": len(rows),
            "failures": len(failures),
            "worst_total_collision_probability": worst[0],
            "worst_run": worst[1],
        },
        "runs": rows,
        "failures": failures,
        "trends": trends,
    }


def load_history(path: Path | None) -> pl.DataFrame | None:
    return None if path is None or not path.is_file() else read_history(path)


def build_report(
    directory: str | Path,
    out_html: str | Path,
    history: str | Path | None = None,
    date: str | None = None,
    screenshots: bool = False,
    executor: Executor | None = None,
    figures: Mapping[Path, RunFigures] | None = None,
    cache_figures: bool = False,
) -> dict:
    """Write OUT.html (self-contained) and OUT.json over the runs in ``directory``.

    ``history``: the nightly history parquet (default: history.parquet in the folder or its
    parent). ``screenshots``: render missing Rerun viewer screenshots at the peak-Pc instant.
    ``executor``: draw the per-run figures in parallel; ``figures``: those already drawn, by
    resolved parquet path; ``cache_figures``: use and keep each run's figures beside its
    outputs (``render_all_figures``). Returns the sidecar dict.
    """
    from rvops.report.html import render_page

    directory = Path(directory)
    out_html = Path(out_html)
    if not directory.is_dir():
        raise InputError(f"{directory}: no such folder of analysed runs")
    runs, refused = collect_runs(directory)
    if screenshots:
        _render_missing_screenshots(runs)
    failures = collect_failures(directory) + refused
    hist_path = Path(history) if history is not None else default_history(directory)
    read = [p for r in runs for p in (r.summary_path, r.parquet, r.rrd, r.screenshot)]
    check_outputs([out_html, out_html.with_suffix(".json")], [*read, hist_path])
    hist = load_history(hist_path)
    trends = nightly_trends(hist) if hist is not None else []
    data = report_data(directory, runs, failures, trends, date)
    run_figures = render_all_figures(runs, executor, figures, cache_figures)
    trend_png = render_trends(trends, executor) if trends else None
    shots = [screenshot_data_uri(r.screenshot) if r.screenshot else None for r in runs]
    notes = [r.screenshot_note for r in runs]
    page = render_page(
        data, runs, run_figures, shots, notes, trend_png, out_html.parent, history_path=hist_path
    )
    with atomic_group([out_html, out_html.with_suffix(".json")]) as (tmp_html, tmp_json):
        tmp_html.write_text(page, encoding="utf-8")
        tmp_json.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
    return data


SCREENSHOT_WIDTH_PX = 1280  # viewer screenshots are 1920 px wide; the page is ~1300 px
SCREENSHOT_JPEG_QUALITY = 85  # a 1920x1080 PNG of the viewer is ~0.6 MB, this JPEG ~0.1 MB


def screenshot_data_uri(png: Path) -> str:
    """The viewer screenshot as a data: URI, downscaled to JPEG to keep the page small."""
    from PIL import Image  # matplotlib's own dependency

    with Image.open(png) as img:
        img = img.convert("RGB")
        if img.width > SCREENSHOT_WIDTH_PX:
            size = (SCREENSHOT_WIDTH_PX, round(img.height * SCREENSHOT_WIDTH_PX / img.width))
            img = img.resize(size, Image.Resampling.LANCZOS)
        buf = io.BytesIO()
        img.save(buf, format="JPEG", quality=SCREENSHOT_JPEG_QUALITY)
    return "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _render_missing_screenshots(runs: list[RunEntry]) -> None:
    from rvops.replay.viewer import screenshot

    for r in runs:
        if r.screenshot is not None or not r.rrd.is_file():
            continue
        png = r.summary_path.with_name(r.summary_path.name.replace(".summary.json", ".peak.png"))
        try:
            screenshot(r.rrd, png, at_s=r.summary.get("peak_pc_time_s"))
        except Exception as exc:  # no renderer: the report notes it
            r.marker = {
                **(r.marker or {}),
                "screenshot": {
                    "path": None,
                    "note": f"no viewer screenshot: {' '.join(str(exc).split())[:300]}",
                },
            }
