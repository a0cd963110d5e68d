"""Closed-loop simulation (rvops.sim.simulate): truth vs its model, sensor statistics,
determinism, faults, capture, and the papers' case-study properties."""

from pathlib import Path

import numpy as np
import pytest
from scipy.stats import chi2, norm

from rvops.dynamics.cw import cw_stm
from rvops.dynamics.maneuvers import ImpulsiveManeuver, execution_covariance_6x6
from rvops.dynamics.orbit import propagate_relative
from rvops.errors import ConfigError
from rvops.frames import ric_to_lvlh
from rvops.guidance.approach import cw_targeting_dv
from rvops.sim.overrides import apply_overrides
from rvops.sim.scenario import load_scenario, scenario_from_dict
from rvops.sim.simulate import simulate, write_run
from rvops.telemetry.mcap_io import open_run

SCENARIOS = Path(__file__).resolve().parents[2] / "pipelines" / "scenarios"

CW_POS_TOL_M = 1e-9  # truth between burns = cw_stm propagation to 1e-9 m
CW_VEL_TOL_MPS = 1e-12
# orbit.py integrates with atol 1e-9 m on the relative state; the simulation restarts the
# integration at every burn (a different step sequence), so agreement is at that level, not
# at round-off: 1e-6 m over 2 revs leaves three orders of margin and is far below the 0.1 m noise.
HIFI_POS_TOL_M = 1e-6
CHI2_TAIL = 1e-4  # two-sided tail probability of each statistical test (false alarm 1 in 10^4)
HOP_GATE = chi2.ppf(1 - CHI2_TAIL, 3)  # Mahalanobis^2 bound of a hop's arrival miss

MINIMAL = {
    "run": {"model": "cw", "duration_s": 2000.0, "end": "duration"},
    "chief": {"body": "mars", "altitude_m": 479e3},
    "chaser": {"position_m": [0.0, 50.0, 0.0]},
    "sensor": {"rate_hz": 1.0, "sigma_m": [0.1, 0.2, 0.3], "frame": "LVLH"},
    "safety": {"hardbody_radius_m": 2.0},
    "phase": [{"name": "hold", "type": "hold", "duration_s": 2000.0}],
}


def _scenario(name, **overrides):
    return load_scenario(SCENARIOS / f"{name}.toml", overrides)


def _truth_arrays(result):
    """Truth times (N,) s and states (N, 6) in RIC."""
    return (
        np.array([r.t_s for r in result.truth]),
        np.array([r.state for r in result.truth]).reshape(-1, 6),
    )


def _burns(result):
    return [m for m in result.maneuvers if m.executed]


def _reconstruct_cw(result, n):
    """Truth re-propagated from the initial state with cw_stm and the executed burns."""
    burns = _burns(result)
    t_prev, x = 0.0, np.array(result.scenario.chaser_state, dtype=float)
    out, b = [], 0
    for rec in result.truth:
        while b < len(burns) and burns[b].t_s < rec.t_s:
            x = cw_stm(n, burns[b].t_s - t_prev) @ x
            x[3:] += burns[b].executed_dv_mps
            t_prev, b = burns[b].t_s, b + 1
        x = cw_stm(n, rec.t_s - t_prev) @ x
        t_prev = rec.t_s
        out.append(x)
    return np.array(out)


@pytest.fixture(scope="module")
def four_hops_cw():
    scn = _scenario("msr_four_hops_straight_line", **{"run.model": "cw"})
    return simulate(scn)


def test_cw_truth_follows_cw_stm_between_and_across_burns(four_hops_cw):
    r = four_hops_cw
    assert len(_burns(r)) >= 10
    _, X = _truth_arrays(r)
    Y = _reconstruct_cw(r, r.scenario.mean_motion_rad_s)
    np.testing.assert_allclose(X[:, :3], Y[:, :3], rtol=0, atol=CW_POS_TOL_M)
    np.testing.assert_allclose(X[:, 3:], Y[:, 3:], rtol=0, atol=CW_VEL_TOL_MPS)


@pytest.mark.parametrize("name", ["msr_ballistic", "msr_four_hops_straight_line"])
def test_hifi_truth_matches_orbit_py(name):
    # one orbit.py call from t = 0 with every executed burn vs the simulation's arc-by-arc truth
    r = simulate(_scenario(name), seed=3)
    burns = [ImpulsiveManeuver(m.t_s, m.executed_dv_mps, 0.0, 0.0) for m in _burns(r)]
    assert len(burns) >= 1
    t, X = _truth_arrays(r)
    scn = r.scenario
    Y = propagate_relative(scn.chief, scn.chaser_state, t, j2=True, drag=None, impulses=burns)
    np.testing.assert_allclose(X[:, :3], Y[:, :3], rtol=0, atol=HIFI_POS_TOL_M)


def test_ukf_onboard_filter_tracks_the_truth():
    scn = _scenario(
        "msr_ballistic", **{"onboard.filter": "ukf", "run.duration_s": 300.0, "run.end": "duration"}
    )
    r = simulate(scn, seed=1)
    _, X = _truth_arrays(r)
    err = np.array([e.x[:3] for e in r.estimates]) - X[:, :3]
    sig = np.sqrt(np.array([np.diag(e.P[:3, :3]) for e in r.estimates]))
    assert len(r.estimates) == 31
    assert np.mean(np.abs(err[10:]) < 3 * sig[10:]) > 0.95  # consistent after convergence


def test_measurement_residuals_have_the_configured_mean_and_covariance():
    doc = apply_overrides(MINIMAL, {"sensor.frame": "LVLH"}, "t.toml")
    r = simulate(scenario_from_dict(doc, "t.toml"), seed=5)
    truth = {rec.t_s: rec.state for rec in r.truth}
    res = np.array([m.position_m - ric_to_lvlh(truth[m.t_s][:3]) for m in r.measurements])
    N = res.shape[0]
    sigma = np.array([0.1, 0.2, 0.3])
    assert N == 2001
    assert all(m.frame == "LVLH" for m in r.measurements)
    np.testing.assert_allclose(r.measurements[0].covariance_m2, np.diag(sigma**2))
    # mean: each axis within the two-sided normal bound of its sample mean
    z = np.abs(res.mean(axis=0)) / (sigma / np.sqrt(N))
    assert np.all(z < 3.9), z  # 3.9 sigma: two-sided tail 1e-4
    # covariance: sum of squared normalised residuals ~ chi2(3N); per axis ~ chi2(N)
    q = (res / sigma) ** 2
    lo, hi = chi2.ppf(CHI2_TAIL / 2, 3 * N), chi2.ppf(1 - CHI2_TAIL / 2, 3 * N)
    assert lo < q.sum() < hi
    lo1, hi1 = chi2.ppf(CHI2_TAIL / 2, N), chi2.ppf(1 - CHI2_TAIL / 2, N)
    assert np.all((q.sum(axis=0) > lo1) & (q.sum(axis=0) < hi1))
    corr = np.corrcoef(res.T)[np.triu_indices(3, 1)]
    assert np.all(np.abs(corr) < 3.9 / np.sqrt(N)), corr  # independent axes


def test_outliers_come_at_the_configured_rate():
    doc = apply_overrides(
        MINIMAL,
        {"sensor.outlier_probability": 0.05, "sensor.outlier_sigma_m": 20.0, "sensor.frame": "RIC"},
        "t.toml",
    )
    r = simulate(scenario_from_dict(doc, "t.toml"), seed=2)
    truth = {rec.t_s: rec.state for rec in r.truth}
    res = np.array([m.position_m - truth[m.t_s][:3] for m in r.measurements])
    big = np.any(np.abs(res) > 2.0, axis=1)  # > 6.7 sigma of the nominal noise
    # an outlier is seen unless all three N(0, 20^2) components stay within 2 m
    p_seen = 0.05 * (1.0 - (norm.cdf(2.0 / 20.0) - norm.cdf(-2.0 / 20.0)) ** 3)
    N = len(res)
    mean, sd = N * p_seen, np.sqrt(N * p_seen * (1 - p_seen))
    assert abs(big.sum() - mean) < 3.9 * sd  # binomial count, two-sided tail ~1e-4


def test_dropout_windows_have_no_measurements_but_truth_and_a_growing_covariance():
    doc = apply_overrides(MINIMAL, {"sensor.dropouts_s": [[500.0, 800.0]]}, "t.toml")
    r = simulate(scenario_from_dict(doc, "t.toml"), seed=1)
    tm = np.array([m.t_s for m in r.measurements])
    assert not np.any((tm >= 500.0) & (tm < 800.0))
    assert tm.size == 2001 - 300
    tt = np.array([x.t_s for x in r.truth])
    assert np.count_nonzero((tt >= 500.0) & (tt < 800.0)) == 300
    gap = [e for e in r.estimates if 499.0 <= e.t_s < 800.0]
    trace = np.array([np.trace(e.P[:3, :3]) for e in gap])
    assert trace.size == 301
    assert np.all(np.diff(trace) > 0)


def test_same_seed_same_bytes_and_another_seed_differs(tmp_path):
    scn = _scenario("msr_ballistic", **{"run.model": "cw"})
    paths = [tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"]
    for path, seed in zip(paths, (4, 4, 5), strict=True):
        write_run(simulate(scn, seed=seed), path)
    a, b, c = (p.read_bytes() for p in paths)
    assert a == b
    assert a != c


@pytest.mark.parametrize(
    ("name", "model"),
    [("msr_ballistic_fault", "hifi"), ("msr_four_hops_straight_line_fault", "cw")],
)
def test_fault_runs_execute_no_burn_after_the_fault(name, model):
    scn = _scenario(name, **{"run.model": model})
    r = simulate(scn)
    t_fault = scn.fault.t_s
    assert r.fault_time_s == t_fault
    assert [e.kind for e in r.events].count("fault") == 1
    assert all(m.t_s < t_fault for m in r.maneuvers)
    planned_after = [s for s in r.schedule.slots if s.t_s >= t_fault]
    if name.startswith("msr_four_hops"):  # the ballistic case has no burn left after its fault
        assert len(planned_after) > 10
    assert r.end_time_s == pytest.approx(scn.run.duration_s)
    if name == "msr_ballistic_fault":  # on a collision course: the free drift hits (seed 3)
        assert [e.kind for e in r.events].count("collision") == 1
        assert r.capture_time_s > t_fault
    if model == "cw":  # after the fault the truth is a free HCW drift from the fault state
        _, X = _truth_arrays(r)
        t = np.array([x.t_s for x in r.truth])
        k = int(np.searchsorted(t, t_fault))
        drift = np.einsum("tij,j->ti", cw_stm(scn.mean_motion_rad_s, t[k:] - t[k - 1]), X[k - 1])
        np.testing.assert_allclose(X[k:, :3], drift[:, :3], atol=CW_POS_TOL_M)


def test_random_faults_from_the_fault_probabilities():
    scn = _scenario(
        "msr_four_hops_straight_line",
        **{
            "run.model": "cw",
            "fault": {"random": True},
            "safety.p_fault_per_observation": 0.0,
            "safety.p_fault_per_maneuver": 1.0,
        },
    )
    r = simulate(scn)
    assert len(r.maneuvers) == 1
    assert not r.maneuvers[0].executed
    fault = next(e for e in r.events if e.kind == "fault")
    assert fault.t_s == r.maneuvers[0].t_s
    assert fault.data["cause"] == "random_maneuver"
    scn = _scenario(
        "msr_four_hops_straight_line",
        **{"run.model": "cw", "fault": {"random": True}, "safety.p_fault_per_observation": 1.0},
    )
    r = simulate(scn)
    assert r.fault_time_s == 0.0
    assert r.maneuvers == []


@pytest.mark.parametrize("model", ["cw", "hifi"])
def test_ballistic_nominal_truth_reaches_the_hardbody_sphere(model):
    # nominal = no execution errors: the hop is flown as planned from the onboard estimate
    scn = _scenario(
        "msr_ballistic",
        **{
            "run.model": model,
            "execution.magnitude_sigma_frac": 0.0,
            "execution.pointing_sigma_rad": 0.0,
        },
    )
    r = simulate(scn, seed=0)
    R = scn.safety.hardbody_radius_m
    assert r.capture_time_s is not None
    captures = [e for e in r.events if e.kind == "capture"]
    assert len(captures) == 1
    assert captures[0].data["range_m"] < R
    assert np.linalg.norm(r.truth[-1].state[:3]) < R
    assert r.truth[-1].t_s == r.capture_time_s
    hop = _burns(r)[0]
    assert hop.kind == "radial_hop"
    assert hop.t_s == pytest.approx(0.5 * scn.period_s)
    half = np.pi / scn.mean_motion_rad_s
    assert hop.t_s + 0.9 * half < r.capture_time_s <= hop.t_s + half
    assert r.end_time_s == r.capture_time_s
    assert r.events[-1].kind == "end"


def test_four_hops_have_equal_durations_and_end_at_their_vbar_points(four_hops_cw):
    r = four_hops_cw
    scn = r.scenario
    n = scn.mean_motion_rad_s
    hops = [m for m in _burns(r) if m.kind == "vbar_hop"]
    assert len(hops) == 4
    T = np.pi / n  # hop_duration_revs = 0.5
    np.testing.assert_allclose(np.diff([h.t_s for h in hops]), T, rtol=0, atol=2e-9)  # ns-rounded
    assert hops[0].t_s == pytest.approx(0.5 * scn.period_s)
    for hop, y_k in zip(hops, [40.0, 30.0, 20.0, 10.0], strict=True):
        d2, _ = _miss_mahalanobis2(r, hop, (0.0, y_k, 0.0), T, n)
        assert d2 < HOP_GATE, (y_k, d2)
        # and the gate is tight enough to see a 3 m error in a 10 m hop's waypoint
        d2_wrong, _ = _miss_mahalanobis2(r, hop, (0.0, y_k - 3.0, 0.0), T, n)
        assert d2_wrong > HOP_GATE


def test_guidance_plans_from_the_onboard_estimate(four_hops_cw):
    r = four_hops_cw
    n = r.scenario.mean_motion_rad_s
    hop = next(m for m in r.maneuvers if m.kind == "vbar_hop")
    e = max((e for e in r.estimates if e.t_s <= hop.t_s), key=lambda e: e.t_s)
    x_pred = cw_stm(n, hop.t_s - e.t_s) @ e.x  # the KF time update is Phi x
    dv = cw_targeting_dv(x_pred, (0.0, 40.0, 0.0), n, np.pi / n)
    np.testing.assert_allclose(hop.dv_mps, dv, rtol=0, atol=1e-12)
    x_true = next(t for t in reversed(r.truth) if t.t_s <= hop.t_s)
    dv_truth = cw_targeting_dv(
        cw_stm(n, hop.t_s - x_true.t_s) @ x_true.state, (0.0, 40.0, 0.0), n, np.pi / n
    )
    assert np.any(np.abs(hop.dv_mps - dv_truth) > 1e-12)  # not planned from the truth


def test_four_hops_end_with_a_capture_on_the_straight_line(four_hops_cw):
    r = four_hops_cw
    R = r.scenario.safety.hardbody_radius_m
    assert r.capture_time_s is not None
    assert r.events[-2].kind == "capture"
    line = [m for m in _burns(r) if m.kind == "straight_line"]
    assert line
    assert line[0].t_s == pytest.approx(
        0.5 * r.scenario.period_s + 4 * np.pi / r.scenario.mean_motion_rad_s
    )
    assert np.linalg.norm(r.truth[-1].state[:3]) < R
    ranges = np.linalg.norm(_truth_arrays(r)[1][:-1, :3], axis=1)
    assert np.all(ranges >= R)  # the capture is the first entry


def test_leo_spiral_has_a_phase_with_little_passive_separation():
    # Posch sec. 2/5.4: shrinking the e/i ellipse through the drift's radial offset makes the
    # free drift pass close to the client; far (formation) and at the 1 km hold it does not.
    # CW truth: the scenario's phase (118 deg) is tuned for its J2 + drag truth, ~25 deg off the
    # HCW-ideal 143.5 deg, so here the closest free drift is ~150 m: 30x below the formation's
    # and 3x below the hold's.
    scn = _scenario("leo_far_range_ei_spiral", **{"run.model": "cw"})
    r = simulate(scn)
    n, period = scn.mean_motion_rad_s, scn.period_s
    horizon = np.arange(0.0, 8 * period, 5.0)  # Posch's 8-orbit prediction horizon
    t, X = _truth_arrays(r)
    spiral = r.schedule.phase_starts[1].t_s
    hold = r.schedule.phase_starts[2].t_s

    def free_drift_min(x):
        return np.linalg.norm(np.einsum("tij,j->ti", cw_stm(n, horizon), x)[:, :3], axis=1).min()

    during = [free_drift_min(X[k]) for k in range(0, t.size, 20) if spiral < t[k] < hold]
    assert min(during) < 200.0
    assert free_drift_min(X[0]) > 5000.0
    k_hold = int(np.searchsorted(t, hold + 600.0))
    assert free_drift_min(X[k_hold]) > 500.0
    assert len(_burns(r)) == 19  # 18 spiral burns + the arrival on the 1 km orbit


def test_safety_circle_hold_keeps_its_radius_and_never_burns():
    r = simulate(_scenario("safety_circle_hold"))
    _, X = _truth_arrays(r)
    np.testing.assert_allclose(np.hypot(X[:, 0], X[:, 2]), 20.0, atol=CW_POS_TOL_M)
    assert r.maneuvers == []
    assert r.capture_time_s is None


def test_explicit_maneuvers_are_executed_with_errors():
    doc = apply_overrides(MINIMAL, {}, "t.toml")
    del doc["phase"]
    doc["maneuver"] = [{"t_s": 100.5, "dv_ric_mps": [0.001, 0.0, 0.0]}]
    r = simulate(scenario_from_dict(doc, "t.toml"), seed=3)
    (m,) = r.maneuvers
    assert m.kind == "explicit"
    assert m.t_s == 100.5
    np.testing.assert_array_equal(m.dv_mps, [0.001, 0.0, 0.0])
    assert not np.array_equal(m.executed_dv_mps, m.dv_mps)
    assert np.all(np.abs(m.executed_dv_mps - m.dv_mps) < 5 * 0.015 * 0.001)
    doc["phase"] = [{"type": "radial_hop"}]
    doc["maneuver"][0]["t_s"] = 0.0
    with pytest.raises(ConfigError, match=r"two burns at t = 0.0 s"):
        simulate(scenario_from_dict(doc, "t.toml"))


def test_a_burn_before_the_first_measurement_is_a_config_error():
    doc = apply_overrides(MINIMAL, {"sensor.start_s": 100.0}, "t.toml")
    doc["phase"] = [{"name": "hop", "type": "radial_hop"}]
    with pytest.raises(ConfigError, match=r"phase 'hop': burn at t = 0.0 s before the first"):
        simulate(scenario_from_dict(doc, "t.toml"))


def test_in_memory_records_equal_what_the_file_reads_back(tmp_path):
    scn = _scenario(
        "msr_four_hops_straight_line",
        **{"run.model": "cw", "sensor.dropouts_s": [[5000.0, 5600.0]]},
    )
    r = simulate(scn)
    write_run(r, tmp_path / "run.mcap")
    with open_run(tmp_path / "run.mcap") as reader:
        back = list(reader.iter_records())
        assert reader.metadata == r.metadata
    assert len(back) == len(r.records) > 5000
    assert all(a == b for a, b in zip(back, r.records, strict=True))


def _miss_mahalanobis2(r, burn, target, T, n):
    """Squared Mahalanobis distance of the true arrival miss of ``burn`` (CW truth) under the
    estimate-plus-execution covariance at the burn, propagated over T."""
    t_truth = np.array([x.t_s for x in r.truth])
    t_end = burn.t_s + T
    i = int(np.searchsorted(t_truth, t_end)) - 1
    x_end = cw_stm(n, t_end - t_truth[i]) @ r.truth[i].state
    e = max((e for e in r.estimates if e.t_s <= burn.t_s), key=lambda e: e.t_s)
    Phi_b = cw_stm(n, burn.t_s - e.t_s)
    P_burn = Phi_b @ e.P @ Phi_b.T + execution_covariance_6x6(
        burn.dv_mps, burn.magnitude_sigma_frac, burn.pointing_sigma_rad
    )
    C = (cw_stm(n, T) @ P_burn @ cw_stm(n, T).T)[:3, :3]
    miss = x_end[:3] - np.asarray(target)
    return float(miss @ np.linalg.solve(C, miss)), x_end


def test_two_impulse_and_short_hops_reach_their_targets_and_stop():
    doc = apply_overrides(MINIMAL, {"run.duration_s": 9000.0, "sensor.rate_hz": 0.1}, "t.toml")
    doc["phase"] = [
        {"name": "settle", "type": "hold", "duration_s": 600.0},
        {"name": "move", "type": "two_impulse", "to_ric_m": [5.0, 30.0, 2.0], "duration_s": 2000.0},
        {"name": "wait", "type": "hold", "duration_s": 500.0},
        {"name": "hops", "type": "vbar_hops", "n": 2, "to_m": 10.0, "hop_duration_s": 1500.0},
        {"name": "stay", "type": "hold", "duration_s": 1000.0},
    ]
    scn = scenario_from_dict(doc, "t.toml")
    r = simulate(scn, seed=4)
    n = scn.mean_motion_rad_s
    kinds = [(m.kind, round(m.t_s, 6)) for m in r.maneuvers]
    assert kinds == [
        ("transfer", 600.0),
        ("arrival", 2600.0),
        ("vbar_hop", 3100.0),
        ("vbar_hop", 4600.0),
        ("arrival", 6100.0),
    ]
    legs = [
        (r.maneuvers[0], (5.0, 30.0, 2.0), 2000.0),
        (r.maneuvers[2], (0.0, 20.0, 0.0), 1500.0),
        (r.maneuvers[3], (0.0, 10.0, 0.0), 1500.0),
    ]
    for burn, target, T in legs:
        d2, _ = _miss_mahalanobis2(r, burn, target, T, n)
        assert d2 < HOP_GATE, (burn.kind, target, d2)
    # the arrival burn stops the chaser: its true velocity just after the burn is zero within
    # the estimate's velocity covariance plus the burn's execution covariance
    stop = r.maneuvers[4]
    before = next(x for x in reversed(r.truth) if x.t_s <= stop.t_s)
    v_after = (cw_stm(n, stop.t_s - before.t_s) @ before.state)[3:] + stop.executed_dv_mps
    e = max((e for e in r.estimates if e.t_s <= stop.t_s), key=lambda e: e.t_s)
    Phi_b = cw_stm(n, stop.t_s - e.t_s)
    C = (Phi_b @ e.P @ Phi_b.T)[3:, 3:] + execution_covariance_6x6(
        stop.dv_mps, stop.magnitude_sigma_frac, stop.pointing_sigma_rad
    )[3:, 3:]
    assert v_after @ np.linalg.solve(C, v_after) < HOP_GATE
    assert np.linalg.norm(v_after) < 0.1 * np.linalg.norm(stop.dv_mps)
