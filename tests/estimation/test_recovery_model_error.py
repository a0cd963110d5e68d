"""The re-acquisition fit's dynamics (CW) against the world's (two-body + J2, drag where the
scenario has it), on the shipped scenarios' orbits: fitted to noise-free fixes of the truth
(``rvops.dynamics.orbit.propagate_relative``, scipy's integration of both spacecraft in
inertial space: independent of CW and of the filter's Encke kernel), the fitted state must
lie well inside its own covariance, so a filter restarted from it is honest. The fit's arc is
what bounds this (``recovery.REACQUIRE_MAX_FIXES``): the error grows with the arc faster than
the covariance shrinks (on the LEO far-range orbit ~0.1 sigma at 10 fixes, ~4 at 40)."""

from pathlib import Path

import numpy as np
import pytest

from rvops.dynamics.orbit import propagate_relative
from rvops.estimation.batch import fit_window
from rvops.estimation.recovery import REACQUIRE_MAX_FIXES
from rvops.sim.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "pipelines" / "scenarios"
# one scenario per distinct orbit, sensor and motion (the four Mars Sample Return scenarios
# share their orbit, sensor and initial hold)
NAMES = ("msr_ballistic", "safety_circle_hold", "leo_far_range_ei_spiral")
WINDOWS = 12  # fit arcs spread over one revolution
MAX_SIGMAS = 0.25  # the fitted state's Mahalanobis distance from the truth, at most


def _fit_errors(name: str, n_fixes: int) -> np.ndarray:
    """Mahalanobis distances of the fits of ``n_fixes`` noise-free fixes, one per window."""
    sc = load_scenario(SCENARIOS / f"{name}.toml")
    dt = 1.0 / sc.sensor.rate_hz
    t = np.arange(0.0, sc.period_s + n_fixes * dt, dt)
    truth = propagate_relative(sc.chief, sc.chaser_state, t, j2=True, drag=sc.drag)
    R = np.broadcast_to(np.diag(np.asarray(sc.sensor.sigma_m, float) ** 2), (n_fixes, 3, 3))
    out = []
    for start in np.linspace(0, t.size - n_fixes, WINDOWS).astype(int):
        arc = slice(start, start + n_fixes)
        fit = fit_window(float(t[arc][-1]), t[arc], truth[arc, :3], R, sc.mean_motion_rad_s)
        assert fit is not None
        e = fit.x - truth[arc][-1]
        out.append(float(np.sqrt(e @ np.linalg.solve(fit.P, e))))
    return np.array(out)


@pytest.mark.parametrize("name", NAMES)
def test_the_reacquisition_arc_keeps_the_cw_fit_inside_its_covariance(name):
    assert _fit_errors(name, REACQUIRE_MAX_FIXES).max() <= MAX_SIGMAS


def test_a_longer_arc_would_not():
    # what the bound is for: four times the arc puts the LEO far-range fit several sigmas off
    assert _fit_errors("leo_far_range_ei_spiral", 4 * REACQUIRE_MAX_FIXES).max() > 1.0
