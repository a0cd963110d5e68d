"""The nightly batch keeps each pass's report figures beside its outputs: a batch run again
over the same night draws none of them and writes the same report; a pass whose outputs
changed, or whose kept figures are unreadable, is drawn again."""

from __future__ import annotations

import json
import os

import pytest

import rvops.report.build as build
from rvops.cli import main as cli_main

NIGHT = "2026-12-01"


def run_batch(cfg) -> int:
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["nightly", str(cfg), "--quiet"])
    return exit_info.value.code


def test_a_rerun_draws_only_the_passes_whose_outputs_changed(
    tmp_path, pass_files, make_site, monkeypatch
):
    cfg = make_site(tmp_path, pass_files[:2], corrupt=False)
    night = tmp_path / "recordings" / NIGHT
    assert run_batch(cfg) == 0
    kept = sorted(p.name for p in night.glob("*.figures.json"))
    assert kept == ["close.figures.json", "mid.figures.json"]
    html = (night / "report.html").read_bytes()

    drawn = []
    real = build.render_run_figures

    def counting(parquet, rrd, summary):
        drawn.append(parquet.name)
        return real(parquet, rrd, summary)

    monkeypatch.setattr(build, "render_run_figures", counting)
    # nothing new: every figure comes from beside the outputs, the same page
    assert run_batch(cfg) == 0
    assert drawn == []
    assert (night / "report.html").read_bytes() == html

    # a pass whose recording changed (here only its time stamp) and one whose kept figures
    # are damaged are drawn again, and their figures rewritten
    rrd = night / "close.rrd"
    os.utime(rrd, ns=(rrd.stat().st_atime_ns, rrd.stat().st_mtime_ns + 1_000_000_000))
    (night / "mid.figures.json").write_text('{"key": ', encoding="utf-8")
    assert run_batch(cfg) == 0
    assert sorted(drawn) == ["close.epochs.parquet", "mid.epochs.parquet"]
    assert (night / "report.html").read_bytes() == html
    for name in ("close", "mid"):
        doc = json.loads((night / f"{name}.figures.json").read_text(encoding="utf-8"))
        assert doc["key"]["files"]["rrd"][1] == (night / f"{name}.rrd").stat().st_mtime_ns
    drawn.clear()
    assert run_batch(cfg) == 0
    assert drawn == []
