"""Validity of the circular relative-motion models on eccentric chiefs, and the choice of model.

The claim in ``relative_models``: HCW's position error over one revolution is about 3.5 e of
the relative motion, measured here against the two-body STM (itself tested against numerical
integration in test_kepler.py)."""

import numpy as np
import pytest

from rvops.bodies import EARTH, ChiefOrbit
from rvops.dynamics.cw import cw_stm
from rvops.dynamics.kepler import kepler_relative_stm
from rvops.dynamics.relative_models import (
    CIRCULAR_E_MAX,
    choose_prediction_model,
    filter_warnings,
)


def _cw_error(e: float) -> float:
    """Largest relative position error of HCW over one rev, over 8 phases of the chief."""
    unit = np.diag([1.0, 1.0, 1.0, 1e-3, 1e-3, 1e-3])  # 1 m and 1 mm/s offsets
    worst = 0.0
    for nu0 in np.linspace(0, 2 * np.pi, 8, endpoint=False):
        chief = ChiefOrbit(EARTH, 7.0e6, e, 0.9, 0.1, 0.3, nu0)
        tau = np.linspace(0.0, chief.period_s, 200)
        exact = (kepler_relative_stm(EARTH.mu_m3_s2, chief.inertial_state(), tau) @ unit)[:, :3]
        hcw = (cw_stm(chief.mean_motion_rad_s, tau) @ unit)[:, :3]
        scale = np.linalg.norm(exact, axis=1).max()
        worst = max(worst, np.linalg.norm(exact - hcw, axis=1).max() / scale)
    return worst


@pytest.mark.parametrize("e", [1e-3, 1e-2])
def test_hcw_error_is_about_3_5_e_per_rev(e):
    assert 2.5 * e <= _cw_error(e) <= 4.5 * e


def test_choice_of_model():
    circular = ChiefOrbit.circular(EARTH, 500e3)
    eccentric = ChiefOrbit(EARTH, 8.0e6, 0.05)
    assert choose_prediction_model(circular, "cw").model == "cw"
    assert choose_prediction_model(circular, "roe").model == "roe"
    switched = choose_prediction_model(eccentric, "roe")
    assert (switched.model, switched.warnings, len(switched.notes)) == ("kepler", (), 1)
    forced = choose_prediction_model(eccentric, "roe", request="cw")
    assert forced.model == "cw"
    assert "outside its validity" in forced.warnings[0]
    assert choose_prediction_model(eccentric, "cw", request="kepler").warnings == ()
    # the limit is per revolution of horizon: 8 revs of Posch's horizon lower it 8 times
    slightly = ChiefOrbit(EARTH, 7.0e6, 0.5 * CIRCULAR_E_MAX)
    assert choose_prediction_model(slightly, "cw", horizon_revs=1.0).model == "cw"
    assert choose_prediction_model(slightly, "cw", horizon_revs=8.0).model == "kepler"


def test_filter_warning_only_for_the_cw_filter_on_an_eccentric_chief():
    eccentric = ChiefOrbit(EARTH, 8.0e6, 0.05)
    assert "CW Kalman filter" in filter_warnings(eccentric, "simplified", "model")[0]
    assert filter_warnings(eccentric, "hifi") == ()
    # the world time update propagates about the eccentric chief itself
    assert filter_warnings(eccentric, "simplified", "world") == ()
    assert filter_warnings(ChiefOrbit.circular(EARTH, 500e3), "simplified") == ()
