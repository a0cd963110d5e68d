"""The long-horizon P_col of every plan: the drift-exit bound against dense HCW propagation, and
the Table 1 plans (pipelines/plans/breger_table1.toml) checked with aborts propagated
independently (tests/_support/safe_lp_truth.py: cw_stm coasts, solve_ivp thrust arcs) over ten
orbits after the safe sequence."""

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from rvops.cli import app
from rvops.dynamics.cw import cw_stm
from rvops.guidance.safe_lp import plan, plan_table
from rvops.guidance.safe_metrics import drift_exit_s, end_of_sequence_states, long_horizon_s
from rvops.guidance.safe_modes import DEFAULT_MODE, LONG_HORIZON_REVS, MAX_DRIFT_REVS, MODES
from rvops.plan.plan_file import load_problem
from tests._support.safe_lp_truth import SAMPLES_PER_STEP, truth_abort

PLAN = Path(__file__).parents[2] / "pipelines" / "plans" / "breger_table1.toml"
N_RAD_S = 0.001
PERIOD_S = 2.0 * np.pi / N_RAD_S
TRUTH_ORBITS = 10  # independent propagation after the safe sequence
# safe over the imposed (one-orbit) horizon only; the a-priori aborts re-enter ~5.6 orbits after
# their one-orbit sequence, beyond a fixed 3-orbit horizon
ONE_ORBIT_SAFE = ("passive", "active_apriori", "active_optimized")


def _last_time_in_slab(states, t_s, center_y, half_y):
    """Brute force: last sampled time the along-track coordinate is inside the box's slab."""
    y = np.einsum("tij,bj->bti", cw_stm(N_RAD_S, t_s)[:, 1:2, :], states)[..., 0]
    inside = np.abs(y - center_y) < half_y
    last = np.where(inside.any(axis=1), t_s[inside.shape[1] - 1 - np.argmax(inside[:, ::-1], 1)], 0)
    return last, inside


def test_drift_exit_bounds_the_last_along_track_visit_and_is_tight_within_one_orbit():
    rng = np.random.default_rng(7)
    b = 200
    states = np.column_stack(
        [rng.normal(0, 2, b), rng.normal(0, 20, b), rng.normal(0, 1, b)]
        + [rng.normal(0, 2e-3, b), rng.normal(0, 2e-3, b), rng.normal(0, 1e-3, b)]
    )
    # half of them near drift-free (y_dot = -2 n x): a drift of ~2 m per orbit
    states[::2, 4] = -2 * N_RAD_S * states[::2, 0] + rng.normal(0, 1e-4, b // 2)
    center_y, half_y = 3.0, 2.0
    t_s = np.arange(1, 60 * 1000 + 1) * PERIOD_S / 1000  # 60 orbits, 6.3 s apart
    exit_s = drift_exit_s(N_RAD_S, states, center_y, half_y)
    last_s, inside = _last_time_in_slab(states, t_s, center_y, half_y)
    rate = np.abs(6 * N_RAD_S * states[:, 0] + 3 * states[:, 4])
    covered = exit_s < 59 * PERIOD_S  # the brute force sees the whole reach interval
    assert covered.sum() > 150
    assert inside[covered].any(axis=1).sum() > 50
    # never in the slab after the bound (under HCW the drift does not come back)
    assert np.all(last_s[covered] <= exit_s[covered] + 1e-6)
    # tight: the oscillation sweeps its full amplitude each orbit, so when it drifts less than
    # the slab's width per orbit the last visit is within one orbit of the bound
    slow = covered & (rate * PERIOD_S < 2 * half_y) & (exit_s > 0)
    assert slow.sum() > 20
    assert np.all(last_s[slow] >= exit_s[slow] - PERIOD_S)


def test_drift_exit_of_drift_free_and_receding_orbits():
    # a safety circle (drift-free: y_dot = -2 n x) around the box: periodic, reachable forever
    circle = np.array([[-4.0, 0.0, 0.0, 0.0, 8e-3, 0.0]])
    assert drift_exit_s(N_RAD_S, circle, 0.0, 1.0)[0] == np.inf
    # the same circle 100 m down-track cannot reach the box: never again
    far = circle + [0.0, 100.0, 0.0, 0.0, 0.0, 0.0]
    assert drift_exit_s(N_RAD_S, far, 0.0, 1.0)[0] == 0.0
    # x0 = 1 m at rest: drifts to -y at 6 n x0 = 6 mm/s around y_c = 50 m with a 2 * 3 x0 = 6 m
    # along-track swing; a box 100 m ahead is never reached again, one at 0 until y_c < -7 m
    ahead = np.array([[1.0, 50.0, 0.0, 0.0, 0.0, 0.0]])
    assert drift_exit_s(N_RAD_S, ahead, 100.0, 1.0)[0] == 0.0
    assert drift_exit_s(N_RAD_S, ahead, 0.0, 1.0)[0] == pytest.approx(57.0 / 6e-3, rel=1e-12)


@pytest.fixture(scope="module")
def problem():
    return load_problem(PLAN)


@pytest.fixture(scope="module")
def results(problem):
    return {m: plan(problem, m) for m in (*ONE_ORBIT_SAFE, DEFAULT_MODE)}


def _truth_hits(problem, r, seq_name):
    """{T: first entry time after the failure (s)} of the aborts that enter the target within
    the safe sequence plus TRUTH_ORBITS orbits, propagated independently."""
    safe_dv = r.safe_dv_mps.get(seq_name, np.zeros((0, 3)))
    steps_after = len(safe_dv) + TRUTH_ORBITS * problem.steps_per_orbit
    out = {}
    for T in range(problem.steps):
        dv = safe_dv if T in problem.failure_steps else np.zeros((0, 3))
        pos, _ = truth_abort(problem, problem.x0, r.dv_mps, T, dv, steps_after)
        inside = problem.target.contains(pos)
        if inside.any():
            out[T] = (np.argmax(inside) + 1) * problem.dt_s / SAMPLES_PER_STEP
    return out


def _weights(problem, steps):
    f = problem.failure_probability
    return sum((1 - f) ** T * f for T in steps)


@pytest.mark.slow  # the module's plan fixture solves four MILPs
@pytest.mark.parametrize("mode", ONE_ORBIT_SAFE)
def test_one_orbit_safe_plans_report_their_late_re_entries(problem, results, mode):
    r = results[mode]
    seq = r.sequences[0]
    assert r.p_col == 0.0  # safe over the imposed horizon ...
    hits = _truth_hits(problem, r, seq.name)
    assert sorted(hits) == r.colliding_failure_steps_long[seq.name]
    assert len(hits) >= 3
    one_orbit_s = problem.horizon_steps * problem.dt_s
    assert min(hits.values()) > one_orbit_s  # ... re-entering after it
    assert r.p_col_long == pytest.approx(_weights(problem, hits), rel=1e-12)
    assert r.p_col_long > 1e-3  # the 0.0049, same as the plan without safety
    # the truth window covers every abort's long horizon, so nothing was missed
    span = long_horizon_s(
        problem, end_of_sequence_states(problem, seq, r.signed_mmps, np.array(sorted(hits)))
    )
    assert np.all(span <= TRUTH_ORBITS * 2 * np.pi / problem.n_rad_s)


@pytest.mark.slow
def test_default_mode_is_safe_over_the_long_horizon(problem, results):
    r = results[DEFAULT_MODE]
    assert MODES[DEFAULT_MODE].invariant
    assert r.p_col_long <= 1e-6
    assert _truth_hits(problem, r, "passive") == {}
    assert r.long_horizon_unresolved_steps == []


@pytest.mark.slow
def test_plan_table_and_plan_json_carry_the_long_horizon(problem, tmp_path):
    table = plan_table(problem, ["passive", DEFAULT_MODE])
    row = next(line for line in table.splitlines() if f">= {LONG_HORIZON_REVS} orbits" in line)
    assert row.split()[-2:] == ["0.0049", "0.0000"]
    out = tmp_path / "plan.json"
    res = CliRunner().invoke(app, ["plan", str(PLAN), "-o", str(out)])  # the default mode
    assert res.exit_code == 0, res.output
    assert f"P_col 0.0000 (>= {LONG_HORIZON_REVS} orbits: 0.0000)" in res.output
    doc = json.loads(out.read_text())
    assert doc["mode"] == DEFAULT_MODE
    assert doc["p_col_long"] == 0.0
    assert doc["colliding_failure_steps_long"] == {"passive": []}
    assert doc["long_horizon"]["min_orbits"] == LONG_HORIZON_REVS
    assert doc["long_horizon"]["max_orbits"] == MAX_DRIFT_REVS
    assert doc["long_horizon"]["unresolved_failure_steps"] == []
