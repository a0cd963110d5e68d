"""Fixtures for the nightly tests: short, cheap CW passes simulated from scenario TOMLs.

Each pass is 150 s of a V-bar approach at 0.1 Hz (16 epochs) with one radial hop, under
Breger's n = 0.001 rad/s (docs/scenario-format.md); the analysis uses a coarse 20-point
horizon grid so the whole batch costs seconds. The physics is tested elsewhere: these passes
only have to be valid, different from each other and quick.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from rvops.sim.scenario import load_scenario
from rvops.sim.simulate import simulate, write_run

SCENARIO = """
[run]
name = "{name}"
seed = {seed}
model = "cw"
end = "duration"
duration_s = 150.0

[chief]
body = "earth"
mean_motion_rad_s = 0.001

[chaser]
type = "ric"
position_m = [0.0, {y0}, 0.0]

[sensor]
rate_hz = 0.1
sigma_m = 0.1

[safety]
hardbody_radius_m = 2.0
p_fault_per_observation = 0.001

[[phase]]
name = "wait"
type = "hold"
duration_s = 20.0

[[phase]]
name = "hop"
type = "radial_hop"
to_m = {y1}
"""

# (name, seed, start in-track m, hop target m): three passes at different risk.
PASSES = (
    ("close", 1, 8.0, 0.0),
    ("mid", 2, 20.0, 5.0),
    ("far", 3, 60.0, 40.0),
    ("extra", 4, 30.0, 10.0),
)

NIGHTLY = """
[nightly]
incoming = "incoming"
output = "recordings"
history = "recordings/history.parquet"
workers = {workers}
date = "2026-12-01"

[analysis]
model = "simplified"

[analysis.prediction]
grid_points = {grid_points}
"""


def write_passes(folder: Path, count: int) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for name, seed, y0, y1 in PASSES[:count]:
        toml = folder / f"{name}.toml"
        toml.write_text(SCENARIO.format(name=name, seed=seed, y0=y0, y1=y1), encoding="utf-8")
        mcap = folder / f"{name}.mcap"
        write_run(simulate(load_scenario(toml)), mcap)
        toml.unlink()
        out.append(mcap)
    return out


@pytest.fixture(scope="session")
def pass_files(tmp_path_factory) -> list[Path]:
    """Four simulated passes, made once per session (copy them, do not modify)."""
    return write_passes(tmp_path_factory.mktemp("passes"), 4)


def write_site(
    root: Path, passes: list[Path], workers: int = 2, grid_points: int = 20, corrupt: bool = True
) -> Path:
    """A nightly site in ``root``: incoming/ with the passes (and a corrupt file), nightly.toml."""
    incoming = root / "incoming"
    incoming.mkdir(parents=True)
    for p in passes:
        shutil.copy(p, incoming / p.name)
    if corrupt:
        # Not an MCAP: starts with text instead of the magic bytes.
        (incoming / "corrupt.mcap").write_bytes(b"this is not an mcap file\n" * 40)
    cfg = root / "nightly.toml"
    cfg.write_text(NIGHTLY.format(workers=workers, grid_points=grid_points), encoding="utf-8")
    return cfg


@pytest.fixture
def make_site():
    """``make_site(root, passes, workers=2, grid_points=20, corrupt=True)`` -> nightly.toml."""
    return write_site
