"""``rvops analyze`` with the deterministic horizon probability and the eccentric-chief model.

A Goggin-like radial hop that passes the 2 m sphere at ~3 m (pipelines/scenarios/
msr_ballistic.toml with the hop aimed at 3 m and 0.5 m fixes): the per-epoch horizon Pc
(Hall's Nc + the mass inside now) is checked against an independent Monte Carlo of the same
HCW drift on a fine grid, against the instantaneous maximum it must exceed, and its pass
total against risk.py on the table. An eccentric chief (e = 0.05) switches the prediction to
the two-body model and says that the CW filter is outside its validity.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rvops.config.toml_file import read_toml
from rvops.dynamics.cw import cw_stm
from rvops.replay.analyze import analyze_records
from rvops.replay.config import AnalysisConfig
from rvops.replay.options import AnalysisOptions
from rvops.replay.tables import covariance_column, epoch_table, summary
from rvops.safety.horizon import entries_monte_carlo
from rvops.safety.risk import total_collision_probability
from rvops.sim.scenario import scenario_from_dict
from rvops.sim.simulate import simulate

pytestmark = pytest.mark.slow  # simulating and analysing a pass takes seconds

SCENARIO = Path(__file__).resolve().parents[2] / "pipelines/scenarios/msr_ballistic.toml"
N_SE = 4.0  # Monte Carlo: 4 standard errors
QUADRATURE_REL = 2e-3  # the Nc's own accuracy (rtol 1e-3 of the time integration)
MC_SAMPLES = 10_000


def _scenario(**chief):
    doc = read_toml(SCENARIO, "scenario")
    doc["phase"][1]["to_m"] = 3.0  # a near miss: the horizon Pc is informative, not 0 or 1
    doc["sensor"]["sigma_m"] = 0.5
    doc["run"]["end"], doc["run"]["duration_revs"] = "duration", 1.1
    if "a_m" in chief:
        doc["chief"].pop("altitude_m")
    doc["chief"].update(chief)
    return scenario_from_dict(doc)


@pytest.fixture(scope="module")
def hop():
    sim = simulate(_scenario(), seed=3)
    options = AnalysisOptions(config=AnalysisConfig(grid_points=200))
    return sim, analyze_records(sim.metadata, sim.records, options)


def test_horizon_pc_matches_a_fine_grid_monte_carlo(hop):
    sim, result = hop
    e = result.epochs
    chief = sim.metadata.chief_orbit()
    phi = cw_stm(chief.mean_motion_rad_s, np.linspace(0.0, chief.period_s, 600))[:, :3]
    informative = np.flatnonzero((e.pc_horizon_nc > 0.05) & (e.pc_horizon_nc < 0.95))
    assert informative.size > 10
    for k in informative[:: max(1, informative.size // 3)][:3]:
        mc = entries_monte_carlo(e.x[k], e.P[k], phi, result.hardbody_radius_m, MC_SAMPLES, int(k))
        tol = N_SE * mc.p_any_se[0] + QUADRATURE_REL * e.pc_horizon_nc[k]
        assert abs(e.pc_horizon_nc[k] - mc.p_any[0]) <= tol
        assert abs(e.nc_entries[k] - mc.mean_entries[0]) <= N_SE * mc.mean_entries_se[0] + tol


def test_horizon_pc_is_at_least_the_instantaneous_maximum(hop):
    # P(inside at some time) >= max over instants of P(inside): the union bound's other side
    e = hop[1].epochs
    assert np.all(e.pc_horizon_nc >= e.pc_max * (1 - QUADRATURE_REL) - 1e-12)
    assert np.all(e.pc_horizon_nc >= e.pc_inside_now - 1e-12)
    assert np.any(e.pc_horizon_nc > 1.02 * e.pc_max)  # and it says more somewhere


def test_pass_total_from_the_horizon_is_risk_py_on_the_table(hop):
    result = hop[1]
    df = epoch_table(result)
    s = summary(result)
    again = total_collision_probability(
        df["pc_horizon_nc"].to_numpy(), result.p_fault_per_observation,
        df["maneuver"].to_numpy(), result.p_fault_per_maneuver, mask=df["in_risk_window"].to_numpy(),
    )  # fmt: skip
    h = s["horizon_probability"]
    assert h["total_collision_probability"] == pytest.approx(again.goggin_total, rel=1e-12)
    assert h["total_collision_probability"] >= s["total_collision_probability"]
    assert h["model"] == "cw"
    assert s["model_validity"]["prediction_model"] == "cw"
    assert s["model_validity"]["warnings"] == []


def test_predictor_comparison_is_in_the_table_summary_events_and_recording(hop, tmp_path):
    from rvops.replay.analyze import write_outputs
    from tests._support.rrd_read import scalar_series, texts

    result = hop[1]
    df = epoch_table(result)
    d = summary(result)["model_disagreement"]
    assert (d["model"], d["other_model"], d["factor"], d["floor"]) == ("cw", "roe", 3.0, 1e-7)
    pc, other = df["pc_max"].to_numpy(), df["pc_other_model"].to_numpy()
    compared = np.isfinite(other)
    assert compared.sum() == d["epochs_compared"] == np.count_nonzero(pc >= 1e-7) > 10
    lo, hi = np.maximum(np.fmin(pc, other), 1e-15), np.maximum(np.fmax(pc, other), 1e-15)
    flagged = compared & (hi / lo > 3.0)
    assert df["model_disagreement"].to_numpy().tolist() == flagged.tolist()
    assert d["epochs_disagreeing"] == flagged.sum()
    assert d["max_ratio"] == pytest.approx(np.max((hi / lo)[compared]), rel=1e-12)
    starts = np.flatnonzero(np.diff(np.r_[False, flagged].astype(int)) == 1)
    events = [ev for ev in result.events if "prediction models disagree" in ev.text]
    assert [ev.t_s for ev in events] == pytest.approx(df["t_s"].to_numpy()[starts].tolist())
    rrd, _, _ = write_outputs(result, tmp_path / "hop.rrd")
    t_rec, v_rec = scalar_series(rrd, "/metrics/log10_pc/other_model")
    assert v_rec.size == compared.sum()
    np.testing.assert_allclose(v_rec, np.maximum(np.log10(other[compared]), -30.0), rtol=1e-6)
    assert sum("prediction models disagree" in t for t in texts(rrd)) == len(events)


def test_a_forced_disagreement_gives_an_event_per_stretch():
    sim = simulate(_scenario(), seed=3)
    cfg = AnalysisConfig(grid_points=100, model_disagreement_factor=1.0)  # any difference
    result = analyze_records(sim.metadata, sim.records, AnalysisOptions(config=cfg))
    d = summary(result)["model_disagreement"]
    assert d["epochs_disagreeing"] > 0
    assert any("prediction models disagree" in ev.text for ev in result.events)
    off = AnalysisConfig(grid_points=50, model_disagreement=False)
    result = analyze_records(sim.metadata, sim.records, AnalysisOptions(config=off))
    assert summary(result)["model_disagreement"] is None
    assert epoch_table(result)["pc_other_model"].is_nan().all()


def test_off_switch_leaves_nan_columns_and_a_null_summary_field():
    sim = simulate(_scenario(), seed=3)
    cfg = AnalysisConfig(grid_points=50, horizon_nc=False)
    result = analyze_records(sim.metadata, sim.records, AnalysisOptions(config=cfg))
    df = epoch_table(result)
    assert df["nc_entries"].is_nan().all()
    assert df["nc_entries_err"].is_nan().all()
    assert summary(result)["horizon_probability"] is None
    assert not any("horizon Pc (Hall Nc) uncertain" in ev.text for ev in result.events)


@pytest.mark.parametrize(
    "model, time_update, request_, expected, warned",
    [
        ("simplified", "model", "auto", "kepler", ("CW Kalman filter",)),
        # the world time update propagates about the eccentric chief itself: no filter warning
        ("simplified", "world", "auto", "kepler", ()),
        ("hifi", "world", "auto", "kepler", ()),
        ("simplified", "model", "cw", "cw", ("CW Kalman filter", "used outside its validity")),
    ],
)
def test_eccentric_chief_gets_the_two_body_model_and_warnings(
    model, time_update, request_, expected, warned
):
    # e = 0.05: HCW is ~18 % off over a rev; perigee 7600 km clears the Earth
    sim = simulate(_scenario(body="earth", a_m=8.0e6, e=0.05), seed=1)
    cfg = AnalysisConfig(
        grid_points=60, prediction_model=request_, horizon_revs=0.5, time_update=time_update
    )
    result = analyze_records(sim.metadata, sim.records, AnalysisOptions(model=model, config=cfg))
    validity = summary(result)["model_validity"]
    assert validity["prediction_model"] == expected
    assert validity["chief_eccentricity"] == pytest.approx(0.05)
    for text in warned:
        assert any(text in w for w in validity["warnings"]), validity["warnings"]
    assert len(validity["warnings"]) == len(warned)
    events = [ev.text for ev in result.events if ev.level == "WARN"]
    assert sum("model outside its validity" in t for t in events) == len(warned)
    assert summary(result)["horizon_probability"]["model"] == (
        "kepler" if expected == "kepler" else "cw"
    )
    switched = request_ == "auto"  # the automatic switch is said once, as a note
    assert len(validity["notes"]) == switched
    assert (
        sum(ev.text.startswith("model: ") for ev in result.events if ev.level == "INFO") == switched
    )


def test_nc_error_column_is_the_integrations_estimate_read_back(hop, tmp_path):
    import polars as pl
    import pyarrow.parquet as pq

    from rvops.replay.analyze import write_outputs
    from rvops.safety.horizon_nc import expected_entries, shared_stm
    from rvops.safety.horizon_pass import GRID_PER_REV

    sim, result = hop
    _, table, _ = write_outputs(result, tmp_path / "hop.rrd")
    df = pl.read_parquet(table)
    units = json.loads(pq.read_metadata(table).metadata[b"rvops.units"])
    assert units["nc_entries_err"] == "1"
    # the same estimates, integrated here in one call on the stage's grid
    chief = sim.metadata.chief_orbit()
    revs = result.config["horizon_revs"]
    tau = np.linspace(0.0, revs * chief.period_s, int(np.ceil(GRID_PER_REV * revs)) + 1)
    rows = np.flatnonzero(df["pc_horizon_nc"].to_numpy() > 1e-6)[::7]
    assert rows.size > 5
    P = np.empty((rows.size, 6, 6))
    for i in range(6):
        for j in range(6):
            P[:, i, j] = df[covariance_column(min(i, j), max(i, j))].to_numpy()[rows]
    x = np.stack([df[f"{a}_hat"].to_numpy()[rows] for a in ("x", "y", "z", "vx", "vy", "vz")], -1)
    n = chief.mean_motion_rad_s
    h = expected_entries(x, P, shared_stm(lambda t: cw_stm(n, t)), tau, result.hardbody_radius_m)
    np.testing.assert_allclose(df["nc_entries"].to_numpy()[rows], h.nc, rtol=1e-9)
    np.testing.assert_allclose(df["nc_entries_err"].to_numpy()[rows], h.nc_err, rtol=1e-9)
    assert np.all(h.nc_err > 0)


def test_a_hop_whose_nc_is_accurate_flags_nothing(hop):
    # the Goggin-like hop's horizon Pc is within 1e-3 of the Monte Carlo (above): no flag
    result = hop[1]
    df = epoch_table(result)
    h = summary(result)["horizon_probability"]
    pc, err = df["pc_horizon_nc"].to_numpy(), df["nc_entries_err"].to_numpy()
    floor = 1e-3 * result.config["warning_threshold"]
    read = pc >= floor
    assert h["nc_err_limit"] == 0.1
    assert h["nc_err_pc_floor"] == pytest.approx(floor)
    assert h["epochs_nc_err_over_limit"] == 0 == np.count_nonzero(read & (err > 0.1 * pc))
    assert h["fraction_nc_err_over_limit"] == 0.0
    armed = read & df["armed"].to_numpy()
    k = int(np.argmax(np.where(armed, err / np.where(read, pc, 1.0), -1.0)))
    assert h["max_nc_err_relative"] == pytest.approx(err[k] / pc[k], rel=1e-12)
    assert 0.0 < h["max_nc_err_relative"] < 0.1
    assert h["max_nc_err_relative_time_s"] == df["t_s"][k]
    assert not any("horizon Pc (Hall Nc) uncertain" in ev.text for ev in result.events)
