"""SIGTERM to the batch mid-run, then a second run → complete outputs and
no partial files."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import polars as pl
import pytest

from rvops.atomic import TMP_MARK
from rvops.cli import main as cli_main

NIGHT = "2026-12-01"
START_TIMEOUT_S = 120.0  # the loaded 2-core CI machine can take long to spawn the first worker
POLL_S = 0.02


def _markers(night: Path) -> list[Path]:
    return sorted(p for p in night.glob("*.nightly.json") if TMP_MARK not in p.name)


@pytest.mark.slow
def test_sigterm_mid_batch_then_rerun_completes(tmp_path, pass_files, make_site):
    cfg = make_site(tmp_path, pass_files, workers=1, corrupt=False)
    night = tmp_path / "recordings" / NIGHT
    env = {**os.environ, "RERUN_ANALYTICS": "off", "MPLBACKEND": "Agg"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "rvops.cli", "nightly", str(cfg), "--quiet"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + START_TIMEOUT_S
    while not _markers(night) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(POLL_S)
    done_at_kill = len(_markers(night))
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=30)
    err = proc.stderr.read().decode()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert err.splitlines()[-1] == "rvops: terminated (SIGTERM); nothing half-written is left"
    assert 1 <= done_at_kill < len(pass_files), "the kill must land mid-batch"
    assert not (night / "report.html").exists()
    # Whatever exists under a final name is complete: readable JSON and parquet.
    for p in night.glob("*.summary.json"):
        if TMP_MARK not in p.name:
            json.loads(p.read_text())
    for p in night.glob("*.epochs.parquet"):
        if TMP_MARK not in p.name:
            pl.read_parquet(p)

    with pytest.raises(SystemExit) as exit_info:
        cli_main(["nightly", str(cfg), "--quiet"])
    assert exit_info.value.code == 0
    names = sorted(p.stem for p in pass_files)
    for name in names:
        for suffix in (".rrd", ".epochs.parquet", ".summary.json", ".nightly.json"):
            assert (night / f"{name}{suffix}").is_file(), f"{name}{suffix} missing"
    leftovers = [p.name for p in tmp_path.rglob(f"*{TMP_MARK}*")]
    assert leftovers == []
    report = json.loads((night / "report.json").read_text())
    assert sorted(r["name"] for r in report["runs"]) == names
    history = pl.read_parquet(tmp_path / "recordings" / "history.parquet")
    assert sorted(history["name"].to_list()) == names
