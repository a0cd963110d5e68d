"""``rvops bench``: performance benchmarks, reported as medians and ratios from the same run.

Each suite is a module ``benchmarks/<suite>.py`` with ``run(quick: bool) -> list[BenchRow]``.
Timed unit tests are avoided (the machine is shared and noisy); these numbers are the record.
This folder belongs to the source checkout, not to the installed package: ``rvops bench``
loads it from the checkout next to ``rvops/``.
"""

from __future__ import annotations

import importlib
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

SUITES = (
    "probability", "assessment", "horizon", "filters", "simulate", "analyze", "plan", "trade",
    "nightly",
)  # fmt: skip


@dataclass
class BenchRow:
    suite: str
    name: str
    median_s: float
    repeats: int
    target: str = ""
    note: str = ""


def median_seconds(fn: Callable[[], object], repeat: int = 7, number: int = 1) -> float:
    """Median over ``repeat`` runs of the time per call, each run timing ``number`` calls."""
    fn()  # warm-up: imports, caches, JIT-free first-touch costs
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return statistics.median(times)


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
        rows.extend(module.run(quick=quick))
    return rows


def format_seconds(s: float) -> str:
    if s < 1e-3:
        return f"{s * 1e6:.1f} us"
    if s < 1:
        return f"{s * 1e3:.2f} ms"
    return f"{s:.2f} s"
