"""``rvops bench --only trade``: the Dask layer of ``rvops trade``.

Target: the hops trade (pipelines/trades/goggin_hops.toml at the 1x manoeuvre fault
probability) with 10 points x 20 seeds in <= 5 min on this 2-core machine. The trade sweeps
n = 1..25 hops; the benchmark takes 10 of them evenly spaced over that range (BENCH_POINTS),
so its mix of cheap (few hops) and costly (many hops, Pc > 0 near the OS) tasks is the
trade's. LocalCluster with 2 single-threaded worker processes (cluster start-up included).
Reported: wall time, tasks per second, and the per-task overhead of the Dask layer
(submission, scheduling, transfer, part-file writing) against calling the task function
directly.
``quick`` skips the suite (one "full run only" row).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from benchmarks import BenchRow, full_run_only, verdict

TARGET_S = 300.0
HOPS = Path(__file__).parents[1] / "pipelines" / "trades" / "goggin_hops.toml"
BENCH_POINTS = 10  # hop counts taken from the trade's sweep, evenly spaced (ends included)
OVERHEAD_TASKS = 8  # cheap tasks timed directly and through Dask, one worker, batch size 1


def _hops_spec(quick: bool):
    import dataclasses

    from rvops.trade.spec import load_trade

    spec = load_trade(HOPS)
    keep = [_spaced(p) for p in spec.parameters if p.key != "safety.p_fault_per_maneuver"]
    fixed = dict(spec.fixed) | {"safety.p_fault_per_maneuver": 1e-4}
    seeds = spec.seeds[:2] if quick else spec.seeds
    if quick:
        fixed["sensor.rate_hz"] = fixed.get("sensor.rate_hz", 0.1) / 5
    return dataclasses.replace(spec, fixed=fixed, parameters=tuple(keep), seeds=seeds)


def _spaced(parameter):
    """The parameter with BENCH_POINTS of its values, evenly spaced by index, ends included."""
    import dataclasses

    import numpy as np

    values = parameter.values
    if len(values) <= BENCH_POINTS:
        return parameter
    picks = np.unique(np.round(np.linspace(0, len(values) - 1, BENCH_POINTS)).astype(int))
    return dataclasses.replace(parameter, values=tuple(values[i] for i in picks))


def _cheap_spec():
    from rvops.trade.spec import trade_from_dict

    hold = Path(__file__).parents[1] / "pipelines" / "scenarios" / "small" / "vbar_hold.toml"
    return trade_from_dict(
        {"trade": {"name": "overhead", "base": str(hold), "seeds": OVERHEAD_TASKS, "batch_size": 1,
                   "metrics": ["peak_pc"]},
         "analysis": {"grid_points": 50, "warning_threshold": 0.99}},
        source="bench-overhead",
    )  # fmt: skip


def _hops_row(quick: bool) -> list[BenchRow]:
    from rvops.trade.runner import run_trade

    spec = _hops_spec(quick)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        out = run_trade(spec, Path(tmp) / "hops.parquet", n_workers=2)
        wall = time.perf_counter() - t0
    n = out.tasks.height
    busy = float(out.tasks["elapsed_s"].sum())
    label = "quick: 10 points x 2 seeds, 5x sparser fixes" if quick else "10 points x 20 seeds"
    return [
        BenchRow("trade", f"hops trade wall ({label})", None, wall, 1,
                 f"<= {TARGET_S:.0f} s wall" if not quick else "",
                 "" if quick else verdict(wall, TARGET_S), f"{n} tasks, {out.failed} failed, {n / wall:.3f} tasks/s, "
                 f"mean task {busy / max(n, 1):.2f} s, worker utilisation {busy / (2 * wall):.0%}"),
    ]  # fmt: skip


def _overhead_rows() -> list[BenchRow]:
    from rvops.trade.runner import dask_client, run_trade
    from rvops.trade.task import make_tasks, run_task

    spec = _cheap_spec()
    tasks = make_tasks(spec)
    run_task(spec, tasks[0])  # warm-up: imports
    t0 = time.perf_counter()
    direct_rows = [run_task(spec, t) for t in tasks]
    direct = time.perf_counter() - t0
    with tempfile.TemporaryDirectory() as tmp, dask_client(n_workers=1) as client:
        run_trade(spec, Path(tmp) / "warm.parquet", client=client)  # warm the worker's imports
        t0 = time.perf_counter()
        out = run_trade(spec, Path(tmp) / "o.parquet", client=client, overwrite=True)
        via_dask = time.perf_counter() - t0
    n = len(direct_rows)
    per_task = (via_dask - direct) / n
    return [
        BenchRow("trade", "task function called directly (per task)", None, direct / n, n),
        BenchRow("trade", "same tasks through Dask, 1 worker, batch 1 (per task)", None, via_dask / n, n),
        BenchRow("trade", "Dask layer overhead per task (difference)", None, max(per_task, 0.0), n, "",
                 "", f"{per_task / (direct / n):+.1%} of a task; includes part-file writes and merge; "
                 f"{out.tasks.height} rows"),
    ]  # fmt: skip


def run(quick: bool = False) -> list[BenchRow]:
    if quick:  # cluster start-up and a 200-task sweep do not fit the quick budget
        return [
            full_run_only("trade", "hops trade 10 points x 20 seeds", f"<= {TARGET_S:.0f} s wall")
        ]
    return _overhead_rows() + _hops_row(quick)
