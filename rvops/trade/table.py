"""Trade rows as polars tables: one row per task, per-point aggregates over seeds, parquet I/O.

Layout (docs/trade.md): ``OUT.parquet`` one row per task (identity, swept parameters, status,
error, elapsed time, metrics); ``OUT.points.parquet`` one row per swept point with
``<metric>_{mean,median,std,min,max}`` over the seeds whose task succeeded, plus ``n_ok`` and
``n_failed``. Both carry the trade fingerprint in their parquet key-value metadata.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq

from rvops.atomic import atomic_path
from rvops.errors import ConfigError
from rvops.trade.spec import TradeSpec
from rvops.trade.task import STATUS_OK, metric_names

ID_COLUMNS = {
    "task_id": pl.Utf8,
    "point_id": pl.Utf8,
    "point_index": pl.Int64,
    "seed": pl.Int64,
}
STATUS_COLUMNS = {"status": pl.Utf8, "error": pl.Utf8, "elapsed_s": pl.Float64}
FINGERPRINT_KEY = b"rvops.trade.fingerprint"


def parameter_value(value: Any) -> Any:
    """Swept values as table cells: scalars as they are, anything else as JSON text."""
    if isinstance(value, bool | int | float | str):
        return value
    return json.dumps(value)


def _parameter_series(spec: TradeSpec, rows: list[dict], key: str) -> pl.Series:
    values = [parameter_value(p.get(key)) for p in (r["_point"] for r in rows)]
    declared = next(p for p in spec.parameters if p.key == key).values
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in declared):
        dtype = pl.Int64 if all(isinstance(v, int) for v in declared) else pl.Float64
        return pl.Series(key, values, dtype=dtype, strict=False)
    return pl.Series(key, [str(v) for v in values], dtype=pl.Utf8)


def rows_to_frame(spec: TradeSpec, rows: list[dict], points: list[dict]) -> pl.DataFrame:
    """One DataFrame with the fixed trade schema; ``points[i]`` is row i's point."""
    rows = [r | {"_point": p} for r, p in zip(rows, points, strict=True)]
    cols: dict[str, pl.Series] = {
        name: pl.Series(name, [r[name] for r in rows], dtype=dtype)
        for name, dtype in ID_COLUMNS.items()
    }
    for key in spec.parameter_keys:
        cols[key] = _parameter_series(spec, rows, key)
    for name, dtype in STATUS_COLUMNS.items():
        cols[name] = pl.Series(name, [r.get(name) for r in rows], dtype=dtype)
    for m in metric_names(spec):
        cols[m] = pl.Series(m, [_as_float(r.get(m)) for r in rows], dtype=pl.Float64)
    return pl.DataFrame(cols)


def _as_float(v: Any) -> float | None:
    if v is None:
        return None
    return float(v)


def empty_frame(spec: TradeSpec) -> pl.DataFrame:
    return rows_to_frame(spec, [], [])


def dedupe_tasks(frame: pl.DataFrame) -> pl.DataFrame:
    """One row per task: a successful row wins over failed ones; among equals the last
    written (frames are concatenated in write order). Sorted by point, then seed."""
    ranked = frame.with_row_index("_order").with_columns(
        (pl.col("status") == STATUS_OK).cast(pl.Int8).alias("_ok")
    )
    best = ranked.sort(["_ok", "_order"]).group_by("task_id", maintain_order=True).last()
    return best.drop(["_ok", "_order"]).sort(["point_index", "seed"]).select(frame.columns)


def point_aggregates(spec: TradeSpec, tasks: pl.DataFrame) -> pl.DataFrame:
    """Per point: parameters, n_ok, n_failed and mean/median/std/min/max of every metric
    over the successful seeds (std is the sample std, ddof = 1; null for one seed)."""
    group = ["point_index", "point_id", *spec.parameter_keys]
    ok = pl.col("status") == STATUS_OK
    exprs = [ok.sum().alias("n_ok"), (~ok).sum().alias("n_failed")]
    for m in metric_names(spec):
        col = pl.col(m).filter(ok)
        exprs += [
            col.mean().alias(f"{m}_mean"),
            col.median().alias(f"{m}_median"),
            col.std(ddof=1).alias(f"{m}_std"),
            col.min().alias(f"{m}_min"),
            col.max().alias(f"{m}_max"),
        ]
    return tasks.group_by(group, maintain_order=True).agg(exprs).sort("point_index")


def write_parquet(frame: pl.DataFrame, path: Path, fingerprint: str) -> None:
    """Atomic parquet write with the trade fingerprint in the file metadata."""
    table = frame.to_arrow()
    meta = dict(table.schema.metadata or {})
    meta[FINGERPRINT_KEY] = fingerprint.encode()
    with atomic_path(path) as tmp:
        pq.write_table(table.replace_schema_metadata(meta), tmp)


def read_fingerprint(path: Path) -> str | None:
    meta = pq.read_schema(path).metadata or {}
    value = meta.get(FINGERPRINT_KEY)
    return value.decode() if value is not None else None


def read_trade_table(path: Path, fingerprint: str, what: str) -> pl.DataFrame:
    """A table an earlier run of this trade wrote (``what``: a part file, its OUT.parquet);
    ConfigError when it cannot be read or another trade wrote it (its fingerprint: the task
    ids hash only the point and the seed, so rows of a trade with another analysis or base
    scenario would pass for this one's)."""
    try:
        found = read_fingerprint(path)
        frame = pl.read_parquet(path)
    except (OSError, ValueError, pa.ArrowException, pl.exceptions.PolarsError) as exc:
        raise ConfigError(
            f"{path}: not a readable {what} ({' '.join(str(exc).split())[:200]}): remove it, "
            "or use --overwrite to start over"
        ) from None
    if found != fingerprint:
        raise ConfigError(
            f"{path}: a {what} of a different trade (base scenario, fixed overrides, analysis "
            "or metrics): --resume cannot mix them; remove it, or use --overwrite"
        )
    return frame
