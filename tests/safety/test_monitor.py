"""Monitor state machine on synthetic Pc series (Posch sec. 4.3, 5.3; Goggin capture) and the
abort recommendation checked against an independent brute-force Pc scan."""

from types import SimpleNamespace

import numpy as np
import pytest

from rvops.bodies import MARS, ChiefOrbit
from rvops.dynamics.cw import cw_stm, radial_hop_dv
from rvops.dynamics.maneuvers import execution_covariance_6x6
from rvops.errors import InputError
from rvops.safety.assess import AssessmentConfig
from rvops.safety.monitor import (
    SafetyState,
    abort_candidates,
    classify_states,
    ei_separating_dv,
    recommend_abort,
    run_monitor,
)
from rvops.safety.probability import pc_sphere

S = SafetyState
THRESHOLD = 1e-5


def test_states_and_transitions_on_a_synthetic_series():
    pc = np.array([0, 1e-7, 2e-5, 3e-5, 1e-7, 2e-5, 2e-5, 4e-5, 1e-3, 1e-9, 1e-9, 0.5])
    hit = np.array([0, 1, 1, 1, 1, 1, 1, 1, 1, 0, 0, 1], bool)
    rng = np.array([50, 40, 30, 25, 20, 18, 15, 12, 10, 8, 1.5, 5.0])
    states = classify_states(pc, hit, rng, 2.0, THRESHOLD, 3)
    expected = [S.NOMINAL, S.CAUTION, S.WARNING, S.WARNING, S.CAUTION, S.WARNING, S.WARNING,
                S.ABORT, S.ABORT, S.NOMINAL, S.CAPTURED, S.CAPTURED]  # fmt: skip
    np.testing.assert_array_equal(states, expected)
    t = np.arange(pc.size) * 10.0
    fake = SimpleNamespace(pc_max=pc, ellipsoid_hit=hit)
    x = np.zeros((pc.size, 6))
    x[:, 1] = rng
    cfg = AssessmentConfig(hardbody_radius_m=2.0)
    res = run_monitor(t, x, np.zeros((pc.size, 6, 6)), fake, None, cfg, recommend=False)
    got = [(tr.index, tr.from_state, tr.to_state) for tr in res.transitions]
    assert got == [
        (1, S.NOMINAL, S.CAUTION), (2, S.CAUTION, S.WARNING), (4, S.WARNING, S.CAUTION),
        (5, S.CAUTION, S.WARNING), (7, S.WARNING, S.ABORT), (9, S.ABORT, S.NOMINAL),
        (10, S.NOMINAL, S.CAPTURED),
    ]  # fmt: skip
    assert list(res.state_names[[0, 7, 11]]) == ["NOMINAL", "ABORT", "CAPTURED"]


def test_threshold_is_inclusive_and_n_is_configurable():
    states = classify_states([1e-5, 1e-5], [True, True], [9, 9], 2.0, 1e-5, 2)
    np.testing.assert_array_equal(states, [S.WARNING, S.ABORT])
    states = classify_states([1e-5] * 3, [True] * 3, [9] * 3, 2.0, 1e-5, 1)
    np.testing.assert_array_equal(states, [S.ABORT] * 3)


def _brute_max_pc(x, P, chief, cfg):
    tau = np.linspace(0, cfg.horizon_revs * chief.period_s, cfg.grid_points)
    phi = cw_stm(chief.mean_motion_rad_s, tau)[:, :3]
    return pc_sphere(phi @ x, phi @ P @ np.swapaxes(phi, 1, 2), cfg.hardbody_radius_m).max()


def test_abort_recommendation_is_the_smallest_safe_candidate():
    chief = ChiefOrbit.circular(MARS, 480e3)
    n = chief.mean_motion_rad_s
    x0 = np.array([0, 30.0, 0, radial_hop_dv(-30.0, n), 0, 0])
    x = cw_stm(n, 0.1 * chief.period_s) @ x0  # early on a collision hop
    P = np.diag([0.05] * 3 + [2e-5] * 3) ** 2
    cfg = AssessmentConfig(hardbody_radius_m=2.0, grid_points=300)
    assert _brute_max_pc(x, P, chief, cfg) > 0.5
    rec = recommend_abort(100.0, x, P, chief, cfg, index=4)
    assert rec.found
    assert rec.index == 4
    dv6 = np.r_[np.zeros(3), rec.dv_ric_mps]
    Pm = P + execution_covariance_6x6(rec.dv_ric_mps)
    pc = _brute_max_pc(x + dv6, Pm, chief, cfg)
    assert pc < THRESHOLD
    assert rec.predicted_pc_max == pytest.approx(pc, rel=1e-9, abs=1e-15)
    names, dvs = abort_candidates()
    dvs = np.concatenate([dvs, ei_separating_dv(x, n)[0]])  # the family includes designed e/i
    smaller = np.linalg.norm(dvs, axis=1) < rec.dv_mps * (1 - 1e-9)
    for dv in dvs[smaller]:
        pc_small = _brute_max_pc(
            x + np.r_[np.zeros(3), dv], P + execution_covariance_6x6(dv), chief, cfg
        )
        assert pc_small >= THRESHOLD


def test_monitor_rejects_mismatched_inputs():
    fake = SimpleNamespace(pc_max=np.zeros(3), ellipsoid_hit=np.zeros(3, bool))
    with pytest.raises(InputError, match="run_monitor"):
        run_monitor(
            np.zeros(3), np.zeros((2, 6)), np.zeros((2, 6, 6)), fake, None, AssessmentConfig()
        )


def test_vectorised_recommendations_equal_single_epoch_calls():
    """recommend_aborts over several epochs (one batched prediction) = one call per epoch."""
    from rvops.safety.monitor import recommend_aborts

    chief = ChiefOrbit.circular(MARS, 480e3)
    n = chief.mean_motion_rad_s
    x0 = np.array([0, 30.0, 0, radial_hop_dv(-30.0, n), 0, 0])
    x = cw_stm(n, np.array([0.1, 0.2, 0.3]) * chief.period_s) @ x0
    P = np.broadcast_to(np.diag([0.05] * 3 + [2e-5] * 3) ** 2, (3, 6, 6))
    cfg = AssessmentConfig(hardbody_radius_m=2.0, grid_points=200, batch_points=20_000)
    many = recommend_aborts([1.0, 2.0, 3.0], x, P, chief, cfg, [4, 5, 6])
    for e, rec in enumerate(many):
        one = recommend_abort(float(e + 1), x[e], P[e], chief, cfg, index=e + 4)
        assert (rec.index, rec.candidate, rec.found) == (one.index, one.candidate, one.found)
        assert rec.predicted_pc_max == pytest.approx(one.predicted_pc_max, rel=1e-12, abs=1e-300)


def test_unarmed_epochs_show_alarm_level_pc_as_caution_and_abort_counts_from_arming():
    # Pc at alarm level from the first epoch; the monitor arms at epoch 4 (filter converged).
    pc = np.array([0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 1e-9])
    hit = np.zeros(pc.size, bool)
    rng_m = np.full(pc.size, 50.0)
    armed = np.arange(pc.size) >= 4
    states = classify_states(pc, hit, rng_m, 2.0, 1e-5, 3, armed=armed)
    names = [SafetyState(int(s)).name for s in states]
    assert names == ["CAUTION"] * 4 + ["WARNING", "WARNING", "ABORT", "NOMINAL"]
    # Without the mask the same series aborts at its third epoch.
    unarmed = [SafetyState(int(s)).name for s in classify_states(pc, hit, rng_m, 2.0, 1e-5, 3)]
    assert unarmed[:3] == ["WARNING", "WARNING", "ABORT"]


# Radial/cross-track separation of the designed e/i candidates: sampled on 4,000 points of a
# revolution, so the sampled minimum is within (2 pi / 4000)^2 / 2 ~ 1.2e-6 relative of the true one.
EI_SEPARATION_REL = 1e-5


@pytest.mark.parametrize("fraction_index", [0, 1])
def test_ei_separating_impulse_gives_parallel_ei_and_the_designed_separation(fraction_index):
    # Independent check by HCW propagation: after the impulse the radial/cross-track motion
    # is an ellipse whose minimum distance from the V-bar axis is f |(E_c, I_c)| (parallel
    # e/i); before the impulse it is ~0 (perpendicular-ish e/i of an arbitrary state).
    chief = ChiefOrbit.circular(MARS, 480e3)
    n = chief.mean_motion_rad_s
    rng = np.random.default_rng(fraction_index)
    for _ in range(5):
        x0 = rng.normal(0, 20.0, 3)
        v = rng.normal(0, 0.01, 3)
        v[1] = -2.0 * n * x0[0]  # no drift (x_c = 0), so the R-N motion is a closed ellipse
        x = np.r_[x0, v]
        dv = ei_separating_dv(x, n)[0]
        assert np.all(dv[:, 1] == 0.0)  # radial + cross-track only: drift unchanged
        c1 = np.hypot(-(3 * x0[0] + 2 * v[1] / n), x0[2])
        tau = np.linspace(0, chief.period_s, 4000)
        for k in (2 * fraction_index, 2 * fraction_index + 1):
            after = cw_stm(n, tau) @ (x + np.r_[0, 0, 0, dv[k]])
            sep = np.hypot(after[:, 0], after[:, 2]).min()
            f = (0.5, 1.0)[fraction_index]
            assert sep == pytest.approx(f * c1, rel=EI_SEPARATION_REL)


def test_after_capture_is_every_epoch_after_the_capture_epoch():
    from rvops.safety.states import SafetyState as S
    from rvops.safety.states import after_capture

    states = np.array([S.NOMINAL, S.ABORT, S.CAPTURED, S.CAPTURED, S.CAPTURED], np.int8)
    assert after_capture(states).tolist() == [False, False, False, True, True]
    # a batch after a capture in an earlier one: every epoch
    assert after_capture(states[2:], captured_before=True).tolist() == [True, True, True]
    assert after_capture(states[:2], captured_before=False).tolist() == [False, False]
    assert after_capture(np.zeros(0, np.int8), captured_before=True).size == 0
