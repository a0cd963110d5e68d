"""The compiled form (numba) of ``relative_dynamics.propagate_relative_states``: RIC states
to inertial differences, fixed-step RK4 of the chief and the K differences (Encke), back to RIC.

The same equations as the numpy functions of ``rvops.estimation.relative_dynamics``, which
stay the reference (``propagate_relative_states(compiled=False)``;
tests/estimation/test_encke_kernel.py checks the two agree to rounding):
the accelerations of ``rvops.dynamics.orbit.acceleration`` (two-body, J2 after Vallado 2013
eq. 8-30, the co-rotating exponential atmosphere's drag), the RIC frame of ``chief_frame``
(rates w = [r a_h / h, 0, h / r^2], Schaub & Junkins 2018 sec. 14.2). A time update costs
microseconds instead of the ~0.3 ms that numpy's per-call overhead on (K, 6) arrays takes;
the Gauss-Markov deputies' decaying acceleration (``DecayingAcceleration``) stays in numpy.
Two compiled functions (``rvops.safety.jit``; an empty cache costs ~1.3 CPU-s to fill).
"""

from __future__ import annotations

import math

import numpy as np

from rvops.bodies import Body
from rvops.dynamics.orbit import DragModel
from rvops.safety.jit import compiled_on_first_call, contiguous, helper

# indices into the parameter vector of ``propagate_encke`` (``encke_parameters``)
MU, RADIUS, J2, USE_J2, OMEGA, RHO0, H0, SCALE_HEIGHT, BC_CHIEF, BC_DEPUTY, USE_DRAG = range(11)
N_PARAMETERS = 11


def encke_parameters(body: Body, j2: bool, drag: DragModel | None) -> np.ndarray:
    """The parameter vector (N_PARAMETERS,) of ``propagate_encke`` for a body and its forces."""
    p = np.zeros(N_PARAMETERS)
    p[MU], p[RADIUS], p[J2], p[USE_J2] = body.mu_m3_s2, body.radius_m, body.j2, float(j2)
    p[OMEGA] = body.rotation_rate_rad_s
    if drag is not None:
        p[RHO0], p[H0], p[SCALE_HEIGHT] = drag.rho0_kg_m3, drag.h0_m, drag.scale_height_m
        p[BC_CHIEF] = drag.ballistic_coeff_chief_m2_kg
        p[BC_DEPUTY] = drag.ballistic_coeff_deputy_m2_kg
        p[USE_DRAG] = 1.0
    return p


def propagate_encke(
    parameters: np.ndarray,
    chief_t0: np.ndarray,
    chief_t1: np.ndarray,
    rel_ric: np.ndarray,
    dt_s: float,
    n_steps: int,
) -> np.ndarray:
    """Relative RIC states (K, 6) after ``dt_s`` in ``n_steps`` RK4 steps of ``rel_ric`` (K, 6)
    (module doc); chief inertial states (6,) at both ends define the RIC frames."""
    rel = contiguous(rel_ric)
    out = np.empty_like(rel)
    h = float(dt_s) / n_steps
    _propagate(parameters, contiguous(chief_t0), contiguous(chief_t1), rel, h, int(n_steps), out)
    return out


@helper
def _acceleration(p: np.ndarray, s: np.ndarray, bc: float, out: np.ndarray) -> None:
    """Inertial acceleration of the state s (6,) into out (3,) (orbit.acceleration)."""
    x, y, z = s[0], s[1], s[2]
    rn2 = x * x + y * y + z * z
    rn = math.sqrt(rn2)
    g = -p[MU] / (rn2 * rn)
    out[0], out[1], out[2] = g * x, g * y, g * z
    if p[USE_J2] != 0.0:
        k = -1.5 * p[J2] * p[MU] * p[RADIUS] ** 2 / (rn2 * rn2 * rn)
        f = 1.0 - 5.0 * z * z / rn2
        out[0] += k * f * x
        out[1] += k * f * y
        out[2] += k * f * z + 2.0 * k * z
    if p[USE_DRAG] != 0.0:
        w = p[OMEGA]
        vx, vy, vz = s[3] + w * y, s[4] - w * x, s[5]  # v - omega x r
        rho = p[RHO0] * math.exp(-((rn - p[RADIUS]) - p[H0]) / p[SCALE_HEIGHT])
        c = -0.5 * bc * rho * math.sqrt(vx * vx + vy * vy + vz * vz)
        out[0] += c * vx
        out[1] += c * vy
        out[2] += c * vz


@compiled_on_first_call(
    "void(float64[::1], float64[::1], float64[::1], float64[:, ::1], float64, int64, float64[:, ::1])"
)
def _propagate(
    p: np.ndarray,
    chief_t0: np.ndarray,
    chief_t1: np.ndarray,
    rel: np.ndarray,
    h: float,
    n_steps: int,
    out: np.ndarray,
) -> None:
    K = rel.shape[0]
    n = 6 * (K + 1)
    C, w, a, s = np.empty((2, 3, 3)), np.empty((2, 3)), np.empty(3), np.empty(6)
    for e in range(2):  # the RIC frames at both ends (relative_dynamics.chief_frame)
        c = chief_t0 if e == 0 else chief_t1
        rx, ry, rz, vx, vy, vz = c[0], c[1], c[2], c[3], c[4], c[5]
        hx, hy, hz = ry * vz - rz * vy, rz * vx - rx * vz, rx * vy - ry * vx
        rn, hn = math.sqrt(rx * rx + ry * ry + rz * rz), math.sqrt(hx * hx + hy * hy + hz * hz)
        C[e, 0, 0], C[e, 0, 1], C[e, 0, 2] = rx / rn, ry / rn, rz / rn
        C[e, 2, 0], C[e, 2, 1], C[e, 2, 2] = hx / hn, hy / hn, hz / hn
        C[e, 1, 0] = C[e, 2, 1] * C[e, 0, 2] - C[e, 2, 2] * C[e, 0, 1]  # z_hat x x_hat
        C[e, 1, 1] = C[e, 2, 2] * C[e, 0, 0] - C[e, 2, 0] * C[e, 0, 2]
        C[e, 1, 2] = C[e, 2, 0] * C[e, 0, 1] - C[e, 2, 1] * C[e, 0, 0]
        w[e, 0], w[e, 1], w[e, 2] = 0.0, 0.0, hn / rn**2
        if p[USE_J2] != 0.0 or p[USE_DRAG] != 0.0:  # w_x = r a_h / h
            _acceleration(p, c, p[BC_CHIEF], a)
            w[e, 0] = rn * (C[e, 2, 0] * a[0] + C[e, 2, 1] * a[1] + C[e, 2, 2] * a[2]) / hn
    y, yt, dy, acc = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for i in range(6):
        y[i] = chief_t0[i]
    for k in range(K):  # C^T rho, C^T (rho' + w x rho)
        o = 6 + 6 * k
        r0, r1, r2 = rel[k, 0], rel[k, 1], rel[k, 2]
        u0 = rel[k, 3] + (w[0, 1] * r2 - w[0, 2] * r1)
        u1 = rel[k, 4] + (w[0, 2] * r0 - w[0, 0] * r2)
        u2 = rel[k, 5] + (w[0, 0] * r1 - w[0, 1] * r0)
        for i in range(3):
            y[o + i] = r0 * C[0, 0, i] + r1 * C[0, 1, i] + r2 * C[0, 2, i]
            y[o + 3 + i] = u0 * C[0, 0, i] + u1 * C[0, 1, i] + u2 * C[0, 2, i]
    for _ in range(n_steps):
        for j in range(4):  # classical RK4: stages at 0, h/2, h/2, h; weights 1, 2, 2, 1
            f = 0.0 if j == 0 else (h if j == 3 else 0.5 * h)
            for i in range(n):
                yt[i] = y[i] if j == 0 else y[i] + f * dy[i]
            # the Encke system (relative_dynamics._derivative): chief, then the differences
            _acceleration(p, yt, p[BC_CHIEF], a)
            ac0, ac1, ac2 = a[0], a[1], a[2]
            dy[0], dy[1], dy[2], dy[3], dy[4], dy[5] = yt[3], yt[4], yt[5], ac0, ac1, ac2
            for k in range(K):
                o = 6 + 6 * k
                for i in range(6):
                    s[i] = yt[i] + yt[o + i]
                _acceleration(p, s, p[BC_DEPUTY], a)
                dy[o], dy[o + 1], dy[o + 2] = yt[o + 3], yt[o + 4], yt[o + 5]
                dy[o + 3], dy[o + 4], dy[o + 5] = a[0] - ac0, a[1] - ac1, a[2] - ac2
            g = 1.0 if (j == 0 or j == 3) else 2.0
            for i in range(n):
                acc[i] = g * dy[i] if j == 0 else acc[i] + g * dy[i]
        for i in range(n):
            y[i] += (h / 6.0) * acc[i]
    for k in range(K):  # C dr, C dv - w x rho
        o = 6 + 6 * k
        for i in range(3):
            out[k, i] = C[1, i, 0] * y[o] + C[1, i, 1] * y[o + 1] + C[1, i, 2] * y[o + 2]
            out[k, 3 + i] = C[1, i, 0] * y[o + 3] + C[1, i, 1] * y[o + 4] + C[1, i, 2] * y[o + 5]
        r0, r1, r2 = out[k, 0], out[k, 1], out[k, 2]
        out[k, 3] -= w[1, 1] * r2 - w[1, 2] * r1
        out[k, 4] -= w[1, 2] * r0 - w[1, 0] * r2
        out[k, 5] -= w[1, 0] * r1 - w[1, 1] * r0
