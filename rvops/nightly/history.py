"""The history table: one row per analysed run across nights (parquet).

Rows are derived from the runs' markers and summaries, so a batch killed after analysing but
before appending simply appends them next time. Appending rewrites the table under a temporary
name and renames it (rvops.atomic): readers see the old table or the new one, never a mix.
"""

from __future__ import annotations

import io
from pathlib import Path

import polars as pl

from rvops.atomic import atomic_path
from rvops.report.collect import RunEntry, badge_state
from rvops.report.history_table import SCHEMA, read_history


def history_row(run: RunEntry) -> dict:
    """One history row from a nightly run (its marker must exist)."""
    s, m = run.summary, run.marker or {}
    formulas = s.get("total_collision_probability_formulas") or {}
    return {
        "date": m.get("date"),
        "key": m.get("key"),
        "name": run.name,
        "input": m.get("input", s.get("input")),
        "input_sha256": m.get("input_sha256", s.get("input_sha256")),
        "config_sha256": m.get("config_sha256"),
        "analysed_utc": m.get("analysed_utc"),
        **{
            k: s.get(k)
            for k in (
                "run_id",
                "scenario",
                "model",
                "epochs",
                "total_collision_probability",
                "peak_pc",
                "peak_pc_time_s",
                "time_on_collision_trajectory_s",
                "first_warning_time_s",
                "abort_time_s",
                "captured_time_s",
                "final_state",
            )
        },
        **{
            k: formulas.get(k)
            for k in ("goggin_eq12", "breger_eq21_exact", "breger_eq22_overbound")
        },
        "nis_fraction_inside": run.nis.fraction_inside,
        "worst_state": badge_state(s),
        "abort_recommendation_count": s.get(
            "abort_recommendation_count", len(s.get("abort_recommendations") or [])
        ),
        "nav_degraded_time_s": s.get("nav_degraded_time_s"),
        "rejected_fix_fraction": s.get("rejected_fix_fraction"),
    }


def append_history(path: Path, rows: list[dict]) -> int:
    """Append rows whose key is not in the table yet; returns how many were appended."""
    old = read_history(path)
    known = set(old["key"].to_list()) if old.height else set()
    fresh = [r for r in rows if r["key"] not in known]
    if not fresh:
        return 0
    new = pl.DataFrame(fresh, schema=SCHEMA)
    table = pl.concat([old, new], how="vertical")
    buffer = io.BytesIO()  # encoded in memory, written by Python: a full disk is an OSError
    table.write_parquet(buffer)
    with atomic_path(path) as tmp:
        tmp.write_bytes(buffer.getvalue())
    return len(fresh)
