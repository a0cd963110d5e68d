"""The UKF's fixed-step RK4 relative propagator against rvops.dynamics.orbit.propagate_relative
(DOP853, rtol 1e-12) and its specialised frame conversion against rvops.frames."""

import numpy as np

from rvops.bodies import EARTH, MARS, ChiefOrbit
from rvops.dynamics.orbit import acceleration, chief_state_at, propagate_relative
from rvops.estimation.relative_dynamics import chief_frame, delta_to_ric, propagate_relative_states
from rvops.frames import inertial_delta_to_ric

# RK4 at h = 20 s in LEO: error ~(n h)^5 per step; observed 0.25 mm after 3 revs at ~1 km,
# far below the 0.1 m measurement noise the filter sees.
POS_TOL_M = 1e-3
VEL_TOL_MPS = 1e-6
FRAME_ATOL = 1e-12  # the same formulas, rounding only


def test_rk4_matches_dop853_over_three_leo_revs():
    chief = ChiefOrbit.circular(EARTH, 400e3, np.radians(85.0))
    n = chief.mean_motion_rad_s
    rel0 = np.array(
        [[200.0, 1000.0, 0.0, 0.0, -2 * n * 200.0, n * 300.0], [-500, 0, 300, 0.1, 0.2, -0.3]]
    )
    t = np.arange(0.0, 3 * chief.period_s, 60.0)
    ref = propagate_relative(chief, rel0, t, j2=True)
    x = rel0.copy()
    err_r = err_v = 0.0
    for k in range(1, t.size):
        c0, c1 = chief_state_at(chief, t[k - 1]), chief_state_at(chief, t[k])
        x = propagate_relative_states(EARTH, c0, c1, x, t[k] - t[k - 1], True, 20.0)
        err_r = max(err_r, np.max(np.abs(x[:, :3] - ref[:, k, :3])))
        err_v = max(err_v, np.max(np.abs(x[:, 3:] - ref[:, k, 3:])))
    assert err_r < POS_TOL_M
    assert err_v < VEL_TOL_MPS


def test_one_long_step_call_bridges_a_gap():
    chief = ChiefOrbit.circular(MARS, 479e3)
    rel0 = np.array([[0.0, 50.0, 0.0, 0.001, 0.0, 0.0]])
    ref = propagate_relative(chief, rel0, [600.0], j2=True)[:, 0]
    x = propagate_relative_states(
        MARS, chief_state_at(chief, 0.0), chief_state_at(chief, 600.0), rel0, 600.0, True
    )
    np.testing.assert_allclose(x, ref, atol=1e-6)


def test_specialised_frame_conversion_matches_rvops_frames():
    chief = ChiefOrbit.circular(EARTH, 400e3, np.radians(85.0))
    c = chief_state_at(chief, 1234.0)
    rng = np.random.default_rng(0)
    delta = rng.normal(0, 100, (5, 6))
    acc = acceleration(EARTH, c[:3], None, True)
    np.testing.assert_allclose(
        delta_to_ric(delta, *chief_frame(EARTH, c, True)),
        inertial_delta_to_ric(c, delta, acc),
        atol=FRAME_ATOL,
    )
