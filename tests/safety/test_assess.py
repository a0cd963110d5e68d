"""Per-epoch assessment: Goggin Exhibit 2 reconstructed (verified by an independent Monte
Carlo of the drift), the radial-hop WARNING -> ABORT case, the passively safe safety circle,
Posch's ellipsoid test vs brute force, the box integral, batching and configuration.

Exhibit 2 reconstruction (the paper gives no numbers for it): Goggin's Mars chief (480 km
circular); combined hard-body radius R = 2 m; the chaser sits on the V-bar at y0 = 10, 15,
20 m and applies the same radial impulse, the one that makes the 10 m start hop exactly onto
the target in half a rev (dvx = -n dy / 4 with dy = -10 m); converged-filter covariance
sigma_pos = 0.05 m, sigma_vel = 2e-5 m/s per axis. The 10 m arc passes through the target,
the 15 m and 20 m arcs miss it by 5 m and 10 m. As in the paper: for 10 m the Pc is near 1,
the Pc where the nominal passes through the target is lower than the maximum (the grown
covariance extends beyond the hard body) and the maximum comes earlier; for 15 m and 20 m the
maximum moves (later, past the closest approach, where the grown covariance reaches the
sphere) and drops.
"""

import numpy as np
import pytest
from scipy.linalg import expm

from rvops.bodies import MARS, ChiefOrbit
from rvops.dynamics.cw import cw_matrix, cw_stm, radial_hop_dv
from rvops.errors import ConfigError, InputError
from rvops.safety.assess import AssessmentConfig, assess_epochs
from rvops.safety.ellipsoid import K_3SIGMA_3D, ellipsoid_distance
from rvops.safety.monitor import SafetyState, run_monitor
from rvops.safety.predictor import predict_cw, prediction_grid
from rvops.safety.probability import pc_sphere

CHIEF = ChiefOrbit.circular(MARS, 480e3)
N = CHIEF.mean_motion_rad_s
T = CHIEF.period_s
R = 2.0
P_EXH2 = np.diag([0.05] * 3 + [2e-5] * 3) ** 2
MC_SAMPLES = 200_000
N_SE = 4.0  # MC agreement: 4 standard errors
# The one-rev HCW prediction is linear-Gaussian, so the drift MC must agree with pc_sphere.


def _exhibit2_states():
    x = np.zeros((3, 6))
    x[:, 1] = [10.0, 15.0, 20.0]
    x[:, 3] = radial_hop_dv(-10.0, N)
    return x


@pytest.fixture(scope="module")
def exhibit2():
    x = _exhibit2_states()
    P = np.broadcast_to(P_EXH2, (3, 6, 6)).copy()
    cfg = AssessmentConfig(hardbody_radius_m=R, horizon_mc_samples=2000, seed=4)
    return x, P, assess_epochs(np.zeros(3), x, P, CHIEF, cfg)


def test_exhibit2_max_pc_near_one_for_10m_and_instant_moves(exhibit2):
    _, _, a = exhibit2
    assert a.pc_max[0] > 0.95
    assert a.pc_max[0] > a.pc_max[1] > a.pc_max[2]
    # where the nominal passes through the target (min range ~ 0, half a rev) Pc is lower
    assert a.min_range_m[0] < 0.05
    assert a.min_range_tau_s[0] == pytest.approx(T / 2, rel=0.01)
    m, c = predict_cw(_exhibit2_states()[:1], P_EXH2[None], prediction_grid(CHIEF, 1.0, 1000))
    g = int(np.argmin(np.linalg.norm(m[0, :, :3], axis=1)))
    assert pc_sphere(m[0, g, :3], c[0, g], R) < a.pc_max[0] - 0.01
    # the instant of maximum Pc moves: before the pass-through for 10 m, later for 15 / 20 m
    assert a.pc_max_tau_s[0] < a.min_range_tau_s[0]
    assert a.pc_max_tau_s[0] < a.pc_max_tau_s[1] < a.pc_max_tau_s[2]
    assert a.pc_max_tau_s[1] > a.min_range_tau_s[1]
    # nearly every potential trajectory of the 10 m case enters the sphere at some time
    # ("almost 100 %", Goggin); and the union over time is >= the best single instant
    assert a.horizon_pc[0] > 0.97
    se = np.maximum(a.horizon_pc_stderr, 1.0 / 2000)  # binomial se is 0 at p = 0: floor 1/S
    assert np.all(a.horizon_pc + N_SE * se >= a.pc_max)


def test_exhibit2_pc_matches_independent_drift_monte_carlo(exhibit2):
    x, P, a = exhibit2
    rng = np.random.default_rng(8)
    for b in range(3):
        s = rng.multivariate_normal(x[b], P[b], MC_SAMPLES)
        pos = s @ expm(cw_matrix(N) * a.pc_max_tau_s[b])[:3].T
        p = np.mean(np.linalg.norm(pos, axis=1) <= R)
        se = np.sqrt(max(p * (1 - p), 1.0 / MC_SAMPLES) / MC_SAMPLES)
        assert abs(p - a.pc_max[b]) <= N_SE * se


def test_ellipsoid_minimum_and_box_integral(exhibit2):
    x, P, a = exhibit2
    grid = prediction_grid(CHIEF, 1.0, 1000)
    m, c = predict_cw(x, P, grid)
    d = ellipsoid_distance(np.zeros(3), m[..., :3], c, K_3SIGMA_3D)
    np.testing.assert_allclose(a.ellipsoid_distance_m, d.min(1), rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(a.ellipsoid_hit, d.min(1) < 0)
    hit = a.ellipsoid_hit
    assert hit[0]
    assert not hit[2]
    assert np.all(np.isnan(a.pc_box[~hit]))
    # the box (half extents R) contains the sphere: box Pc >= sphere Pc at the same instant
    pc_same = pc_sphere(a.pc_max_mean[hit], a.pc_max_cov[hit], R)
    assert np.all(a.pc_box[hit] >= pc_same * (1 - 1e-6))
    assert np.all(a.pc_box[hit] <= 1.0)


def test_recording_arrays_have_the_documented_shapes(exhibit2):
    _, _, a = exhibit2
    assert a.arc_means.shape == (3, 100, 3)
    assert a.arc_means.dtype == np.float32
    assert a.ellipsoid_means.shape == (3, 5, 3)
    assert a.ellipsoid_covs.shape == (3, 5, 3, 3)
    assert a.pc_max_mean.shape == (3, 3)
    assert a.pc_max_cov.shape == (3, 3, 3)
    assert a.arc_tau_s[0] == 0.0
    assert a.arc_tau_s[-1] == pytest.approx(T)
    assert set(a.pc_max_indicator_name) <= set(a.indicator_names)


def _hop_epochs():
    """5 hold epochs at +50 m on V-bar, then a radial hop to the target (Goggin's ballistic
    case, Exhibit 5-6), epochs every 60 s, converged covariance (0.02 m, 1e-5 m/s)."""
    t_hold = np.arange(5) * 60.0
    x_hold = np.tile([0.0, 50.0, 0, 0, 0, 0], (5, 1))
    x_hop0 = np.array([0.0, 50.0, 0, radial_hop_dv(-50.0, N), 0, 0])
    t_hop = np.arange(1, 8) * 60.0
    x_hop = cw_stm(N, t_hop) @ x_hop0
    t = np.r_[t_hold, t_hold[-1] + t_hop]
    P = np.broadcast_to(np.diag([0.02] * 3 + [1e-5] * 3) ** 2, (t.size, 6, 6)).copy()
    return t, np.r_[x_hold, x_hop], P


def test_radial_hop_pc_near_one_and_monitor_warns_then_aborts():
    t, x, P = _hop_epochs()
    cfg = AssessmentConfig(hardbody_radius_m=R, grid_points=300)
    a = assess_epochs(t, x, P, CHIEF, cfg)
    assert np.all(a.pc_max[:5] < 1e-9)
    assert np.all(a.pc_max[5:] > 0.999)
    res = run_monitor(t, x, P, a, CHIEF, cfg)
    states = res.states
    assert np.all(states[:5] == SafetyState.NOMINAL)
    assert list(states[5:8]) == [SafetyState.WARNING, SafetyState.WARNING, SafetyState.ABORT]
    assert [tr.to_state for tr in res.transitions][:2] == [SafetyState.WARNING, SafetyState.ABORT]
    (rec,) = res.aborts
    assert rec.index == 7
    assert rec.found
    assert rec.predicted_pc_max < cfg.warning_threshold


def test_safety_circle_stays_nominal_with_negligible_pc():
    """A 2x1 relative ellipse centred on the target (radial 20 m, in-track 40 m) with a 10 m
    cross-track motion in quadrature: |r| >= 20 m at all times (Breger's safety circle)."""
    rho_x, rho_z = 20.0, 10.0
    x0 = np.array([0.0, 2 * rho_x, rho_z, N * rho_x, 0.0, 0.0])
    t = np.linspace(0, T, 12, endpoint=False)
    x = cw_stm(N, t) @ x0
    P = np.broadcast_to(P_EXH2, (t.size, 6, 6)).copy()
    cfg = AssessmentConfig(hardbody_radius_m=R, grid_points=500)
    a = assess_epochs(t, x, P, CHIEF, cfg)
    assert np.all(a.pc_max < 1e-9)
    assert np.all(a.min_range_m > 19.0)
    assert not a.ellipsoid_hit.any()
    res = run_monitor(t, x, P, a, CHIEF, cfg)
    assert np.all(res.states == SafetyState.NOMINAL)
    assert res.transitions == []


def test_batching_does_not_change_results(exhibit2):
    x, P, a = exhibit2
    cfg = AssessmentConfig(hardbody_radius_m=R, batch_points=1000)  # one epoch per batch
    b = assess_epochs(np.zeros(3), x, P, CHIEF, cfg)
    for name in ("pc_max", "pc_max_tau_s", "ellipsoid_distance_m", "mahalanobis_distance"):
        # batched pc_sphere may round differently in the last bit: 1e-13 relative
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-13)


def test_unscented_and_roe_models_agree_with_cw_at_10m():
    x = _exhibit2_states()[:1]
    P = P_EXH2[None]
    lin = assess_epochs([0.0], x, P, CHIEF, AssessmentConfig(hardbody_radius_m=R, grid_points=300))
    ut = assess_epochs(
        [0.0],
        x,
        P,
        CHIEF,
        AssessmentConfig(hardbody_radius_m=R, grid_points=300, ut_reevaluation=True),
    )
    roe = assess_epochs(
        [0.0], x, P, CHIEF, AssessmentConfig(hardbody_radius_m=R, grid_points=300, model="roe")
    )
    # 10 m from the target nonlinearity and J2 over half a rev move the mean by < 1 cm,
    # so the Pc changes by well under 0.02
    assert ut.pc_max[0] == pytest.approx(lin.pc_max[0], abs=0.02)
    assert ut.linear_pc_max[0] == lin.pc_max[0]
    assert roe.pc_max[0] == pytest.approx(lin.pc_max[0], abs=0.02)


def test_bad_config_and_inputs_raise():
    with pytest.raises(ConfigError, match="model must be one of"):
        AssessmentConfig(model="sgp4")
    with pytest.raises(ConfigError, match="hardbody_radius_m"):
        AssessmentConfig(hardbody_radius_m=-1.0)
    with pytest.raises(ConfigError, match="grid_points"):
        AssessmentConfig(grid_points=1)
    with pytest.raises(InputError, match="expected t_s"):
        assess_epochs([0.0, 1.0], np.zeros((1, 6)), np.zeros((1, 6, 6)), CHIEF)
    bad = np.eye(6)[None].copy()
    bad[0, 0, 1] = 1.0
    with pytest.raises(InputError, match="not symmetric"):
        assess_epochs([0.0], np.zeros((1, 6)), bad, CHIEF)


def test_ellipsoid_distance_bounds_bracket_eberly():
    """The screens' lower / upper bounds (cheap ones + supporting planes + chords) bracket
    Eberly's signed distance (tested against brute force in test_ellipsoid.py) on random
    ellipsoids up to condition number 1e8, the target inside and outside."""
    from rvops.safety.ellipsoid_bounds import ellipsoid_distance_bounds

    rng = np.random.default_rng(21)
    n = 3000
    Q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    s = 10.0 ** rng.uniform(-2, 2, (n, 3))
    cov = np.einsum("nij,nj,nkj->nik", Q, s**2, Q)
    mean = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-2, 2, (n, 1))
    k = K_3SIGMA_3D
    d = ellipsoid_distance(np.zeros(3), mean, cov, k)
    lo, up, M = ellipsoid_distance_bounds(mean, cov, k)
    tol = 1e-9 * (np.abs(d) + np.sqrt(k * np.trace(cov, axis1=1, axis2=2)))
    inside = k > M**2
    assert 0.2 < inside.mean() < 0.8
    assert np.all(lo <= d + tol)
    assert np.all(d <= up + tol)


def _floor_epochs():
    """The hop epochs plus V-bar holds at 10-33 m whose Pc spans many decades."""
    t, x, P = _hop_epochs()
    holds = np.zeros((7, 6))
    holds[:, 1] = [10.0, 15.0, 20.0, 24.0, 27.0, 30.0, 33.0]
    Ph = np.broadcast_to(np.diag([0.1] * 3 + [1e-4] * 3) ** 2, (7, 6, 6))
    return np.r_[t, t[-1] + 60.0 * np.arange(1, 8)], np.r_[x, holds], np.r_[P, Ph]


def test_grid_check_floor_changes_no_state_and_no_value_above_it():
    """check_floor (default 1e-3 x threshold) vs the check down to PC_FLOOR: identical states;
    identical max Pc where the exact value is >= the floor; below it the reported value is a
    lower bound and ``pc_max_upper`` (<= floor) an upper bound of the exact one."""
    t, x, P = _floor_epochs()
    fast = AssessmentConfig(hardbody_radius_m=R, grid_points=300)
    exact = AssessmentConfig(hardbody_radius_m=R, grid_points=300, grid_check_floor=0.0)
    assert fast.check_floor == pytest.approx(1e-8)
    a, b = assess_epochs(t, x, P, CHIEF, fast), assess_epochs(t, x, P, CHIEF, exact)
    above = b.pc_max >= fast.check_floor
    assert above.sum() >= 7  # both sides of the floor are exercised
    assert (~above & (b.pc_max > 1e-15)).sum() >= 2
    np.testing.assert_allclose(a.pc_max[above], b.pc_max[above], rtol=1e-12)
    assert np.all(a.pc_max[~above] <= b.pc_max[~above] * (1 + 1e-12))
    assert np.all(b.pc_max[~above] <= a.pc_max_upper[~above] * (1 + 1e-6))
    assert np.all(a.pc_max_upper[~above] <= fast.check_floor)
    sa = run_monitor(t, x, P, a, CHIEF, fast, recommend=False).states
    sb = run_monitor(t, x, P, b, CHIEF, exact, recommend=False).states
    np.testing.assert_array_equal(sa, sb)
    with pytest.raises(ConfigError, match="grid_check_floor"):
        AssessmentConfig(grid_check_floor=1e-5)
