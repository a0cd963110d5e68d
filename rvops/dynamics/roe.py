"""Quasi-nonsingular relative orbital elements (ROE) with secular J2 and differential drag.

ROE (Posch eq. 1; D'Amico 2010, eq. 2.2), dimensionless, chief c, deputy d:

    da  = (a_d - a_c) / a_c              dl  = (u_d - u_c) + (O_d - O_c) cos i_c
    dex = e_d cos w_d - e_c cos w_c      dey = e_d sin w_d - e_c sin w_c
    dix = i_d - i_c                      diy = (O_d - O_c) sin i_c

with u = M + w the mean argument of latitude. For a near-circular chief the RIC state is a
linear function of the ROE and the chief's argument of latitude u (D'Amico 2010, eq. 2.20;
the same map as Posch eq. 1, which is printed in his LVLH axes x V-bar, y -H-bar, z -R-bar
with a garbled column order: we use D'Amico's RIC form and test it against CW):

    x  = a (da - dex cos u - dey sin u)      vx = a n (dex sin u - dey cos u)
    y  = a (dl + 2 dex sin u - 2 dey cos u)  vy = a n (-3/2 da + 2 dex cos u + 2 dey sin u)
    z  = a (dix sin u - diy cos u)           vz = a n (dix cos u + diy sin u)

Here dl is the *current* relative mean longitude (it drifts by -3/2 n da per unit time), so
the map is invertible at every u and is exactly the HCW solution for a circular chief.
"""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from rvops.bodies import ChiefOrbit
from rvops.errors import ConfigError, InputError

if TYPE_CHECKING:  # orbit imports at run time only where it is used (the heavier module)
    from rvops.dynamics.orbit import DragModel
from rvops.frames import (
    inertial_to_kepler,
    inertial_to_ric,
    kepler_to_inertial,
    mean_to_true_anomaly,
    ric_to_inertial,
    true_to_mean_anomaly,
)


def roe_to_ric_matrix(a_m: ArrayLike, u_rad: ArrayLike, mean_motion_rad_s: ArrayLike) -> np.ndarray:
    """Jacobian d(RIC state) / d(ROE) (..., 6, 6) of the linear map above (D'Amico 2010)."""
    a, u, n = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (a_m, u_rad, mean_motion_rad_s))
    )
    c, s = np.cos(u), np.sin(u)
    an = a * n
    J = np.zeros(u.shape + (6, 6))
    J[..., 0, 0], J[..., 0, 2], J[..., 0, 3] = a, -a * c, -a * s
    J[..., 1, 1], J[..., 1, 2], J[..., 1, 3] = a, 2 * a * s, -2 * a * c
    J[..., 2, 4], J[..., 2, 5] = a * s, -a * c
    J[..., 3, 2], J[..., 3, 3] = an * s, -an * c
    J[..., 4, 0], J[..., 4, 2], J[..., 4, 3] = -1.5 * an, 2 * an * c, 2 * an * s
    J[..., 5, 4], J[..., 5, 5] = an * c, an * s
    return J


def ric_to_roe_matrix(a_m: ArrayLike, u_rad: ArrayLike, mean_motion_rad_s: ArrayLike) -> np.ndarray:
    """Analytic inverse of roe_to_ric_matrix (..., 6, 6), used for Posch eq. 4.

    With X = x/a, Y = y/a, Vi = vi/(a n): da = 4X + 2Vy, dl = Y - 2Vx, p = 3X + 2Vy,
    dex = p cos u + Vx sin u, dey = p sin u - Vx cos u, dix = Z sin u + Vz cos u,
    diy = -Z cos u + Vz sin u.
    """
    a, u, n = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (a_m, u_rad, mean_motion_rad_s))
    )
    c, s = np.cos(u), np.sin(u)
    ia, ian = 1.0 / a, 1.0 / (a * n)
    T = np.zeros(u.shape + (6, 6))
    T[..., 0, 0], T[..., 0, 4] = 4 * ia, 2 * ian
    T[..., 1, 1], T[..., 1, 3] = ia, -2 * ian
    T[..., 2, 0], T[..., 2, 4], T[..., 2, 3] = 3 * ia * c, 2 * ian * c, ian * s
    T[..., 3, 0], T[..., 3, 4], T[..., 3, 3] = 3 * ia * s, 2 * ian * s, -ian * c
    T[..., 4, 2], T[..., 4, 5] = ia * s, ian * c
    T[..., 5, 2], T[..., 5, 5] = -ia * c, ian * s
    return T


def roe_to_ric(
    roe: ArrayLike, a_m: ArrayLike, u_rad: ArrayLike, mean_motion_rad_s: ArrayLike
) -> np.ndarray:
    """RIC state (..., 6) m, m/s from ROE (..., 6) at chief argument of latitude u_rad."""
    return np.einsum(
        "...ij,...j->...i", roe_to_ric_matrix(a_m, u_rad, mean_motion_rad_s), np.asarray(roe, float)
    )


def ric_to_roe(
    rel: ArrayLike, a_m: ArrayLike, u_rad: ArrayLike, mean_motion_rad_s: ArrayLike
) -> np.ndarray:
    """ROE (..., 6) from the RIC state (..., 6) m, m/s at chief argument of latitude u_rad."""
    return np.einsum(
        "...ij,...j->...i", ric_to_roe_matrix(a_m, u_rad, mean_motion_rad_s), np.asarray(rel, float)
    )


# ---- secular J2 and differential drag ------------------------------------------------------


def _j2_kappa(chief: ChiefOrbit) -> float:
    """kappa = 3/4 J2 (R/a)^2 n = 3/2 gamma n with Posch's gamma = J2/2 (R/a)^2 (e = 0)."""
    return 0.75 * chief.body.j2 * (chief.body.radius_m / chief.a_m) ** 2 * chief.mean_motion_rad_s


def argument_of_latitude_rate(chief: ChiefOrbit, j2: bool = True) -> float:
    """Secular rate du/dt (rad/s) of the chief's mean argument of latitude, circular orbit:
    n + dM/dt + dw/dt = n + kappa (3 cos^2 i - 1) + kappa (5 cos^2 i - 1) (Vallado eq. 9-41)."""
    n = chief.mean_motion_rad_s
    if not j2:
        return n
    c2 = np.cos(chief.i_rad) ** 2
    return n + _j2_kappa(chief) * ((3 * c2 - 1) + (5 * c2 - 1))


def roe_stm(chief: ChiefOrbit, dt: ArrayLike, j2: bool = True) -> np.ndarray:
    """ROE state-transition matrix (..., 6, 6) over dt (...) s for a near-circular chief.

    Keplerian part: dl += -3/2 n da dt. Secular J2 (Posch eq. 2 / D'Amico 2010 eq. 2.36, in
    the complete first-order form of Koenig, Guffanti & D'Amico 2017, eq. A6 with e = 0):
    with kappa = 3/2 gamma n, P = 3cos^2 i - 1, Q = 5cos^2 i - 1, S = sin 2i, T = sin^2 i,

        dl  += -7 kappa P dt da - 7 kappa S dt dix   (-7 kappa S dt = -21/2 gamma sin 2i du)
        de  rotates by phi' du = kappa Q dt           (phi' = 3/2 gamma (5cos^2 i - 1))
        diy += 7/2 kappa S dt da + 2 kappa T dt dix   (2 kappa T dt = 3 gamma sin^2 i du)

    Posch's printed eq. 2 agrees with these coefficients where it has terms; it omits the
    da couplings (zero for his e/i-separated formation), which we keep.
    """
    dt = np.asarray(dt, dtype=float)
    n = chief.mean_motion_rad_s
    Phi = np.zeros(dt.shape + (6, 6))
    Phi[..., range(6), range(6)] = 1.0
    Phi[..., 1, 0] = -1.5 * n * dt
    if not j2:
        return Phi
    k, i = _j2_kappa(chief), chief.i_rad
    P, Q = 3 * np.cos(i) ** 2 - 1, 5 * np.cos(i) ** 2 - 1
    S, T = np.sin(2 * i), np.sin(i) ** 2
    wt = k * Q * dt
    c, s = np.cos(wt), np.sin(wt)
    Phi[..., 1, 0] += -7.0 * k * P * dt
    Phi[..., 1, 4] = -7.0 * k * S * dt
    Phi[..., 2, 2], Phi[..., 2, 3] = c, -s
    Phi[..., 3, 2], Phi[..., 3, 3] = s, c
    Phi[..., 5, 0] = 3.5 * k * S * dt
    Phi[..., 5, 4] = 2.0 * k * T * dt
    return Phi


def drag_offset(
    chief: ChiefOrbit,
    dt: ArrayLike,
    drag: DragModel | None,
    j2: bool = False,
    rho_kg_m3: float | None = None,
) -> np.ndarray:
    """Additive ROE change (..., 6) from differential drag over dt (...) s (Posch eq. 3).

    d(da) = -dB rho v^2 du / (a n^2), d(dl) = 3/4 dB rho v^2 du^2 / (a n^2), du = n dt, with
    dB = B_deputy - B_chief (B = Cd A / m, drag acceleration 1/2 B rho v^2: this is Gauss'
    da/dt = 2 a_T / n) and v the speed relative to the co-rotating atmosphere, whose
    along-track part for a circular orbit is a (n - omega_body cos i) at every latitude.
    With ``j2`` the drag-induced da(t) also feeds the J2 da couplings of roe_stm
    (integrals of -7 kappa P da and 7/2 kappa S da over time), which Posch leaves out.
    ``rho_kg_m3`` overrides the density rho(a - R) (roe_predict passes the orbit average).
    """
    dt = np.asarray(dt, dtype=float)
    out = np.zeros(dt.shape + (6,))
    if drag is None:
        return out
    a, n = chief.a_m, chief.mean_motion_rad_s
    v = a * (n - chief.body.rotation_rate_rad_s * np.cos(chief.i_rad))
    rho = drag.density(a - chief.body.radius_m) if rho_kg_m3 is None else rho_kg_m3
    dB = drag.ballistic_coeff_deputy_m2_kg - drag.ballistic_coeff_chief_m2_kg
    rate = dB * rho * v**2 / (a * n**2)  # per radian of u
    du = n * dt
    out[..., 0] = -rate * du
    out[..., 1] = 0.75 * rate * du**2
    if j2:
        k, i = _j2_kappa(chief), chief.i_rad
        int_da = -0.5 * rate * n * dt**2  # integral of d(da) over time
        out[..., 1] += -7.0 * k * (3 * np.cos(i) ** 2 - 1) * int_da
        out[..., 5] += 3.5 * k * np.sin(2 * i) * int_da
    return out


@lru_cache(maxsize=256)
def _fitted_latitude(
    chief: ChiefOrbit, j2: bool, drag: DragModel | None
) -> tuple[float, float, float]:
    """(u at t = 0, du/dt, orbit-averaged density or nan) of the chief, fitted to
    its high-fidelity trajectory over two revolutions. The J2 short-period terms of u (at u
    and 2u) are fitted alongside; left out, they bias a two-revolution rate by ~1e-7 rad/s."""
    from rvops.dynamics.orbit import chief_state_at  # local: orbit is the heavier module

    t = np.linspace(0.0, 2.0 * chief.period_s, 257)
    states = chief_state_at(chief, t, j2, drag)
    el = inertial_to_kepler(chief.body.mu_m3_s2, states)
    u = np.unwrap(el["argp"] + el["nu"])
    design = np.stack([np.ones_like(t), t, np.sin(u), np.cos(u), np.sin(2 * u), np.cos(2 * u)], 1)
    u_epoch, rate = np.linalg.lstsq(design, u, rcond=None)[0][:2]
    rho = np.nan
    if drag is not None:
        altitude = np.linalg.norm(states[:-1, :3], axis=1) - chief.body.radius_m
        rho = float(np.mean(drag.density(altitude)))  # equally spaced over whole revolutions
    return float(u_epoch), float(rate), rho


def chief_argument_of_latitude(
    chief: ChiefOrbit, t_s: ArrayLike, j2: bool = True, drag: DragModel | None = None
) -> np.ndarray:
    """The chief's mean argument of latitude (rad) at t_s (s since the run epoch).

    Keplerian circular chief: u0 + n t exactly. Under J2/drag the first-order analytic rate
    (argument_of_latitude_rate) is computed from *osculating* elements and is off by about
    2e-6 rad/s in LEO (the osculating-mean difference of a is O(J2 R^2 / a), ~0.13 rad per
    day); the rate is therefore fitted once (cached) to the chief's integrated trajectory.
    """
    t_s = np.asarray(t_s, dtype=float)
    if not j2 and drag is None:
        return chief.argp_rad + chief.nu0_rad + chief.mean_motion_rad_s * t_s
    u_epoch, rate, _ = _fitted_latitude(chief, bool(j2), drag)
    return u_epoch + rate * t_s


def chief_mean_density(chief: ChiefOrbit, j2: bool, drag: DragModel | None) -> float:
    """Density (kg/m^3) averaged over the integrated chief's orbit. Under J2 a chief started
    circular at radius a has a mean radius ~5 km below a in LEO (the osculating-mean
    offset), which with H = 60 km means ~9 % more drag than rho(a - R)."""
    return _fitted_latitude(chief, bool(j2), drag)[2]


def _chief_reference_state(
    chief: ChiefOrbit, t_s: ArrayLike, j2: bool, drag: DragModel | None
) -> np.ndarray:
    """Inertial state (..., 6) of the mean circular chief: a, i fixed, secular node and u."""
    u = chief_argument_of_latitude(chief, t_s, j2, drag)
    node_rate = -2.0 * _j2_kappa(chief) * np.cos(chief.i_rad) if j2 else 0.0  # Vallado 9-41
    raan = chief.raan_rad + node_rate * np.asarray(t_s, dtype=float)
    return kepler_to_inertial(chief.body.mu_m3_s2, chief.a_m, 0.0, chief.i_rad, raan, 0.0, u)


def _wrap(angle: np.ndarray) -> np.ndarray:
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def _nonsingular_elements(
    mu: float, state: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(a, ex, ey, i, raan, lambda = M + w) (each (...)) from inertial states (..., 6)."""
    el = inertial_to_kepler(mu, state)
    mean_anomaly = true_to_mean_anomaly(el["nu"], el["e"])
    return (
        el["a"],
        el["e"] * np.cos(el["argp"]),
        el["e"] * np.sin(el["argp"]),
        el["i"],
        el["raan"],
        el["argp"] + mean_anomaly,
    )


def _check_inclined(i_rad: float) -> None:
    if abs(np.sin(i_rad)) < 1e-6:
        raise ConfigError(
            f"ROE exact mapping: chief inclination {np.degrees(i_rad):.6f} deg is equatorial, "
            "where diy = dO sin i is singular; use mapping='linear'"
        )


def ric_to_roe_exact(rel: np.ndarray, chief_state: ArrayLike, mu_m3_s2: float) -> np.ndarray:
    """ROE (..., 6) by their definition (module docstring) from RIC states (..., 6) m, m/s
    relative to a chief with inertial state (..., 6): no linearisation."""
    chief_state = np.asarray(chief_state, dtype=float)
    a, ex, ey, i, raan, lam = _nonsingular_elements(mu_m3_s2, chief_state)
    ad, exd, eyd, id_, raand, lamd = _nonsingular_elements(
        mu_m3_s2, ric_to_inertial(chief_state, rel)
    )
    d_raan = _wrap(raand - raan)
    return np.stack(
        [(ad - a) / a, _wrap(lamd - lam) + d_raan * np.cos(i), exd - ex, eyd - ey,
         id_ - i, d_raan * np.sin(i)], axis=-1,
    )  # fmt: skip


def roe_to_ric_exact(roe: ArrayLike, chief_state: ArrayLike, mu_m3_s2: float) -> np.ndarray:
    """RIC states (..., 6) m, m/s of deputies with ROE (..., 6) relative to a chief with
    inertial state (..., 6), through the deputy's Keplerian elements: no linearisation."""
    roe = np.asarray(roe, dtype=float)
    chief_state = np.asarray(chief_state, dtype=float)
    a, ex, ey, i, raan, lam = _nonsingular_elements(mu_m3_s2, chief_state)
    d_raan = roe[..., 5] / np.sin(i)
    exd, eyd = ex + roe[..., 2], ey + roe[..., 3]
    e_d, argp_d = np.hypot(exd, eyd), np.arctan2(eyd, exd)
    lam_d = lam + roe[..., 1] - d_raan * np.cos(i)
    nu_d = mean_to_true_anomaly(lam_d - argp_d, e_d)
    deputy = kepler_to_inertial(
        mu_m3_s2, a * (1.0 + roe[..., 0]), e_d, i + roe[..., 4], raan + d_raan, argp_d, nu_d
    )
    return inertial_to_ric(chief_state, deputy)


def _stack_times(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A (..., 6, 6) @ B (6, 6) as ONE matrix product (a broadcast matmul makes one per
    matrix of the stack: 3x slower on a 1,000-point grid; results measured equal to the bit)."""
    return (A.reshape(-1, A.shape[-1]) @ B).reshape(A.shape[:-1] + B.shape[-1:])


def roe_predict(
    x0_ric: ArrayLike,
    P0: ArrayLike,
    chief: ChiefOrbit,
    t_grid: ArrayLike,
    t0_s: float = 0.0,
    j2: bool = True,
    drag: DragModel | None = None,
    mapping: str = "linear",
    position_block: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Predicted RIC means (T, 6) and covariances (T, 6, 6) on t_grid (T,) s since the epoch;
    ``position_block``: the covariances' position block (T, 3, 3) only (a quarter of the products).

    Linear mapping (Posch eq. 1-4): x(t) = M(t) x0 + J(u(t)) d_drag(t) with
    M(t) = J(u(t)) Phi_roe(t - t0) T(u(t0)). For a circular Keplerian chief this is exactly
    HCW. ``mapping="exact"`` maps the mean state between RIC and ROE through the Keplerian
    elements of a mean circular chief instead (no curvature error: a 10 km along-track
    separation is 10 km of arc, not of straight line); use it for km-scale separations.
    Differential drag (Posch eq. 3) uses the density averaged over the integrated chief's
    orbit (chief_mean_density). Either way the covariance is M P0 M^T (Posch eq. 4 maps P0 through T; we also carry it
    through the J2 STM, which Posch leaves out, because the map is linear either way).
    """
    x0 = np.asarray(x0_ric, dtype=float)
    P0 = np.asarray(P0, dtype=float)
    if x0.shape != (6,) or P0.shape != (6, 6):
        raise InputError(f"roe_predict: expected x0 (6,) and P0 (6, 6), got {x0.shape}, {P0.shape}")
    if mapping not in ("linear", "exact"):
        raise ConfigError(f"roe_predict: mapping must be 'linear' or 'exact', got {mapping!r}")
    t = np.asarray(t_grid, dtype=float)
    a, n = chief.a_m, chief.mean_motion_rad_s
    dt = t - float(t0_s)
    u0 = chief_argument_of_latitude(chief, t0_s, j2, drag)
    u = chief_argument_of_latitude(chief, t, j2, drag)
    J = roe_to_ric_matrix(a, u, n)
    Phi = roe_stm(chief, dt, j2)
    M = _stack_times(J @ Phi, ric_to_roe_matrix(a, u0, n))
    rows = np.ascontiguousarray(M[..., :3, :]) if position_block else M
    covs = _stack_times(rows, P0) @ np.swapaxes(rows, -1, -2)
    rho = None if drag is None else chief_mean_density(chief, j2, drag)
    offset = drag_offset(chief, dt, drag, j2, rho)
    if mapping == "linear":
        means = np.einsum("...ij,j->...i", M, x0) + np.einsum("...ij,...j->...i", J, offset)
        return means, covs
    _check_inclined(chief.i_rad)
    mu = chief.body.mu_m3_s2
    roe0 = ric_to_roe_exact(x0, _chief_reference_state(chief, t0_s, j2, drag), mu)
    roes = np.einsum("...ij,j->...i", Phi, roe0) + offset
    means = roe_to_ric_exact(roes, _chief_reference_state(chief, t, j2, drag), mu)
    return means, covs
