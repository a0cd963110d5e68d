"""Read an .rrd back with rerun.chunk.RrdReader (no rvops code): series, states, texts."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import polars as pl
import pyarrow as pa
from rerun.chunk import RrdReader


def _table(rrd: Path, entity: str, component: str, static: bool) -> pa.Table | None:
    chunks = (
        RrdReader(str(rrd))
        .stream()
        .filter(content=entity, is_static=static, components=component)
        .to_chunks()
    )
    return pa.Table.from_batches([c.to_record_batch() for c in chunks]) if chunks else None


def _frame(rrd: Path, entity: str, component: str) -> pl.DataFrame:
    table = _table(rrd, entity, component, static=False)
    return pl.DataFrame() if table is None else pl.from_arrow(table).sort("met")


def scalar_series(rrd: Path, entity: str) -> tuple[np.ndarray, np.ndarray]:
    """(met seconds, values) of a Scalars entity, sorted by mission elapsed time."""
    df = _frame(rrd, entity, "Scalars:scalars")
    met = df["met"].dt.total_nanoseconds().to_numpy() / 1e9
    return met, df["Scalars:scalars"].list.first().to_numpy()


def state_changes(rrd: Path, entity: str = "/status") -> tuple[np.ndarray, list[str]]:
    df = _frame(rrd, entity, "StateChange:state")
    met = df["met"].dt.total_nanoseconds().to_numpy() / 1e9
    return met, df["StateChange:state"].list.first().to_list()


def texts(rrd: Path, entity: str = "/events") -> list[str]:
    df = _frame(rrd, entity, "TextLog:text")
    return df["TextLog:text"].list.first().to_list()


def static_values(rrd: Path, entity: str, component: str) -> list:
    """The values of a static component (one list per logged row)."""
    table = _table(rrd, entity, component, static=True)
    return [] if table is None else table.column(component).to_pylist()


def component_rows(rrd: Path, entity: str, component: str) -> list:
    """The values of a time-varying component, one list per row, sorted by met."""
    df = _frame(rrd, entity, component)
    return df[component].to_list() if df.height else []


def row_counts(rrd: Path, entity: str, component: str) -> int:
    return _frame(rrd, entity, component).height


def verify(rrd: Path) -> subprocess.CompletedProcess:
    """Run ``rerun rrd verify`` on the file (the venv's rerun CLI)."""
    rerun = Path(sys.executable).parent / "rerun"
    return subprocess.run(
        [str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=120
    )


def blueprint_views(container):
    """Every view (a blueprint item with an origin) under a blueprint container."""
    for child in container.contents:
        if hasattr(child, "origin"):
            yield child
        else:
            yield from blueprint_views(child)
