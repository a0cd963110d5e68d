"""``rvops nightly``: the batch over three simulated passes and
one corrupt file, its idempotence, re-analysis on a changed config, and the report's numbers."""

from __future__ import annotations

import json
import os
from html.parser import HTMLParser
from pathlib import Path

import polars as pl
import pytest
from scipy.stats import chi2

from rvops.cli import main as cli_main
from rvops.nightly.config import load_nightly_config
from rvops.nightly.lock import batch_lock
from rvops.safety.states import severity_rank

NIGHT = "2026-12-01"
# Fields of summary.json the report shows; compared for exact equality (same JSON floats).
SHOWN = (
    "run_id",
    "scenario",
    "model",
    "epochs",
    "total_collision_probability",
    "total_collision_probability_formulas",
    "peak_pc",
    "peak_pc_time_s",
    "time_on_collision_trajectory_s",
    "first_warning_time_s",
    "abort_time_s",
    "captured_time_s",
    "final_state",
)
NIS_DOF = 3  # 3D position fixes
NIS_INTERVAL = 0.95


def run_cli(*args: str) -> int:
    with pytest.raises(SystemExit) as exit_info:
        cli_main(["nightly", *args, "--quiet"])
    return exit_info.value.code


class _Cells(HTMLParser):
    """Collects data-value attributes per summary-table row (data-run)."""

    def __init__(self):
        super().__init__()
        self.rows: dict[str, list] = {}
        self._run = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "tr" and "data-run" in a:
            self._run = a["data-run"]
            self.rows[self._run] = []
        elif tag == "td" and "data-value" in a and self._run is not None:
            v = a["data-value"]
            self.rows[self._run].append(json.loads(v) if v else None)

    def handle_endtag(self, tag):
        if tag == "tr":
            self._run = None


def outputs(night: Path) -> dict[str, float]:
    return {p.name: p.stat().st_mtime_ns for p in sorted(night.glob("*.summary.json"))}


def check_report_numbers(night: Path) -> None:
    """The report's numbers (sidecar and HTML data-value cells) equal the runs' summaries."""
    report = json.loads((night / "report.json").read_text())
    cells = _Cells()
    cells.feed((night / "report.html").read_text())
    for row in report["runs"]:
        summary = json.loads((night / f"{row['name']}.summary.json").read_text())
        for key in SHOWN:
            assert row[key] == summary[key], (row["name"], key)
        assert row["worst_state"] == summary["worst_state"]
        assert row["nav_degraded_time_s"] == summary["nav_degraded_time_s"]
        # The HTML table carries the same raw values: epochs, Goggin total, Breger eq. 21 total,
        # peak Pc, its time, time on collision trajectory, first WARNING, ABORT, CAPTURED,
        # time NAV_DEGRADED, NIS.
        html_values = cells.rows[row["name"]]
        f = summary["total_collision_probability_formulas"]
        expected = [
            summary["epochs"],
            summary["total_collision_probability"],
            f["breger_eq21_exact"],
            summary["peak_pc"],
            summary["peak_pc_time_s"],
            summary["time_on_collision_trajectory_s"],
            summary["first_warning_time_s"],
            summary["abort_time_s"],
            summary["captured_time_s"],
            summary["nav_degraded_time_s"],
        ]
        assert html_values[:-1] == expected
        # Filter consistency, recomputed here from the epoch table with scipy's chi2 quantiles.
        nis = (
            pl.read_parquet(night / f"{row['name']}.epochs.parquet")["nis"].drop_nans().drop_nulls()
        )
        lo, hi = chi2.ppf([(1 - NIS_INTERVAL) / 2, (1 + NIS_INTERVAL) / 2], NIS_DOF)
        fraction = float(((nis >= lo) & (nis <= hi)).mean())
        assert row["nis_fraction_inside"] == pytest.approx(fraction, rel=1e-12)
        assert html_values[-1] == pytest.approx(fraction, rel=1e-12)
        assert row["view_command"] == f"rvops view {night / (row['name'] + '.rrd')}"
    # Sorted by risk: worst state first (rvops.safety.states.SEVERITY), then total probability.
    order = [
        (severity_rank(r["worst_state"]), r["total_collision_probability"]) for r in report["runs"]
    ]
    assert order == sorted(order, reverse=True), "summary table must be sorted by risk"
    totals = [r["total_collision_probability"] for r in report["runs"]]
    assert report["header"]["worst_total_collision_probability"] == max(totals)


@pytest.mark.slow
def test_batch_failures_idempotence_and_config_change(tmp_path, pass_files, make_site):
    """One site, three batches (a single test so the sequence holds under pytest-xdist)."""
    cfg = make_site(tmp_path, pass_files[:3])
    night = tmp_path / "recordings" / NIGHT
    history_path = tmp_path / "recordings" / "history.parquet"

    # 1. Three passes analysed, the corrupt file listed under failures, exit code 1.
    assert run_cli(str(cfg)) == 1
    assert sorted(outputs(night)) == ["close.summary.json", "far.summary.json", "mid.summary.json"]
    report = json.loads((night / "report.json").read_text())
    assert report["header"]["passes"] == 3
    assert report["header"]["failures"] == 1
    (failure,) = report["failures"]
    assert failure["file"].endswith("corrupt.mcap")
    assert "corrupt.mcap" in failure["error"]
    assert "\n" not in failure["error"]
    assert "corrupt.mcap" in (night / "report.html").read_text()
    assert sorted(pl.read_parquet(history_path)["name"].to_list()) == ["close", "far", "mid"]
    check_report_numbers(night)

    # 2. Second run: nothing analysed, byte-identical report, history unchanged. Touching a pass
    #    (new mtime, same bytes) is not a change: keys are content hashes.
    before = outputs(night)
    html = (night / "report.html").read_bytes()
    sidecar = (night / "report.json").read_bytes()
    history = history_path.read_bytes()
    os.utime(tmp_path / "incoming" / "mid.mcap")
    assert run_cli(str(cfg)) == 1  # the corrupt file is still there, still failing
    assert outputs(night) == before  # nothing re-analysed (summaries not rewritten)
    assert (night / "report.html").read_bytes() == html
    assert (night / "report.json").read_bytes() == sidecar
    assert history_path.read_bytes() == history

    # 3. A changed analysis setting re-analyses every pass under new keys.
    first = {p.name: json.loads(p.read_text())["key"] for p in night.glob("*.nightly.json")}
    cfg.write_text(cfg.read_text().replace("grid_points = 20", "grid_points = 21"))
    assert run_cli(str(cfg)) == 1
    after = outputs(night)
    assert sorted(after) == sorted(before)
    assert all(after[k] != before[k] for k in before), "every pass must be re-analysed"
    second = {p.name: json.loads(p.read_text())["key"] for p in night.glob("*.nightly.json")}
    assert all(first[k] != second[k] for k in first)
    for p in night.glob("*.summary.json"):
        assert json.loads(p.read_text())["config"]["grid_points"] == 21
    assert pl.read_parquet(history_path).height == 6  # two analyses of three passes
    check_report_numbers(night)


def test_second_batch_while_one_runs_raises_lock_error(tmp_path, pass_files, make_site):
    cfg_path = make_site(tmp_path, pass_files[:1], corrupt=False)
    cfg = load_nightly_config(cfg_path)
    with batch_lock(cfg.lock_path):
        from rvops.errors import LockError
        from rvops.nightly.batch import run_nightly

        with pytest.raises(LockError, match=r"another rvops nightly is running \(pid \d+\)"):
            run_nightly(cfg)
    assert not (cfg.night_dir / "report.html").exists()
