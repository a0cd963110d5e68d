"""No command writes over its own input: every ``-o`` (and the default output names) is
compared with the inputs by resolved path and by inode (hard links, symlinks). The command
exits 2 with one line before any work, and the input is unchanged."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from tests._support import passes
from tests._support.cli import assert_one_line_error, run_cli

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "pipelines" / "scenarios" / "safety_circle_hold.toml"
PLAN = REPO / "pipelines" / "plans" / "breger_table1.toml"


@pytest.fixture(scope="module")
def analysed(tmp_path_factory):
    """A pass, its config, and its analysed output set in one folder."""
    folder = tmp_path_factory.mktemp("analysed")
    mcap = passes.write_pass(folder / "run.mcap", n=12)
    cfg = passes.fast_config(folder)
    assert run_cli(["analyze", mcap, "-q", "--config", cfg]).code == 0
    return folder, mcap, cfg


def assert_refused(run, victim: Path, before: bytes) -> None:
    assert_one_line_error(run, "would overwrite the input", exit_code=2)
    assert victim.read_bytes() == before, f"{victim} changed"


def test_an_mcap_named_like_a_recording_is_not_overwritten_by_the_default_output(
    tmp_path, analysed
):
    _, mcap, cfg = analysed
    p = tmp_path / "p.rrd"
    shutil.copy(mcap, p)
    before = p.read_bytes()
    run = run_cli(["analyze", p, "-q", "--config", cfg])
    assert_refused(run, p, before)
    assert sorted(q.name for q in tmp_path.iterdir()) == ["p.rrd"]


@pytest.mark.parametrize("link", ["hard", "symbolic"])
def test_analyze_output_through_a_link_to_the_input(tmp_path, analysed, link):
    _, mcap, cfg = analysed
    src = tmp_path / "in.mcap"
    shutil.copy(mcap, src)
    out = tmp_path / "out.rrd"
    (os.link if link == "hard" else os.symlink)(src, out)
    before = src.read_bytes()
    assert_refused(run_cli(["analyze", src, "-q", "--config", cfg, "-o", out]), src, before)


def test_simulate_onto_its_scenario(tmp_path):
    s = tmp_path / "S.toml"
    shutil.copy(SCENARIO, s)
    before = s.read_bytes()
    assert_refused(run_cli(["simulate", s, "-o", s, "-q"]), s, before)


@pytest.mark.parametrize("flag", ["-o", "--scenario-out", "--plot"])
def test_plan_onto_its_plan_file(tmp_path, flag):
    p = tmp_path / "P.toml"
    shutil.copy(PLAN, p)
    before = p.read_bytes()
    args = ["plan", p, "-q", "-o", tmp_path / "plan.json"]
    args = [*args, flag, p] if flag != "-o" else ["plan", p, "-q", "-o", p]
    assert_refused(run_cli(args), p, before)


def test_trade_onto_its_base_scenario_through_a_hard_link(tmp_path):
    base = tmp_path / "S.toml"
    shutil.copy(SCENARIO, base)
    trade = tmp_path / "T.toml"
    trade.write_text('[trade]\nbase = "S.toml"\nseeds = 1\n[sweep]\n"sensor.sigma_m" = [0.1]\n')
    os.link(base, tmp_path / "out.parquet")  # OUT.parquet is the base scenario's inode
    before = base.read_bytes()
    run = run_cli(["trade", trade, "-o", tmp_path / "out.parquet", "-q"])
    assert_refused(run, base, before)


def test_report_onto_a_summary_it_reads(tmp_path, analysed):
    folder, _, _ = analysed
    report_dir = tmp_path / "runs"
    shutil.copytree(folder, report_dir)
    summary = report_dir / "run.summary.json"
    before = summary.read_bytes()
    # -o run.summary.json: the HTML and its .json sidecar would both be that file
    assert_refused(run_cli(["report", report_dir, "-o", summary]), summary, before)


def test_view_screenshot_onto_the_recording(tmp_path, analysed):
    folder, _, _ = analysed
    rrd = tmp_path / "run.rrd"
    shutil.copy(folder / "run.rrd", rrd)
    before = rrd.read_bytes()
    assert_refused(run_cli(["view", rrd, "--screenshot", rrd]), rrd, before)


def test_a_path_that_is_not_utf8_is_one_line_before_any_work(tmp_path, analysed):
    _, mcap, cfg = analysed
    odd = Path(os.fsdecode(bytes(tmp_path) + b"/r\xfeun.mcap"))
    shutil.copy(mcap, odd)
    for args, shown, code in (
        ([odd], f"{tmp_path}/r\\xfeun.mcap: the path is not valid UTF-8", 1),
        ([mcap, "-o", Path(os.fsdecode(bytes(tmp_path) + b"/o\xff.rrd"))],
         f"{tmp_path}/o\\xff.rrd: the path is not valid UTF-8", 2),
    ):  # fmt: skip
        run = run_cli(["analyze", *args, "-q", "--config", cfg])
        assert_one_line_error(run, shown, exit_code=code)
    assert sorted(os.listdir(tmp_path)) == [os.fsdecode(b"r\xfeun.mcap")]
