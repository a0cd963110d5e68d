"""The unscented re-evaluation (hifi) looks where the nonlinear drift crosses the sphere, not
only at the linear model's instant. Reference: the same unscented transform on a dense set of
instants (0.05 s apart) around the crossing."""

from __future__ import annotations

import dataclasses

import numpy as np

from rvops.bodies import EARTH, ChiefOrbit
from rvops.safety.assess import AssessmentConfig, assess_epochs
from rvops.safety.predictor import unscented_positions_epochs
from rvops.safety.probability import pc_sphere

# An estimate of a simulated pass (LEO, i = 51.6 deg, J2 world) 2.2 km into a collision course
# the truth completes: the J2 drift crosses the 2 m sphere ~5.5 s (one grid step) after the
# linear ROE prediction does, where the unscented transform alone gave Pc 7e-7.
CHIEF = ChiefOrbit(EARTH, 6778137.0, 0.0, 0.9005898940290741, 0.0, 0.0, 0.0)
T0_S = 950.0
X = np.array([-554.357965, 63.5277959, -0.800952817, 0.927681054, 0.755552898, 0.00158850247])
P = np.array([
    [4.65559465e-04, -2.38777183e-05, 1.07721786e-07, 9.20596169e-07, -6.07057497e-07, 5.97423570e-10],
    [-2.38777183e-05, 3.86944978e-04, -5.94557648e-08, 3.50604507e-07, 5.46913229e-07, 2.97468717e-10],
    [1.07721786e-07, -5.94557648e-08, 3.79260420e-04, 5.50212814e-10, -8.82025594e-10, 5.01976766e-07],
    [9.20596169e-07, 3.50604507e-07, 5.50212814e-10, 2.49189072e-09, -5.91238829e-10, 1.89270029e-12],
    [-6.07057497e-07, 5.46913229e-07, -8.82025594e-10, -5.91238829e-10, 1.86651649e-09, -1.06342704e-12],
    [5.97423570e-10, 2.97468717e-10, 5.01976766e-07, 1.89270029e-12, -1.06342704e-12, 1.10015486e-09],
])  # fmt: skip


def test_the_unscented_maximum_is_where_the_nonlinear_drift_crosses():
    cfg = dataclasses.replace(
        AssessmentConfig(), model="roe", ut_reevaluation=True, hardbody_radius_m=2.0
    )
    got = assess_epochs([T0_S], X[None], P[None], CHIEF, cfg)
    tau = got.pc_max_tau_s[0] + np.arange(-15.0, 15.0, 0.05)  # relative to the epoch
    m, c = unscented_positions_epochs(np.array([T0_S]), X[None], P[None], CHIEF, tau)
    dense = float(pc_sphere(m[0], c[0], 2.0).max())
    assert dense > 0.99
    assert got.pc_max[0] >= 0.99 * dense
