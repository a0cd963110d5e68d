"""`rvops plan` end to end: PLAN.json, PNG, scenario export, and plan -> simulate -> analyze."""

import json
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from rvops.cli import app, main

PLAN = Path(__file__).parents[2] / "pipelines" / "plans" / "breger_table1.toml"
runner = CliRunner()


def _plan(tmp_path, mode, *extra):
    out = tmp_path / f"{mode}.json"
    res = runner.invoke(app, ["plan", str(PLAN), "-o", str(out), "--mode", mode, "--quiet", *extra])
    assert res.exit_code == 0, res.output
    return json.loads(out.read_text())


def test_plan_json_png_and_scenario(tmp_path):
    png, scn = tmp_path / "p.png", tmp_path / "s.toml"
    doc = _plan(tmp_path, "passive", "--plot", str(png), "--scenario-out", str(scn))
    assert doc["mode"] == "passive"
    assert doc["solver"]["status"] == "optimal"
    assert doc["p_col"] == 0.0
    assert doc["fuel_cost_mmps"]["nominal"] > 0
    total = sum(abs(c) for m in doc["maneuvers"] for c in m["dv_ric_mps"]) * 1e3
    assert total == pytest.approx(doc["fuel_cost_mmps"]["nominal"], rel=1e-9)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    scenario = tomllib.loads(scn.read_text())
    burns = sum(abs(c) for m in scenario["maneuver"] for c in m["dv_ric_mps"]) * 1e3
    assert burns == pytest.approx(doc["fuel_cost_mmps"]["nominal"], rel=1e-6)
    assert scenario["chaser"]["position_m"] == pytest.approx(doc["initial_state_ric"][:3])


def test_bad_plan_file_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[plan]\nmean_motion_rad_s = -1\n")
    with pytest.raises(SystemExit) as exc:
        main(["plan", str(bad), "-o", str(tmp_path / "x.json")])
    assert exc.value.code == 2
    assert (
        f"rvops: error: {bad}: [plan] mean_motion_rad_s: expected a number > 0, got -1\n"
        == capsys.readouterr().err
    )


def _simulate_and_analyze(tmp_path, mode):
    scn = tmp_path / f"{mode}.toml"
    _plan(tmp_path, mode, "--scenario-out", str(scn))
    text = scn.read_text().replace("rate_hz = 0.1\n", "rate_hz = 0.004\n")  # ~1 fix per step: fast
    scn.write_text(text)
    cfg = tmp_path / "cfg.toml"
    cfg.write_text("[prediction]\ngrid_points = 100\n[recording]\nmax_arcs = 0\n")
    mcap = tmp_path / f"{mode}.mcap"
    res = runner.invoke(app, ["simulate", str(scn), "-o", str(mcap), "--quiet"])
    assert res.exit_code == 0, res.output
    rrd = tmp_path / f"{mode}.rrd"
    res = runner.invoke(
        app, ["analyze", str(mcap), "-o", str(rrd), "--config", str(cfg), "--quiet"]
    )
    assert res.exit_code == 0, res.output
    return json.loads((tmp_path / f"{mode}.summary.json").read_text())


@pytest.mark.slow
def test_safe_plan_flies_with_lower_total_collision_probability(tmp_path):
    # rvops simulate flies aborts as passive drift (no burns after a fault), so the passive mode
    # is the safe plan to compare with the fuel-optimal one
    unsafe = _simulate_and_analyze(tmp_path, "none")
    safe = _simulate_and_analyze(tmp_path, "passive")
    assert safe["total_collision_probability"] < unsafe["total_collision_probability"]


def test_the_plan_plot_draws_the_line_of_sight_cone_as_its_two_edges():
    import numpy as np

    from rvops.report.plan_plot import legend_handles, los_cone_outline

    apex, axis = np.array([0.0, 2.0, 0.0]), np.array([0.0, 1.0, 0.0])
    cone = los_cone_outline(apex, axis, np.radians(30.0), 10.0, 1, 0)  # (y, x) plane
    np.testing.assert_allclose(cone[0], [2.0, 0.0])
    for edge in cone[1:]:
        d = edge - cone[0]
        assert np.degrees(np.arctan2(abs(d[1]), d[0])) == pytest.approx(30.0)
        assert d[0] == pytest.approx(10.0)  # reaches `length` along the axis
    assert los_cone_outline(apex, np.array([0.0, 0.0, 1.0]), 0.5, 10.0, 1, 0) is None
    labels = [h.get_label() for h in legend_handles(45.0)]
    assert "docking (terminal) box" in labels
    assert "line-of-sight cone (±45°)" in labels
