"""The three files of one analysis as a unit: ``OUT.rrd``, ``OUT.epochs.parquet`` and
``OUT.summary.json`` (docs/recording-layout.md §Output set).

The summary is written and renamed last (``rvops.atomic.atomic_group``) and its ``outputs``
field records the name, size and sha256 of the other two as they were written. A reader
(``rvops report``, ``rvops nightly``, ``rvops export``) accepts a set only when the files
beside the summary still match: a kill between the renames, two analyses writing the same OUT
at once, or a partial copy shows up as a named mismatch instead of a recording beside someone
else's table; a summary edited since it was written shows up when a field no longer matches its JSON Schema
(a field missing or unknown is no mismatch: summaries of older and newer rvops are read).
Writers that stream (write a file in batches) keep this: they hash what they wrote before the
summary is written.
"""

from __future__ import annotations

import os
from pathlib import Path

from rvops.atomic import sibling_outputs
from rvops.replay.read import sha256_file
from rvops.replay.summary_schema import summary_field_errors

ROLES = ("recording", "epoch_table")


def output_paths(out_rrd: Path) -> tuple[Path, Path, Path]:
    """(OUT.rrd, OUT.epochs.parquet, OUT.summary.json) beside each other."""
    rrd, parquet, summary = sibling_outputs(
        out_rrd, ".rrd", (".rrd", ".epochs.parquet", ".summary.json")
    )
    return rrd, parquet, summary


def manifest(files: dict[str, tuple[Path, Path]]) -> dict[str, dict]:
    """role -> {file, bytes, sha256} of each (final name, file as written)."""
    return {
        role: {
            "file": final.name,
            "bytes": os.path.getsize(written),
            "sha256": sha256_file(written),
        }
        for role, (final, written) in files.items()
    }


def output_set_problem(summary_path: Path, summary: dict, full: bool = True) -> str | None:
    """Why the files beside ``summary_path`` are not the set its summary was written with, or
    None. ``full``: compare sha256 (else sizes only, a cheap check)."""
    outputs = summary.get("outputs") if isinstance(summary, dict) else None
    if not isinstance(outputs, dict) or set(outputs) != set(ROLES):
        return (
            f"{summary_path}: no output manifest (not written by this rvops analyze); "
            "analyse the pass again"
        )
    for role in ROLES:
        entry = outputs[role]
        name = entry.get("file") if isinstance(entry, dict) else None
        if not isinstance(name, str) or Path(name).name != name:
            return f"{summary_path}: outputs.{role} does not name a file beside it"
        path = summary_path.with_name(name)
        if not path.is_file():
            return f"{summary_path}: its {role} {name} is missing (an incomplete output set)"
        if path.stat().st_size != entry.get("bytes") or (
            full and sha256_file(path) != entry.get("sha256")
        ):
            return (
                f"{summary_path}: its {role} {name} is not the file it was written with (a "
                "mixed or damaged output set); analyse the pass again"
            )
    errors = summary_field_errors(summary)  # edited since it was written: readers trust its types
    if errors:
        return (
            f"{summary_path}: does not match the summary schema ({'; '.join(errors[:2])}); "
            "analyse the pass again"
        )
    return None
