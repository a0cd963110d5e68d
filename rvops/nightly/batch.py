"""``rvops nightly``: analyse what is new in the incoming folder, in parallel, then report.

Order of work, under the batch lock:
1. delete temporaries a killed batch left in the night folders and beside the history table;
2. find the passes (glob), key each by content hash + analysis-options hash;
3. skip keys already done (a complete marker in any night folder), analyse the rest in a
   spawned process pool; a failure is recorded, never raised;
4. write the night's failures.json, append new runs to the history table, build the report.
Every output is written under a temporary name and renamed, so a kill at any point leaves
only complete files and the next batch finishes the work.
"""

from __future__ import annotations

import contextlib
import json
import multiprocessing
import re
from collections.abc import Iterator
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

from rvops.atomic import TMP_MARK, atomic_path, remove_stale_temporaries
from rvops.errors import ConfigError
from rvops.nightly.config import NightlyConfig
from rvops.nightly.history import append_history, history_row, read_history
from rvops.nightly.keys import config_hash, content_hash, run_key
from rvops.nightly.lock import batch_lock
from rvops.nightly.worker import (
    MARKER_SUFFIX,
    Outcome,
    PassJob,
    analyse_pass,
    die_with_parent,
    outputs_complete,
)
from rvops.progress import progress_bar

NIGHT_DIR_RE = re.compile(r"^\d{4}-\d{2}-\d{2}$")
FAILURES_FILE = "failures.json"


@dataclass
class BatchResult:
    date: str
    night_dir: Path
    report: Path
    found: int = 0
    analysed: list[Outcome] = field(default_factory=list)
    already_done: list[str] = field(default_factory=list)  # inputs skipped (key done)
    failures: list[dict] = field(default_factory=list)  # {"file", "error"}
    history_appended: int = 0
    stale_removed: int = 0

    @property
    def exit_code(self) -> int:
        """0 when every file was analysed (now or before), 1 when any failed."""
        return 1 if self.failures else 0


def night_dirs(output: Path) -> list[Path]:
    if not output.is_dir():
        return []
    return sorted(p for p in output.iterdir() if p.is_dir() and NIGHT_DIR_RE.match(p.name))


def remove_stale(cfg: NightlyConfig) -> int:
    """Temporaries of a killed batch: in every night folder and beside the history table."""
    n = sum(remove_stale_temporaries(d) for d in night_dirs(cfg.output))
    h = cfg.history
    for p in h.parent.glob(f".{h.stem}{TMP_MARK}-*{h.suffix}"):
        with contextlib.suppress(OSError):
            p.unlink()
            n += 1
    return n


def find_inputs(cfg: NightlyConfig) -> list[Path]:
    if not cfg.incoming.is_dir():
        raise ConfigError(f"{cfg.source}: incoming folder {cfg.incoming} does not exist")
    return sorted(p for p in cfg.incoming.glob(cfg.glob) if p.is_file() and TMP_MARK not in p.name)


def output_name(cfg: NightlyConfig, path: Path) -> str:
    """Output stem: the path under the incoming folder, folders joined by '__', no suffix."""
    rel = path.relative_to(cfg.incoming).with_suffix("")
    return "__".join(rel.parts)


def done_markers(output: Path) -> dict[str, tuple[Path, str]]:
    """key -> (night folder, name) for every run whose outputs and marker are complete."""
    done = {}
    for night in night_dirs(output):
        for marker in sorted(night.glob(f"*{MARKER_SUFFIX}")):
            if TMP_MARK in marker.name:
                continue
            name = marker.name[: -len(MARKER_SUFFIX)]
            try:
                key = json.loads(marker.read_text(encoding="utf-8"))["key"]
            except (OSError, ValueError, KeyError, TypeError):
                continue  # unreadable marker: the run is redone
            if outputs_complete(night, name):
                done[key] = (night, name)
    return done


def plan(cfg: NightlyConfig, inputs: list[Path], force: bool, result: BatchResult) -> list[PassJob]:
    options_sha = config_hash(cfg.options)
    done = {} if force else done_markers(cfg.output)
    jobs = []
    for path in inputs:
        try:
            sha = content_hash(path)
        except OSError as exc:
            result.failures.append(
                {"file": str(path), "error": f"{path}: cannot read ({exc.strerror or exc})"}
            )
            continue
        key = run_key(sha, options_sha)
        if key in done:
            result.already_done.append(str(path))
            continue
        jobs.append(
            PassJob(
                path,
                output_name(cfg, path),
                cfg.night_dir,
                key,
                sha,
                options_sha,
                cfg.date.isoformat(),
                cfg.options,
                cfg.screenshots,
            )
        )
    return jobs


@contextlib.contextmanager
def worker_pool(workers: int) -> Iterator[Executor]:
    """A spawn-safe process pool whose workers die with the batch process."""
    ex = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=die_with_parent,
    )
    try:
        yield ex
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


def run_jobs(ex: Executor, jobs: list[PassJob], quiet: bool) -> list[Outcome]:
    outcomes = []
    with progress_bar(len(jobs), "nightly", quiet, unit="pass") as bar:
        futures = {ex.submit(analyse_pass, j): j for j in jobs}
        for fut in as_completed(futures):
            job = futures[fut]
            try:
                outcome = fut.result()
            except Exception as exc:  # the worker process itself died (e.g. out of memory)
                outcome = Outcome(
                    job.input,
                    job.name,
                    job.key,
                    False,
                    f"{job.input}: worker failed ({type(exc).__name__}: {exc})",
                )
            outcomes.append(outcome)
            bar.update(1)
            bar.set_postfix(failed=sum(not o.ok for o in outcomes))
    return sorted(outcomes, key=lambda o: str(o.input))


def write_failures(night_dir: Path, date: str, failures: list[dict]) -> None:
    with atomic_path(night_dir / FAILURES_FILE) as tmp:
        tmp.write_text(json.dumps({"date": date, "failures": failures}, indent=2) + "\n", "utf-8")


def sync_history(cfg: NightlyConfig) -> int:
    """Append every nightly run (any night) not yet in the history table."""
    from rvops.report.collect import load_run

    known = set(read_history(cfg.history)["key"].to_list())
    rows = []
    for key, (night, name) in sorted(done_markers(cfg.output).items()):
        if key not in known:
            rows.append(history_row(load_run(night, night / f"{name}.summary.json")))
    rows.sort(key=lambda r: (r["date"] or "", r["name"]))
    return append_history(cfg.history, rows)


def run_nightly(cfg: NightlyConfig, quiet: bool = True, force: bool = False) -> BatchResult:
    """The whole batch (see the module docstring); ``force`` re-analyses every file."""
    from rvops.report.build import build_report

    result = BatchResult(cfg.date.isoformat(), cfg.night_dir, cfg.report_path)
    with batch_lock(cfg.lock_path):
        result.stale_removed = remove_stale(cfg)
        inputs = find_inputs(cfg)
        result.found = len(inputs)
        cfg.night_dir.mkdir(parents=True, exist_ok=True)
        jobs = plan(cfg, inputs, force, result)
        with contextlib.ExitStack() as stack:
            ex = stack.enter_context(worker_pool(min(cfg.workers, len(jobs)))) if jobs else None
            outcomes = run_jobs(ex, jobs, quiet) if ex else []
            result.analysed = [o for o in outcomes if o.ok]
            result.failures += [
                {"file": str(o.input), "error": o.error} for o in outcomes if not o.ok
            ]
            result.failures.sort(key=lambda f: f["file"])
            write_failures(cfg.night_dir, result.date, result.failures)
            result.history_appended = sync_history(cfg)
            build_report(
                cfg.night_dir, cfg.report_path, history=cfg.history, date=result.date, executor=ex
            )
    return result
