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

from rvops.atomic import NOT_UTF8, TMP_MARK, undecodable_path
from rvops.errors import InputError
from rvops.replay.output_set import output_set_problem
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
    """One analysed run; InputError when its output set is incomplete, mixed or damaged
    (``replay.output_set``), one of its files leads outside ``directory``, or its name is
    not valid UTF-8."""
    if shown := undecodable_path(summary_path):  # no HTML or JSON page can hold its name
        raise InputError(f"{shown}: {NOT_UTF8}")
    stem = summary_path.name[: -len(SUMMARY_SUFFIX)]
    parquet = summary_path.with_name(stem + ".epochs.parquet")
    marker_path = summary_path.with_name(stem + MARKER_SUFFIX)
    rrd = summary_path.with_name(stem + ".rrd")
    png = summary_path.with_name(stem + SCREENSHOT_SUFFIX)
    for path in (summary_path, parquet, rrd, marker_path, png):
        refuse_outside(directory, path)
    summary = read_json(summary_path)
    problem = output_set_problem(summary_path, summary)
    if problem:
        raise InputError(problem)
    nis = pl.read_parquet(parquet, columns=["nis"])["nis"].to_numpy().astype(float)
    if summary.get("estimates") == "onboard":  # fixes against a posteriori estimates: not chi2(3)
        nis = nis[:0]
    name = str(summary_path.relative_to(directory))[: -len(SUMMARY_SUFFIX)]
    return RunEntry(
        name=name,
        summary_path=summary_path,
        summary=summary,
        parquet=parquet,
        rrd=rrd,
        marker=read_json(marker_path) if marker_path.is_file() else None,
        nis=nis_consistency(nis),
    )


def refuse_outside(directory: Path, path: Path) -> None:
    """InputError when ``path`` exists and resolves (through a symlink) outside ``directory``:
    a report embeds what it reads, and must not embed a file from elsewhere."""
    if (path.exists() or path.is_symlink()) and not path.resolve().is_relative_to(
        directory.resolve()
    ):
        raise InputError(f"{path}: leads outside {directory} (to {path.resolve()}); refused")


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


def collect_runs(directory: Path) -> tuple[list[RunEntry], list[dict]]:
    """(the runs riskiest first, the refused ones as failures {"file", "error"})."""
    runs, refused = [], []
    for path in find_summaries(directory):
        try:
            runs.append(load_run(directory, path))
        except InputError as exc:
            shown = undecodable_path(path) or str(path)
            refused.append({"file": shown, "error": " ".join(str(exc).split())})
    return sorted(runs, key=risk_order), refused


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
