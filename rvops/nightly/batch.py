"""``rvops nightly``: analyse what is new in the incoming folder, in parallel, then report.

Order of work, under the batch lock:
1. delete temporaries a killed batch left in the night folders and beside the history table;
2. find the passes (glob), key each by content hash + analysis-options hash;
3. skip keys already done (a complete marker in any night folder), analyse the rest in a
   spawned process pool (``pool``: a dying worker costs only its pass); a failure is
   recorded, never raised;
4. append new runs to the history table, write the night's failures.json, build the report
   (each pass's figures kept beside its outputs, ``report.figure_cache``, for the next batch).
Every output is written under a temporary name and renamed, so a kill at any point leaves
only complete files and the next batch finishes the work.
"""

from __future__ import annotations

import contextlib
import json
import re
from collections import Counter
from concurrent.futures import BrokenExecutor, Executor, Future
from dataclasses import dataclass, field
from pathlib import Path

from rvops.atomic import (
    NOT_UTF8,
    TMP_MARK,
    atomic_path,
    remove_stale_temporaries,
    undecodable_path,
)
from rvops.errors import ConfigError, InputError
from rvops.nightly.config import NightlyConfig
from rvops.nightly.history import append_history, history_row, read_history
from rvops.nightly.keys import config_hash, content_hash, run_key
from rvops.nightly.lock import batch_lock
from rvops.nightly.pool import run_jobs, worker_pool
from rvops.nightly.worker import MARKER_SUFFIX, Outcome, PassJob, outputs_complete, pass_recording
from rvops.replay.output_set import output_paths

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
    """Temporaries of a killed batch (dead processes): in every night folder and beside the
    history table."""
    n = sum(remove_stale_temporaries(d) for d in night_dirs(cfg.output))
    return n + remove_stale_temporaries(cfg.history.parent, recursive=False)


def find_inputs(cfg: NightlyConfig) -> tuple[list[Path], list[dict]]:
    """(the passes to consider, the refused ones as failures): a file that resolves outside
    the incoming folder (a symlink out of the tree) is refused, not read, as are a link to
    nothing and a path that is not valid UTF-8."""
    if not cfg.incoming.is_dir():
        raise ConfigError(f"{cfg.source}: incoming folder {cfg.incoming} does not exist")
    root = cfg.incoming.resolve()
    found, refused = [], []
    for p in sorted(cfg.incoming.glob(cfg.glob)):
        if TMP_MARK in p.name:
            continue
        if p.is_symlink() and not p.exists():
            shown = undecodable_path(p) or str(p)
            refused.append({"file": shown, "error": f"{shown}: a link to nothing ({p.readlink()})"})
            continue
        if not p.is_file():
            continue
        if shown := undecodable_path(p):
            refused.append({"file": shown, "error": f"{shown}: {NOT_UTF8}"})
            continue
        if not p.resolve().is_relative_to(root):
            refused.append(
                {
                    "file": str(p),
                    "error": f"{p}: a link that leads outside the incoming folder "
                    f"{cfg.incoming} (to {p.resolve()}); refused",
                }
            )
            continue
        found.append(p)
    return found, refused


def output_names(cfg: NightlyConfig, inputs: list[Path]) -> dict[Path, str]:
    """Output name of each input, unique: its path under the incoming folder without the
    suffix, folders kept (``a/b.mcap`` -> ``a/b``, ``a__b.mcap`` -> ``a__b``); inputs that
    would still share a name (``b`` and ``b.mcap``) keep their whole file name."""
    rel = {p: p.relative_to(cfg.incoming) for p in inputs}
    names = {p: r.with_suffix("").as_posix() for p, r in rel.items()}
    while True:
        counts = Counter(names.values())
        clashing = [p for p, n in names.items() if counts[n] > 1 and n != rel[p].as_posix()]
        if not clashing:
            return names
        for p in clashing:
            names[p] = rel[p].as_posix()  # whole relative paths are unique


def done_markers(output: Path) -> dict[str, tuple[Path, str]]:
    """key -> (night folder, name) for every run whose outputs and marker are complete."""
    done = {}
    for night in night_dirs(output):
        for marker in sorted(night.rglob(f"*{MARKER_SUFFIX}")):
            if TMP_MARK in marker.name:
                continue
            name = marker.relative_to(night).as_posix()[: -len(MARKER_SUFFIX)]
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
    names = output_names(cfg, inputs)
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
                names[path],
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


def write_failures(night_dir: Path, date: str, failures: list[dict]) -> None:
    with atomic_path(night_dir / FAILURES_FILE) as tmp:
        tmp.write_text(json.dumps({"date": date, "failures": failures}, indent=2) + "\n", "utf-8")


def sync_history(cfg: NightlyConfig) -> tuple[int, list[dict]]:
    """Append every nightly run (any night) not yet in the history table: (rows appended,
    runs refused because their output set does not match its summary, as failures)."""
    from rvops.report.collect import load_run

    known = set(read_history(cfg.history)["key"].to_list())
    rows, refused = [], []
    for key, (night, name) in sorted(done_markers(cfg.output).items()):
        if key in known:
            continue
        summary = night / f"{name}.summary.json"
        try:
            rows.append(history_row(load_run(night, summary)))
        except InputError as exc:
            refused.append({"file": str(summary), "error": " ".join(str(exc).split())})
    rows.sort(key=lambda r: (r["date"] or "", r["name"]))
    return append_history(cfg.history, rows), refused


class FigureQueue:
    """Each analysed pass's report figures, queued on the batch's workers as soon as the pass
    is done, so that they are drawn while the other passes are analysed (not after them)."""

    def __init__(self, executor: Executor | None, night_dir: Path) -> None:
        self.executor, self.night_dir = executor, night_dir
        self.futures: dict[Path, Future] = {}

    def submit(self, outcome: Outcome) -> None:
        from rvops.report.build import render_run_figures

        rrd, parquet, summary = output_paths(pass_recording(self.night_dir, outcome.name))
        try:
            doc = json.loads(summary.read_text(encoding="utf-8"))
            self.futures[parquet.resolve()] = self.executor.submit(  # type: ignore[union-attr]
                render_run_figures, parquet, rrd, doc
            )
        except (OSError, ValueError, BrokenExecutor):
            pass  # the report draws (or refuses) this run itself

    def results(self) -> dict:
        """The figures that were drawn; a failed one is left to the report."""
        done = {}
        for key, fut in self.futures.items():
            with contextlib.suppress(Exception):
                done[key] = fut.result()
        return done


def run_nightly(cfg: NightlyConfig, quiet: bool = True, force: bool = False) -> BatchResult:
    """The whole batch (see the module docstring); ``force`` re-analyses every file."""
    from rvops.report.build import build_report

    result = BatchResult(cfg.date.isoformat(), cfg.night_dir, cfg.report_path)
    with batch_lock(cfg.lock_path):
        result.stale_removed = remove_stale(cfg)
        inputs, refused = find_inputs(cfg)
        result.found = len(inputs) + len(refused)
        result.failures += refused
        cfg.night_dir.mkdir(parents=True, exist_ok=True)
        jobs = plan(cfg, inputs, force, result)
        workers = min(cfg.workers, len(jobs))
        with contextlib.ExitStack() as stack:
            ex = stack.enter_context(worker_pool(workers)) if jobs else None
            drawing = FigureQueue(ex, cfg.night_dir)
            outcomes, broken = (
                run_jobs(ex, jobs, workers, quiet, drawing.submit) if ex else ([], False)
            )
            result.analysed = [o for o in outcomes if o.ok]
            result.failures += [
                {"file": str(o.input), "error": o.error} for o in outcomes if not o.ok
            ]
            result.history_appended, unmatched = sync_history(cfg)
            result.failures += unmatched
            result.failures.sort(key=lambda f: f["file"])
            write_failures(cfg.night_dir, result.date, result.failures)
            build_report(
                cfg.night_dir,
                cfg.report_path,
                history=cfg.history,
                date=result.date,
                executor=None if broken else ex,
                figures=drawing.results(),
                cache_figures=True,
            )
    return result
