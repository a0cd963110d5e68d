"""End to end on Posch's LEO far-range e/i spiral (Posch et al., sec. 5.1-5.4).

``rvops simulate pipelines/scenarios/leo_far_range_ei_spiral.toml`` writes the pass (LEO
~400 km, ~85 deg, J2 + drag, servicer spiralling in from ~10 km behind); ``rvops analyze`` with
Posch's settings (8-orbit horizon, warning threshold 1e-5, 3 consecutive warnings, 3-sigma
ellipsoid k = 14.157) replays it. Sec. 5.3: early on the ellipsoid test hits while Pc stays
far below the threshold (CAUTION, no WARNING; Posch's max Pc ~ 8e-7). Sec. 5.4: when the
separation shrinks both tests fail: WARNING, then ABORT after n warnings, and an abort
manoeuvre is recommended and logged.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from rvops.cli import main as cli_main
from tests._support import rrd_read

SCENARIO = (
    Path(__file__).resolve().parents[2] / "pipelines" / "scenarios" / "leo_far_range_ei_spiral.toml"
)
ANALYSIS_CONFIG = """
[prediction]
horizon_revs = 8          # Posch sec. 3: 8 predicted orbits
grid_points = 500       # 8 revs / 500 = 89 s steps (1/60 of an orbit); fewer points than Posch for test time
horizon_nc = false        # Posch's verdicts read the max Pc; the horizon Nc is tested in test_analyze_horizon.py
[monitor]
warning_threshold = 1e-5  # Posch sec. 4.3
consecutive_warnings = 3
ellipsoid_k = 14.157      # Posch sec. 4.2
[filter]                  # the scenario's far-range velocity prior (see its [onboard] table)
initial_velocity_sigma_mps = 1.0
"""
MODEL = "simplified"
THRESHOLD = 1e-5
# "Early on": the first third of the pass (Posch's ellipsoid case is at t = 1200 s of 18000 s).
EARLY_FRACTION = 1.0 / 3.0


def _simulate_and_analyze(scenario: Path, mcap: Path) -> None:
    cfg = mcap.parent / "posch.toml"
    cfg.write_text(ANALYSIS_CONFIG)
    for args in (
        ["simulate", str(scenario), "-o", str(mcap), "--quiet"],
        ["analyze", str(mcap), "--model", MODEL, "--config", str(cfg), "--quiet"],
    ):
        code = 0
        try:
            cli_main(args)
        except SystemExit as exc:
            code = exc.code or 0
        assert code == 0, f"rvops {' '.join(args)} exited {code}"


@pytest.fixture(scope="module")
def posch(tmp_path_factory):
    folder = tmp_path_factory.mktemp("posch")
    _simulate_and_analyze(SCENARIO, folder / "leo.mcap")
    return (
        pl.read_parquet(folder / "leo.epochs.parquet"),
        json.loads((folder / "leo.summary.json").read_text()),
        folder / "leo.rrd",
    )


def test_early_ellipsoid_hit_with_acceptable_probability(posch):
    """Sec. 5.3: CAUTION (ellipsoid hit) without WARNING early in the approach."""
    df, _, _ = posch
    t = df["t_s"].to_numpy()
    early = t <= t[0] + EARLY_FRACTION * (t[-1] - t[0])
    states = np.array(df["state"].to_list())
    pc = df["pc_max"].to_numpy()
    assert np.any(states[early] == "CAUTION")
    assert not np.any(np.isin(states[early], ["WARNING", "ABORT"]))
    caution = early & (states == "CAUTION")
    assert pc[caution].max() < THRESHOLD
    assert np.all(df["ellipsoid_distance_m"].to_numpy()[caution] <= 0.0)


def test_warning_then_abort_when_the_separation_shrinks(posch):
    """Sec. 5.4: WARNING -> ABORT later, at a smaller range than the early caution."""
    df, s, _ = posch
    assert s["first_warning_time_s"] is not None
    assert s["abort_time_s"] is not None
    assert s["first_warning_time_s"] < s["abort_time_s"]
    t = df["t_s"].to_numpy()
    r = df["range_m"].to_numpy()
    states = np.array(df["state"].to_list())
    first_caution = t[np.argmax(states == "CAUTION")]
    assert np.interp(s["abort_time_s"], t, r) < np.interp(first_caution, t, r)


def test_abort_recommendation_is_logged_with_its_dv(posch):
    _, s, rrd = posch
    assert s["abort_recommendations"], "no abort recommendation in the summary"
    rec = s["abort_recommendations"][0]
    assert rec["dv_mps"] > 0
    texts = rrd_read.texts(rrd)
    assert any(t.startswith("ABORT recommended") and "m/s RIC" in t for t in texts)


# Sec. 5.3 as a sustained phase: Posch's early CAUTION ("the initial navigation error is quite
# big") needs a navigation error that stays large for ~1,200 s. With the scenario's 5 m / 0.1 Hz
# fixes the filter converges within a minute; a far-range sensor (1 % of the 10 km range
# along-track, 100 m radial and cross-track, one fix per 100 s) keeps it large (docs/safety.md).
FAR_RANGE_SENSOR = {
    "rate_hz = 0.1\n": "rate_hz = 0.01\n",
    "sigma_m = 5.0\n": "sigma_m = [100.0, 1000.0, 100.0]\n",
    'frame = "LVLH"': 'frame = "RIC"',
}


@pytest.fixture(scope="module")
def posch_far_range_nav(tmp_path_factory):
    folder = tmp_path_factory.mktemp("posch_far")
    text = SCENARIO.read_text()
    for old, new in FAR_RANGE_SENSOR.items():
        assert old in text, old
        text = text.replace(old, new)
    scenario = folder / "far.toml"
    scenario.write_text(text)
    _simulate_and_analyze(scenario, folder / "far.mcap")
    return pl.read_parquet(folder / "far.epochs.parquet")


@pytest.mark.slow
def test_sustained_caution_with_a_far_range_sensor(posch_far_range_nav):
    df = posch_far_range_nav
    t = df["t_s"].to_numpy()
    states = np.array(df["state"].to_list())
    pc = df["pc_max"].to_numpy()
    first_other = int(np.argmax(states != "CAUTION"))
    assert t[first_other] >= 1000.0  # CAUTION from the first fix for >= 1,000 s
    phase = slice(0, first_other)
    assert np.all(df["ellipsoid_distance_m"].to_numpy()[phase] <= 0.0)
    assert pc[phase].max() < THRESHOLD
    assert pc[phase].max() > 1e-8  # Posch: ~8e-7
