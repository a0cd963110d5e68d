"""Two-body (Keplerian) motion and the linearised relative motion it implies, for any e < 1.

CW (``rvops.dynamics.cw``) assumes a circular chief; on an eccentric chief its error grows
like e n t (about 10 % on the Alfano 2009 Molniya cases, e = 0.74). This module gives the
exact linearisation of two-body relative motion about the chief's own elliptic orbit:

- ``kepler_propagate``: Lagrange f and g functions with the eccentric-anomaly difference
  dE as the variable (Battin 1999, sec. 4.5; Vallado 2013, alg. 8): no singular elements,
  so circular, equatorial and retrograde orbits need no special case;
- ``inertial_stm``: the two-body STM d x(t) / d x0 as the exact derivative of that solution,
  by the chain rule through it (dE by implicit differentiation of Kepler's equation in
  Battin's form, eq. 4.43); the tests check it against complex-step differentiation of
  ``kepler_propagate`` (Squire & Trapp 1998: derivative = Im f(x + i h) / h, exact to
  rounding), which costs ~4x as much;
- ``kepler_relative_stm``: Phi(t) of the relative RIC state (x radial, y in-track, z
  cross-track, velocities seen in the rotating frame) about the chief, from the inertial
  STM. This is the same linear model as the Yamanaka-Ankersen STM (JGCD 25(1), 2002),
  obtained without transcribing its closed form, and it reduces to the HCW matrix for
  e = 0 (tested).

The relative state is a deputy's difference from the chief mapped into the chief's RIC frame
(``rvops.frames.inertial_delta_to_ric``); linearisation neglects terms of order
|rho|^2 / r (a millimetre at 1 km in LEO).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from rvops.bodies import ChiefOrbit
from rvops.errors import InputError

_NEWTON_STEPS = 30  # real Newton on dE from Danby's start: converged well before for e < 0.99
# Newton steps on Battin's form (eq. 4.43) after the real solve: dE then solves the equation in
# the state's own a, r0 and sigma0, as inertial_stm's implicit derivative assumes; on complex
# input they carry the derivative, which converges quadratically
_BATTIN_STEPS = 3


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.sum(a * b, axis=-1)  # no conjugation: analytic in complex-step arithmetic


def _elements(
    mu: float, r0: np.ndarray, v0: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Semi-major axis, r0 and sigma0 = r0.v0 / sqrt(mu) (analytic in complex arithmetic)."""
    rn = np.sqrt(_dot(r0, r0))
    a = 1.0 / (2.0 / rn - _dot(v0, v0) / mu)
    return a, rn, _dot(r0, v0) / np.sqrt(mu)


def _real_delta_e(
    mu: float, a: np.ndarray, rn: np.ndarray, sigma0: np.ndarray, dt: np.ndarray
) -> np.ndarray:
    """The eccentric-anomaly change dE over dt from real parts (unwrapped: several revs)."""
    a, rn, sigma0 = np.real(a), np.real(rn), np.real(sigma0)
    ecos0 = 1.0 - rn / a  # e cos E0
    esin0 = sigma0 / np.sqrt(a)  # e sin E0
    e = np.hypot(ecos0, esin0)
    E0 = np.arctan2(esin0, ecos0)
    M = E0 - esin0 + np.sqrt(mu / a**3) * dt  # mean anomaly at t, unwrapped
    turns = np.floor(M / (2 * np.pi))
    m = M - 2 * np.pi * turns
    E = m + 0.85 * e * np.sign(np.sin(m))  # Danby 1988, eq. 6.6.7
    return _newton(E, e, m) + 2 * np.pi * turns - E0


def _newton(E: np.ndarray, e: np.ndarray, m: np.ndarray) -> np.ndarray:
    """The result of _NEWTON_STEPS Newton steps on Kepler's equation E - e sin E = m from E,
    to the bit, stepping each element only until its last value is known: a step that
    changes no bit is a fixed point, and rounding often leaves Newton alternating between
    two neighbouring values, whose last one follows from the parity of the remaining steps.
    Near perigee at high e a few elements wander over several values to the end."""
    shape = np.broadcast_shapes(E.shape, e.shape, m.shape)
    E, e, m = (np.broadcast_to(q, shape).ravel() for q in (E, e, m))
    out = np.empty(E.size)
    live = np.arange(E.size)  # the elements still stepping
    previous = None
    for k in range(_NEWTON_STEPS):
        step = E - (E - e * np.sin(E) - m) / (1.0 - e * np.cos(E))
        bits = step.view(np.int64)
        fixed = bits == E.view(np.int64)
        settled = fixed if previous is None else fixed | (bits == previous.view(np.int64))
        if (_NEWTON_STEPS - k - 1) % 2 == 0:  # an even number of steps left: step is last
            out[live[settled]] = step[settled]
        else:
            out[live[settled]] = E[settled]
        if settled.all():
            return out.reshape(shape)
        going = ~settled
        live, previous, E, e, m = live[going], E[going], step[going], e[going], m[going]
    out[live] = E
    return out.reshape(shape)


class _Solution(NamedTuple):
    """The intermediates of one two-body solve (shapes (...)), kept for the STM's chain rule."""

    a: np.ndarray
    rn: np.ndarray
    sigma0: np.ndarray
    n: np.ndarray
    dE: np.ndarray
    s: np.ndarray
    c: np.ndarray
    r: np.ndarray
    f: np.ndarray
    g: np.ndarray
    fdot: np.ndarray
    gdot: np.ndarray


def _solve(mu: float, state0: np.ndarray, dt: np.ndarray) -> _Solution:
    """dE and the Lagrange coefficients after dt (...) from state0 (..., 6); complex-capable."""
    a, rn, sigma0 = _elements(mu, state0[..., :3], state0[..., 3:])
    if np.any(np.real(a) <= 0) or not np.all(np.isfinite(np.real(a))):
        raise InputError("kepler_propagate: the orbit is not elliptic (energy >= 0)")
    a, rn, sigma0 = (
        np.broadcast_to(q, np.broadcast_shapes(np.shape(q), dt.shape)) for q in (a, rn, sigma0)
    )
    dE = _real_delta_e(mu, a, rn, sigma0, dt).astype(np.result_type(a, float))
    n = np.sqrt(mu / a**3)
    for _ in range(_BATTIN_STEPS):  # dM = dE - (1 - r0/a) sin dE + s0/sqrt(a) (1 - cos dE)
        s, c = np.sin(dE), np.cos(dE)
        f_dm = dE - (1.0 - rn / a) * s + sigma0 / np.sqrt(a) * (1.0 - c) - n * dt
        dE = dE - f_dm / (1.0 - (1.0 - rn / a) * c + sigma0 / np.sqrt(a) * s)
    s, c = np.sin(dE), np.cos(dE)
    r = a + (rn - a) * c + sigma0 * np.sqrt(a) * s
    f = 1.0 - a / rn * (1.0 - c)  # Lagrange coefficients (Vallado 2013, eq. 2-67 with dE)
    g = dt - np.sqrt(a**3 / mu) * (dE - s)
    fdot = -np.sqrt(mu * a) / (r * rn) * s
    gdot = 1.0 - a / r * (1.0 - c)
    return _Solution(a, rn, sigma0, n, dE, s, c, r, f, g, fdot, gdot)


def _states(sol: _Solution, state0: np.ndarray) -> np.ndarray:
    r0, v0 = state0[..., :3], state0[..., 3:]
    pos = sol.f[..., None] * r0 + sol.g[..., None] * v0
    vel = sol.fdot[..., None] * r0 + sol.gdot[..., None] * v0
    return np.concatenate([pos, vel], axis=-1)


def kepler_propagate(mu: float, state0: ArrayLike, dt_s: ArrayLike) -> np.ndarray:
    """Two-body states (..., 6) after dt_s (...) s (either sign) from state0 (..., 6), m, m/s.

    Elliptic orbits only (InputError otherwise). Accepts complex input: complex-step
    differentiation of it is the tests' independent check of ``inertial_stm``.
    """
    state0 = np.asarray(state0)
    return _states(_solve(mu, state0, np.asarray(dt_s, dtype=float)), state0)


def inertial_stm(mu: float, state0: ArrayLike, dt_s: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Two-body states (..., 6) after dt_s and the inertial STM d x(t) / d x0 (..., 6, 6);
    state0 (..., 6) and dt_s (...) broadcast together."""
    state0 = np.asarray(state0, dtype=float)
    dt = np.asarray(dt_s, dtype=float)
    shape = np.broadcast_shapes(state0.shape[:-1], dt.shape)
    state0, dt = np.broadcast_to(state0, shape + (6,)), np.broadcast_to(dt, shape)
    sol = _solve(mu, state0, dt)
    a, rn, sig, s, c, r = sol.a, sol.rn, sol.sigma0, sol.s, sol.c, sol.r
    r0, v0 = state0[..., :3], state0[..., 3:]

    def col(q: np.ndarray) -> np.ndarray:
        return q[..., None]

    # the chain rule through _solve, each gradient (..., 6) with respect to x0 = (r0, v0)
    d_rn = np.concatenate([r0 / col(rn), np.zeros_like(v0)], axis=-1)
    d_sig = np.concatenate([v0, r0], axis=-1) / np.sqrt(mu)
    d_a = 2.0 * col(a) ** 2 * np.concatenate([r0 / col(rn) ** 3, v0 / mu], axis=-1)
    sqa = np.sqrt(a)
    # dE is implicit in Battin eq. 4.43, F(dE) = 0, whose derivative in dE is r / a
    f_rn = s / a
    f_a = -rn / a**2 * s - 0.5 * sig / (a * sqa) * (1.0 - c) + 1.5 * sol.n * dt / a
    f_sig = (1.0 - c) / sqa
    d_de = -col(a / r) * (col(f_rn) * d_rn + col(f_a) * d_a + col(f_sig) * d_sig)
    d_r = (
        col(1.0 - c + 0.5 * sig * s / sqa) * d_a + col(c) * d_rn + col(sqa * s) * d_sig
        + col(sig * sqa * c - (rn - a) * s) * d_de
    )  # fmt: skip
    d_f = -col((1.0 - c) / rn) * (d_a - col(a / rn) * d_rn) - col(a / rn * s) * d_de
    d_g = (
        -col(1.5 * np.sqrt(a / mu) * (sol.dE - s)) * d_a
        - col(np.sqrt(a**3 / mu) * (1.0 - c)) * d_de
    )
    d_fdot = (
        col(sol.fdot) * (0.5 * d_a / col(a) - d_r / col(r) - d_rn / col(rn))
        - col(np.sqrt(mu * a) / (r * rn) * c) * d_de
    )
    d_gdot = -col((1.0 - c) / r) * (d_a - col(a / r) * d_r) - col(a / r * s) * d_de

    # x(t) = (f r0 + g v0, fdot r0 + gdot v0): Phi = the coefficients' identity blocks plus
    # the outer products of r0 and v0 with the coefficients' gradients
    phi = np.zeros(shape + (6, 6))
    for rows, p, q in ((slice(0, 3), sol.f, sol.g), (slice(3, 6), sol.fdot, sol.gdot)):
        for k in range(3):
            phi[..., rows.start + k, k] = p
            phi[..., rows.start + k, 3 + k] = q
    for rows, dp, dq in ((slice(0, 3), d_f, d_g), (slice(3, 6), d_fdot, d_gdot)):
        phi[..., rows, :] += (
            r0[..., :, None] * dp[..., None, :] + v0[..., :, None] * dq[..., None, :]
        )
    return _states(sol, state0), phi


def kepler_relative_stm(mu: float, chief_state0: ArrayLike, tau_s: ArrayLike) -> np.ndarray:
    """Phi (..., 6, 6) with rho(tau) = Phi(tau) rho(0) for the relative RIC state about a chief
    whose inertial state at tau = 0 is chief_state0 (..., 6); tau_s (...) s, either sign (the
    two broadcast: one chief on a grid, or one chief state per epoch)."""
    from rvops.frames import inertial_delta_to_ric, ric_to_inertial_delta

    chief_state0 = np.asarray(chief_state0, dtype=float)
    chief_t, phi_in = inertial_stm(mu, chief_state0, tau_s)
    # the RIC unit vectors at tau = 0 as inertial differences: once per chief state, not per tau
    to_inertial = ric_to_inertial_delta(chief_state0[..., None, :], np.eye(6))  # (..., 6, 6)
    columns = np.matmul(to_inertial, np.swapaxes(phi_in, -1, -2))  # (..., 6 inputs, 6 inertial)
    ric = inertial_delta_to_ric(chief_t[..., None, :], columns)  # (..., 6 inputs, 6 RIC)
    return np.swapaxes(ric, -1, -2)


def chief_two_body_state(chief: ChiefOrbit, t_s: ArrayLike) -> np.ndarray:
    """The chief's inertial state (..., 6) at t_s (...) s since the run epoch, two-body."""
    return kepler_propagate(chief.body.mu_m3_s2, chief.inertial_state(), t_s)
