"""Navigation integrity end to end: the safety-circle hold tracks from the
first fixes; a lock-out (forced by a burn the analysis is not told about) is NAV_DEGRADED, is
left by re-acquisition, and the estimate is then within 3 sigma of the truth; a sensor bias
step is NAV_DEGRADED within a stated time; no shipped scenario is NOMINAL with more than 10 %
of its fixes rejected."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rvops.config.toml_file import read_toml
from rvops.replay.analyze import analyze_records
from rvops.replay.config import AnalysisConfig
from rvops.replay.options import AnalysisOptions
from rvops.replay.tables import summary
from rvops.safety.states import severity_rank
from rvops.sim.scenario import load_scenario, scenario_from_dict
from rvops.sim.simulate import simulate
from rvops.telemetry.records import ManeuverRecord

SCENARIOS = Path(__file__).resolve().parents[2] / "pipelines" / "scenarios"
CIRCLE = SCENARIOS / "safety_circle_hold.toml"
WITHIN_3SIGMA_MIN = 0.95  # required: after recovery, >= 95 % of the epochs
MAX_REJECTED_IF_NOMINAL = 0.10  # a NOMINAL pass rejects at most this fraction of its fixes
UNKNOWN_BURN = {"t_s": 3000.0, "dv_ric_mps": [0.02, 0.0, 0.0]}  # 0.2 m per fix interval
BIAS_STEP_T_S = 4000.0
BIAS_STEP_M = [1.0, 0.0, 0.0]  # 10 sigma of the 0.1 m sensor, radial
FIX_INTERVAL_S = 10.0  # the circle's 0.1 Hz sensor
# NAV_DEGRADED after max_consecutive_rejections (3) rejected fixes: within 3 fix intervals
BIAS_DETECTION_S = 3 * FIX_INTERVAL_S


def inside_3sigma(result) -> np.ndarray:
    e = result.epochs
    sd = np.sqrt(np.diagonal(e.P[:, :3, :3], axis1=1, axis2=2))
    return np.all(np.abs(e.x[:, :3] - e.truth_x[:, :3]) <= 3 * sd, axis=1)


def test_safety_circle_hold_tracks_from_the_first_fixes():
    sim = simulate(load_scenario(CIRCLE))
    result = analyze_records(sim.metadata, sim.records)
    s = summary(result)
    assert s["rejected_fix_fraction"] < 0.01
    assert inside_3sigma(result).mean() >= 0.99
    assert s["worst_state"] == "NOMINAL"
    assert s["nav_degraded_time_s"] == 0.0
    assert s["navigation"]["events"] == []


@pytest.fixture(scope="module")
def unknown_burn():
    doc = read_toml(CIRCLE, "scenario")
    doc["maneuver"] = [UNKNOWN_BURN]
    sim = simulate(scenario_from_dict(doc, str(CIRCLE)))
    records = [r for r in sim.records if not isinstance(r, ManeuverRecord)]
    return analyze_records(sim.metadata, records)


def test_a_lock_out_is_nav_degraded_then_reacquired(unknown_burn):
    e = unknown_burn.epochs
    state = e.state.astype(str)
    after = e.t_s > UNKNOWN_BURN["t_s"]
    degraded = np.flatnonzero(after & (state == "NAV_DEGRADED"))
    assert degraded.size, "the lock-out is not shown"
    assert "consecutive fixes rejected" in e.state_reason[degraded[0]]
    events = [ev for ev in unknown_burn.nav_events if ev.name == "reacquired"]
    assert events
    assert events[0].t_s > UNKNOWN_BURN["t_s"]
    later = e.t_s >= events[0].t_s
    assert inside_3sigma(unknown_burn)[later].mean() >= WITHIN_3SIGMA_MIN
    texts = [ev.text for ev in unknown_burn.events]
    assert any(t.startswith("navigation: navigation re-acquired after") for t in texts)
    assert any("-> NAV_DEGRADED" in t and "consecutive fixes rejected" in t for t in texts)
    # an unknown burn and a fix bias look alike to the fixes: the event says so
    assert "a fix bias or an unknown manoeuvre" in events[0].text


def test_a_sensor_bias_step_is_nav_degraded_within_three_fix_intervals():
    scn = load_scenario(
        CIRCLE, {"sensor.bias_step_t_s": BIAS_STEP_T_S, "sensor.bias_step_m": BIAS_STEP_M}
    )
    sim = simulate(scn)
    result = analyze_records(sim.metadata, sim.records)
    e = result.epochs
    state = e.state.astype(str)
    assert not np.any(state[e.t_s < BIAS_STEP_T_S] == "NAV_DEGRADED")
    first = e.t_s[(e.t_s >= BIAS_STEP_T_S) & (state == "NAV_DEGRADED")][0]
    assert first - BIAS_STEP_T_S <= BIAS_DETECTION_S
    assert severity_rank(summary(result)["worst_state"]) >= severity_rank("NAV_DEGRADED")
    # re-acquired onto the biased fixes: 1 m (10 sigma) off the prediction, without a burn
    (event,) = [ev for ev in result.nav_events if ev.name == "reacquired"]
    assert "a fix bias or an unknown manoeuvre" in event.text
    metres = float(event.text.split("; the fit is ")[1].split(" m (")[0])
    assert metres == pytest.approx(np.linalg.norm(BIAS_STEP_M), rel=0.3)


@pytest.mark.slow
@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_no_scenario_is_nominal_with_more_than_a_tenth_of_its_fixes_rejected(path):
    sim = simulate(load_scenario(path))
    # the states do not depend on the horizon Nc or the predictor comparison (costly here)
    config = AnalysisConfig(horizon_nc=False, model_disagreement=False)
    s = summary(analyze_records(sim.metadata, sim.records, AnalysisOptions(config=config)))
    if s["rejected_fix_fraction"] > MAX_REJECTED_IF_NOMINAL:
        assert s["worst_state"] != "NOMINAL", s["rejected_fix_fraction"]


# the onboard estimates as they are; no horizon Nc: the lost estimate's diffuse covariance makes
# it the costly part (the split rule at every node), and it is not what these tests are about
ONBOARD = AnalysisOptions(estimates="onboard", config=AnalysisConfig(horizon_nc=False))


@pytest.fixture(scope="module")
def circle_onboard(tmp_path_factory):
    """The safety-circle hold simulated, as an MCAP, analysed from its onboard estimates (the
    simulator's filter, no recovery: it locks out while the fixes follow the truth) in
    memory and written: (MCAP, result, OUT.rrd)."""
    from rvops.replay.analyze import analyze_run, write_outputs
    from rvops.sim.simulate import write_run

    folder = tmp_path_factory.mktemp("circle")
    path, out = folder / "circle.mcap", folder / "whole" / "c.rrd"
    write_run(simulate(load_scenario(CIRCLE)), path)
    result = analyze_run(path, ONBOARD)
    out.parent.mkdir()
    write_outputs(result, out)
    return path, result, out


def test_onboard_estimates_that_lost_their_fixes_are_nav_degraded(circle_onboard):
    _, result, _ = circle_onboard
    e = result.epochs
    lost = np.linalg.norm(e.x[:, :3] - e.truth_x[:, :3], axis=1) > 10.0  # the onboard filter's
    assert lost.mean() > 0.9  # the premise: the onboard estimate leaves the truth early
    s = summary(result)
    assert s["worst_state"] == "NAV_DEGRADED"
    assert np.all(e.state[lost] == "NAV_DEGRADED")
    assert s["rejected_fix_fraction"] > 0.9  # the fixes disagree with the onboard estimates
    assert not s["navigation"]["ever_healthy"]


def test_onboard_integrity_streamed_equals_the_in_memory_analysis(circle_onboard, tmp_path):
    from rvops.replay.analyze import stream_outputs
    from tests._support.output_compare import assert_same_outputs

    path, _, whole = circle_onboard
    streamed = tmp_path / "c.rrd"
    stream_outputs(path, streamed, ONBOARD, 500)
    assert_same_outputs(whole, streamed)
