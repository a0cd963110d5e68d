"""A free drift onto the target at 1 m/s, simulated and analysed end to end: the crossing
(~2 s inside the 1 m sphere) falls between the prediction grid's points (7.3 s apart on the
Mars revolution). Counted only at the grid points, the first 89 of its 150 epochs were
NOMINAL and the total risk was 3.6e-3; the crossing between points makes every epoch an
alarm."""

from __future__ import annotations

import json

from tests._support.cli import run_cli_clean

SCENARIO = """[run]
name = "flyby"
model = "cw"
seed = 0
duration_s = 300.0

[chief]
body = "mars"
altitude_m = 479000.0

[chaser]
type = "ric"
# the HCW state whose free drift passes through the target at t = 150.3 s, at 1 m/s along -y
position_m = [-19.35274, 148.635525, 0.0]
velocity_mps = [0.257165, -0.966795, 0.0]

[sensor]
rate_hz = 1.0
sigma_m = 0.05

[safety]
hardbody_radius_m = 1.0
p_fault_per_observation = 1e-4

[[phase]]
name = "drift"
type = "hold"
duration_s = 300.0
"""


def test_a_collision_course_crossing_between_grid_points_is_never_nominal(tmp_path):
    scenario, mcap = tmp_path / "flyby.toml", tmp_path / "flyby.mcap"
    scenario.write_text(SCENARIO)
    assert run_cli_clean(["simulate", scenario, "-o", mcap, "-q"]).code == 0
    config = tmp_path / "arm.toml"
    config.write_text("[monitor]\narm_after_revs = 0.0\n")  # armed from the first fix
    out = tmp_path / "out" / "flyby.rrd"
    run = run_cli_clean(["analyze", mcap, "--config", config, "-o", out, "-q"])
    assert run.code == 0, run.err
    s = json.loads(out.with_name("flyby.summary.json").read_text())
    time_in = s["time_in_state_s"]
    assert "NOMINAL" not in time_in
    assert time_in["ABORT"] >= 140.0
    assert s["worst_state"] == "ABORT"
    assert s["total_collision_probability"] > 0.01
