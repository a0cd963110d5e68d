"""Benchmark: the nightly batch over 20 one-revolution passes on all cores.

Bars: 20 one-rev passes on the 2-core machine in <= 2 min, using both cores; the serial part
(start-up, planning, history, report: everything outside the worker pool) <= 10 % of it. The
passes are Breger's safety-circle hold (pipelines/scenarios/safety_circle_hold.toml, n = 0.001
rad/s, so one revolution is 6283 s) shortened to one revolution, with the sensor at 0.02 Hz
(126 epochs per pass) and a 200-point horizon grid. CPU/wall is the parent's plus the reaped
workers' CPU time over the wall time: ~2 means both cores were busy.
"""

from __future__ import annotations

import os
import resource
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from benchmarks import BenchRow, full_run_only, progress, verdict

PASSES = 20
SENSOR_RATE_HZ = 0.02
GRID_POINTS = 200
SCENARIO = (
    Path(__file__).resolve().parents[1] / "pipelines" / "scenarios" / "safety_circle_hold.toml"
)
NIGHTLY = """
[nightly]
incoming = "incoming"
output = "recordings"
history = "recordings/history.parquet"
workers = {workers}
date = "2026-12-01"

[analysis.prediction]
grid_points = {grid}
"""


def make_passes(folder: Path, count: int) -> None:
    from rvops.sim.scenario import load_scenario
    from rvops.sim.simulate import simulate, write_run

    overrides = {
        "run.duration_revs": 1.0,
        "phase.hold.duration_revs": 1.0,
        "sensor.rate_hz": SENSOR_RATE_HZ,
    }
    scn = load_scenario(SCENARIO, overrides=overrides)
    folder.mkdir(parents=True)
    for k in range(count):
        write_run(simulate(scn, seed=k + 1), folder / f"pass{k:02d}.mcap")


def _cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _batch(root: Path, count: int, workers: int) -> dict:
    """One nightly batch in this process; the pool's phase timed by wrapping ``run_jobs``."""
    from rvops.nightly import batch
    from rvops.nightly.config import load_nightly_config

    cfg_path = root / "nightly.toml"
    cfg_path.write_text(NIGHTLY.format(workers=workers, grid=GRID_POINTS), encoding="utf-8")
    cfg = load_nightly_config(cfg_path)
    phases: dict[str, float] = {}

    def timed(name, fn):
        def call(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                phases[name] = phases.get(name, 0.0) + time.perf_counter() - t0

        return call

    import rvops.report.build as report_build

    originals = [
        (batch, "run_jobs"),
        (batch, "sync_history"),
        (batch, "plan"),
        (report_build, "build_report"),
    ]
    saved = [getattr(m, n) for m, n in originals]
    for (module, name), fn in zip(originals, saved, strict=True):
        setattr(module, name, timed(name, fn))
    try:
        cpu0, wall0 = _cpu_s(), time.perf_counter()
        result = batch.run_nightly(cfg, quiet=True)
        wall = time.perf_counter() - wall0
        cpu = _cpu_s() - cpu0
    finally:
        for (module, name), fn in zip(originals, saved, strict=True):
            setattr(module, name, fn)
    pool = {"wall_s": phases.get("run_jobs", 0.0)}
    return {
        "result": result,
        "wall_s": wall,
        "cpu_s": cpu,
        "pool_wall_s": pool["wall_s"],
        "phases": phases,
    }


# What ``rvops nightly`` imports before its batch starts (rvops.commands.nightly and the
# modules ``run_nightly`` loads), which ``_batch`` has already imported when it starts its clock.
_STARTUP = (
    "import rvops.cli, rvops.commands.nightly, rvops.nightly.batch, rvops.nightly.config, "
    "rvops.report.collect, rvops.report.build"
)


def _startup_s() -> float:
    """Wall time of starting ``rvops nightly`` up to its batch: the interpreter, the command
    line and the modules the batch uses."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", _STARTUP], capture_output=True, check=True)
    return time.perf_counter() - t0


def run(quick: bool) -> list[BenchRow]:
    if quick:  # the targets are about a 20-pass batch; a smaller one would answer another question
        return [
            full_run_only("nightly", f"batch: {PASSES} one-rev passes", "<= 120 s wall"),
            full_run_only("nightly", "serial part: start-up + plan + history + report",
                          "<= 10 % of the batch"),
        ]  # fmt: skip
    count = PASSES
    workers = os.cpu_count() or 1
    with tempfile.TemporaryDirectory(prefix="rvops-bench-nightly-") as tmp:
        root = Path(tmp)
        progress(f"nightly: simulating {count} passes")
        make_passes(root / "incoming", count)
        progress(f"nightly: the batch of {count} passes on {workers} workers")
        m = _batch(root, count, workers)
        progress("nightly: the same batch again (nothing new)")
        again = _batch(root, count, workers)
    result = m["result"]
    analysed = len(result.analysed)
    per_worker = sorted(Counter(o.pid for o in result.analysed).values(), reverse=True)
    ok = (
        "all analysed"
        if not result.failures and analysed == count
        else f"{len(result.failures)} failed"
    )
    startup = _startup_s()
    serial = m["wall_s"] - m["pool_wall_s"] + startup
    share = serial / (m["wall_s"] + startup)
    full = not quick
    return [
        BenchRow(
            "nightly", f"batch: {count} one-rev passes ({workers} workers)", m["cpu_s"], m["wall_s"],
            1, "<= 120 s wall" if full else "", verdict(m["wall_s"], 120.0) if full else "",
            f"CPU/wall {m['cpu_s'] / m['wall_s']:.2f} on {workers} cores; passes per worker "
            f"process {per_worker}; {ok}",
        ),
        BenchRow(
            "nightly", "serial part: start-up + plan + history + report", None, serial, 1,
            "<= 10 % of the batch" if full else "", verdict(share, 0.10) if full else "",
            f"{share:.1%} of the batch's wall time (start-up {startup:.2f} s, outside the pool "
            f"{m['wall_s'] - m['pool_wall_s']:.2f} s: "
            + ", ".join(f"{k} {v:.2f} s" for k, v in m["phases"].items() if k != "run_jobs") + ")",
            value=100 * share, unit=" %",
        ),
        BenchRow(
            "nightly", "the same batch again, nothing new", again["cpu_s"], again["wall_s"], 1,
            note=f"{len(again['result'].already_done)} passes already done; the report from "
            "the figures kept beside their outputs",
        ),
    ]  # fmt: skip
