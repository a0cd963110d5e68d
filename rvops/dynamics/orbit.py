"""Nonlinear inertial propagation: two-body + J2 (+ optional exponential-atmosphere drag).

This is Goggin & Spencer's "high-fidelity model" (sec. "High Fidelity Model"): chief and
deputies are integrated with scipy's DOP853 at rtol 1e-12, and relative states are returned
in RIC. The inertial frame is body-centred with z along the body's spin axis (J2 and the
co-rotating atmosphere assume this).

Relative propagation integrates the chief and the inertial *differences* deputy - chief of
all K deputies as one stacked ODE (Encke's formulation): the differences keep their own
absolute tolerance (10 nm), so metre-scale relative motion is not lost in the rounding of
7000 km absolute positions.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, cast

import numpy as np
from numpy.typing import ArrayLike

from rvops.bodies import Body, ChiefOrbit
from rvops.dynamics.maneuvers import ImpulsiveManeuver
from rvops.errors import ConfigError, InputError
from rvops.frames import inertial_delta_to_ric, ric_angular_velocity, ric_to_inertial_delta

if TYPE_CHECKING:
    from scipy.integrate import OdeSolution

RTOL = 1e-12
ATOL_POS_M = 1e-6  # absolute states: 1 micrometre (rtol dominates at 1e6-1e7 m)
ATOL_VEL_MPS = 1e-9
ATOL_REL_POS_M = 1e-8  # deputy - chief differences: 10 nm
ATOL_REL_VEL_MPS = 1e-11
FIRST_STEP_FRAC = 1e-3  # first step at most 1e-3 of a period (~6 s in LEO)


@dataclass(frozen=True)
class DragModel:
    """Exponential atmosphere rho = rho0 exp(-(h - h0) / H), co-rotating with the body.

    Ballistic coefficients B = Cd A / m in m^2/kg; the drag acceleration is
    -1/2 B rho |v_rel| v_rel with v_rel = v - omega_body x r.
    """

    rho0_kg_m3: float
    h0_m: float
    scale_height_m: float
    ballistic_coeff_chief_m2_kg: float
    ballistic_coeff_deputy_m2_kg: float

    def __post_init__(self) -> None:
        for name in ("rho0_kg_m3", "scale_height_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ConfigError(f"drag model: {name} must be > 0, got {value!r}")
        for name in ("ballistic_coeff_chief_m2_kg", "ballistic_coeff_deputy_m2_kg"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"drag model: {name} must be >= 0, got {value!r}")

    def density(self, altitude_m: ArrayLike) -> np.ndarray:
        """Atmospheric density (kg/m^3) at ``altitude_m`` above the equatorial radius."""
        return self.rho0_kg_m3 * np.exp(-(np.asarray(altitude_m) - self.h0_m) / self.scale_height_m)


# A drag deceleration of 1e-2 m/s^2 lowers a 400 km orbit by ~60 km an hour (da/dt =
# -2 a^2 v a_D / mu): a re-entry within the pass, not a rendezvous. Beyond it the relative
# motion is a decay the exponential atmosphere does not model, and the integration turns stiff.
MAX_DRAG_ACCEL_MPS2 = 1e-2


def perigee_drag_bound_mps2(drag: DragModel, chief: ChiefOrbit) -> float:
    """An upper bound of the drag deceleration 1/2 B rho v^2 at ``chief``'s perigee: the larger
    ballistic coefficient, at the perigee speed plus the air's rotation speed there (at least
    the speed relative to the air); inf where it overflows."""
    body, perigee_m = chief.body, chief.perigee_radius_m
    speed_mps = math.sqrt(body.mu_m3_s2 * (1.0 + float(chief.e)) / perigee_m)  # vis-viva
    speed_mps += body.rotation_rate_rad_s * perigee_m
    b_m2_kg = max(drag.ballistic_coeff_chief_m2_kg, drag.ballistic_coeff_deputy_m2_kg)
    if b_m2_kg == 0.0:
        return 0.0
    exponent = -(perigee_m - body.radius_m - drag.h0_m) / drag.scale_height_m
    log_accel = math.log(0.5 * b_m2_kg * drag.rho0_kg_m3 * speed_mps**2) + exponent
    return math.exp(log_accel) if log_accel < 700.0 else math.inf


def drag_problem(drag: DragModel, chief: ChiefOrbit) -> str | None:
    """Why ``drag`` cannot be the atmosphere of a pass about ``chief``, or None: the bound of
    its deceleration at the perigee (``perigee_drag_bound_mps2``) above MAX_DRAG_ACCEL_MPS2."""
    accel = perigee_drag_bound_mps2(drag, chief)
    if accel <= MAX_DRAG_ACCEL_MPS2:
        return None
    altitude_km = (chief.perigee_radius_m - chief.body.radius_m) / 1e3
    return (
        f"the drag deceleration at the chief's perigee ({altitude_km:.6g} km) is up to "
        f"{'more than 1e300' if accel > 1e300 else f'{accel:.3g}'} m/s^2; rvops models at most "
        f"{MAX_DRAG_ACCEL_MPS2:g} m/s^2 (more is a re-entry within the pass, not a rendezvous): "
        "check rho0_kg_m3, h0_m, scale_height_m and the ballistic coefficients"
    )


def acceleration(
    body: Body,
    r: np.ndarray,
    v: np.ndarray | None,
    j2: bool = True,
    drag: DragModel | None = None,
    bc: ArrayLike | None = None,
) -> np.ndarray:
    """Inertial acceleration (..., 3) m/s^2 at positions r and velocities v (..., 3).

    ``v`` and ``bc`` (...,) ballistic coefficients m^2/kg are used only if ``drag`` is given.
    """
    rn2 = np.einsum("...i,...i->...", r, r)[..., None]
    rn = np.sqrt(rn2)
    acc = -body.mu_m3_s2 * r / (rn2 * rn)  # two-body
    if j2:
        acc = acc + _j2_acceleration(body, r, rn2)
    if drag is not None:
        if v is None:
            raise InputError("acceleration: drag needs the velocities v")
        acc = acc + _drag_acceleration(body, r, v, rn, drag, bc)
    return acc


def _j2_acceleration(body: Body, r: np.ndarray, rn2: np.ndarray) -> np.ndarray:
    # a_J2 = -3/2 J2 mu R^2 / r^5 [x (1 - 5 z^2/r^2), y (1 - 5 z^2/r^2), z (3 - 5 z^2/r^2)]
    # (Vallado 2013, eq. 8-30)
    k = -1.5 * body.j2 * body.mu_m3_s2 * body.radius_m**2 / (rn2 * rn2 * np.sqrt(rn2))
    f = 1.0 - 5.0 * r[..., 2:3] ** 2 / rn2
    acc = (k * f) * r
    acc[..., 2:3] += 2.0 * k * r[..., 2:3]
    return acc


def _drag_acceleration(
    body: Body, r: np.ndarray, v: np.ndarray, rn: np.ndarray, drag: DragModel, bc: ArrayLike | None
) -> np.ndarray:
    w = body.rotation_rate_rad_s
    # v_rel = v - omega x r, omega = w z_hat (atmosphere co-rotating with the body)
    v_rel = v + w * np.stack([r[..., 1], -r[..., 0], np.zeros_like(r[..., 0])], axis=-1)
    rho = drag.density(rn - body.radius_m)
    speed = np.linalg.norm(v_rel, axis=-1, keepdims=True)
    return -0.5 * np.asarray(bc)[..., None] * rho * speed * v_rel


def _check_grid(t_grid: ArrayLike, t0_s: float, what: str) -> np.ndarray:
    t = np.atleast_1d(np.asarray(t_grid, dtype=float))
    if t.ndim != 1 or t.size == 0 or not np.all(np.isfinite(t)):
        raise InputError(f"{what}: t_grid must be a non-empty 1-D array of finite times")
    if np.any(np.diff(t) < 0) or t[0] < t0_s:
        raise InputError(f"{what}: t_grid must be non-decreasing and start at or after t0_s")
    return t


def _integrate(
    rhs: Callable[[float, np.ndarray], np.ndarray],
    y0: np.ndarray,
    ta: float,
    tb: float,
    t_eval: np.ndarray,
    atol: np.ndarray,
    max_first_step: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate from ta to tb; return (y(tb), y at t_eval (len, n)). t_eval lies in [ta, tb].

    The first step is min(tb - ta, max_first_step) rather than scipy's conservative guess:
    an 8th-order step of a few seconds on an orbit is far inside rtol 1e-12, and the error
    control still rejects and shrinks it if not. This makes short UKF steps ~4x cheaper.
    """
    from scipy.integrate import solve_ivp  # scipy.integrate costs ~0.3 s to import: only here

    if tb == ta:
        return y0, np.repeat(y0[None, :], t_eval.size, axis=0)
    t_all = np.unique(np.append(t_eval, tb))  # solve_ivp needs strictly increasing t_eval
    sol = solve_ivp(rhs, (ta, tb), y0, method="DOP853", rtol=RTOL, atol=atol, t_eval=t_all,
                    first_step=min(tb - ta, max_first_step))  # fmt: skip
    if not sol.success:
        raise InputError(f"orbit propagation from t={ta} s to {tb} s failed: {sol.message}")
    return sol.y[:, -1], sol.y[:, np.searchsorted(t_all, t_eval)].T


def propagate_inertial(
    body: Body,
    states: ArrayLike,
    t_grid: ArrayLike,
    j2: bool = True,
    drag: DragModel | None = None,
    ballistic_coeffs_m2_kg: ArrayLike | None = None,
    t0_s: float | None = None,
) -> np.ndarray:
    """Inertial states (K, T, 6) on ``t_grid`` (T,) s of K spacecraft given at ``t0_s``.

    ``states`` (K, 6) inertial m, m/s at t0_s (default t_grid[0]). With drag, every
    spacecraft uses ``ballistic_coeffs_m2_kg`` (K,) or, if None, the chief's coefficient.
    """
    states = np.atleast_2d(np.asarray(states, dtype=float))
    t = np.atleast_1d(np.asarray(t_grid, dtype=float))
    t0 = float(t[0]) if t0_s is None else float(t0_s)
    t = _check_grid(t, t0, "propagate_inertial")
    K = states.shape[0]
    bc = None
    if drag is not None:
        bc = (
            np.full(K, drag.ballistic_coeff_chief_m2_kg)
            if ballistic_coeffs_m2_kg is None
            else np.broadcast_to(np.asarray(ballistic_coeffs_m2_kg, float), (K,))
        )

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        s = y.reshape(K, 6)
        acc = acceleration(body, s[:, :3], s[:, 3:], j2, drag, bc)
        return np.concatenate([s[:, 3:], acc], axis=1).ravel()

    atol = np.tile([ATOL_POS_M] * 3 + [ATOL_VEL_MPS] * 3, K)
    period = 2 * np.pi * np.sqrt(np.min(np.linalg.norm(states[:, :3], axis=1)) ** 3 / body.mu_m3_s2)
    _, Y = _integrate(rhs, states.ravel(), t0, float(t[-1]), t, atol, FIRST_STEP_FRAC * period)
    return Y.reshape(t.size, K, 6).transpose(1, 0, 2)


# ---- chief trajectory, cached in one-period chunks so repeated queries cost nothing -------


_WARM_UP_STRIDE = 400  # chunks; keeps the cached recursion far below Python's limit


@lru_cache(maxsize=8192)
def _chief_chunk(chief: ChiefOrbit, j2: bool, drag: DragModel | None, k: int) -> OdeSolution:
    """Dense DOP853 solution of the chief over [k P, (k+1) P] (P = Keplerian period).

    Chunk k starts from the end of chunk k-1 (k > 0) or chunk k+1 (k < 0), so every query
    gives the same numbers whatever the order of earlier queries.
    """
    period = chief.period_s
    if k == 0 or k == -1:
        y0, ta = chief.inertial_state(), 0.0
    elif k > 0:
        y0, ta = _chief_chunk(chief, j2, drag, k - 1)(k * period), k * period
    else:
        y0, ta = _chief_chunk(chief, j2, drag, k + 1)((k + 1) * period), (k + 1) * period
    tb = (k + 1) * period if k >= 0 else k * period
    bc = None if drag is None else drag.ballistic_coeff_chief_m2_kg

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        return np.concatenate([y[3:], acceleration(chief.body, y[:3], y[3:], j2, drag, bc)])

    from scipy.integrate import solve_ivp

    atol = np.array([ATOL_POS_M] * 3 + [ATOL_VEL_MPS] * 3)
    sol = solve_ivp(rhs, (ta, tb), y0, method="DOP853", rtol=RTOL, atol=atol, dense_output=True)
    return cast("OdeSolution", sol.sol)  # dense_output=True: never None


def chief_state_at(
    chief: ChiefOrbit, t: ArrayLike, j2: bool = True, drag: DragModel | None = None
) -> np.ndarray:
    """The chief's inertial state (..., 6) at times t (...) s since the run epoch."""
    t = np.asarray(t, dtype=float)
    period = chief.period_s
    flat = t.ravel()
    out = np.empty((flat.size, 6))
    chunks = np.floor(flat / period).astype(int)
    for k in np.unique(chunks):  # a handful of chunks per call, not per sample
        for j in range(0, int(k), _WARM_UP_STRIDE if k >= 0 else -_WARM_UP_STRIDE):
            _chief_chunk(chief, j2, drag, j)
        sel = chunks == k
        out[sel] = _chief_chunk(chief, j2, drag, int(k))(flat[sel]).T
    return out.reshape(t.shape + (6,))


# ---- relative propagation -------------------------------------------------------------------


def _stacked_rhs(
    body: Body, K: int, j2: bool, drag: DragModel | None
) -> Callable[[float, np.ndarray], np.ndarray]:
    """RHS of [chief, K deputy - chief differences]; one acceleration call for all K + 1."""
    bc = None
    if drag is not None:
        bc = np.array([drag.ballistic_coeff_chief_m2_kg] + [drag.ballistic_coeff_deputy_m2_kg] * K)

    def rhs(_t: float, y: np.ndarray) -> np.ndarray:
        c = y[:6]
        d = y[6:].reshape(K, 6)
        s = np.empty((K + 1, 6))
        s[0] = c
        s[1:] = c + d
        acc = acceleration(body, s[:, :3], s[:, 3:], j2, drag, bc)
        out = np.empty((K + 1, 6))
        out[0, :3] = c[3:]
        out[1:, :3] = d[:, 3:]
        out[:, 3:] = acc
        out[1:, 3:] -= acc[0]
        return out.ravel()

    return rhs


def _perturbing_accel(
    body: Body, chief_states: np.ndarray, j2: bool, drag: DragModel | None
) -> np.ndarray | None:
    """Chief's acceleration for the RIC frame rate (its orbit-normal part), or None."""
    if not j2 and drag is None:
        return None
    r, v = chief_states[..., :3], chief_states[..., 3:]
    bc = None if drag is None else np.full(r.shape[:-1], drag.ballistic_coeff_chief_m2_kg)
    return acceleration(body, r, v, j2, drag, bc)


def _burn_schedule(
    impulses: Iterable[ImpulsiveManeuver], t0: float, t_end: float
) -> list[tuple[float, np.ndarray]]:
    burns = sorted((float(m.t_s), np.asarray(m.dv_ric_mps, float)) for m in impulses)
    return [(tb, dv) for tb, dv in burns if t0 <= tb <= t_end]


def propagate_relative(
    chief: ChiefOrbit,
    rel0_ric: ArrayLike,
    t_grid: ArrayLike,
    j2: bool = True,
    drag: DragModel | None = None,
    impulses: Iterable[ImpulsiveManeuver] = (),
    t0_s: float = 0.0,
) -> np.ndarray:
    """Relative RIC states (T, 6) or (K, T, 6) on ``t_grid`` (T,) s since the run epoch.

    ``rel0_ric`` (6,) or (K, 6) m, m/s at ``t0_s``; the chief starts from
    ``chief_state_at(chief, t0_s, j2, drag)``. ``impulses`` are ImpulsiveManeuver-like objects
    (``t_s``, ``dv_ric_mps``) applied to every deputy at t0_s <= t_s <= t_grid[-1]; a grid
    time equal to a burn time reports the post-burn state. RIC velocities are rates in the
    true rotating frame (including the frame's radial rotation rate r a_h / h under J2/drag).
    """
    rel0 = np.asarray(rel0_ric, dtype=float)
    single = rel0.ndim == 1
    rel0 = np.atleast_2d(rel0)
    if rel0.shape[-1] != 6 or rel0.ndim != 2 or not np.all(np.isfinite(rel0)):
        raise InputError(
            f"propagate_relative: rel0_ric must be finite (6,) or (K, 6), got {rel0.shape}"
        )
    t = _check_grid(t_grid, float(t0_s), "propagate_relative")
    K = rel0.shape[0]
    body = chief.body
    c0 = chief_state_at(chief, float(t0_s), j2, drag)
    acc0 = _perturbing_accel(body, c0, j2, drag)
    y = np.concatenate([c0, ric_to_inertial_delta(c0, rel0, acc0).ravel()])
    rhs = _stacked_rhs(body, K, j2, drag)
    atol = np.concatenate(
        [
            [ATOL_POS_M] * 3,
            [ATOL_VEL_MPS] * 3,
            np.tile([ATOL_REL_POS_M] * 3 + [ATOL_REL_VEL_MPS] * 3, K),
        ]
    )
    Y = np.empty((t.size, y.size))
    ta = float(t0_s)
    for tb, dv in [*_burn_schedule(impulses, ta, float(t[-1])), (float(t[-1]), None)]:
        sel = (t >= ta) & ((t < tb) if dv is not None else (t <= tb))
        y, Y[sel] = _integrate(rhs, y, ta, tb, t[sel], atol, FIRST_STEP_FRAC * chief.period_s)
        if dv is not None:
            C, _ = ric_angular_velocity(y[:6])
            d = y[6:].reshape(K, 6).copy()
            d[:, 3:] += dv @ C  # C^T dv: RIC impulse to inertial
            y = np.concatenate([y[:6], d.ravel()])
        ta = tb
    chief_states = Y[:, :6]
    acc = _perturbing_accel(body, chief_states, j2, drag)
    deltas = Y[:, 6:].reshape(t.size, K, 6).transpose(1, 0, 2)
    rel = inertial_delta_to_ric(chief_states[None], deltas, None if acc is None else acc[None])
    return rel[0] if single else rel


def propagate_relative_epochs(
    chief: ChiefOrbit, rel0_ric: ArrayLike, t0_s: ArrayLike, tau_s: ArrayLike, j2: bool = True
) -> np.ndarray:
    """Relative RIC states (E, K, T, 6) of K deputies from each of E epochs, at the relative
    times ``tau_s`` (T,) >= 0 after their own epoch; ``rel0_ric`` (E, K, 6) at ``t0_s`` (E,).

    ``propagate_relative`` (no drag, no impulses) for several epochs at once: the dynamics
    are autonomous, so every epoch's chief (``chief_state_at``) and deputy differences are
    integrated in relative time as ONE stacked ODE system (DOP853, the same tolerances)."""
    from rvops.dynamics.epochs_rhs import epochs_rhs  # numba, imported where it is used

    rel0 = np.asarray(rel0_ric, dtype=float)
    t0 = np.atleast_1d(np.asarray(t0_s, dtype=float))
    if rel0.ndim != 3 or rel0.shape[-1] != 6 or rel0.shape[0] != t0.size:
        raise InputError(f"propagate_relative_epochs: rel0_ric (E, K, 6), got {rel0.shape}")
    if not np.all(np.isfinite(rel0)):
        raise InputError("propagate_relative_epochs: rel0_ric must be finite")
    tau = _check_grid(tau_s, 0.0, "propagate_relative_epochs")
    E, K = rel0.shape[:2]
    c0 = chief_state_at(chief, t0, j2, None)  # (E, 6)
    acc0 = _perturbing_accel(chief.body, c0, j2, None)
    d0 = ric_to_inertial_delta(c0[:, None], rel0, None if acc0 is None else acc0[:, None])
    atol = np.concatenate([
        np.tile([ATOL_POS_M] * 3 + [ATOL_VEL_MPS] * 3, E),
        np.tile([ATOL_REL_POS_M] * 3 + [ATOL_REL_VEL_MPS] * 3, E * K),
    ])  # fmt: skip
    y0 = np.concatenate([c0.ravel(), d0.ravel()])
    rhs = epochs_rhs(chief.body, E, K, j2)  # compiled: numpy's overhead would dominate
    _, Y = _integrate(rhs, y0, 0.0, float(tau[-1]), tau, atol, FIRST_STEP_FRAC * chief.period_s)
    chiefs = Y[:, : 6 * E].reshape(tau.size, E, 6).transpose(1, 0, 2)  # (E, T, 6)
    deltas = Y[:, 6 * E :].reshape(tau.size, E, K, 6).transpose(1, 2, 0, 3)  # (E, K, T, 6)
    acc = _perturbing_accel(chief.body, chiefs, j2, None)
    return inertial_delta_to_ric(chiefs[:, None], deltas, None if acc is None else acc[:, None])
