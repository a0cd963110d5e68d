"""Central bodies and chief orbits.

Constants and their sources:

- Earth: GM = 3.986004418e14 m^3/s^2 (IERS Conventions 2010, Table 1.1 / WGS 84 G1762);
  equatorial radius 6378137 m (WGS 84); J2 = 1.08262668e-3 (EGM2008, unnormalised C20);
  rotation rate 7.292115e-5 rad/s (IERS Conventions 2010, Table 1.1).
- Mars: GM = 4.282837e13 m^3/s^2, equatorial radius 3396190 m (IAU WGCCRE 2015 / MGM1025,
  Konopliv et al. 2006 JPL); J2 = 1.9555e-3 (Konopliv et al. 2006, MRO110B);
  rotation rate 7.088218e-5 rad/s (sidereal day 88642.663 s, IAU WGCCRE 2015).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import ConfigError


@dataclass(frozen=True)
class Body:
    name: str
    mu_m3_s2: float
    radius_m: float
    j2: float
    rotation_rate_rad_s: float
    source: str


EARTH = Body(
    name="earth",
    mu_m3_s2=3.986004418e14,
    radius_m=6378137.0,
    j2=1.08262668e-3,
    rotation_rate_rad_s=7.292115e-5,
    source="IERS Conventions 2010 Table 1.1; WGS 84; EGM2008 C20",
)

MARS = Body(
    name="mars",
    mu_m3_s2=4.282837e13,
    radius_m=3396190.0,
    j2=1.9555e-3,
    rotation_rate_rad_s=7.088218e-5,
    source="IAU WGCCRE 2015; Konopliv et al. 2006 (MRO110B)",
)

BODIES = {b.name: b for b in (EARTH, MARS)}


def get_body(name: str) -> Body:
    """The body called ``name`` (case-insensitive), or a ConfigError listing the known ones."""
    try:
        return BODIES[name.lower()]
    except KeyError:
        raise ConfigError(
            f"unknown central body {name!r}; known bodies: {', '.join(sorted(BODIES))}"
        ) from None


# Keplerian elements of a chief orbit, in the order of ChiefOrbit's fields after the body.
ELEMENT_NAMES = ("a_m", "e", "i_rad", "raan_rad", "argp_rad", "nu0_rad")
# Beyond the Moon's orbit (3.8e8 m): a period of ~115 days about Earth, no chief rvops models.
MAX_SEMI_MAJOR_AXIS_M = 1e9


def chief_orbit_problems(body: Body, elements: Mapping[str, float]) -> list[tuple[str, str]]:
    """Why ``elements`` (ELEMENT_NAMES) cannot be a chief orbit about ``body``, as (element,
    problem) pairs; empty when they can. The one list of bounds every input format applies:
    finite elements, an inclination in [0, pi] and the other angles in [-2 pi, 2 pi], a closed
    orbit (0 <= e < 1), a perigee a (1 - e) above the surface, a <= MAX_SEMI_MAJOR_AXIS_M."""
    bad = [
        (k, f"expected a finite number, got {elements[k]!r}")
        for k in ELEMENT_NAMES
        if not math.isfinite(elements[k])
    ]
    if bad:
        return bad
    # an inclination is in [0, pi]; the other angles within a turn either way
    if not 0.0 <= elements["i_rad"] <= math.pi:
        return [("i_rad", f"expected a number in [0, pi], got {elements['i_rad']!r}")]
    for k in ("raan_rad", "argp_rad", "nu0_rad"):
        if not abs(elements[k]) <= 2.0 * math.pi:
            return [(k, f"expected a number in [-2 pi, 2 pi], got {elements[k]!r}")]
    a_m, e = float(elements["a_m"]), float(elements["e"])
    if not 0.0 <= e < 1.0:
        return [("e", f"expected a number in [0, 1) (a closed orbit), got {e!r}")]
    if not a_m <= MAX_SEMI_MAJOR_AXIS_M:
        return [("a_m", f"a = {a_m:.6g} m is beyond {MAX_SEMI_MAJOR_AXIS_M:g} m")]
    perigee_m = a_m * (1.0 - e)
    if not perigee_m > body.radius_m:
        return [
            (
                "a_m",
                f"perigee a (1 - e) = {perigee_m:.6g} m is not above the surface of {body.name} "
                f"(radius {body.radius_m:.6g} m)",
            )
        ]
    return []


def mean_motion(mu_m3_s2: float, a_m: ArrayLike) -> np.ndarray:
    """Keplerian mean motion n = sqrt(mu / a^3) in rad/s."""
    return np.sqrt(mu_m3_s2 / np.asarray(a_m, dtype=float) ** 3)


def orbital_period(mu_m3_s2: float, a_m: ArrayLike) -> np.ndarray:
    """Keplerian period 2 pi / n in s."""
    return 2.0 * np.pi / mean_motion(mu_m3_s2, a_m)


@dataclass(frozen=True)
class ChiefOrbit:
    """The target's (chief's) osculating Keplerian elements at the run epoch.

    Angles in radians; ``nu0_rad`` is the true anomaly at t = 0.
    """

    body: Body
    a_m: float
    e: float = 0.0
    i_rad: float = 0.0
    raan_rad: float = 0.0
    argp_rad: float = 0.0
    nu0_rad: float = 0.0

    @classmethod
    def circular(
        cls,
        body: Body,
        altitude_m: float,
        i_rad: float = 0.0,
        raan_rad: float = 0.0,
        u0_rad: float = 0.0,
    ) -> ChiefOrbit:
        """A circular orbit ``altitude_m`` above the body's equatorial radius."""
        return cls(body, body.radius_m + altitude_m, 0.0, i_rad, raan_rad, 0.0, u0_rad)

    @property
    def mean_motion_rad_s(self) -> float:
        return float(mean_motion(self.body.mu_m3_s2, self.a_m))

    @property
    def period_s(self) -> float:
        return float(orbital_period(self.body.mu_m3_s2, self.a_m))

    @property
    def perigee_radius_m(self) -> float:
        return float(self.a_m) * (1.0 - float(self.e))

    def inertial_state(self) -> np.ndarray:
        """Inertial position and velocity (6,) of the chief at t = 0."""
        from rvops.frames import kepler_to_inertial

        return kepler_to_inertial(
            self.body.mu_m3_s2,
            self.a_m,
            self.e,
            self.i_rad,
            self.raan_rad,
            self.argp_rad,
            self.nu0_rad,
        )
