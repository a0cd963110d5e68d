"""What one batch worker does with one pass: analyse, write outputs, optional screenshot, marker.

Runs in a spawned worker process, so everything here is a top-level, picklable function of
plain data. The marker ``NAME.nightly.json`` is written last: its presence means the run's
outputs are complete and records the key they were made with.
"""

from __future__ import annotations

import atexit
import ctypes
import datetime as dt
import json
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from rvops.atomic import atomic_path, check_outputs
from rvops.errors import RvopsError
from rvops.replay.analyze import analyze_run, write_outputs
from rvops.replay.options import AnalysisOptions
from rvops.replay.output_set import output_paths, output_set_problem

MARKER_SUFFIX = ".nightly.json"
SCREENSHOT_SUFFIX = ".peak.png"
_PR_SET_PDEATHSIG = 1  # linux/prctl.h


@dataclass(frozen=True)
class PassJob:
    """One pass the batch analyses tonight, with everything the worker needs to do it."""

    input: Path  # the MCAP pass
    name: str  # output stem inside the night's folder
    night_dir: Path
    key: str
    content_sha256: str
    config_sha256: str
    date: str  # ISO date of the batch
    options: AnalysisOptions
    screenshot: bool


@dataclass(frozen=True)
class Outcome:
    input: Path
    name: str
    key: str
    ok: bool
    error: str | None = None  # one line, naming the file
    elapsed_s: float = 0.0
    pid: int = 0  # worker process that ran it


def one_line(exc: BaseException, path: Path) -> str:
    """The error on one line; rvops errors already name the file, others get it prefixed."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, RvopsError):
        return text if str(path) in text or path.name in text else f"{path}: {text}"
    return f"{path}: {type(exc).__name__}: {text}"


def die_with_parent() -> None:
    """Worker initializer: ask Linux to SIGTERM this worker when the batch process dies, so a
    killed batch does not leave workers writing into the night's folder."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


def pool_worker_start() -> None:
    """Pool worker initializer: ``die_with_parent``; and, when the pool lets the worker go,
    end the process once the exit handlers registered after this one (the libraries'
    flushes) have run, without the interpreter's module teardown (~1-2 s for a worker that
    has loaded numba, rerun, polars and matplotlib; every output is closed and renamed by
    then, and nothing reads a pool worker's exit code)."""
    die_with_parent()
    atexit.register(_exit_now)


def _exit_now() -> None:
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


def pass_recording(night_dir: Path, name: str) -> Path:
    """The recording of the pass ``name`` in the night's folder (its other outputs beside)."""
    return night_dir / f"{name}.rrd"


def marker_path(night_dir: Path, name: str) -> Path:
    return night_dir / f"{name}{MARKER_SUFFIX}"


def analyse_pass(job: PassJob) -> Outcome:
    """Analyse one pass; never raises for a bad input (the Outcome carries the error)."""
    start = time.perf_counter()
    try:
        out = pass_recording(job.night_dir, job.name)
        check_outputs(output_paths(out), [job.input])
        marker_path(job.night_dir, job.name).unlink(missing_ok=True)  # vouches for old outputs
        result = analyze_run(job.input, job.options)
        rrd, parquet, summary = write_outputs(result, out)
        shot = _screenshot(rrd, result, job) if job.screenshot else _no_shot()
        _write_marker(job, rrd, parquet, summary, shot, time.perf_counter() - start)
    except Exception as exc:  # a bad file must never stop the batch: report it, go on
        return Outcome(
            job.input,
            job.name,
            job.key,
            False,
            one_line(exc, job.input),
            time.perf_counter() - start,
            os.getpid(),
        )
    return Outcome(
        job.input, job.name, job.key, True, None, time.perf_counter() - start, os.getpid()
    )


def _no_shot() -> dict:
    return {"path": None, "note": "viewer screenshots are off ([nightly].screenshots = false)"}


def _screenshot(rrd: Path, result, job: PassJob) -> dict:
    """Rerun viewer PNG at the peak-Pc epoch; a renderer failure only becomes a note."""
    from rvops.replay.tables import summary

    png = job.night_dir / f"{job.name}{SCREENSHOT_SUFFIX}"
    at_s = summary(result)["peak_pc_time_s"]
    try:
        from rvops.replay.viewer import screenshot

        method = screenshot(rrd, png, at_s=at_s)
    except Exception as exc:  # no renderer on this machine: the report says so
        png.unlink(missing_ok=True)
        return {"path": None, "note": f"no viewer screenshot: {' '.join(str(exc).split())[:300]}"}
    when = "peak-Pc instant" if at_s is not None else "last epoch"
    return {"path": png.name, "note": f"Rerun viewer at the {when} ({method})", "at_s": at_s}


def _write_marker(job: PassJob, rrd, parquet, summary, shot: dict, elapsed_s: float) -> None:
    marker = {
        "key": job.key,
        "input": str(job.input),
        "input_sha256": job.content_sha256,
        "config_sha256": job.config_sha256,
        "date": job.date,
        "name": job.name,
        "outputs": {"rrd": rrd.name, "parquet": parquet.name, "summary": summary.name},
        "screenshot": shot,
        "analysed_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "elapsed_s": round(elapsed_s, 3),
    }
    final = marker_path(job.night_dir, job.name)
    with atomic_path(final) as tmp:
        tmp.write_text(json.dumps(marker, indent=2) + "\n", encoding="utf-8")


def outputs_complete(night_dir: Path, name: str) -> bool:
    """The marker and a summary whose output set matches it by size (the cheap check; the
    report and the history compare sha256)."""
    summary = output_paths(night_dir / f"{name}.rrd")[2]
    if not (summary.is_file() and marker_path(night_dir, name).is_file()):
        return False
    try:
        doc = json.loads(summary.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return output_set_problem(summary, doc, full=False) is None
