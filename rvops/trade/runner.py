"""Run a trade on Dask distributed, streaming finished batches to disk (docs/trade.md).

``run_trade`` submits batches of tasks to a ``dask.distributed.Client`` (a ``LocalCluster``
sized to the machine, or an existing scheduler). The client writes one parquet part file per
finished batch, atomically, into ``OUT.parts/`` as results arrive (``as_completed``); at the
end the parts are merged into ``OUT.parquet`` and ``OUT.points.parquet`` and the parts folder is
removed. An interrupted sweep keeps its parts; ``resume=True`` runs only the tasks without a
successful row. A worker that dies is handled by the scheduler (its tasks are recomputed
elsewhere); because only the client writes, and each future completes once, no row is lost
or written twice.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import re
import shutil
import signal
import sys
import threading
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import polars as pl

from rvops.atomic import atomic_path, sibling_outputs
from rvops.errors import ConfigError, TradeFailedError, TradeInterruptedError
from rvops.trade.spec import TradeSpec
from rvops.trade.table import (
    dedupe_tasks,
    empty_frame,
    point_aggregates,
    read_trade_table,
    rows_to_frame,
    write_parquet,
)
from rvops.trade.task import STATUS_FAILED, STATUS_OK, TradeTask, make_tasks, run_batch

BATCHES_PER_WORKER = 4  # enough batches for load balancing, few enough to amortise overhead
MAX_AUTO_BATCH = 32
MANIFEST = "manifest.json"
PART_GLOB = "part-*.parquet"
PART_NAME = re.compile(r"part-\d{6,}-[0-9a-f]{8}\.parquet")  # sequence, run id


@dataclass
class TradeOutputs:
    tasks_path: Path  # OUT.parquet
    points_path: Path  # OUT.points.parquet
    tasks: pl.DataFrame
    points: pl.DataFrame
    ran: int  # tasks run by this call
    skipped: int  # tasks already done (resume)
    failed: int  # rows with status failed in the final table


def output_paths(out: Path) -> tuple[Path, Path, Path]:
    """(OUT.parquet, OUT.points.parquet, OUT.parts/) for ``-o OUT.parquet``."""
    tasks, points, parts = sibling_outputs(
        out, ".parquet", (".parquet", ".points.parquet", ".parts")
    )
    return tasks, points, parts


def trade_outputs(out: Path) -> list[Path]:
    """The files ``rvops trade -o OUT`` may write (the validation table too; not OUT.parts/)."""
    from rvops.trade.validation import validation_path

    tasks, points, _ = output_paths(out)
    return [tasks, points, validation_path(tasks)]


def auto_batch_size(n_tasks: int, n_workers: int) -> int:
    """~BATCHES_PER_WORKER batches per worker, at most MAX_AUTO_BATCH tasks each."""
    per = math.ceil(n_tasks / max(1, n_workers * BATCHES_PER_WORKER))
    return max(1, min(MAX_AUTO_BATCH, per))


def batches(tasks: list[TradeTask], size: int) -> list[list[TradeTask]]:
    return [tasks[i : i + size] for i in range(0, len(tasks), size)]


# ------------------------------------------------------------------------ the parts folder


def _prepare_parts(spec: TradeSpec, parts: Path, resume: bool, overwrite: bool) -> None:
    fingerprint = spec.fingerprint()
    if parts.exists() and not resume:
        if not overwrite:
            n = len(list(parts.glob(PART_GLOB)))
            raise ConfigError(
                f"{parts}: holds {n} part files of an earlier, unfinished sweep: "
                "pass --resume to keep them or --overwrite to start over"
            )
        shutil.rmtree(parts)
    if parts.exists():
        manifest = _read_manifest(parts / MANIFEST)
        if manifest.get("fingerprint") != fingerprint:
            raise ConfigError(
                f"{parts}: written by a different trade (base scenario, fixed overrides, analysis "
                "or metrics changed): --resume cannot mix them; use --overwrite"
            )
        return
    parts.mkdir(parents=True)
    with atomic_path(parts / MANIFEST) as tmp:
        tmp.write_text(json.dumps({"fingerprint": fingerprint, "trade": spec.name}) + "\n")


def _read_manifest(path: Path) -> dict:
    """The parts folder's manifest ({} when absent or not an object: no fingerprint then)."""
    if not path.exists():
        return {}
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(
            f"{path}: unreadable ({' '.join(str(exc).split())}): use --overwrite to start over"
        ) from None
    return doc if isinstance(doc, dict) else {}


def part_files(parts: Path) -> list[Path]:
    """The part files in ``parts`` in write order; ConfigError naming a file whose name rvops
    does not write (its sequence number orders the parts)."""
    files = sorted(parts.glob(PART_GLOB))
    for path in files:
        if not PART_NAME.fullmatch(path.name):
            raise ConfigError(
                f"{path}: not a part file of rvops trade (part-NNNNNN-xxxxxxxx.parquet): "
                "remove it, or use --overwrite to start over"
            )
    return files


def _read_done(spec: TradeSpec, parts: Path, tasks_path: Path, resume: bool) -> pl.DataFrame:
    """Rows already on disk: the part files, and OUT.parquet of a finished earlier run."""
    fingerprint = spec.fingerprint()
    frames = [read_trade_table(p, fingerprint, "part file") for p in part_files(parts)]
    if resume and tasks_path.exists():
        frames.insert(0, read_trade_table(tasks_path, fingerprint, "trade table"))
    if not frames:
        return empty_frame(spec)
    return pl.concat(frames, how="vertical_relaxed")


class _PartWriter:
    """Writes each finished batch as part-<sequence>-<run>.parquet (atomic), in order."""

    def __init__(self, spec: TradeSpec, parts: Path, points: dict[int, dict]):
        self.spec, self.parts, self.points = spec, parts, points
        self.run_id = uuid.uuid4().hex[:8]
        existing = [int(p.name.split("-")[1]) for p in part_files(parts)]
        self.sequence = max(existing, default=-1) + 1

    def write(self, rows: list[dict]) -> None:
        frame = rows_to_frame(self.spec, rows, [self.points[r["point_index"]] for r in rows])
        path = self.parts / f"part-{self.sequence:06d}-{self.run_id}.parquet"
        write_parquet(frame, path, self.spec.fingerprint())
        self.sequence += 1


# ------------------------------------------------------------------------ Dask


@contextlib.contextmanager
def dask_client(scheduler: str | None = None, n_workers: int | None = None) -> Iterator:
    """A Client on ``scheduler`` (tcp://host:port), else on a new LocalCluster with one
    single-threaded worker process per core (``n_workers`` overrides the count)."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except OSError as exc:
            raise ConfigError(f"--scheduler {scheduler}: cannot connect: {exc}") from None
        with client:
            yield client
        return
    workers = n_workers or os.cpu_count() or 1
    with _workers_ignore_ctrl_c():  # the worker processes start here and inherit it
        cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",  # a free port: 8787 may be taken
            # Only critical worker logs: chatter would break the progress bar, a task's error
            # is in its row, and a worker's complaints while the sweep stops are not news.
            silence_logs=logging.CRITICAL,
        )
    with cluster, Client(cluster) as client:
        yield client


RESOURCE_TRACKER_WARNING = "ignore::UserWarning:multiprocessing.resource_tracker"


@contextlib.contextmanager
def _workers_ignore_ctrl_c() -> Iterator[None]:
    """While the cluster's processes start, ignore SIGINT: they inherit the ignored signal, so
    a Ctrl-C at the terminal (sent to the whole process group) reaches only this process,
    which stops the sweep in one line instead of every worker printing its traceback."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    # multiprocessing's resource tracker (started with the cluster, with this interpreter's
    # -W options) would warn about the semaphores of workers stopped by an interrupt.
    if RESOURCE_TRACKER_WARNING not in sys.warnoptions:
        sys.warnoptions.append(RESOURCE_TRACKER_WARNING)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _quiet_dask_shutdown() -> None:
    """After an interrupt, the cluster's close reports the cancelled tasks: not news."""
    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL)


def _worker_count(client) -> int:
    return max(1, sum(client.nthreads().values()))


def _failed_rows(batch: list[TradeTask], exc: BaseException) -> list[dict]:
    """Rows for a batch the cluster could not run at all (e.g. its workers kept dying)."""
    text = f"{type(exc).__name__}: {exc}"
    return [
        {
            "task_id": t.task_id,
            "point_id": t.point_id,
            "point_index": t.point_index,
            "seed": t.seed,
            "status": STATUS_FAILED,
            "error": text,
            "elapsed_s": None,
        }
        for t in batch
    ]


def execute(client, spec: TradeSpec, todo: list[TradeTask], batch_size: int, on_rows) -> None:
    """Submit the batches and hand each finished batch's rows to ``on_rows`` as it completes."""
    from dask.distributed import as_completed

    run = uuid.uuid4().hex[:8]
    pending, futures = {}, []
    for i, batch in enumerate(batches(todo, batch_size)):
        fut = client.submit(run_batch, spec, batch, key=f"rvops-trade-{run}-{i}", pure=False)
        pending[fut.key] = batch
        futures.append(fut)
    completed = as_completed(futures)
    futures.clear()  # only as_completed holds them now: each is released once written
    for fut in completed:
        batch = pending.pop(fut.key)
        try:
            rows = fut.result()
        except Exception as exc:
            rows = _failed_rows(batch, exc)
        fut.release()
        on_rows(rows)


# ------------------------------------------------------------------------ the trade


class TaskCostEta:
    """Time left from the measured cost of the finished tasks (their ``elapsed_s``), not from
    the rate of the first batches (which start all at once and finish all at once)."""

    def __init__(self, todo: int, workers: int = 1):
        self.todo, self.workers = todo, workers
        self.done, self.cost_s = 0, 0.0
        self.measured = 0
        self.interrupted = False

    def add(self, rows: list[dict]) -> None:
        self.done += len(rows)
        costs = [r["elapsed_s"] for r in rows if r.get("elapsed_s") is not None]
        self.cost_s += float(sum(costs))
        self.measured += len(costs)

    def seconds_left(self) -> float | None:
        if not self.measured:
            return None
        per_task = self.cost_s / self.measured
        return (self.todo - self.done) * per_task / max(self.workers, 1)

    def text(self) -> str:
        left = self.seconds_left()
        if left is None:
            return "ETA: measuring"
        minutes, seconds = divmod(int(round(left)), 60)
        return f"ETA {minutes} min {seconds:02d} s ({self.cost_s / self.measured:.1f} s/task)"


def _quiet_dask_shutdown_if(eta: TaskCostEta) -> None:
    if eta.interrupted:
        _quiet_dask_shutdown()


def run_trade(
    spec: TradeSpec,
    out: Path,
    scheduler: str | None = None,
    n_workers: int | None = None,
    resume: bool = False,
    overwrite: bool = False,
    batch_size: int | None = None,
    quiet: bool = True,
    client=None,
) -> TradeOutputs:
    """Run every task of ``spec`` not yet done; write OUT.parquet and OUT.points.parquet."""
    from rvops.progress import progress_bar

    tasks_path, points_path, parts = output_paths(Path(out))
    _prepare_parts(spec, parts, resume, overwrite)
    tasks = make_tasks(spec)
    done = _read_done(spec, parts, tasks_path, resume)
    ok_ids = set(done.filter(pl.col("status") == STATUS_OK)["task_id"].to_list())
    todo = [t for t in tasks if t.task_id not in ok_ids]
    points = dict(enumerate(spec.points()))
    writer = _PartWriter(spec, parts, points)
    with progress_bar(len(tasks), f"trade {spec.name}", quiet, unit="task") as bar:
        bar.update(len(tasks) - len(todo))
        eta = TaskCostEta(len(todo))

        def on_rows(rows: list[dict]) -> None:
            writer.write(rows)
            eta.add(rows)
            bar.set_postfix_str(eta.text(), refresh=False)
            bar.update(len(rows))

        if todo:
            _execute_todo(spec, todo, eta, on_rows, parts, client, scheduler, n_workers, batch_size)
    final = _merge(spec, parts, tasks_path, points_path, resume, {t.task_id for t in tasks})
    failed = final.filter(pl.col("status") != STATUS_OK).height
    outputs = TradeOutputs(
        tasks_path,
        points_path,
        final,
        pl.read_parquet(points_path),
        ran=len(todo),
        skipped=len(tasks) - len(todo),
        failed=failed,
    )
    shutil.rmtree(parts)
    return outputs


def _execute_todo(
    spec: TradeSpec,
    todo: list,
    eta: TaskCostEta,
    on_rows,
    parts: Path,
    client,
    scheduler: str | None,
    n_workers: int | None,
    batch_size: int | None,
) -> None:
    """Run ``todo`` on ``client`` (or a Dask client of its own); Ctrl-C keeps the finished
    tasks and says how to resume."""
    try:
        with contextlib.ExitStack() as stack:
            if client is None:
                client = stack.enter_context(dask_client(scheduler, n_workers))
            eta.workers = _worker_count(client)
            size = batch_size or spec.batch_size or auto_batch_size(len(todo), eta.workers)
            stack.callback(_quiet_dask_shutdown_if, eta)
            try:
                execute(client, spec, todo, size, on_rows)
            except KeyboardInterrupt:
                eta.interrupted = True
                raise
    except KeyboardInterrupt:
        raise TradeInterruptedError(
            f"{spec.source}: interrupted after {eta.done} of {len(todo)} tasks; the "
            f"finished ones are kept in {parts}: run again with --resume"
        ) from None


def _merge(spec, parts: Path, tasks_path: Path, points_path: Path, resume: bool, ids: set):
    """Parts (+ the previous OUT.parquet on resume) → one row per task of this trade."""
    frame = _read_done(spec, parts, tasks_path, resume)
    frame = dedupe_tasks(frame.filter(pl.col("task_id").is_in(list(ids))))
    fingerprint = spec.fingerprint()
    write_parquet(frame, tasks_path, fingerprint)
    write_parquet(point_aggregates(spec, frame), points_path, fingerprint)
    return frame


@dataclass
class TradeStudy:
    """What ``run_trade_study`` did: the tables, every file written, the validation text."""

    spec: TradeSpec
    outputs: TradeOutputs
    written: list[Path]  # OUT.parquet, OUT.points.parquet, [OUT.validation.parquet], plots
    validation_report: str | None  # the fault Monte Carlo verdicts (fault_validation mode)
    failure_warning: str | None  # one line counting the failed tasks when some (not all) failed

    def report_line(self) -> str:
        o = self.outputs
        return (
            f"{self.spec.name}: {o.tasks.height} tasks ({o.ran} run, {o.skipped} resumed, "
            f"{o.failed} failed) -> {', '.join(map(str, self.written))}"
        )


def failure_check(source: str | Path, outputs: TradeOutputs) -> str | None:
    """TradeFailedError (exit 1) when no task succeeded; the warning line when some failed."""
    total, failed = outputs.tasks.height, outputs.failed
    if not failed:
        return None
    errors = outputs.tasks.filter(outputs.tasks["status"] != STATUS_OK)["error"].to_list()
    first = next((e.splitlines()[0] for e in errors if e), "no error text")
    if failed == total:
        raise TradeFailedError(
            f"{source}: all {total} tasks failed (first: {first}); the rows in "
            f"{outputs.tasks_path} hold every error"
        )
    return (
        f"{source}: {failed} of {total} tasks failed (first: {first}); "
        f"their rows in {outputs.tasks_path} have status = failed"
    )


def run_trade_study(
    spec: TradeSpec,
    out: Path,
    plot_dir: Path | None = None,
    source: str | Path | None = None,
    **run,
) -> TradeStudy:
    """``rvops trade``: ``run_trade(spec, out, **run)``, the failure check (``source`` names the
    trade file in its messages), then the fault Monte Carlo validation table (mode
    fault_validation) and the PNG plots (``plot_dir``)."""
    outputs = run_trade(spec, out, **run)
    warning = failure_check(source or spec.source, outputs)
    written = [outputs.tasks_path, outputs.points_path]
    report = None
    if spec.mode == "fault_validation":
        from rvops.trade.validation import validation_report, write_validation

        path, table = write_validation(spec, outputs.tasks, outputs.tasks_path)
        written.append(path)
        report = validation_report(table)
    if plot_dir is not None:
        from rvops.trade.plots import plot_trade

        written += plot_trade(spec, outputs.points, outputs.tasks, plot_dir)
    return TradeStudy(spec, outputs, written, report, warning)
