"""Dask clusters for the trade tests: a real LocalCluster (2 worker processes) and a separately
started ``dask scheduler`` + ``dask worker`` on 127.0.0.1, both started and stopped here with
timeouts. Module-scoped: cluster start-up is most of the Dask layer's test cost."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"
START_TIMEOUT_S = 90.0  # the machine is shared: process start-up can take tens of seconds
STOP_TIMEOUT_S = 20.0


@pytest.fixture(scope="session")
def local_client():
    from dask.distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",  # a free port: 8787 may be taken
            silence_logs=40,
        ) as cluster,
        Client(cluster, timeout="60s") as client,
    ):  # fmt: skip
        client.wait_for_workers(2, timeout=START_TIMEOUT_S)
        yield client


def _dask_cli() -> str:
    return str(Path(sys.executable).with_name("dask"))


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(STOP_TIMEOUT_S)


@pytest.fixture(scope="session")
def external_scheduler(tmp_path_factory):
    """Address tcp://127.0.0.1:PORT of a `dask scheduler` with one `dask worker` (2 procs)."""
    from dask.distributed import Client

    folder = tmp_path_factory.mktemp("dask")
    scheduler_file = folder / "scheduler.json"
    env = os.environ | {"RERUN_ANALYTICS": "off", "MPLBACKEND": "Agg"}
    logs = [open(folder / name, "w") for name in ("scheduler.log", "worker.log")]  # noqa: SIM115
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                [
                    _dask_cli(),
                    "scheduler",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    "0",
                    "--no-dashboard",
                    "--scheduler-file",
                    str(scheduler_file),
                ],
                stdout=logs[0],
                stderr=subprocess.STDOUT,
                env=env,
            )  # fmt: skip
        )
        deadline = time.monotonic() + START_TIMEOUT_S
        while not scheduler_file.exists():
            if time.monotonic() > deadline or procs[0].poll() is not None:
                raise RuntimeError(
                    f"dask scheduler did not start: {(folder / 'scheduler.log').read_text()}"
                )
            time.sleep(0.2)
        address = json.loads(scheduler_file.read_text())["address"]
        procs.append(
            subprocess.Popen(
                [
                    _dask_cli(),
                    "worker",
                    address,
                    "--nworkers",
                    "2",
                    "--nthreads",
                    "1",
                    "--no-dashboard",
                    "--host",
                    "127.0.0.1",
                ],
                stdout=logs[1],
                stderr=subprocess.STDOUT,
                env=env,
            )  # fmt: skip
        )
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=START_TIMEOUT_S)
        yield address
    finally:
        for proc in reversed(procs):
            _stop(proc)
        for log in logs:
            log.close()
