"""Compare two output sets of ``rvops analyze`` by content: the epoch tables column by
column, the recordings entity by entity (every component's rows, sorted by time, read back
with rerun.chunk.RrdReader), the summaries field by field except the output manifest."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq
from rerun.chunk import RrdReader

# With a tolerance, floats near zero are compared to this absolute level too (log10 of a Pc
# next to 1 is a difference of two nearly equal numbers).
ATOL = 1e-12
# The other predictor's peak Pc (the model comparison) re-evaluates through the nonlinear J2
# dynamics with one DOP853 integration (shared steps) for the epochs compared together:
# regrouped epochs change it by ~1e-8 relative, the integrator's tolerance amplified by Pc.
MODEL_COMPARISON_RTOL = 1e-6
MODEL_COMPARISON_PARTS = ("pc_other_model", "model_disagreement", "metrics/log10_pc/other_model")


def _rtol(name: str, rtol: float) -> float:
    """The tolerance for a column, an entity or a summary field of that name."""
    loose = rtol and name.lstrip("/") in MODEL_COMPARISON_PARTS
    return max(rtol, MODEL_COMPARISON_RTOL) if loose else rtol


def recording_content(path: Path) -> dict[tuple[str, bool], pl.DataFrame]:
    """(entity, static) -> its rows (every component column, row ids dropped), sorted."""
    chunks = RrdReader(str(path)).stream().to_chunks()
    by_entity: dict[tuple[str, bool], list] = {}
    for c in chunks:
        batch = c.to_record_batch()
        key = (c.entity_path, bool(c.is_static))
        by_entity.setdefault(key, []).append(batch)
    out = {}
    for key, batches in by_entity.items():
        frames = []
        for b in batches:
            t = pa.Table.from_batches([b])
            t = t.drop_columns([n for n in t.column_names if n.startswith("rerun.controls")])
            frames.append(pl.from_arrow(t))
        df = pl.concat(frames, how="diagonal_relaxed")
        df = df.select(sorted(df.columns))
        if key[1]:  # static: the last write of each component wins
            df = df.tail(1)
        else:
            time_cols = [n for n in ("utc", "met") if n in df.columns]
            df = df.sort(time_cols, maintain_order=True) if time_cols else df
        out[key] = df
    return out


def assert_same_recording(a: Path, b: Path, rtol: float = 0.0) -> None:
    ca, cb = recording_content(a), recording_content(b)
    assert sorted(ca) == sorted(cb), set(ca) ^ set(cb)
    for key in ca:
        da, db = ca[key], cb[key]
        if key[1]:
            da, db = _static_last_values(a, key[0]), _static_last_values(b, key[0])
            assert da == db, key
            continue
        assert da.columns == db.columns, key
        assert da.height == db.height, (key, da.height, db.height)
        if not rtol:
            assert da.equals(db, null_equal=True), key
            continue
        for name in da.columns:
            x, y = _flat(da[name]), _flat(db[name])
            if x.dtype.is_float():
                x, y = x.to_numpy(), y.to_numpy()
                tol, atol = _rtol(key[0], rtol), ATOL
                if x.dtype == np.float32:
                    tol, atol = _float32_tolerances(x, tol)
                np.testing.assert_allclose(x, y, rtol=tol, atol=atol, err_msg=f"{key} {name}")
            else:
                assert x.equals(y, null_equal=True), (key, name)
    ra, rb = RrdReader(str(a)), RrdReader(str(b))
    assert [s.application_id for s in ra.blueprints()] == [
        s.application_id for s in rb.blueprints()
    ]
    assert len(ra.blueprints()) == 1


def _float32_tolerances(x: np.ndarray, rtol: float) -> tuple[float, float]:
    """(rtol, atol) for a float32 column (positions, half sizes, quaternions): its storage
    resolution. A float64 rounding difference from regrouped epochs can move a value across a
    float32 rounding boundary (one ulp, 1.2e-7 relative), and the components of a unit
    quaternion near 0 are resolved only to that ulp of the column's scale (an ellipsoid with
    two nearly equal axes turns by ~1e-10 rad under such rounding)."""
    eps = float(np.finfo(np.float32).eps)
    finite = np.abs(x[np.isfinite(x)])
    scale = float(finite.max()) if finite.size else 0.0
    return max(rtol, eps), max(ATOL, eps * scale)


def _flat(series: pl.Series) -> pl.Series:
    """A column with its (nested) lists and arrays flattened."""
    while isinstance(series.dtype, pl.List | pl.Array):
        series = (
            series.list.explode() if isinstance(series.dtype, pl.List) else series.arr.explode()
        )
    return series


def _static_last_values(path: Path, entity: str) -> dict:
    """component -> its last static value (as Python objects) of ``entity``."""
    values: dict = {}
    for c in RrdReader(str(path)).stream().filter(content=entity, is_static=True).to_chunks():
        if c.entity_path != entity:
            continue
        t = pa.Table.from_batches([c.to_record_batch()])
        for name in t.column_names:
            if name.startswith("rerun.controls"):
                continue
            col = t.column(name).to_pylist()
            if col and col[-1] is not None:
                values[name] = col[-1]
    return values


def assert_same_table(a: Path, b: Path, rtol: float = 0.0) -> None:
    ta, tb = pl.read_parquet(a), pl.read_parquet(b)
    assert ta.columns == tb.columns
    for name in ta.columns:
        assert ta[name].dtype == tb[name].dtype, name
        if rtol and ta[name].dtype == pl.Float64:
            np.testing.assert_allclose(
                ta[name].to_numpy(), tb[name].to_numpy(), rtol=_rtol(name, rtol), atol=ATOL,
                err_msg=name,
            )  # fmt: skip
        else:
            assert ta[name].equals(tb[name], check_names=True), name
    ma = pq.read_metadata(a).metadata
    mb = pq.read_metadata(b).metadata
    keys = [k for k in ma if k.startswith(b"rvops.")]
    assert keys
    assert {k: ma[k] for k in keys} == {k: mb.get(k) for k in keys}


def assert_same_summary(a: Path, b: Path, rtol: float = 0.0) -> None:
    sa = json.loads(Path(a).read_text())
    sb = json.loads(Path(b).read_text())
    for s in (sa, sb):
        s.pop("outputs", None)
    assert sa.keys() == sb.keys()
    for key in sa:
        if rtol:
            assert _close(sa[key], sb[key], _rtol(key, rtol)), key
        else:
            assert sa[key] == sb[key], key


def _close(a, b, rtol: float) -> bool:
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k], rtol) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y, rtol) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float):
        return abs(a - b) <= rtol * max(abs(a), abs(b))
    return a == b


def assert_same_outputs(rrd_a: Path, rrd_b: Path, rtol: float = 0.0) -> None:
    """The two output sets beside ``rrd_a`` and ``rrd_b`` hold the same content (floats
    within ``rtol``; 0: bit for bit)."""
    from rvops.replay.output_set import output_paths

    a, b = output_paths(rrd_a), output_paths(rrd_b)
    assert_same_table(a[1], b[1], rtol)
    assert_same_summary(a[2], b[2], rtol)
    assert_same_recording(a[0], b[0], rtol)
    assert a[0].stat().st_size > 0
