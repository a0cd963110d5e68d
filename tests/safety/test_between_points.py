"""The mean's closest approach between two grid points (``between_points``): a collision
course that crosses the hard-body sphere faster than the grid step is assessed as a dense grid
assesses it. Reference: the same assessment on 100,000 grid points (a 0.057 s step on the LEO
revolution, against 5.7 s at the default 1,000)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rvops.bodies import EARTH, ChiefOrbit
from rvops.dynamics.cw import cw_stm
from rvops.safety.assess import AssessmentConfig, assess_epochs
from rvops.safety.between_points import chord_candidates
from rvops.safety.predictor import predict

LEO = ChiefOrbit.circular(EARTH, 500e3, 0.9)
DENSE = 100_000
P_SMALL = np.diag([0.01, 0.01, 0.01, 1e-8, 1e-8, 1e-8])  # 0.1 m sigmas


def course(speed_mps: float, at_s: float, miss_m: float = 0.0) -> np.ndarray:
    """The HCW state whose free drift passes ``miss_m`` radially from the target at ``at_s``,
    moving along-track at ``speed_mps`` there."""
    there = np.array([miss_m, 0.0, 0.0, 0.0, speed_mps, 0.0])
    return cw_stm(LEO.mean_motion_rad_s, -at_s) @ there


def assess(x, P, radius_m, grid_points=1000, model="cw"):
    cfg = dataclasses.replace(
        AssessmentConfig(), grid_points=grid_points, hardbody_radius_m=radius_m, model=model
    )
    return assess_epochs([0.0], x[None], P[None], LEO, cfg)


@pytest.mark.parametrize(
    "speed_mps, radius_m",
    # each gave a grid maximum Pc of 0 to 2e-7 (and no ellipsoid hit) at 1,000 points
    [(1.0, 0.5), (0.5, 0.5), (3.0, 2.0), (3.0, 0.5)],
)
def test_a_collision_course_between_grid_points_is_found(speed_mps, radius_m):
    x = course(speed_mps, at_s=100.3)
    dense = assess(x, P_SMALL, radius_m, DENSE)
    got = assess(x, P_SMALL, radius_m)
    assert dense.pc_max[0] > 0.99
    # at least the dense grid's maximum (that grid misses the peak by its own step)
    assert got.pc_max[0] >= dense.pc_max[0] * (1 - 1e-9)
    assert got.pc_max[0] == pytest.approx(dense.pc_max[0], rel=1e-4)
    assert got.pc_max_tau_s[0] == pytest.approx(100.3, abs=0.05)
    assert got.pc_max_indicator_name[0] == "between_points"
    assert got.ellipsoid_hit[0]
    assert got.ellipsoid_distance_m[0] < 0.0


def test_a_fast_near_miss_between_grid_points_gets_its_peak():
    # 3 m/s, passing 3 m from a 2 m sphere with 1 m sigmas: Pc ~ 0.1 at the crossing,
    # a step of 17 m between grid points
    P = np.diag([1.0, 1.0, 1.0, 1e-8, 1e-8, 1e-8])
    x = course(3.0, at_s=203.7, miss_m=3.0)
    dense = assess(x, P, 2.0, DENSE)
    got = assess(x, P, 2.0)
    assert 0.01 < dense.pc_max[0] < 0.5
    # the chord's closest approach of the mean, not the Pc's own maximum: within 1 %
    assert got.pc_max[0] == pytest.approx(dense.pc_max[0], rel=1e-2)
    assert got.pc_max[0] <= dense.pc_max[0] * (1 + 1e-6)


@pytest.mark.parametrize("speed_mps", [300.0, 3000.0])
@pytest.mark.parametrize("model", ["cw", "kepler"])
def test_a_fast_course_whose_chord_sags_past_the_sphere_is_found(speed_mps, model):
    # At km/s the Coriolis acceleration 2 n v (~6 m/s^2 at 3 km/s) bends the drift ~25 m off
    # the chord over one 5.7 s step, far outside R + 8 sigma: the chord test screened the
    # crossing out and pc_max read 0. Reference: the Pc at the crossing instant (the course
    # is built through the target's centre at 100.3 s), from the state transition there and
    # an independent quadrature (Ruben's series).
    from tests._support.oracles import ruben_pc

    x = course(speed_mps, at_s=100.3)
    got = assess(x, P_SMALL, 1.0, model=model)
    phi = cw_stm(LEO.mean_motion_rad_s, 100.3)[:3]
    mean, cov = phi @ x, phi @ P_SMALL @ phi.T
    if model == "cw":
        assert np.linalg.norm(mean) < 1e-6
    at_crossing = ruben_pc(mean, cov, 1.0) if model == "cw" else 0.99
    assert got.pc_max[0] >= at_crossing * (1 - 1e-6)
    assert got.pc_max_tau_s[0] == pytest.approx(100.3, abs=1e-3)
    assert got.pc_max_indicator_name[0] == "between_points"
    assert got.ellipsoid_hit[0]


def test_the_two_body_model_is_evaluated_between_points_too():
    x = course(3.0, at_s=100.3)
    dense = assess(x, P_SMALL, 0.5, DENSE, model="kepler")
    got = assess(x, P_SMALL, 0.5, model="kepler")
    assert dense.pc_max[0] > 0.99
    assert got.pc_max[0] >= dense.pc_max[0] * (1 - 1e-9)
    assert got.pc_max[0] == pytest.approx(dense.pc_max[0], rel=1e-4)


@pytest.mark.parametrize("model", ["cw", "kepler", "roe"])
def test_predict_at_is_the_model_on_the_grid(model):
    # each row its own epoch and instant: the same states as the model's whole-grid prediction
    from rvops.safety.between_points import predict_at
    from rvops.safety.predictor import prediction_grid

    grid = prediction_grid(LEO, 1.0, 50)
    rng = np.random.default_rng(7)
    x = np.c_[rng.normal(size=(3, 3)) * 100, rng.normal(size=(3, 3)) * 0.1]
    P = np.tile(np.diag([1.0, 4.0, 0.5, 1e-4, 1e-4, 1e-4]), (3, 1, 1))
    t0 = np.array([0.0, 600.0, 1800.0])
    means, covs = predict(t0, x, P, LEO, grid, model)
    k = np.array([3, 17, 41])
    m_at, c_at = predict_at(t0, x, P, LEO, grid.tau_s[k], model)
    np.testing.assert_allclose(m_at, means[np.arange(3), k, :3], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(c_at, covs[np.arange(3), k], rtol=1e-9, atol=1e-12)


def test_a_resolved_encounter_has_no_candidate():
    # 5 cm/s: the mean moves 0.28 m a step past a 2 m sphere; the grid resolves it
    x = course(0.05, at_s=100.3, miss_m=1.0)
    cfg = AssessmentConfig()
    from rvops.safety.predictor import prediction_grid

    grid = prediction_grid(LEO, cfg.horizon_revs, cfg.grid_points)
    means, cov6 = predict(np.zeros(1), x[None], P_SMALL[None], LEO, grid, arc_layout=True)
    owner, _ = chord_candidates(means, cov6, grid.tau_s, 2.0)
    assert owner.size == 0


def test_an_abort_burn_whose_drift_still_passes_between_grid_points_is_not_recommended():
    # On the 3 m/s course through a 0.5 m sphere, the smallest burns leave the drift on the
    # target, crossing it between grid points: their grid maximum was 0, so one was
    # recommended as safe. The recommended burn must be safe on the dense grid.
    from rvops.dynamics.maneuvers import execution_covariance_6x6
    from rvops.safety.monitor import recommend_abort

    x = course(3.0, at_s=100.3)
    cfg = dataclasses.replace(AssessmentConfig(), hardbody_radius_m=0.5)
    rec = recommend_abort(0.0, x, P_SMALL, LEO, cfg)
    assert rec.found
    after = x + np.r_[np.zeros(3), rec.dv_ric_mps]
    P_after = P_SMALL + execution_covariance_6x6(rec.dv_ric_mps[None, None])[0, 0]
    dense = assess(after, P_after, 0.5, DENSE)
    assert dense.pc_max[0] < cfg.warning_threshold
    assert rec.predicted_pc_max < cfg.warning_threshold


def test_the_unscented_re_evaluation_keeps_a_crossing_between_grid_points():
    # hifi re-evaluates Pc at the grid's indicator instants through J2: it replaced the
    # between-points maximum by the grid's
    x = course(3.0, at_s=100.3)
    cfg = dataclasses.replace(
        AssessmentConfig(), hardbody_radius_m=0.5, ut_reevaluation=True, model="cw"
    )
    got = assess_epochs([0.0], x[None], P_SMALL[None], LEO, cfg)
    assert got.pc_max[0] > 0.99
    assert got.pc_max_indicator_name[0] == "between_points"


def test_a_conjunction_whose_closest_approach_falls_between_grid_instants_keeps_its_peak():
    # Two LEO objects crossing at 7 km/s, the means' closest approach 1 s after the stated
    # TCA: the instantaneous-maximum grid (2.8 s apart over half a period each side) sampled
    # only points kilometres apart and found 0.
    from rvops.dynamics.orbit import chief_state_at
    from rvops.safety.conjunction_assess import assess_conjunction

    s1 = chief_state_at(LEO, np.array([0.0]), j2=False)[0]
    r_hat = s1[:3] / np.linalg.norm(s1[:3])
    v_rel = 7000.0 * np.cross(r_hat, s1[3:] / np.linalg.norm(s1[3:]))  # cross-track
    s2 = s1 + np.r_[-1.0 * v_rel + 5.0 * r_hat, v_rel]  # at the closest approach 1 s later
    cov = np.diag([25.0, 25.0, 25.0, 1e-4, 1e-4, 1e-4])
    a = assess_conjunction(LEO.body.mu_m3_s2, s1, s2, cov, cov, 20.0, mc_samples=0)
    assert a.pc_instant_max > 0.5
    assert a.pc_instant_max_time_s == pytest.approx(1.0, abs=0.01)
