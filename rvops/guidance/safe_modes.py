"""The planner's formulation modes (Breger & How, Table 1 and sec. V) and their safe sequences.

A mode says which abort trajectory follows a failure at step T in F: none (no safety
constraints), passive drift (thrusters off), a fixed a-priori sequence (eq. 13), one sequence
optimised jointly with the nominal plan (eq. 15), or one optimised sequence per thruster
direction (eq. 23); whether the abort must end on a closed relative orbit (eq. 16); whether
the safety constraints are posed for a sample of initial states (sec. V.A); and over how long.

Breger & How impose eq. 14 over the safety horizon S (one orbit in Table 1) and say so:
passive safety holds for the horizon it is imposed over. An abort that is safe for one orbit
can re-enter later (the slow drift of a non-closed relative orbit brings it back). Every
mode's P_col is therefore also reported over a long horizon
(``safe_metrics.collision_report(..., long=True)``): the mode's horizon and, after the safe
sequence, free drift for at least LONG_HORIZON_REVS orbits and until the abort's along-track
drift has carried its whole relative ellipse past the target (in HCW the drift is linear in
time, so it never comes back), at most MAX_DRIFT_REVS orbits. The invariant modes end every
abort on a closed orbit (eq. 16, checked over one full period): safe for as long as HCW
holds; ``passive_invariant`` is the default of ``rvops plan`` (DEFAULT_MODE). Imposing eq. 14
over a longer fixed horizon only moves the problem: on the Table 1 scenario a passive plan
with horizon_steps = 60 (3 orbits) still has its aborts at T = 15..19 re-enter after the third
orbit (long-horizon P_col 0.0049).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rvops.errors import ConfigError
from rvops.guidance.safe_problem import AXES, PlanProblem


@dataclass(frozen=True)
class Mode:
    name: str
    kind: str  # "none" | "passive" | "apriori" | "optimized" | "thruster"
    invariant: bool = False
    robust: bool = False
    label: str = ""


MODES = {
    m.name: m
    for m in (
        Mode("none", "none", label="No safety, nominal"),
        Mode("passive", "passive", label="Passive safety"),
        Mode("passive_invariant", "passive", True, label="Passive safety, invariant"),
        Mode("active_apriori", "apriori", label="Active safety, a priori"),
        Mode("active_apriori_invariant", "apriori", True, label="Active, a priori, invariant"),
        Mode("active_optimized", "optimized", label="Active safety, optimized"),
        Mode("active_optimized_invariant", "optimized", True, label="Active, optimized, invariant"),
        Mode("thruster_failure", "thruster", label="Active, one sequence per thruster (eq. 23)"),
        Mode(
            "active_optimized_robust", "optimized", robust=True, label="Active, optimized, robust"
        ),
    )
}
# The long-horizon P_col every plan reports (module docstring): at least this many orbits
# after the safe sequence, longer until the drift has left, at most MAX_DRIFT_REVS.
LONG_HORIZON_REVS = 3
MAX_DRIFT_REVS = 50
CLOSED_DRIFT_M = 1e-3  # drift over MAX_DRIFT_REVS orbits below which an orbit counts as closed
DEFAULT_MODE = "passive_invariant"  # rvops plan's default: passively safe for all time (HCW)
TABLE1_MODES = tuple(list(MODES)[:7])


@dataclass(frozen=True)
class SafeSequence:
    """One abort input sequence: fixed (a priori), free (optimised) or empty (passive).

    ``offset`` is the index of its first variable in the signed decision vector (None when
    fixed or empty); ``axes`` are the RIC axes it may use (eq. 23's H_x, H_y).
    """

    name: str
    length: int
    fixed_dv_mps: np.ndarray | None = None
    offset: int | None = None
    axes: tuple[int, ...] = (0, 1, 2)


def get_mode(name: str) -> Mode:
    if name not in MODES:
        raise ConfigError(f"unknown plan mode {name!r}; expected one of {', '.join(MODES)}")
    return MODES[name]


def safe_sequences(p: PlanProblem, mode: Mode) -> list[SafeSequence]:
    """The abort sequences a mode constrains, with their place in the decision vector."""
    first = 3 * p.steps
    ns = p.optimized_steps
    if mode.kind == "none":
        return []
    if mode.kind == "passive":
        return [SafeSequence("passive", 0)]
    if mode.kind == "apriori":
        return [SafeSequence("apriori", len(p.apriori_dv_mps), fixed_dv_mps=p.apriori_dv_mps)]
    if mode.kind == "optimized":
        return [SafeSequence("optimized", ns, offset=first)]
    return [
        SafeSequence(f"{d}-thruster", ns, offset=first + 3 * ns * q, axes=(AXES[d],))
        for q, d in enumerate(p.thruster_directions)
    ]


def horizon_steps(p: PlanProblem, mode: Mode, seq: SafeSequence) -> int:
    """Steps after a failure over which the abort is checked.

    With invariance the horizon covers the safe sequence plus one whole revolution after it,
    so the closed orbit that eq. 16 guarantees is checked over its full period (then it is
    safe for as long as the HCW model holds, as the paper argues).
    """
    if mode.invariant:
        return max(p.horizon_steps, seq.length + p.steps_per_orbit)
    return p.horizon_steps


def initial_state_samples(p: PlanProblem, mode: Mode) -> np.ndarray:
    """(J, 6) initial states for which safety is posed: x0, plus for robust modes the corners of
    the initial-velocity uncertainty box (sec. V.A, 'a representative sampling')."""
    if not mode.robust:
        return p.x0[None, :]
    axes = np.flatnonzero(p.robust_velocity_half_width_mps > 0)
    corners = (
        np.array(np.meshgrid(*[[-1.0, 1.0]] * len(axes), indexing="ij")).reshape(len(axes), -1).T
    )
    samples = np.repeat(p.x0[None, :], len(corners) + 1, axis=0)
    samples[1:, 3 + axes] += corners * p.robust_velocity_half_width_mps[axes]
    return samples
