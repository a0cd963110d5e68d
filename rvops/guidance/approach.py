"""HCW approach-guidance primitives (pure math, no I/O): the two-impulse targeting velocity,
radial-hop durations and V-bar hop waypoints, the straight-line V-bar schedule, and the
e/i-separated orbit and spiral. The simulator's manoeuvre schedule (``rvops.sim.schedule``)
builds its burns from them.

Burns are computed with the HCW model from the chaser's *estimated* RIC state (Goggin &
Spencer 2018, Exhibit 1: "planned by solving for the desired impulse using the linearized
CW equations"), whatever dynamics the truth follows; the closed loop corrects the model
error at the next burn.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rvops.dynamics.cw import cw_stm
from rvops.errors import ConfigError

# |sin(nT)| below this: the cross-track block of Phi_rv is singular (T a multiple of half a
# period), no impulse can change z(T); we then only cancel the cross-track velocity.
_SINGULAR_SIN = 1e-9


def cw_targeting_velocity(
    x0: ArrayLike, r1: ArrayLike, mean_motion_rad_s: float, T: float
) -> np.ndarray:
    """Velocity (..., 3) m/s needed at x0 (..., 6) to reach position r1 (..., 3) after T s (HCW).

    In-plane: solve the 2x2 block r_xy(T) = Phi_rr r0 + Phi_rv v0 (Fehse 2003, eq. 3.25).
    Cross-track: z(T) = cos(nT) z0 + sin(nT)/n vz0, so vz0 = n (z1 - cos(nT) z0) / sin(nT);
    where sin(nT) ~ 0 (half-revolution hops) z(T) = +-z0 whatever vz0 is, and we choose
    vz0 = 0 (the smallest cross-track oscillation).
    """
    n = mean_motion_rad_s
    x0 = np.asarray(x0, dtype=float)
    r1 = np.asarray(r1, dtype=float)
    if not (np.isfinite(T) and T > 0.0):
        raise ConfigError(f"CW targeting: transfer time must be > 0 s, got {T}")
    Phi = cw_stm(n, T)
    Prr, Prv = Phi[:3, :3], Phi[:3, 3:]
    rhs = r1 - x0[..., :3] @ Prr.T
    v_xy = np.linalg.solve(Prv[:2, :2], rhs[..., :2, None])[..., 0]
    s = np.sin(n * T)
    if abs(s) < _SINGULAR_SIN:
        vz = np.zeros(x0.shape[:-1])
    else:
        vz = rhs[..., 2] / Prv[2, 2]
    return np.concatenate([v_xy, vz[..., None]], axis=-1)


def cw_targeting_dv(x0: ArrayLike, r1: ArrayLike, mean_motion_rad_s: float, T: float) -> np.ndarray:
    """Departure Delta-v (..., 3) m/s that puts state x0 (..., 6) on a T-second HCW arc to r1."""
    return (
        cw_targeting_velocity(x0, r1, mean_motion_rad_s, T) - np.asarray(x0, dtype=float)[..., 3:]
    )


def half_revolution_s(mean_motion_rad_s: float) -> float:
    """Duration of a radial-impulse hop: half an orbital period, pi / n (s)."""
    return float(np.pi / mean_motion_rad_s)


def vbar_hop_waypoints(from_m: float, to_m: float, n_hops: int) -> np.ndarray:
    """The n_hops V-bar points (in-track, m) hop k ends at: from + (to - from) k / n, k = 1..n."""
    if int(n_hops) != n_hops or n_hops < 1:
        raise ConfigError(f"V-bar hops: number of hops must be an integer >= 1, got {n_hops}")
    k = np.arange(1, int(n_hops) + 1)
    return from_m + (to_m - from_m) * k / n_hops


def straight_line_schedule(
    from_m: float, to_m: float, duration_s: float, impulse_spacing_s: float
) -> tuple[np.ndarray, np.ndarray]:
    """Burn times (m,) s relative to the phase start and the waypoint each burn targets (m,) m.

    The straight line from in-track ``from_m`` to ``to_m`` is split into m = ceil(duration /
    spacing) legs of equal duration (so the closing speed is constant); burn j at j*dt
    targets the waypoint y_{j+1} reached at (j+1)*dt.
    """
    if not (duration_s > 0.0 and impulse_spacing_s > 0.0):
        raise ConfigError(
            f"straight line: duration ({duration_s} s) and impulse spacing "
            f"({impulse_spacing_s} s) must be > 0"
        )
    m = int(np.ceil(duration_s / impulse_spacing_s - 1e-9))
    dt = duration_s / m
    j = np.arange(m)
    return j * dt, from_m + (to_m - from_m) * (j + 1) / m


def ei_orbit_state(
    along_track_m: ArrayLike,
    radial_amplitude_m: ArrayLike,
    cross_track_amplitude_m: ArrayLike,
    phase_rad: ArrayLike,
    mean_motion_rad_s: float,
) -> np.ndarray:
    """Drift-free HCW relative orbit with parallel e/i vectors, (..., 6) at phase theta.

    x = -A_r cos th, y = y_c + 2 A_r sin th, z = A_c sin th (and the time derivatives with
    th' = n): the bounded HCW solution (vy = -2 n x, Fehse 2003 eq. 3.28 with no drift) whose
    radial and cross-track motions are 90 deg apart, so x and z are never zero together
    (Breger & How sec. IV "safety circle" after Naasz 2004 for A_r = A_c; D'Amico's e/i
    separation, Posch sec. 2).
    """
    n = mean_motion_rad_s
    th = np.asarray(phase_rad, dtype=float)
    yc = np.asarray(along_track_m, dtype=float)
    Ar = np.asarray(radial_amplitude_m, dtype=float)
    Ac = np.asarray(cross_track_amplitude_m, dtype=float)
    s, c = np.sin(th), np.cos(th)
    return np.stack(
        [-Ar * c, yc + 2.0 * Ar * s, Ac * s, Ar * n * s, 2.0 * Ar * n * c, Ac * n * c], axis=-1
    )


def ei_spiral_nodes(
    start: ArrayLike,
    end: ArrayLike,
    t_start_s: float,
    duration_s: float,
    n_maneuvers: int,
    mean_motion_rad_s: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Node times (m + 1,) s, node positions (m + 1, 3) m and the final state (6,) of an e/i
    spiral with m = ``n_maneuvers`` burns.

    ``start`` = (along_track_m, radial_amplitude_m, cross_track_amplitude_m, phase_rad) at
    ``t_start_s``; ``end`` = the same three sizes at the end (its phase is ignored). The centre
    drifts at the constant rate v = (y_end - y_start) / duration, which in HCW needs the radial
    offset x_c = -2 v / (3 n) (Fehse 2003 eq. 3.28: y' = -3/2 n x_c); the amplitudes shrink
    linearly (Posch sec. 2: the servicer spirals in, reducing the e/i ellipse). The path

        x = x_c - A_r cos th,  y = y_c(t) + 2 A_r sin th,  z = A_c sin th,  th = phase + n t

    is an HCW solution while the amplitudes are constant, so the burns only shrink them. The
    final state is the drift-free e/i orbit at the end values (matched by an arrival burn).
    """
    n = mean_motion_rad_s
    if int(n_maneuvers) != n_maneuvers or n_maneuvers < 1:
        raise ConfigError(f"e/i spiral: n_maneuvers must be an integer >= 1, got {n_maneuvers}")
    if not duration_s > 0.0:
        raise ConfigError(f"e/i spiral: duration must be > 0 s, got {duration_s}")
    f = np.linspace(0.0, 1.0, int(n_maneuvers) + 1)
    p0, p1 = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
    sizes = p0[None, :3] + (p1[:3] - p0[:3])[None, :] * f[:, None]
    phase = p0[3] + n * duration_s * f
    drift_mps = (p1[0] - p0[0]) / duration_s
    x_c = -2.0 * drift_mps / (3.0 * n)
    pos = ei_orbit_state(sizes[:, 0], sizes[:, 1], sizes[:, 2], phase, n)[:, :3]
    pos[1:-1, 0] += x_c  # the last node is on the drift-free end orbit
    final = ei_orbit_state(sizes[-1, 0], sizes[-1, 1], sizes[-1, 2], phase[-1], n)
    return t_start_s + duration_s * f, pos, final
