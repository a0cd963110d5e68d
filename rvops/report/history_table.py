"""The history table's columns and its reader: one row per analysed run across nights
(parquet; ``rvops.nightly.history`` appends to it, the report draws its trends from it)."""

from __future__ import annotations

from pathlib import Path

import polars as pl

from rvops.errors import InputError

SCHEMA = {
    "date": pl.Utf8,
    "key": pl.Utf8,
    "name": pl.Utf8,
    "input": pl.Utf8,
    "input_sha256": pl.Utf8,
    "config_sha256": pl.Utf8,
    "analysed_utc": pl.Utf8,
    "run_id": pl.Utf8,
    "scenario": pl.Utf8,
    "model": pl.Utf8,
    "epochs": pl.Int64,
    "total_collision_probability": pl.Float64,
    "goggin_eq12": pl.Float64,
    "breger_eq21_exact": pl.Float64,
    "breger_eq22_overbound": pl.Float64,
    "peak_pc": pl.Float64,
    "peak_pc_time_s": pl.Float64,
    "time_on_collision_trajectory_s": pl.Float64,
    "first_warning_time_s": pl.Float64,
    "abort_time_s": pl.Float64,
    "captured_time_s": pl.Float64,
    "final_state": pl.Utf8,
    "nis_fraction_inside": pl.Float64,
    "worst_state": pl.Utf8,
    "abort_recommendation_count": pl.Int64,
    "nav_degraded_time_s": pl.Float64,
    "rejected_fix_fraction": pl.Float64,
}


def read_history(path: Path) -> pl.DataFrame:
    """The table with SCHEMA's columns and types, or an empty one if it does not exist yet.
    A column an older rvops did not write is null; one it does not know is dropped. A file
    that is no parquet, or a column of another type, is an InputError naming the file."""
    if not path.is_file():
        return pl.DataFrame(schema=SCHEMA)
    try:
        table = pl.read_parquet(path)
        missing = [
            pl.lit(None, dtype).alias(k) for k, dtype in SCHEMA.items() if k not in table.columns
        ]
        return table.with_columns(missing).select(list(SCHEMA)).cast(SCHEMA)
    except Exception as exc:  # polars raises several kinds; a damaged history is bad input
        raise InputError(
            f"{path}: unreadable history table ({' '.join(str(exc).split())})"
        ) from None
