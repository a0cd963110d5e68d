"""A run's report figures, kept beside its outputs (``<run>.figures.json``) by the nightly
batch, so that a report built again over the same outputs (a re-run, a late pass) draws
only the runs that changed.

An entry is used only while the files it was drawn from are unchanged: its key is the size
and modification time of the run's summary, epoch table and recording, with this format's
version and rvops' own. A missing, unreadable or stale entry is drawn again and rewritten
(atomically); failing to write one costs only the next report's time.
"""

from __future__ import annotations

import base64
import json
from dataclasses import dataclass
from pathlib import Path

import rvops
from rvops.atomic import atomic_path
from rvops.report.collect import SUMMARY_SUFFIX, RunEntry

FIGURES_SUFFIX = ".figures.json"
FIGURES_VERSION = 1


@dataclass
class RunFigures:
    risk_png: bytes
    trajectory_png: bytes
    note: str  # what the trajectory figure could not show, or ""


def cache_path(run: RunEntry) -> Path:
    name = run.summary_path.name
    return run.summary_path.with_name(name[: -len(SUMMARY_SUFFIX)] + FIGURES_SUFFIX)


def _key(run: RunEntry) -> dict:
    """What the figures were drawn from: the three files' sizes and modification times."""
    files = {}
    for part, path in (("summary", run.summary_path), ("table", run.parquet), ("rrd", run.rrd)):
        st = path.stat()
        files[part] = [st.st_size, st.st_mtime_ns]
    return {"version": FIGURES_VERSION, "rvops": rvops.__version__, "files": files}


def load_figures(run: RunEntry) -> RunFigures | None:
    """The run's cached figures, or None when there are none or they are stale."""
    try:
        doc = json.loads(cache_path(run).read_text(encoding="utf-8"))
        if doc.get("key") != _key(run):
            return None
        return RunFigures(
            base64.b64decode(doc["risk_png"], validate=True),
            base64.b64decode(doc["trajectory_png"], validate=True),
            str(doc["note"]),
        )
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def save_figures(run: RunEntry, figures: RunFigures) -> None:
    """Keep ``figures`` beside the run's outputs (best effort)."""
    try:
        doc = {
            "key": _key(run),
            "risk_png": base64.b64encode(figures.risk_png).decode("ascii"),
            "trajectory_png": base64.b64encode(figures.trajectory_png).decode("ascii"),
            "note": figures.note,
        }
        with atomic_path(cache_path(run)) as tmp:
            tmp.write_text(json.dumps(doc) + "\n", encoding="utf-8")
    except OSError:
        pass
