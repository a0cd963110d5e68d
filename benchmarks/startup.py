"""``rvops bench --only startup``: what starting rvops costs before any work.

- ``rvops --version`` and ``rvops --help`` in a fresh interpreter (CPU of the child process,
  ``resource.getrusage``): the command modules are imported only when a command runs;
- the numba cost of a cold cache: ``rvops analyze`` of the shipped sample pass with an empty
  ``NUMBA_CACHE_DIR`` minus the same with the cache it left (the compiled kernels are cached
  on disk after their first use). Full runs only (``--quick`` skips it: ~13 s a run).
"""

from __future__ import annotations

import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from benchmarks import BenchRow, progress, verdict

VERSION_TARGET_CPU_S = 0.3
COLD_CACHE_TARGET_CPU_S = 1.0
SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "sample_pass.mcap"


def child_run(args: list[str], env: dict | None = None) -> tuple[float, float]:
    """(CPU s, wall s) of ``python -m rvops.cli ARGS`` in a child process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "rvops.cli", *args], capture_output=True, check=True,
        env={**os.environ, "RERUN_ANALYTICS": "off", **(env or {})},
    )  # fmt: skip
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    return cpu, wall


def _median_run(args: list[str], repeat: int, env_for=None) -> tuple[float, float]:
    runs = [child_run(args, None if env_for is None else env_for(i)) for i in range(repeat)]
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)


def _cold_cache_rows(repeat: int) -> list[BenchRow]:
    with tempfile.TemporaryDirectory(prefix="rvops-bench-numba-") as tmp:
        out = Path(tmp) / "out" / "sample.rrd"
        args = ["analyze", str(SAMPLE), "-o", str(out), "--quiet"]
        progress(f"startup: analyze with a cold numba cache ({repeat} runs)")
        cold = _median_run(args, repeat, lambda i: {"NUMBA_CACHE_DIR": f"{tmp}/cold{i}"})
        warm = _median_run(args, repeat, lambda i: {"NUMBA_CACHE_DIR": f"{tmp}/cold0"})
    extra = cold[0] - warm[0]
    return [
        BenchRow("startup", "first analyze: extra CPU of a cold numba cache", extra, cold[1] - warm[1],
                 repeat, f"<= {COLD_CACHE_TARGET_CPU_S:g} CPU-s", verdict(extra, COLD_CACHE_TARGET_CPU_S),
                 f"rvops analyze of the sample pass: cold {cold[0]:.2f} CPU-s, warm {warm[0]:.2f} CPU-s"),
    ]  # fmt: skip


def run(quick: bool) -> list[BenchRow]:
    repeat = 5
    progress("startup: rvops --version / --help")
    version = _median_run(["--version"], repeat)
    help_ = _median_run(["--help"], repeat)
    rows = [
        BenchRow("startup", "rvops --version", version[0], version[1], repeat,
                 f"<= {VERSION_TARGET_CPU_S:g} CPU-s", verdict(version[0], VERSION_TARGET_CPU_S),
                 "fresh interpreter, CPU of the child"),
        BenchRow("startup", "rvops --help", help_[0], help_[1], repeat, note="lists every command"),
    ]  # fmt: skip
    return rows if quick else rows + _cold_cache_rows(repeat)  # cold cache: ~13 s a run
