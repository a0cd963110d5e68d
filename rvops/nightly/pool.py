"""The batch's worker processes: passes are analysed in a spawned process pool, and a worker
that dies (killed, out of memory) costs only its own pass.

When a worker dies, Python's pool breaks and every pass it had not finished fails with it,
whichever worker was running it. Those passes are retried once, each in a fresh process of
its own, so that the death is attributed: a pass whose retry dies too fails with the reason
("killed by SIGKILL"); the others are analysed. The batch then goes on (history, report)
without the broken pool.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import signal
from collections.abc import Callable, Iterator
from concurrent.futures import (
    FIRST_COMPLETED,
    BrokenExecutor,
    Executor,
    Future,
    ProcessPoolExecutor,
    ThreadPoolExecutor,
    wait,
)

from rvops.nightly.worker import Outcome, PassJob, analyse_pass, die_with_parent, pool_worker_start
from rvops.progress import progress_bar

_SPAWN = multiprocessing.get_context("spawn")


@contextlib.contextmanager
def worker_pool(workers: int) -> Iterator[Executor]:
    """A spawn-safe process pool whose workers die with the batch process."""
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=_SPAWN, initializer=pool_worker_start)
    try:
        yield ex
    except BaseException:
        ex.shutdown(wait=False, cancel_futures=True)
        raise
    ex.shutdown(wait=True)


def run_jobs(
    ex: Executor,
    jobs: list[PassJob],
    workers: int,
    quiet: bool,
    on_analysed: Callable[[Outcome], None] | None = None,
) -> tuple[list, bool]:
    """(outcomes sorted by input, whether the pool broke): every job ends as an Outcome.
    ``on_analysed`` is called with each successful Outcome as it arrives (the batch uses it
    to queue the pass's report figures on the same workers while the others are analysed).
    At most ``workers`` passes are queued at a time, so work queued by ``on_analysed`` runs
    next rather than after every pass."""
    outcomes, orphans = [], []
    waiting = list(reversed(jobs))
    futures: dict[Future, PassJob] = {}

    def submit_next() -> None:
        if waiting:
            job = waiting.pop()
            try:
                futures[ex.submit(analyse_pass, job)] = job
            except BrokenExecutor:  # the pool is gone: this pass and the rest are retried
                orphans.append(job)
                orphans.extend(reversed(waiting))
                waiting.clear()

    with progress_bar(len(jobs), "nightly", quiet, unit="pass") as bar:
        for _ in range(max(workers, 1)):
            submit_next()
        while futures:
            done, _ = wait(futures, return_when=FIRST_COMPLETED)
            for fut in done:
                job = futures.pop(fut)
                try:
                    outcome = fut.result()
                except BrokenExecutor:  # a worker died: which one ran this pass is unknown
                    orphans.append(job)
                    orphans.extend(reversed(waiting))  # the pool is gone: so are the rest
                    waiting.clear()
                    continue
                outcomes.append(outcome)
                if outcome.ok and on_analysed is not None:
                    on_analysed(outcome)
                submit_next()
                bar.update(1)
                bar.set_postfix(failed=sum(not o.ok for o in outcomes))
        if orphans:
            with ThreadPoolExecutor(max_workers=workers) as threads:
                for outcome in threads.map(run_isolated, orphans):
                    outcomes.append(outcome)
                    bar.update(1)
    return sorted(outcomes, key=lambda o: str(o.input)), bool(orphans)


def run_isolated(job: PassJob) -> Outcome:
    """``analyse_pass(job)`` in a fresh process of its own; a death becomes a failed Outcome."""
    receive, send = _SPAWN.Pipe(duplex=False)
    process = _SPAWN.Process(target=_analyse_and_send, args=(job, send), daemon=True)
    process.start()
    send.close()
    try:
        outcome = receive.recv()
    except EOFError:  # the process died before it could answer
        outcome = None
    finally:
        receive.close()
        process.join()
    if outcome is not None:
        return outcome
    return Outcome(
        job.input,
        job.name,
        job.key,
        False,
        f"{job.input}: the worker process analysing it died twice "
        f"({exit_reason(process.exitcode)}; out of memory?); the pass was not analysed",
    )


def _analyse_and_send(job: PassJob, send) -> None:
    die_with_parent()
    send.send(analyse_pass(job))
    send.close()


def exit_reason(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        with contextlib.suppress(ValueError):
            return f"killed by {signal.Signals(-exitcode).name}"
    return f"exit code {exitcode}"
