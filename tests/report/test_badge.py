"""The nightly report badges a pass with its worst state and sorts by it: a pass with aborts
or NAV_DEGRADED is never badged NOMINAL, also for a summary without a ``worst_state`` field."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from rvops.replay.analyze import write_outputs
from rvops.report.build import build_report
from rvops.report.collect import badge_state
from tests.replay.conftest import synthetic_result


def _pass(kind: str):
    r = synthetic_result(n=120, truth=False)
    e = r.epochs
    e.state[:] = "NOMINAL"
    if kind == "aborted":
        e.state[60:63] = ["WARNING", "WARNING", "ABORT"]
    elif kind == "degraded":
        e.state[20:30] = "NAV_DEGRADED"
        e.navigation.reasons[20:30] = 2
        r.aborts = []
    else:
        r.aborts = []
        r.totals = {k: 0.5 for k in r.totals}  # the riskiest total of the three
    r.run_id = kind
    return r


@pytest.fixture(scope="module")
def night(tmp_path_factory):
    folder = tmp_path_factory.mktemp("2026-12-02")
    for kind in ("calm", "aborted", "degraded"):
        write_outputs(_pass(kind), folder / f"{kind}.rrd")
    data = build_report(folder, folder / "report.html")
    return folder, data


def test_badge_is_the_worst_state_and_the_sort_puts_it_first(night):
    folder, data = night
    rows = {r["name"]: r for r in data["runs"]}
    assert {n: r["final_state"] for n, r in rows.items()} == dict.fromkeys(rows, "NOMINAL")
    assert rows["aborted"]["worst_state"] == "ABORT"
    assert rows["degraded"]["worst_state"] == "NAV_DEGRADED"
    assert rows["aborted"]["abort_recommendations"] == 1
    assert [r["name"] for r in data["runs"]] == ["aborted", "degraded", "calm"]
    html = (folder / "report.html").read_text()
    badges = re.findall(r'<tr data-run="(\w+)"><td>.*?<td><span class="state (\w+)">', html)
    assert dict(badges) == {"aborted": "ABORT", "degraded": "NAV_DEGRADED", "calm": "NOMINAL"}


@pytest.mark.parametrize(
    ("summary", "badge"),
    [
        ({"final_state": "NOMINAL", "abort_recommendations": [{"t_s": 1.0}]}, "ABORT"),
        ({"final_state": "CAPTURED", "abort_time_s": 50.0}, "ABORT"),
        ({"final_state": "NOMINAL", "first_warning_time_s": 5.0}, "WARNING"),
        ({"final_state": "NOMINAL", "worst_state": "NAV_DEGRADED"}, "NAV_DEGRADED"),
        ({"final_state": "NOMINAL"}, "NOMINAL"),
    ],
)
def test_summaries_without_worst_state_are_never_badged_below_what_they_show(summary, badge):
    assert badge_state(summary) == badge


def test_an_old_summary_with_aborts_is_badged_abort_in_the_report(night, tmp_path):
    folder, _ = night
    for f in folder.glob("aborted.*"):
        (tmp_path / f.name).write_bytes(f.read_bytes())
    path = tmp_path / "aborted.summary.json"
    s = json.loads(path.read_text())
    for key in ("worst_state", "abort_recommendation_count", "time_in_state_s"):
        s.pop(key)
    path.write_text(json.dumps(s))
    data = build_report(tmp_path, tmp_path / "r.html")
    assert data["runs"][0]["worst_state"] == "ABORT"
    assert np.isfinite(data["runs"][0]["total_collision_probability"])


def test_a_pass_that_never_armed_is_marked_as_no_verdict(tmp_path):
    folder = tmp_path / "2026-12-03"
    folder.mkdir()
    for kind in ("calm", "unarmed"):
        r = _pass("calm")
        r.run_id = kind
        if kind == "unarmed":
            r.epochs.armed[:] = False  # a pass shorter than the monitor's arming time
        write_outputs(r, folder / f"{kind}.rrd")
    data = build_report(folder, folder / "report.html")
    rows = {r["name"]: r for r in data["runs"]}
    assert rows["unarmed"]["armed_time_s"] == 0.0
    assert rows["calm"]["armed_time_s"] > 0.0
    html = (folder / "report.html").read_text()
    marked = re.findall(
        r'<tr data-run="(\w+)">(?:(?!</tr>).)*never armed: no collision verdict', html
    )
    assert marked == ["unarmed"]
