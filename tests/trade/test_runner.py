"""The Dask layer of ``rvops trade`` on real clusters:

- a LocalCluster with 2 worker processes and a separately started `dask scheduler` +
  `dask worker` (via the CLI's --scheduler) give identical tables, equal to calling the task
  function directly without Dask;
- killing a worker mid-sweep neither loses nor duplicates a row;
- an interrupted sweep (the CLI process killed) resumes with exactly one row per task;
- a failing task is a row with status = failed and its error, not a crash.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from rvops.cli import main as cli_main
from rvops.errors import ConfigError
from rvops.trade.runner import TaskCostEta, output_paths, run_trade
from rvops.trade.spec import load_trade, trade_from_dict
from rvops.trade.task import make_tasks, run_task

DATA = Path(__file__).parent / "data"
HOLD = Path(__file__).resolve().parents[2] / "pipelines" / "scenarios" / "small" / "vbar_hold.toml"
SWEEP_BASE = "../../../pipelines/scenarios/small/vbar_hold.toml"  # as sweep.toml names it
SWEEP = DATA / "sweep.toml"
WAIT_TIMEOUT_S = 120.0  # polling limit for a part file to appear (shared, loaded machine)
VOLATILE = ["elapsed_s"]  # wall-clock time: the only column allowed to differ between runs


def _stable(frame: pl.DataFrame) -> pl.DataFrame:
    return frame.drop(VOLATILE)


def _wait_for(predicate, what: str, timeout_s: float = WAIT_TIMEOUT_S) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _parts(out) -> list:
    return sorted(output_paths(out)[2].glob("part-*.parquet"))


@pytest.mark.slow
def test_local_cluster_and_external_scheduler_give_identical_tables(
    tmp_path, local_client, external_scheduler
):
    spec = load_trade(SWEEP)
    local = run_trade(spec, tmp_path / "local.parquet", client=local_client)
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["trade", str(SWEEP), "-o", str(tmp_path / "remote.parquet"), "-q",
                  "--scheduler", external_scheduler])  # fmt: skip
    assert exit_info.value.code == 0
    remote = pl.read_parquet(tmp_path / "remote.parquet")
    assert local.tasks.height == 4 == remote.height
    assert local.tasks["task_id"].n_unique() == 4
    assert (local.tasks["status"] == "ok").all()
    assert _stable(local.tasks).equals(_stable(remote))
    # The Dask layer changes nothing: the same rows as calling the task function directly.
    direct = [run_task(spec, t) for t in make_tasks(spec)[::3]]  # 2 of 4: test-time budget
    by_id = {r["task_id"]: r for r in direct}
    for row in local.tasks.filter(pl.col("task_id").is_in(list(by_id))).iter_rows(named=True):
        assert (
            row["total_collision_probability"]
            == by_id[row["task_id"]]["total_collision_probability"]
        )
        assert row["peak_pc"] == by_id[row["task_id"]]["peak_pc"]
    # The rows do depend on seed and sigma (a table of constants would pass the above); on
    # this short hold the filter's start-up (before the monitor is armed) has the largest Pc.
    assert local.tasks["peak_pc_unarmed"].n_unique() == 4
    # Per-point aggregates against numpy over the same rows.
    points = pl.read_parquet(tmp_path / "local.points.parquet")
    assert points.height == 2
    for p in points.iter_rows(named=True):
        values = local.tasks.filter(pl.col("point_index") == p["point_index"])["peak_pc"].to_numpy()
        assert p["n_ok"] == 2
        assert p["peak_pc_mean"] == pytest.approx(np.mean(values), rel=1e-12)
        assert p["peak_pc_std"] == pytest.approx(np.std(values, ddof=1), rel=1e-12)
        assert p["peak_pc_min"] == values.min()
        assert p["peak_pc_max"] == values.max()
    assert not output_paths(tmp_path / "local.parquet")[2].exists()  # parts merged and removed


def test_killing_a_worker_mid_sweep_loses_and_duplicates_no_row(tmp_path, local_client):
    doc_spec = load_trade(SWEEP)
    spec = trade_from_dict(
        {"trade": {"name": "kill", "base": str(HOLD), "seeds": 4, "batch_size": 1,
                   "metrics": list(doc_spec.metrics)},
         # Longer passes (~90 fixes): a task must still be running when the worker dies.
         "set": {"run.duration_s": 1800.0, "phase.hold.duration_s": 1800.0},
         "sweep": {"sensor.sigma_m": [0.1, 0.2, 0.4]}, "analysis": dict(doc_spec.analysis)},
        source="kill.toml",
    )  # fmt: skip
    out = tmp_path / "kill.parquet"
    killed = {}

    def kill_a_busy_worker():
        _wait_for(lambda: len(_parts(out)) >= 1, "the first finished batch")
        pids = local_client.run(os.getpid)
        busy = {w: keys for w, keys in local_client.processing().items() if keys}
        address = sorted(busy)[0]
        killed["keys"] = list(busy[address])
        os.kill(pids[address], signal.SIGKILL)

    killer = threading.Thread(target=kill_a_busy_worker, daemon=True)
    killer.start()
    result = run_trade(spec, out, client=local_client)
    killer.join(WAIT_TIMEOUT_S)
    assert killed["keys"]  # the killed worker was running a batch of this sweep
    expected = {t.task_id for t in make_tasks(spec)}
    assert result.tasks.height == 12
    assert set(result.tasks["task_id"]) == expected
    assert (result.tasks["status"] == "ok").all()  # the lost batch was recomputed elsewhere
    local_client.wait_for_workers(2, timeout=WAIT_TIMEOUT_S)  # the nanny restarts it


@pytest.mark.slow
def test_resume_after_an_interrupted_sweep_has_one_row_per_task(tmp_path, external_scheduler):
    trade = tmp_path / "resume.toml"
    trade.write_text(SWEEP.read_text().replace(f'base = "{SWEEP_BASE}"', f'base = "{HOLD}"')
                     .replace("seeds = 2", "seeds = 3"))  # fmt: skip
    out = tmp_path / "resume.parquet"
    cmd = [sys.executable, "-m", "rvops.cli", "trade", str(trade), "-o", str(out), "-q",
           "--scheduler", external_scheduler]  # fmt: skip
    env = os.environ | {"RERUN_ANALYTICS": "off"}
    proc = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE)
    try:
        _wait_for(lambda: len(_parts(out)) >= 1, "the first part file")
    finally:
        proc.kill()  # an interrupted sweep: SIGKILL, no chance to clean up
        proc.wait(30)
    done_before = len(_parts(out))
    assert 1 <= done_before < 6
    assert not out.exists()
    spec = load_trade(trade)
    with pytest.raises(ConfigError, match="--resume"):
        run_trade(spec, out, scheduler=external_scheduler)
    result = run_trade(spec, out, scheduler=external_scheduler, resume=True)
    assert result.skipped >= done_before  # finished batches were not run again
    assert result.ran == 6 - result.skipped
    assert result.tasks.height == 6
    assert result.tasks["task_id"].n_unique() == 6
    assert (result.tasks["status"] == "ok").all()
    # A resume of a finished trade runs nothing and keeps the table.
    again = run_trade(spec, out, scheduler=external_scheduler, resume=True)
    assert again.ran == 0
    assert _stable(again.tasks).equals(_stable(result.tasks))


def test_resume_refuses_parts_of_a_different_trade(tmp_path):
    spec = load_trade(SWEEP)
    out = tmp_path / "mix.parquet"
    parts = output_paths(out)[2]
    parts.mkdir()
    (parts / "manifest.json").write_text('{"fingerprint": "0000000000000000"}')
    with pytest.raises(ConfigError, match="different trade"):
        run_trade(spec, out, resume=True)


def test_a_failing_task_is_a_failed_row_not_a_crash(tmp_path, local_client):
    # Measurements starting after the end of the run: the analysis has nothing to filter.
    spec = trade_from_dict(
        {"trade": {"name": "fail", "base": str(HOLD), "seeds": 1,
                   "metrics": ["peak_pc"]},
         "sweep": {"sensor.start_s": [0.0, 700.0]}, "analysis": {"grid_points": 50}},
        source="fail.toml",
    )  # fmt: skip
    result = run_trade(spec, tmp_path / "fail.parquet", client=local_client)
    rows = {r["sensor.start_s"]: r for r in result.tasks.iter_rows(named=True)}
    assert rows[0.0]["status"] == "ok"
    assert rows[0.0]["error"] is None
    assert rows[700.0]["status"] == "failed"
    assert "MissingTopicError" in rows[700.0]["error"]
    assert rows[700.0]["peak_pc"] is None
    assert result.failed == 1
    points = result.points.sort("point_index")
    assert points["n_failed"].to_list() == [0, 1]


@pytest.mark.slow
def test_ctrl_c_stops_the_sweep_in_one_line_and_keeps_the_parts(tmp_path):
    # Ctrl-C at a terminal sends SIGINT to the whole process group: rvops and its Dask
    # workers. Only rvops may answer, in one line; the finished batches stay for --resume.
    trade = tmp_path / "ctrl_c.toml"
    trade.write_text(SWEEP.read_text().replace(f'base = "{SWEEP_BASE}"', f'base = "{HOLD}"')
                     .replace("seeds = 2", "seeds = 12"))  # fmt: skip
    out = tmp_path / "ctrl_c.parquet"
    cmd = [sys.executable, "-m", "rvops.cli", "trade", str(trade), "-o", str(out), "-q",
           "--workers", "2", "--batch-size", "1"]  # fmt: skip
    env = os.environ | {"RERUN_ANALYTICS": "off"}
    proc = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _wait_for(lambda: len(_parts(out)) >= 1, "the first part file")
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(30)
    lines = [line for line in err.splitlines() if line.strip()]
    assert proc.returncode == 130, err
    assert len(lines) == 1, err
    assert "interrupted after" in lines[0]
    assert "--resume" in lines[0]
    assert len(_parts(out)) >= 1
    assert not out.exists()


def test_the_eta_comes_from_the_measured_cost_of_finished_tasks():
    eta = TaskCostEta(todo=10, workers=2)
    assert eta.seconds_left() is None
    assert eta.text() == "ETA: measuring"
    eta.add([{"elapsed_s": 3.0}, {"elapsed_s": 5.0}, {"elapsed_s": None}])  # a failed row
    # 7 tasks left x 4 s a task / 2 workers
    assert eta.seconds_left() == pytest.approx(14.0)
    assert eta.text() == "ETA 0 min 14 s (4.0 s/task)"
