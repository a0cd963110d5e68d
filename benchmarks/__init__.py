"""``rvops bench``: performance benchmarks, reported as medians and ratios from the same run.

Each suite is a module ``benchmarks/<suite>.py`` with ``run(quick: bool) -> list[BenchRow]``.
Timed unit tests are avoided (the machine is shared and noisy); these numbers are the record.
Every timing is the median of ``repeat`` runs of CPU time (``time.process_time``, or
``resource.getrusage`` of a child process) next to wall time: on a shared, loaded machine the
CPU time is the number that means something, and ratios are taken within one run. A row with
a target carries a verdict, PASS or OVER. Progress goes to stderr while the suites run.
This folder belongs to the source checkout, not to the installed package: ``rvops bench``
loads it from the checkout next to ``rvops/``.
"""

from __future__ import annotations

import importlib
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

SUITES = (
    "machine",
    "startup",
    "probability",
    "assessment",
    "horizon",
    "filters",
    "consistency",
    "simulate",
    "analyze",
    "long_pass",
    "plan",
    "trade",
    "nightly",
)


@dataclass
class BenchRow:
    """One measured quantity: CPU and wall seconds (medians), or ``value`` in ``unit`` for
    rows that are not times (a ratio, megabytes); ``verdict`` PASS / OVER where there is a
    target, "" otherwise."""

    suite: str
    name: str
    cpu_s: float | None
    wall_s: float | None
    repeats: int
    target: str = ""
    verdict: str = ""
    note: str = ""
    value: float | None = None
    unit: str = ""


@dataclass(frozen=True)
class Timing:
    cpu_s: float  # median CPU seconds per call
    wall_s: float  # median wall seconds per call


def measure(fn: Callable[[], object], repeat: int = 5, number: int = 1) -> Timing:
    """Medians over ``repeat`` runs of the CPU and wall time per call, each run timing
    ``number`` calls, after one warm-up call (imports, caches, compiled kernels)."""
    fn()
    cpu, wall = [], []
    for _ in range(repeat):
        c0, w0 = time.process_time(), time.perf_counter()
        for _ in range(number):
            fn()
        cpu.append((time.process_time() - c0) / number)
        wall.append((time.perf_counter() - w0) / number)
    return Timing(statistics.median(cpu), statistics.median(wall))


QUICK_REPEAT = 5  # --quick keeps medians of 5 where a row reports a median; it shrinks the work


def full_run_only(suite: str, name: str, target: str) -> BenchRow:
    """The row ``--quick`` gives for a batch-scale target it cannot answer in its budget."""
    return BenchRow(suite, name, None, None, 0, target, "", "full run only (--quick skips it)")


def verdict(value: float, limit: float, at_least: bool = False) -> str:
    """PASS when ``value`` <= ``limit`` (or >= with ``at_least``), else OVER."""
    ok = value >= limit if at_least else value <= limit
    return "PASS" if ok else "OVER"


def progress(message: str) -> None:
    """One line on stderr while the benchmarks run."""
    print(f"bench: {message}", file=sys.stderr, flush=True)


def run_suites(only: list[str] | None = None, quick: bool = False) -> list[BenchRow]:
    rows: list[BenchRow] = []
    for suite in SUITES:
        if only and suite not in only:
            continue
        try:
            module = importlib.import_module(f"{__name__}.{suite}")
        except ModuleNotFoundError as exc:
            if exc.name == f"{__name__}.{suite}":
                continue
            raise
        progress(f"{suite} ...")
        t0 = time.perf_counter()
        rows.extend(module.run(quick=quick))
        progress(f"{suite} done in {time.perf_counter() - t0:.0f} s")
    return rows


def format_seconds(s: float | None) -> str:
    if s is None:
        return "-"
    if s < 1e-3:
        return f"{s * 1e6:.1f} us"
    if s < 1:
        return f"{s * 1e3:.2f} ms"
    return f"{s:.2f} s"


def format_value(row: BenchRow) -> str:
    """The row's measured value for the table: CPU time, or its value and unit."""
    if row.value is not None:
        return f"{row.value:.3g}{row.unit}"
    return format_seconds(row.cpu_s)
