"""P_col of a plan (Breger & How eq. 20-22) and its failure / abort trajectories.

For each possible failure step T = 0..N-1 the chaser follows the mode's abort (its safe
sequence when T is in F, passive drift otherwise, and passive drift for the no-safety mode) and
collides if it enters the target region (true box, no margin) within the horizon; checked on
the fine grid, so also between steps. P_col = sum_T (1 - f)^T f * collides(T) (eq. 20-21).
The horizon is the mode's (the one eq. 14 is imposed over), or with ``long`` the long horizon
of ``safe_modes`` for every mode: per abort, the mode's horizon and, after its safe sequence,
free drift for at least LONG_HORIZON_REVS orbits and until it has left the target's
along-track reach (``drift_exit_s``), at most MAX_DRIFT_REVS orbits (aborts that need more are
listed by ``unresolved_failure_steps``).
"""

from __future__ import annotations

import numpy as np

from rvops.dynamics.cw import cw_stm
from rvops.guidance import safe_lp_build as build
from rvops.guidance.safe_modes import (
    CLOSED_DRIFT_M,
    LONG_HORIZON_REVS,
    MAX_DRIFT_REVS,
    Mode,
    SafeSequence,
    horizon_steps,
)
from rvops.guidance.safe_problem import PlanProblem

PASSIVE = SafeSequence("passive", 0)
_DRIFT_CHUNK = 1_000_000  # free-drift samples held at once by the long-horizon check


def abort_positions(
    p: PlanProblem, mode: Mode, seq: SafeSequence, s: np.ndarray, fail_steps: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (len(F), H * substeps, 3) and times (s) of the abort trajectories of seq."""
    nvar = s.size
    H = horizon_steps(p, mode, seq)
    T, t = build.abort_grid(p, fail_steps, H, p.check_substeps)
    Phi, L, c_fixed = build.trajectory_maps(p, seq, T, t, nvar)
    pos = (Phi @ p.x0)[:, :3] + c_fixed[:, :3] + L[:, :3] @ s
    shape = (len(fail_steps), H * p.check_substeps)
    return pos.reshape(shape + (3,)), t.reshape(shape)


def drift_exit_s(n: float, state: np.ndarray, box_center_y: float, box_half_y: float) -> np.ndarray:
    """(B,) time (s) after which HCW free drift from state (B, 6) can no longer touch the box
    along-track: inf for a drift-free orbit that still reaches it, 0 if it never does again.

    HCW: y(t) = y_c0 + ydot_s t + periodic terms of amplitude a_y, with ydot_s = -(6 n x0 +
    3 ydot0), y_c0 = y0 - 2 xdot0 / n, a_y = 2 sqrt((3 x0 + 2 ydot0 / n)^2 + (xdot0 / n)^2);
    y can be inside the box only while |y_c(t) - c_y| <= h_y + a_y, one interval of t. An orbit
    drifting less than CLOSED_DRIFT_M over MAX_DRIFT_REVS orbits counts as drift-free.
    """
    x, y, xd, yd = state[:, 0], state[:, 1], state[:, 3], state[:, 4]
    rate = -(6.0 * n * x + 3.0 * yd)
    center = y - 2.0 * xd / n - box_center_y
    reach = box_half_y + 2.0 * np.hypot(3.0 * x + 2.0 * yd / n, xd / n)
    closed = np.abs(rate) * MAX_DRIFT_REVS * 2.0 * np.pi / n < CLOSED_DRIFT_M
    safe_rate = np.where(closed, 1.0, rate)
    t_out = np.maximum((reach - center) / safe_rate, (-reach - center) / safe_rate)
    t_out = np.where(closed, np.where(np.abs(center) <= reach, np.inf, 0.0), t_out)
    return np.maximum(t_out, 0.0)


def collision_report(
    p: PlanProblem, mode: Mode, seqs: list[SafeSequence], s: np.ndarray, long: bool = False
) -> tuple[float, dict[str, float], dict[str, list[int]]]:
    """(P_col, P_col per safe sequence, colliding failure steps per sequence), over the mode's
    horizon or (``long``) over the long horizon (``long_horizon_s``).

    With several sequences (eq. 23) each is evaluated as the one in use; P_col is the largest.
    """
    hits_of = _long_hits if long else _hits
    all_T = np.arange(p.steps)
    in_F = np.isin(all_T, p.failure_steps)
    drift_hits = hits_of(p, mode, PASSIVE, s, all_T)
    weights = (1.0 - p.failure_probability) ** all_T * p.failure_probability  # eq. 21
    by_seq, colliding = {}, {}
    for seq in seqs or [PASSIVE]:
        hits = drift_hits.copy()
        if mode.kind != "none" and np.any(in_F):
            hits[in_F] = hits_of(p, mode, seq, s, all_T[in_F])
        by_seq[seq.name] = float(np.sum(weights[hits]))  # eq. 20
        colliding[seq.name] = all_T[hits].tolist()
    return max(by_seq.values()), by_seq, colliding


def _hits(
    p: PlanProblem, mode: Mode, seq: SafeSequence, s: np.ndarray, fail_steps: np.ndarray
) -> np.ndarray:
    pos, _ = abort_positions(p, mode, seq, s, fail_steps)
    return np.any(p.target.contains(pos), axis=-1)


def end_of_sequence_states(
    p: PlanProblem, seq: SafeSequence, s: np.ndarray, fail_steps: np.ndarray
) -> np.ndarray:
    """(len(F), 6) state when each abort's safe sequence ends and its free drift begins."""
    end_s = (np.asarray(fail_steps) + seq.length) * p.dt_s
    Phi, L, c_fixed = build.trajectory_maps(p, seq, fail_steps, end_s, s.size)
    return Phi @ p.x0 + c_fixed + L @ s


def long_horizon_s(p: PlanProblem, state: np.ndarray) -> np.ndarray:
    """(B,) length (s) of the free drift from state (B, 6) the long horizon checks: at least
    LONG_HORIZON_REVS orbits and until the drift has left the target's along-track reach
    (``drift_exit_s``; drift-free: LONG_HORIZON_REVS orbits), at most MAX_DRIFT_REVS orbits."""
    period_s = 2.0 * np.pi / p.n_rad_s
    out = drift_exit_s(p.n_rad_s, state, p.target.center_m[1], p.target.half_extents_m[1])
    out = np.where(np.isinf(out), 0.0, out)
    return np.clip(out, LONG_HORIZON_REVS * period_s, MAX_DRIFT_REVS * period_s)


def _long_hits(
    p: PlanProblem, mode: Mode, seq: SafeSequence, s: np.ndarray, fail_steps: np.ndarray
) -> np.ndarray:
    """Hits within the mode's horizon, or during the free drift after the safe sequence over
    long_horizon_s, sampled as finely as the check grid (dt / check_substeps)."""
    hits = _hits(p, mode, seq, s, fail_steps)
    state = end_of_sequence_states(p, seq, s, fail_steps)
    span_s = long_horizon_s(p, state)
    step_s = p.dt_s / p.check_substeps
    tau = np.arange(1, int(np.ceil(span_s.max() / step_s)) + 1) * step_s
    Phi_r = cw_stm(p.n_rad_s, tau)[:, :3, :]  # (K, 3, 6)
    rows = max(1, _DRIFT_CHUNK // tau.size)  # bounds the (rows, K, 3) position block
    for i in range(0, len(state), rows):
        pos = np.einsum("kij,bj->bki", Phi_r, state[i : i + rows])
        inside = p.target.contains(pos) & (tau[None, :] <= span_s[i : i + rows, None])
        hits[i : i + rows] |= np.any(inside, axis=-1)
    return hits


def unresolved_failure_steps(
    p: PlanProblem, mode: Mode, seqs: list[SafeSequence], s: np.ndarray
) -> list[int]:
    """Failure steps whose abort drift is still within the target's along-track reach after
    MAX_DRIFT_REVS orbits (their long-horizon verdict covers only that span)."""
    period_s = 2.0 * np.pi / p.n_rad_s
    all_T = np.arange(p.steps)
    out: set[int] = set()
    for seq in [PASSIVE] + ([] if mode.kind == "none" else seqs):
        steps = all_T if seq is PASSIVE else np.asarray(p.failure_steps)
        state = end_of_sequence_states(p, seq, s, steps)
        t_out = drift_exit_s(p.n_rad_s, state, p.target.center_m[1], p.target.half_extents_m[1])
        out |= set(steps[np.isfinite(t_out) & (t_out > MAX_DRIFT_REVS * period_s)].tolist())
    return sorted(out)


def nominal_positions(
    p: PlanProblem, s: np.ndarray, substeps: int
) -> tuple[np.ndarray, np.ndarray]:
    """The nominal trajectory on a fine grid over the plan: positions (K, 3) and times (K,)."""
    t = np.arange(p.steps * substeps + 1) * p.dt_s / substeps
    Phi, L, _ = build.trajectory_maps(p, None, np.full(t.size, p.steps), t, s.size)
    return (Phi @ p.x0)[:, :3] + L[:, :3] @ s, t


def nominal_states(p: PlanProblem, s: np.ndarray) -> np.ndarray:
    """Nominal states x_0..x_N (N + 1, 6) at the plan steps (eq. 5)."""
    k = np.arange(p.steps + 1)
    Phi, L, _ = build.trajectory_maps(p, None, np.full(k.size, p.steps), k * p.dt_s, s.size)
    return Phi @ p.x0 + L @ s
