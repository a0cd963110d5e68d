"""A folder of analysed runs for the report tests: two short simulated CW passes analysed in
process (rvops.replay.analyze), a failures.json and a two-night history table."""

from __future__ import annotations

import json
from pathlib import Path

import polars as pl
import pytest

from rvops.replay.analyze import analyze_run, write_outputs
from rvops.replay.config import AnalysisConfig
from rvops.replay.options import AnalysisOptions
from rvops.report.history_table import SCHEMA
from rvops.sim.scenario import load_scenario
from rvops.sim.simulate import simulate, write_run

SCENARIO = """
[run]
name = "{name}"
seed = 1
model = "cw"
end = "duration"
duration_s = 150.0

[chief]
body = "earth"
mean_motion_rad_s = 0.001

[chaser]
type = "ric"
position_m = [{x0}, {y0}, 1.0]
velocity_mps = [0.0, 0.0, 0.001]

[sensor]
rate_hz = 0.1
sigma_m = 0.1

[safety]
hardbody_radius_m = 2.0
p_fault_per_observation = 0.001

[[phase]]
name = "wait"
type = "hold"
duration_s = 150.0
"""
PASSES = (("near", 0.5, 6.0), ("far", 0.0, 40.0))
FAST = AnalysisConfig(grid_points=20)  # coarse horizon grid: seconds, not minutes

# History rows (date, input, analysed_utc, total, peak): "p1" is analysed twice on 2026-11-30
# (a config change); the trend must keep the later analysis only.
HISTORY = (
    ("2026-11-30", "p1", "2026-11-30T01:00:00+00:00", 1e-6, 1e-3),
    ("2026-11-30", "p1", "2026-11-30T02:00:00+00:00", 2e-6, 5e-4),
    ("2026-11-30", "p2", "2026-11-30T01:00:00+00:00", 4e-7, 2e-4),
    ("2026-12-01", "p3", "2026-12-01T01:00:00+00:00", 3e-2, 0.5),
)


def analysed_folder(folder: Path) -> tuple[Path, dict]:
    """Simulate and analyse the passes into ``folder``; returns (folder, name -> AnalysisResult)."""
    folder.mkdir(parents=True, exist_ok=True)
    results = {}
    for name, x0, y0 in PASSES:
        toml = folder / f"{name}.toml"
        toml.write_text(SCENARIO.format(name=name, x0=x0, y0=y0), encoding="utf-8")
        mcap = folder / f"{name}.mcap"
        write_run(simulate(load_scenario(toml)), mcap)
        result = analyze_run(mcap, AnalysisOptions(config=FAST))
        write_outputs(result, folder / f"{name}.rrd")
        results[name] = result
    failures = {
        "date": "2026-12-01",
        "failures": [{"file": "/in/bad.mcap", "error": "/in/bad.mcap: not an MCAP file"}],
    }
    (folder / "failures.json").write_text(json.dumps(failures))
    rows = []
    for i, (date, sha, when, total, peak) in enumerate(HISTORY):
        row = dict.fromkeys(SCHEMA)
        row.update(
            date=date,
            key=f"k{i}",
            name=sha,
            input_sha256=sha,
            analysed_utc=when,
            total_collision_probability=total,
            peak_pc=peak,
        )
        rows.append(row)
    pl.DataFrame(rows, schema=SCHEMA).write_parquet(folder / "history.parquet")
    return folder, results


@pytest.fixture(scope="session")
def analysed(tmp_path_factory):
    return analysed_folder(tmp_path_factory.mktemp("night") / "2026-12-01")
