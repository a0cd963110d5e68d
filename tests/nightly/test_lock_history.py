"""The batch lock (fcntl.flock) and the history table's atomic, de-duplicated append."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import polars as pl
import pytest

from rvops.atomic import TMP_MARK
from rvops.errors import InputError, LockError
from rvops.nightly.history import append_history
from rvops.nightly.lock import batch_lock
from rvops.report.history_table import SCHEMA, read_history
from tests._support.cli import run_cli

HOLDER_START_TIMEOUT_S = 60.0


def test_lock_is_exclusive_and_released_on_exit(tmp_path):
    lock = tmp_path / "x.lock"
    held = rf"{lock}: another rvops nightly is running \(pid {os.getpid()}\)"
    with batch_lock(lock), pytest.raises(LockError, match=held), batch_lock(lock):
        pass
    with batch_lock(lock):  # released: can be taken again
        pass


def test_lock_of_a_killed_holder_is_free(tmp_path):
    lock = tmp_path / "x.lock"
    code = (
        "import sys, time, pathlib\n"
        "from rvops.nightly.lock import batch_lock\n"
        f"with batch_lock(pathlib.Path({str(lock)!r})):\n"
        "    print('held', flush=True)\n"
        "    time.sleep(600)\n"
    )
    holder = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(LockError, match=rf"pid {holder.pid}"), batch_lock(lock):
            pass
    finally:
        holder.send_signal(signal.SIGKILL)
        holder.wait(timeout=30)
    deadline = time.monotonic() + HOLDER_START_TIMEOUT_S
    while True:  # the kernel drops a dead process's flock at once; retry only for safety
        try:
            with batch_lock(lock):
                break
        except LockError:
            assert time.monotonic() < deadline
            time.sleep(0.05)


def _row(key: str, total: float) -> dict:
    row = dict.fromkeys(SCHEMA)
    row.update(
        date="2026-12-01",
        key=key,
        name=key,
        input_sha256=key,
        analysed_utc="t",
        total_collision_probability=total,
        epochs=3,
    )
    return row


def test_history_appends_new_keys_only_and_leaves_no_temporaries(tmp_path):
    path = tmp_path / "history.parquet"
    assert append_history(path, [_row("a", 1e-5), _row("b", 2e-3)]) == 2
    assert append_history(path, [_row("b", 9.0), _row("c", 0.0)]) == 1
    table = pl.read_parquet(path)
    assert table["key"].to_list() == ["a", "b", "c"]
    assert table["total_collision_probability"].to_list() == [1e-5, 2e-3, 0.0]
    assert table.schema == pl.Schema(SCHEMA)
    assert append_history(path, [_row("a", 1.0)]) == 0
    assert [p.name for p in tmp_path.iterdir() if TMP_MARK in p.name] == []


def test_a_history_of_an_older_rvops_is_read_with_its_missing_columns_null(tmp_path):
    path = tmp_path / "history.parquet"
    old = {k: v for k, v in _row("a", 1e-5).items() if k not in ("worst_state", "peak_pc")}
    pl.DataFrame([old | {"a_column_since_dropped": 1}]).write_parquet(path)
    table = read_history(path)
    assert table.schema == pl.Schema(SCHEMA)
    assert table["worst_state"].to_list() == [None]
    assert table["total_collision_probability"].to_list() == [1e-5]


@pytest.mark.parametrize(
    "write",
    [
        lambda p: p.write_bytes(b"PAR1 not a parquet file"),
        lambda p: pl.DataFrame({"total_collision_probability": ["high"]}).write_parquet(p),
    ],
)
def test_a_damaged_history_is_one_input_error_for_the_nightly_and_the_report(tmp_path, write):
    """Its columns were used unchecked: a table of other types ended in a polars traceback."""
    path = tmp_path / "history.parquet"
    write(path)
    with pytest.raises(InputError, match=r"history\.parquet: unreadable history table"):
        read_history(path)
    with pytest.raises(InputError, match=r"history\.parquet: unreadable history table"):
        append_history(path, [_row("b", 1e-3)])
    run = run_cli(["report", tmp_path, "-o", tmp_path / "r.html", "--history", path])
    assert run.code == 1, run.err
    assert len(run.err_lines) == 1, run.err
    assert run.err_lines[0].startswith(f"rvops: error: {path}: unreadable history table ("), run.err
