"""``rvops trade --resume`` over an earlier run's files that are damaged or not its own: one
line naming the file, before any task runs (no Dask cluster is started)."""

from __future__ import annotations

import pytest

from rvops.errors import ConfigError
from rvops.trade.runner import MANIFEST, output_paths, run_trade
from rvops.trade.spec import load_trade
from rvops.trade.table import empty_frame, write_parquet
from tests._support.cli import assert_one_line_error, run_cli_clean
from tests.trade.test_runner import SWEEP

PART = "part-000000-0123abcd.parquet"


def parts_of(tmp_path, spec):
    """An interrupted sweep's folder: its manifest and one (empty) part of this trade."""
    out = tmp_path / "t.parquet"
    parts = output_paths(out)[2]
    parts.mkdir()
    (parts / MANIFEST).write_text(f'{{"fingerprint": "{spec.fingerprint()}"}}\n')
    write_parquet(empty_frame(spec), parts / PART, spec.fingerprint())
    return out, parts


def _flip_middle_byte(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "damage, match",
    [
        # each was a traceback (JSONDecodeError, polars ComputeError, ValueError of int())
        (lambda p, spec: (p / MANIFEST).write_text("{not json"),
         r"t.parts/manifest.json: unreadable \(Expecting property name"),
        (lambda p, spec: _flip_middle_byte(p / PART),
         rf"t.parts/{PART}: not a readable part file \("),
        (lambda p, spec: (p / PART).write_bytes(b"PAR1"),
         rf"t.parts/{PART}: not a readable part file \("),
        (lambda p, spec: (p / PART).rename(p / "part-copy-0123abcd.parquet"),
         r"t.parts/part-copy-0123abcd.parquet: not a part file of rvops trade"),
        # a part of a trade with another analysis: its task ids (point and seed) are this
        # trade's, and its rows were taken as done
        (lambda p, spec: write_parquet(empty_frame(spec), p / PART, "0" * 16),
         rf"t.parts/{PART}: a part file of a different trade"),
    ],
)  # fmt: skip
def test_damaged_or_foreign_parts_stop_the_resume_in_one_line(tmp_path, damage, match):
    spec = load_trade(SWEEP)
    out, parts = parts_of(tmp_path, spec)
    damage(parts, spec)
    with pytest.raises(ConfigError, match=match):
        run_trade(spec, out, resume=True)
    assert not out.exists()


def test_a_damaged_finished_table_stops_the_resume_in_one_line(tmp_path):
    spec = load_trade(SWEEP)
    out = tmp_path / "t.parquet"
    write_parquet(empty_frame(spec), out, spec.fingerprint())
    _flip_middle_byte(out)
    run = run_cli_clean(["trade", SWEEP, "-o", out, "--resume", "-q"])
    assert_one_line_error(run, f"{out}: not a readable trade table (", exit_code=2)
