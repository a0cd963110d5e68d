"""Nonlinear relative dynamics for the UKF time update: K deputies about a two-body + J2 chief.

Why not ``rvops.dynamics.orbit.propagate_relative`` (DOP853 at rtol 1e-12) per time update: the
UKF propagates 13 sigma points over a few seconds between fixes, where an adaptive integrator's
set-up costs milliseconds per call. Here the same equations (Encke form: chief inertial state
plus the inertial differences deputy - chief, accelerations from ``orbit.acceleration``) are
integrated with fixed-step classical RK4, all K deputies and the chief as one vectorised
system, with steps of at most ``max_step_s``. With n h <= 0.03 rad (h = 20 s in LEO) the
RK4 local error is ~(n h)^5 / 120 ~ 2e-10 of the relative state per step, i.e. sub-millimetre
over 3 LEO revolutions at 1 km; tests/estimation/test_relative_dynamics.py checks it against
``propagate_relative``. RIC conversions use ``rvops.frames`` with the chief's J2 acceleration
(the frame's small radial rotation rate), exactly as ``propagate_relative`` does.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike

from rvops.bodies import Body
from rvops.dynamics.orbit import DragModel, acceleration
from rvops.frames import cross3

DEFAULT_MAX_STEP_S = 20.0


@dataclass(frozen=True)
class DecayingAcceleration:
    """An acceleration of the deputies, RIC (K, 3) m/s^2 at the start of a propagation,
    decaying as exp(-t / tau_s) (the mean of a first-order Gauss-Markov process,
    rvops.estimation.gauss_markov), turning with the chief's RIC frame."""

    ric_mps2: np.ndarray
    tau_s: float

    def inertial(self, chief_state: np.ndarray, t_s: float) -> np.ndarray:
        """(K, 3) inertial acceleration at ``t_s`` after the start, chief state (6,) then."""
        return (self.ric_mps2 * np.exp(-t_s / self.tau_s)) @ ric_rotation(chief_state)


def _derivative(
    body: Body,
    c: np.ndarray,
    d: np.ndarray,
    j2: bool,
    extra: DecayingAcceleration | None = None,
    t_s: float = 0.0,
    drag: DragModel | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Time derivative of the chief state c (6,) and the differences d (K, 6) (``extra``:
    the deputies' additional acceleration, at ``t_s`` since its start; ``drag``: the
    exponential-atmosphere drag of the chief and the deputies, rvops.dynamics.orbit)."""
    r = np.concatenate([c[None, :3], c[None, :3] + d[:, :3]])
    if drag is None:
        acc = acceleration(body, r, None, j2)
    else:
        v = np.concatenate([c[None, 3:], c[None, 3:] + d[:, 3:]])
        bc = np.full(len(r), drag.ballistic_coeff_deputy_m2_kg)
        bc[0] = drag.ballistic_coeff_chief_m2_kg
        acc = acceleration(body, r, v, j2, drag, bc)
    dc = np.concatenate([c[3:], acc[0]])
    diff = acc[1:] - acc[0]
    if extra is not None:
        diff = diff + extra.inertial(c, t_s)
    dd = np.concatenate([d[:, 3:], diff], axis=1)
    return dc, dd


def rk4_encke(
    body: Body,
    c: np.ndarray,
    d: np.ndarray,
    dt_s: float,
    j2: bool,
    max_step_s: float = DEFAULT_MAX_STEP_S,
    extra: DecayingAcceleration | None = None,
    drag: DragModel | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Chief state (6,) and inertial differences (K, 6) after ``dt_s`` seconds (RK4, module doc);
    ``extra``: an additional acceleration of the deputies; ``drag``: with atmospheric drag."""
    n_steps = max(1, int(np.ceil(abs(dt_s) / max_step_s)))
    h = dt_s / n_steps
    for k in range(n_steps):
        t = k * h
        k1c, k1d = _derivative(body, c, d, j2, extra, t, drag)
        k2c, k2d = _derivative(
            body, c + 0.5 * h * k1c, d + 0.5 * h * k1d, j2, extra, t + 0.5 * h, drag
        )
        k3c, k3d = _derivative(
            body, c + 0.5 * h * k2c, d + 0.5 * h * k2d, j2, extra, t + 0.5 * h, drag
        )
        k4c, k4d = _derivative(body, c + h * k3c, d + h * k3d, j2, extra, t + h, drag)
        c = c + (h / 6.0) * (k1c + 2.0 * k2c + 2.0 * k3c + k4c)
        d = d + (h / 6.0) * (k1d + 2.0 * k2d + 2.0 * k3d + k4d)
    return c, d


def chief_frame_accel(
    body: Body, chief_state: np.ndarray, j2: bool, drag: DragModel | None = None
) -> np.ndarray | None:
    """The chief's acceleration for the RIC frame rate (None without J2 or drag: Keplerian
    frame)."""
    if drag is not None:
        r, v = chief_state[..., :3], chief_state[..., 3:]
        return acceleration(body, r, v, j2, drag, drag.ballistic_coeff_chief_m2_kg)
    if not j2:
        return None
    return acceleration(body, chief_state[..., :3], None, True)


def propagate_relative_states(
    body: Body,
    chief_t0: ArrayLike,
    chief_t1: ArrayLike,
    rel_ric: ArrayLike,
    dt_s: float,
    j2: bool = True,
    max_step_s: float = DEFAULT_MAX_STEP_S,
    extra: DecayingAcceleration | None = None,
    drag: DragModel | None = None,
    compiled: bool = True,
) -> np.ndarray:
    """Relative RIC states (K, 6) after ``dt_s`` s of RIC states ``rel_ric`` (K, 6) at t0.

    ``chief_t0`` / ``chief_t1`` (6,) are the chief's inertial states at t0 and t0 + dt (from an
    accurate reference, e.g. ``orbit.chief_state_at``, with the same ``j2`` and ``drag``)
    defining the RIC frames at both ends; ``extra``: an additional acceleration of each deputy
    (unmodelled-acceleration states); ``drag``: the chief and the deputies feel drag.
    ``compiled``: through rvops.estimation.encke_kernel (the same equations; not with
    ``extra``), else in numpy (``rk4_encke``, the kernel's reference in the tests).
    """
    rel_ric = np.asarray(rel_ric, dtype=float)
    chief_t0, chief_t1 = np.asarray(chief_t0, float), np.asarray(chief_t1, float)
    if compiled and extra is None:
        from rvops.estimation.encke_kernel import propagate_encke

        n_steps = max(1, int(np.ceil(abs(dt_s) / max_step_s)))
        p = _parameters(body, j2, drag)
        return propagate_encke(p, chief_t0, chief_t1, rel_ric, dt_s, n_steps)
    d0 = ric_to_delta(rel_ric, *chief_frame(body, chief_t0, j2, drag))
    _, d1 = rk4_encke(body, chief_t0, d0, dt_s, j2, max_step_s, extra, drag)
    return delta_to_ric(d1, *chief_frame(body, chief_t1, j2, drag))


@lru_cache(maxsize=64)
def _cached_parameters(body: Body, j2: bool, drag: DragModel | None) -> np.ndarray:
    from rvops.estimation.encke_kernel import encke_parameters

    return encke_parameters(body, j2, drag)  # not read-only: numba's signature is mutable


def _parameters(body: Body, j2: bool, drag: DragModel | None) -> np.ndarray:
    """The kernel's parameters of a body and its forces, built once per combination."""
    return _cached_parameters(body, bool(j2), drag)


def ric_rotation(chief_state: np.ndarray) -> np.ndarray:
    """RIC rotation C (3, 3) (rows = axes) of a chief state (6,)."""
    r, v = chief_state[:3], chief_state[3:]
    h = cross3(r, v)
    x_hat, z_hat = r / np.sqrt(r @ r), h / np.sqrt(h @ h)
    return np.stack([x_hat, cross3(z_hat, x_hat), z_hat])


def chief_frame(
    body: Body, chief_state: np.ndarray, j2: bool, drag: DragModel | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """RIC rotation C (3, 3) (rows = axes) and the transpose of the skew matrix of the frame
    rate w = [r a_h / h, 0, h / r^2], so that cross(w, rho) = rho @ Wt.

    Same definition as rvops.frames.ric_angular_velocity, written for one chief state with
    scalar products (``frames.cross3``; tests compare the two).
    """
    r, v = chief_state[:3], chief_state[3:]
    h = cross3(r, v)
    rn, hn = np.sqrt(r @ r), np.sqrt(h @ h)
    z_hat = h / hn
    C = ric_rotation(chief_state)
    acc = chief_frame_accel(body, chief_state, j2, drag)
    w = np.array([0.0 if acc is None else rn * (z_hat @ acc) / hn, 0.0, hn / rn**2])
    Wt = np.array([[0.0, w[2], -w[1]], [-w[2], 0.0, w[0]], [w[1], -w[0], 0.0]])
    return C, Wt


# The two conversions below are rvops.frames.ric_to_inertial_delta / inertial_delta_to_ric
# specialised to one chief state and K stacked deputies (one 3x3 product each instead of
# broadcast einsums: 4x faster at K = 13); tests check them against rvops.frames.
def ric_to_delta(rel: np.ndarray, C: np.ndarray, Wt: np.ndarray) -> np.ndarray:
    rho, rho_dot = rel[:, :3], rel[:, 3:]
    return np.concatenate(
        [rho @ C, (rho_dot + rho @ Wt) @ C], axis=1
    )  # C^T rho, C^T (rho' + w x rho)


def delta_to_ric(delta: np.ndarray, C: np.ndarray, Wt: np.ndarray) -> np.ndarray:
    rho = delta[:, :3] @ C.T
    return np.concatenate([rho, delta[:, 3:] @ C.T - rho @ Wt], axis=1)  # C dr, C dv - w x rho
