"""Filter step cost: CW Kalman filter predict + update, J2 UKF predict + update (median per step).

Goggin's baseline: Mars 479 km, hold at +50 m V-bar, one 0.1 m fix every 5 s. The measurement
objects are built beforehand (input parsing is not part of a filter step).
"""

from __future__ import annotations

import numpy as np

from benchmarks import BenchRow, measure
from rvops.bodies import MARS, ChiefOrbit
from rvops.estimation.acceleration_budget import Dynamics
from rvops.estimation.kalman import CWKalmanFilter
from rvops.estimation.measurements import PositionMeasurement
from rvops.estimation.navigation import make_navigation_filter
from rvops.estimation.ukf import J2UnscentedFilter

DT_S = 5.0
HOLD = np.array([0.0, 50.0, 0.0, 0.0, 0.0, 0.0])
P0 = np.diag([0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-4])


def _stepper(filt, n_steps: int):
    rng = np.random.default_rng(0)
    R = 0.01 * np.eye(3)
    fixes = [
        PositionMeasurement(DT_S * (k + 1), HOLD[:3] + 0.1 * rng.standard_normal(3), R)
        for k in range(n_steps)
    ]
    filt.initialize(0.0, HOLD, P0)
    it = iter(fixes)
    return lambda: filt.step(next(it))


def run(quick: bool) -> list[BenchRow]:
    chief = ChiefOrbit.circular(MARS, 479e3)
    repeat, number = (5, 200) if quick else (11, 1000)
    n_steps = (repeat + 1) * number + 1
    rows = []
    kf = _stepper(CWKalmanFilter(chief.mean_motion_rad_s), n_steps)  # fixed q = 0
    t = measure(kf, repeat, number)
    rows.append(
        BenchRow(
            "filters",
            "kf_step",
            t.cpu_s,
            t.wall_s,
            repeat,
            note=f"CW KF predict + gated update, 5 s step; medians of {number}-step runs",
        )
    )
    budget = _stepper(make_navigation_filter("kf", chief, Dynamics()), n_steps)
    t = measure(budget, repeat, number)
    rows.append(
        BenchRow(
            "filters",
            "kf_step_budget",
            t.cpu_s,
            t.wall_s,
            repeat,
            note="CW KF step with the acceleration-budget process noise (what the pipelines "
            f"run); medians of {number}-step runs",
        )
    )
    repeat, number = (5, 50) if quick else (7, 200)
    ukf = _stepper(J2UnscentedFilter(chief), (repeat + 1) * number + 1)
    t = measure(ukf, repeat, number)
    rows.append(
        BenchRow(
            "filters",
            "ukf_step",
            t.cpu_s,
            t.wall_s,
            repeat,
            note="J2 UKF: 13 sigma points RK4 (h <= 20 s) + gated update, 5 s step; medians of "
            f"{number}-step runs",
        )
    )
    return rows
