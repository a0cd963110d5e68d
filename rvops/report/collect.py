"""Find what a report covers: the analysed runs in a folder, the batch's failures, the history.

A run is any ``NAME.summary.json`` (with ``NAME.epochs.parquet`` and ``NAME.rrd`` beside it, as
``rvops analyze`` writes them); the nightly batch adds ``NAME.nightly.json`` (key, screenshot)
and ``failures.json``. Everything here reads files; nothing renders.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import polars as pl

from rvops.atomic import TMP_MARK
from rvops.errors import InputError
from rvops.report.consistency import NisConsistency, nis_consistency
from rvops.safety.states import severity_rank, worst_state

SUMMARY_SUFFIX = ".summary.json"
MARKER_SUFFIX = ".nightly.json"
SCREENSHOT_SUFFIX = ".peak.png"
FAILURES_FILE = "failures.json"
HISTORY_FILE = "history.parquet"


@dataclass
class RunEntry:
    name: str  # summary path relative to the folder, without .summary.json
    summary_path: Path
    summary: dict
    parquet: Path
    rrd: Path
    marker: dict | None
    nis: NisConsistency

    @property
    def screenshot(self) -> Path | None:
        png = self.summary_path.with_name(
            self.summary_path.name[: -len(SUMMARY_SUFFIX)] + SCREENSHOT_SUFFIX
        )
        return png if png.is_file() else None

    @property
    def screenshot_note(self) -> str | None:
        return ((self.marker or {}).get("screenshot") or {}).get("note")


def read_json(path: Path) -> dict | list:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{path}: unreadable JSON ({' '.join(str(exc).split())})") from None


def find_summaries(directory: Path) -> list[Path]:
    """Every complete summary under ``directory`` (temporaries of a running write excluded)."""
    return sorted(p for p in directory.rglob(f"*{SUMMARY_SUFFIX}") if TMP_MARK not in p.name)


def load_run(directory: Path, summary_path: Path) -> RunEntry:
    stem = summary_path.name[: -len(SUMMARY_SUFFIX)]
    parquet = summary_path.with_name(stem + ".epochs.parquet")
    if not parquet.is_file():
        raise InputError(f"{summary_path}: its epoch table {parquet.name} is missing")
    nis = pl.read_parquet(parquet, columns=["nis"])["nis"].to_numpy().astype(float)
    marker_path = summary_path.with_name(stem + MARKER_SUFFIX)
    name = str(summary_path.relative_to(directory))[: -len(SUMMARY_SUFFIX)]
    return RunEntry(
        name=name,
        summary_path=summary_path,
        summary=read_json(summary_path),
        parquet=parquet,
        rrd=summary_path.with_name(stem + ".rrd"),
        marker=read_json(marker_path) if marker_path.is_file() else None,
        nis=nis_consistency(nis),
    )


def badge_state(summary: dict) -> str | None:
    """The state a pass is badged with: its worst state (``worst_state``). A summary written
    without it gets the most severe of its final state and what its times and abort
    recommendations show, so a pass with an abort is never badged NOMINAL."""
    if summary.get("worst_state"):
        return summary["worst_state"]
    seen = [summary.get("final_state")]
    if summary.get("abort_recommendations") or summary.get("abort_time_s") is not None:
        seen.append("ABORT")
    if summary.get("first_warning_time_s") is not None:
        seen.append("WARNING")
    if summary.get("first_caution_time_s") is not None:
        seen.append("CAUTION")
    return worst_state(s for s in seen if s is not None)


def risk_order(run: RunEntry) -> tuple:
    """Riskiest first: worst state (``SEVERITY``), total collision probability, then peak Pc,
    then name."""
    s = run.summary
    total = s.get("total_collision_probability")
    peak = s.get("peak_pc")
    return (
        -severity_rank(badge_state(s)),
        -(total if total is not None else -1.0),
        -(peak if peak is not None else -1.0),
        run.name,
    )


def collect_runs(directory: Path) -> list[RunEntry]:
    runs = [load_run(directory, p) for p in find_summaries(directory)]
    return sorted(runs, key=risk_order)


def collect_failures(directory: Path) -> list[dict]:
    path = directory / FAILURES_FILE
    if not path.is_file():
        return []
    data = read_json(path)
    return list(data.get("failures", [])) if isinstance(data, dict) else []


def default_history(directory: Path) -> Path | None:
    """history.parquet in the folder or its parent (the nightly layout), else None."""
    for candidate in (directory / HISTORY_FILE, directory.parent / HISTORY_FILE):
        if candidate.is_file():
            return candidate
    return None


def nightly_trends(history: pl.DataFrame) -> list[dict]:
    """Per night: passes, worst total collision probability and worst peak Pc (with run).

    A pass re-analysed the same night (changed config) counts once, with its latest analysis.
    """
    if history.height == 0:
        return []
    latest = history.sort("analysed_utc").unique(["date", "input_sha256"], keep="last")
    rows = []
    for date in sorted(latest["date"].unique().to_list()):
        night = latest.filter(pl.col("date") == date)
        rows.append(
            {
                "date": date,
                "passes": night.height,
                "worst_total_collision_probability": _max_or_none(
                    night["total_collision_probability"]
                ),
                "worst_peak_pc": _max_or_none(night["peak_pc"]),
            }
        )
    return rows


def _max_or_none(col: pl.Series) -> float | None:
    v = col.drop_nulls().to_numpy().astype(float)
    v = v[np.isfinite(v)]
    return float(v.max()) if v.size else None
