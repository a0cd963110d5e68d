"""Benchmark: the nightly batch over 20 one-revolution passes on all cores.

Issue 7's bar: 20 one-rev passes on the 2-core machine in <= 2 min, using both cores. The
passes are Breger's safety-circle hold (pipelines/scenarios/safety_circle_hold.toml, n = 0.001
rad/s, so one revolution is 6283 s) shortened to one revolution, with the sensor at 0.02 Hz
(126 epochs per pass) and a 200-point horizon grid. CPU/wall is the parent's plus the reaped
workers' CPU time over the wall time: ~2 means both cores were busy.
"""

from __future__ import annotations

import os
import resource
import tempfile
import time
from collections import Counter
from pathlib import Path

from benchmarks import BenchRow

PASSES = 20
QUICK_PASSES = 4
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


def run(quick: bool) -> list[BenchRow]:
    from rvops.nightly.batch import run_nightly
    from rvops.nightly.config import load_nightly_config

    count = QUICK_PASSES if quick else PASSES
    workers = os.cpu_count() or 1
    with tempfile.TemporaryDirectory(prefix="rvops-bench-nightly-") as tmp:
        root = Path(tmp)
        make_passes(root / "incoming", count)
        cfg_path = root / "nightly.toml"
        cfg_path.write_text(NIGHTLY.format(workers=workers, grid=GRID_POINTS), encoding="utf-8")
        cfg = load_nightly_config(cfg_path)
        cpu0, wall0 = _cpu_s(), time.perf_counter()
        result = run_nightly(cfg, quiet=True)
        wall = time.perf_counter() - wall0
        cpu = _cpu_s() - cpu0
        analysed = len(result.analysed)
        per_worker = sorted(Counter(o.pid for o in result.analysed).values(), reverse=True)
    ok = (
        "all analysed"
        if not result.failures and analysed == count
        else f"{len(result.failures)} failed"
    )
    return [
        BenchRow(
            suite="nightly",
            name=f"batch: {count} one-rev passes ({workers} workers)",
            median_s=wall,
            repeats=1,  # one batch: minutes of work, the whole point is the wall time of one
            target="<= 120 s (20 passes)",
            note=f"CPU/wall {cpu / wall:.2f} on {workers} cores; passes per worker process "
            f"{per_worker}; {ok}",
        )
    ]
