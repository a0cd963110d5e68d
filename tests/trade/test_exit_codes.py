"""`rvops trade` exit codes through the CLI: 1 with one line when every task failed, 0 with a
counted warning line when only some failed; the table of rows is written in both cases."""

from __future__ import annotations

from pathlib import Path

import polars as pl
import pytest

from rvops.cli import main as cli_main

DATA = Path(__file__).parent / "data"
HOLD = Path(__file__).resolve().parents[2] / "pipelines" / "scenarios" / "small" / "vbar_hold.toml"

# sensor.start_s beyond the 600 s run: the pass has no measurement, its analysis fails.
TRADE = """[trade]
name = "exit_codes"
base = "{base}"
seeds = 1
metrics = ["peak_pc"]
[sweep]
"sensor.start_s" = {starts}
[analysis]
grid_points = 50
"""


def _trade(tmp_path, local_client, capsys, starts: str):
    path = tmp_path / "t.toml"
    path.write_text(TRADE.format(base=HOLD, starts=starts))
    out = tmp_path / "t.parquet"
    address = local_client.scheduler.address
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["trade", str(path), "-o", str(out), "-q", "--scheduler", address])
    err = capsys.readouterr().err
    return exit_info.value.code, err.splitlines(), path, out


def test_every_task_failed_is_exit_1_with_one_line(tmp_path, local_client, capsys):
    code, lines, path, out = _trade(tmp_path, local_client, capsys, "[700.0, 800.0]")
    assert code == 1
    assert len(lines) == 1, lines
    assert lines[0].startswith(
        f"rvops: error: {path}: all 2 tasks failed (first: rvops.errors.MissingTopicError"
    )
    assert "Traceback" not in lines[0]
    assert (pl.read_parquet(out)["status"] == "failed").all()


def test_some_tasks_failed_is_exit_0_with_a_counted_warning(tmp_path, local_client, capsys):
    code, lines, path, out = _trade(tmp_path, local_client, capsys, "[0.0, 700.0]")
    assert code == 0
    assert len(lines) == 1, lines
    assert lines[0].startswith(
        f"rvops: warning: {path}: 1 of 2 tasks failed (first: rvops.errors.MissingTopic"
    )
    assert sorted(pl.read_parquet(out)["status"].to_list()) == ["failed", "ok"]
