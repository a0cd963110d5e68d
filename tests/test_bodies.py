"""Central bodies and chief orbits."""

import numpy as np
import pytest

from rvops.bodies import EARTH, MARS, ChiefOrbit, get_body, mean_motion, orbital_period
from rvops.errors import ConfigError

# Published values, independent of the constants' source tables:
# ISS-like 400 km circular orbit period 92.56 min (Vallado 2013, Kepler's third law example
# values); Mars sidereal day 24.6229 h (Allison & McEwen 2000); Earth sidereal day 86164.09 s.
ISS_PERIOD_MIN = 92.56
MARS_SIDEREAL_DAY_S = 24.6229 * 3600.0
EARTH_SIDEREAL_DAY_S = 86164.0905


def test_period_of_400_km_earth_orbit():
    T = orbital_period(EARTH.mu_m3_s2, EARTH.radius_m + 400e3) / 60.0
    assert pytest.approx(ISS_PERIOD_MIN, abs=0.01) == T


def test_rotation_rates_match_sidereal_days():
    assert 2 * np.pi / MARS.rotation_rate_rad_s == pytest.approx(MARS_SIDEREAL_DAY_S, rel=1e-5)
    assert 2 * np.pi / EARTH.rotation_rate_rad_s == pytest.approx(EARTH_SIDEREAL_DAY_S, rel=1e-6)


def test_mean_motion_broadcasts_and_satisfies_keplers_third_law():
    a = np.array([7e6, 8e6, 4.2e7])
    n = mean_motion(EARTH.mu_m3_s2, a)
    np.testing.assert_allclose(n**2 * a**3, EARTH.mu_m3_s2, rtol=1e-14)


def test_circular_chief_state_has_circular_speed_and_requested_geometry():
    chief = ChiefOrbit.circular(MARS, 479e3, i_rad=np.radians(25.0), raan_rad=0.3, u0_rad=1.0)
    s = chief.inertial_state()
    r, v = np.linalg.norm(s[:3]), np.linalg.norm(s[3:])
    assert r == pytest.approx(MARS.radius_m + 479e3, rel=1e-14)
    assert v == pytest.approx(np.sqrt(MARS.mu_m3_s2 / r), rel=1e-14)
    h = np.cross(s[:3], s[3:])
    assert np.degrees(np.arccos(h[2] / np.linalg.norm(h))) == pytest.approx(25.0, abs=1e-12)
    assert chief.period_s == pytest.approx(2 * np.pi / chief.mean_motion_rad_s, rel=1e-15)


def test_get_body_is_case_insensitive_and_names_known_bodies():
    assert get_body("Mars") is MARS
    with pytest.raises(
        ConfigError, match="unknown central body 'venus'; known bodies: earth, mars"
    ):
        get_body("venus")
