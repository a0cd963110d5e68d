"""P_col of a plan (Breger & How eq. 20-22) and its failure / abort trajectories.

For each possible failure step T = 0..N-1 the chaser follows the mode's abort (its safe
sequence when T is in F, passive drift otherwise, and passive drift for the no-safety mode) and
collides if it enters the target region (true box, no margin) within the horizon; checked on
the fine grid, so also between steps. P_col = sum_T (1 - f)^T f * collides(T) (eq. 20-21).
"""

from __future__ import annotations

import numpy as np

from rvops.guidance import safe_lp_build as build
from rvops.guidance.safe_modes import Mode, SafeSequence, horizon_steps
from rvops.guidance.safe_problem import PlanProblem

PASSIVE = SafeSequence("passive", 0)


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


def collision_report(
    p: PlanProblem, mode: Mode, seqs: list[SafeSequence], s: np.ndarray
) -> tuple[float, dict[str, float], dict[str, list[int]]]:
    """(P_col, P_col per safe sequence, colliding failure steps per sequence).

    With several sequences (eq. 23) each is evaluated as the one in use; P_col is the largest.
    """
    all_T = np.arange(p.steps)
    in_F = np.isin(all_T, p.failure_steps)
    drift_hits = _hits(p, mode, PASSIVE, s, all_T)
    weights = (1.0 - p.failure_probability) ** all_T * p.failure_probability  # eq. 21
    by_seq, colliding = {}, {}
    for seq in seqs or [PASSIVE]:
        hits = drift_hits.copy()
        if mode.kind != "none" and np.any(in_F):
            hits[in_F] = _hits(p, mode, seq, s, all_T[in_F])
        by_seq[seq.name] = float(np.sum(weights[hits]))  # eq. 20
        colliding[seq.name] = all_T[hits].tolist()
    return max(by_seq.values()), by_seq, colliding


def _hits(
    p: PlanProblem, mode: Mode, seq: SafeSequence, s: np.ndarray, fail_steps: np.ndarray
) -> np.ndarray:
    pos, _ = abort_positions(p, mode, seq, s, fail_steps)
    return np.any(p.target.contains(pos), axis=-1)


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
