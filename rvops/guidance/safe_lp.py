"""Breger & How safe trajectory planning: the MILP of eq. 19 with the safety modes of Table 1.

``plan(problem, mode)`` solves min sum ||u_i||_1 (eq. 6-7) subject to the input bounds (eq. 11),
the LOS cone (eq. 17), the docking set (eq. 18) and, by mode, the abort-safety constraints
x_FT(t) outside the target region for t in (T dt, (T + S) dt], T in F (eq. 14, Big-M eq. 9-10),
with passive, a-priori (eq. 13), optimised (eq. 15) or per-thruster (eq. 23) safe sequences,
optional invariance (eq. 16) and a sample of initial states (sec. V.A).

Eq. 14 is imposed by constraint generation: solve with the safety samples found so far, check
every abort trajectory of every T in F on a fine time grid (check_substeps per step, so also
between steps), add Big-M constraints where one enters the keep-out box, repeat. The final
plan satisfies every sample of the full eq. 14 on that grid and is optimal for the problem
restricted to the generated samples, hence for the full one (its feasible set is smaller).
The keep-out box is the target region plus ``keepout_margin_m``.
"""

from __future__ import annotations

import time
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike
from scipy.optimize import Bounds, LinearConstraint, OptimizeResult, milp

from rvops.errors import ConfigError, InfeasibleError, SolverError
from rvops.guidance import safe_lp_build as build
from rvops.guidance.safe_lp_build import Cut, Rows
from rvops.guidance.safe_metrics import collision_report, unresolved_failure_steps
from rvops.guidance.safe_modes import (
    LONG_HORIZON_REVS,
    Mode,
    SafeSequence,
    get_mode,
    horizon_steps,
    initial_state_samples,
    safe_sequences,
)
from rvops.guidance.safe_problem import STRATEGIES, Box, PlanProblem

FAMILIES = ("input_bounds", "los", "terminal", "invariance", "safety")
MAX_ITERATIONS = 60
BUDGET_SLACK_MMPS = 2.0  # first objective cut: no-safety optimum + this; the excess triples
# later cuts: the previous iteration's optimum (a lower bound, constraints are only added) + this;
# a tight cut gives small Big-M values and fixes many binaries (the robust MILP needs it)
ITER_SLACK_MMPS = 0.5
MAX_BUDGET_MMPS = 1e5  # beyond this the objective cut is no longer a useful bound
INSIDE_TOL_M = 1e-4  # a sample counts as inside the keep-out box if deeper than this


@dataclass
class _CheckSet:
    """The abort trajectories of one safe sequence on the check grid, as affine maps."""

    seq: SafeSequence
    fail_step: np.ndarray  # (B,)
    step: np.ndarray  # (B,) plan step each sample falls in
    t_s: np.ndarray  # (B,)
    const: np.ndarray  # (J, B, 3) position part for each initial-state sample
    L: np.ndarray  # (B, 3, nvar)


@dataclass(frozen=True)
class _Program:
    """What every solve of one plan shares: the problem, its safe sequences, the number of
    signed variables, the keep-out box and the constraint families imposed."""

    p: PlanProblem
    seqs: list[SafeSequence]
    nvar: int
    keepout: Box
    families: tuple[str, ...]


@dataclass
class _Budget:
    """The objective cut J <= cut (mm/s) of ``_budget_loop``: ``floor`` a lower bound of the
    optimum (None before the first solve), ``big_m`` the per-cut Big-M cache."""

    floor: float | None = None
    cut: float | None = None
    big_m: dict[tuple[int, float], tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)


@dataclass
class PlanResult:
    """A solved plan. Delta-v in m/s per step (RIC); costs in mm/s (sum of |dv| components)."""

    mode: str
    label: str
    status: str
    solve_time_s: float
    iterations: int
    n_binaries: int
    dv_mps: np.ndarray  # (N, 3) nominal step delta-v
    safe_dv_mps: dict[str, np.ndarray]  # sequence name -> (Ns, 3)
    nominal_cost_mmps: float
    safety_cost_mmps: dict[str, float]
    p_col: float
    p_col_by_sequence: dict[str, float]
    p_col_overbound: float
    colliding_failure_steps: dict[str, list[int]]
    problem: PlanProblem = field(repr=False)
    mode_spec: Mode | None = field(repr=False, default=None)
    sequences: list[SafeSequence] = field(repr=False, default_factory=list)
    signed_mmps: np.ndarray | None = field(repr=False, default=None)  # the solver's signed s
    strategy: str = "milp"  # how eq. 14 was solved: milp, milp_incumbent, fixed_faces (+ why)
    mip_gap: float = 0.0  # relative MIP gap of the final solve (nan for the fixed_faces LP)
    # the same over the long horizon (safe_metrics: >= LONG_HORIZON_REVS orbits after each
    # safe sequence, until the drift has left); unresolved: still in reach at MAX_DRIFT_REVS
    p_col_long: float = 0.0
    p_col_long_by_sequence: dict[str, float] = field(default_factory=dict)
    colliding_failure_steps_long: dict[str, list[int]] = field(default_factory=dict)
    long_horizon_unresolved_steps: list[int] = field(default_factory=list)


def plan(
    p: PlanProblem,
    mode: str | Mode,
    families: tuple[str, ...] = FAMILIES,
    strategy: str = "auto",
    diagnose: bool = True,
) -> PlanResult:
    """Solve one mode; InfeasibleError names the constraint family at fault, SolverError on
    time-outs or solver failures.

    strategy "milp" (exact, eq. 9-10 Big-M binaries), "fixed_faces" (each generated safety
    sample must stay outside the face of the keep-out box nearest to it in the iterate that
    violated it: an LP, safe but conservative, not optimal), "milp_incumbent" (the MILP with
    at most ``iteration_time_limit_s`` per solve, continuing from the best incumbent when that
    runs out: safe on the check grid, optimal only if the last solve was not cut short; the fixed_faces
    LP if a solve finds no incumbent at all) or "auto" (the problem's [solver].strategy if set;
    else fixed_faces for the robust mode, whose exact MILP takes minutes here, and milp
    otherwise).
    """
    mode = get_mode(mode) if isinstance(mode, str) else mode
    strategy = _resolve_strategy(p, mode, strategy)
    start = time.perf_counter()
    seqs = safe_sequences(p, mode)
    nvar = build.n_signed(p, seqs)
    base = _base_rows(p, mode, seqs, nvar, set(families))
    checks = _check_sets(p, mode, seqs, nvar, p.failure_steps) if "safety" in families else []
    keepout = p.target.inflated(p.keepout_margin_m)
    program = _Program(p, seqs, nvar, keepout, families)
    cuts: list[tuple[np.ndarray, np.ndarray]] = []  # (cp (C,3), Lp (C,3,nvar)) blocks
    budget = _Budget()
    for iteration in range(1, MAX_ITERATIONS + 1):
        remaining = p.time_limit_s - (time.perf_counter() - start)
        if strategy == "milp_incumbent":
            remaining = min(remaining, p.iteration_time_limit_s)
        res = _budget_loop(program, base, cuts, remaining, budget)
        if res.status == 2:
            deadline = start + p.time_limit_s
            detail = _diagnose(p, mode, families, strategy, deadline) if diagnose else "infeasible"
            raise InfeasibleError(detail)
        if strategy == "milp_incumbent" and res.x is None:
            return _fixed_faces_fallback(p, mode, families, start)
        if res.x is None or (res.status == 1 and strategy != "milp_incumbent"):
            raise SolverError(
                f"plan {p.name!r} mode {mode.name}: solver stopped ({res.message.strip()}) after "
                f"{time.perf_counter() - start:.1f} s (time limit {p.time_limit_s:g} s)"
            )
        s = res.x[:nvar] - res.x[nvar : 2 * nvar]
        new = [blk for blk in (_violations(c, s, keepout) for c in checks) if blk is not None]
        if not new:
            n_bin = 6 * sum(c[0].shape[0] for c in cuts)
            elapsed = time.perf_counter() - start
            # optimal iff the last solve was: a relaxation's optimum feasible for all of eq. 14
            limited = res.status == 1
            return _result(p, mode, seqs, s, elapsed, iteration, n_bin, strategy, limited, res)
        if strategy == "fixed_faces":
            base = _add_face_rows(base, new, s, keepout)
        else:
            cuts.extend(blk[:2] for blk in new)
    raise SolverError(
        f"plan {p.name!r} mode {mode.name}: safety constraint generation did not converge in "
        f"{MAX_ITERATIONS} iterations"
    )


def _resolve_strategy(p: PlanProblem, mode: Mode, strategy: str) -> str:
    """The strategy "auto" stands for (``plan``'s docstring); ConfigError if unknown."""
    if strategy == "auto":
        strategy = p.strategy
    if strategy == "auto":
        strategy = "fixed_faces" if mode.robust else "milp"
    if strategy not in STRATEGIES:
        raise ConfigError(f"unknown plan strategy {strategy!r}; expected one of {STRATEGIES}")
    return strategy


def _fixed_faces_fallback(
    p: PlanProblem, mode: Mode, families: tuple[str, ...], start: float
) -> PlanResult:
    """milp_incumbent without an incumbent in time: the conservative LP, from scratch on the
    remaining time."""
    left = p.time_limit_s - (time.perf_counter() - start)
    fallback = plan(p.with_(time_limit_s=max(left, 1.0)), mode, families, "fixed_faces")
    fallback.solve_time_s = time.perf_counter() - start
    fallback.strategy = "fixed_faces (fallback: the MILP found no incumbent in time)"
    return fallback


def _add_face_rows(
    base: Rows, blocks: list[tuple[np.ndarray, np.ndarray, np.ndarray]], s: np.ndarray, keepout: Box
) -> Rows:
    """fixed_faces strategy: a_f . p >= b_f for the face f nearest to each violating sample."""
    a, b = keepout.faces()
    G, lo, hi = base
    for cp, Lp, f in blocks:
        G = np.vstack([G, np.einsum("ci,civ->cv", a[f], Lp)])
        lo = np.concatenate([lo, b[f] - np.einsum("ci,ci->c", a[f], cp)])
        hi = np.concatenate([hi, np.full(len(f), np.inf)])
    return G, lo, hi


def _budget_loop(
    program: _Program, base: Rows, cuts: list[Cut], time_left: float, budget: _Budget
) -> OptimizeResult:
    """Solve with an objective cut J <= budget.cut (mm/s), which bounds every variable and gives
    each Big-M row its own small, valid M (a much tighter LP relaxation than one global M).

    Exact: an optimum strictly below the cut is the optimum without it; when the cut binds or
    makes the problem infeasible, its excess over the no-safety optimum (a lower bound of
    every mode) is tripled and the problem re-solved. ``budget`` is updated in place; after an
    optimum the floor becomes it (every later iteration only adds constraints) and the next cut
    is that floor + ITER_SLACK_MMPS.
    """
    t0 = time.perf_counter()
    if not cuts:
        res = _solve(program, base, cuts, time_left, None, budget.big_m)
        if res.x is not None and budget.floor is None:
            budget.floor, budget.cut = res.fun, res.fun + BUDGET_SLACK_MMPS
        return res
    # set by the first solve, which found an optimum (plan stops otherwise)
    assert budget.floor is not None
    assert budget.cut is not None
    while True:
        left = time_left - (time.perf_counter() - t0)
        res = _solve(program, base, cuts, left, budget.cut, budget.big_m)
        binding = res.x is not None and res.fun >= budget.cut - 1e-6 * max(1.0, abs(budget.cut))
        if res.status not in (0, 2) or not (binding or res.status == 2):
            if res.status == 0:
                budget.floor = res.fun * (1.0 - program.p.mip_rel_gap)
                budget.cut = min(budget.cut, res.fun + ITER_SLACK_MMPS)
            return res
        if budget.cut >= MAX_BUDGET_MMPS:
            return res
        budget.cut = min(budget.cut + 2 * (budget.cut - budget.floor), MAX_BUDGET_MMPS)


def _base_rows(
    p: PlanProblem, mode: Mode, seqs: list[SafeSequence], nvar: int, families: set[str]
) -> Rows:
    G, lo, hi = build.nominal_rows(p, nvar, families)
    if mode.invariant and "invariance" in families:
        for seq in seqs:
            Gi, ci = build.invariance_rows(p, seq, nvar)
            G, lo, hi = np.vstack([G, Gi]), np.concatenate([lo, ci]), np.concatenate([hi, ci])
    return G, lo, hi


def _check_sets(
    p: PlanProblem, mode: Mode, seqs: list[SafeSequence], nvar: int, fail_steps: ArrayLike
) -> list[_CheckSet]:
    x0s = initial_state_samples(p, mode)
    out = []
    for seq in seqs:
        T, t = build.abort_grid(p, fail_steps, horizon_steps(p, mode, seq), p.check_substeps)
        Phi, L, c_fixed = build.trajectory_maps(p, seq, T, t, nvar)
        const = np.einsum("bij,mj->mbi", Phi[:, :3], x0s) + c_fixed[None, :, :3]
        step = np.ceil(t / p.dt_s - 1e-9).astype(int) - 1
        out.append(_CheckSet(seq, T, step, t, const, L[:, :3]))
    return out


def _depth(pos: np.ndarray, box: Box) -> np.ndarray:
    """How far inside the box each (..., 3) position is (m); negative outside."""
    return np.min(box.half_extents_m - np.abs(pos - box.center_m), axis=-1)


def _violations(
    c: _CheckSet, s: np.ndarray, keepout: Box
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Safety samples to add for the abort trajectories inside the keep-out box: per
    initial-state sample and failure step, the deepest sample (one cut usually clears its
    neighbours too). Returns (cp (C, 3), Lp (C, 3, nvar), face (C,)) or None; face is the one
    nearest to the sample (used by the fixed_faces strategy)."""
    pos = c.const + np.einsum("biv,v->bi", c.L, s)[None]  # (J, B, 3)
    depth = _depth(pos, keepout)
    j, b = np.nonzero(depth > INSIDE_TOL_M)
    if j.size == 0:
        return None
    key = j * 10**4 + c.fail_step[b]
    order = np.lexsort((-depth[j, b], key))
    _, first = np.unique(key[order], return_index=True)
    pick = order[first]
    a, off = keepout.faces()
    # nearest face: the shortest way out (entry faces were tried and conflict between samples)
    faces = np.argmin(off[None, :] - pos[j[pick], b[pick]] @ a.T, axis=1)
    return c.const[j[pick], b[pick]], c.L[b[pick]], faces


def _solve(
    program: _Program,
    base: Rows,
    cuts: list[Cut],
    time_left: float,
    budget: float | None,
    big_m: dict[tuple[int, float], tuple[np.ndarray, np.ndarray]],
) -> OptimizeResult:
    """One MILP (or LP without cuts): the signed inputs s = s+ - s- (2 nvar columns) and six
    face binaries per safety sample, under the objective cut ``budget`` if given."""
    p, nvar = program.p, program.nvar
    n_cut = sum(cp.shape[0] for cp, _ in cuts)
    weights = _cost_weights(p, program.seqs, nvar)
    ub_cont = _variable_bounds(p, program.seqs, nvar, "input_bounds" in program.families)
    if budget is not None:
        ub_cont = np.minimum(ub_cont, budget / np.maximum(weights, 1e-12))
    c = np.concatenate([weights, weights, np.zeros(6 * n_cut)])
    A, lo, hi, y_lb = build.milp_rows(
        base, cuts, weights, ub_cont, budget, big_m, program.keepout, p.big_m_m
    )
    if budget is not None:
        A = sp.vstack([A, sp.csr_matrix(c[None])]).tocsr()
        lo, hi = np.append(lo, -np.inf), np.append(hi, budget)
    bounds = Bounds(
        np.concatenate([np.zeros(2 * nvar), y_lb]),
        np.concatenate([ub_cont, ub_cont, np.ones(6 * n_cut)]),
    )
    integrality = np.concatenate([np.zeros(2 * nvar), np.ones(6 * n_cut)])
    constraints = [LinearConstraint(A, lo, hi)] if A.shape[0] else []
    return milp(
        c,
        integrality=integrality,
        bounds=bounds,
        constraints=constraints,
        options={"time_limit": max(time_left, 1e-3), "mip_rel_gap": p.mip_rel_gap, "disp": False},
    )


def _cost_weights(p: PlanProblem, seqs: list[SafeSequence], nvar: int) -> np.ndarray:
    """Eq. 6 on the nominal inputs plus the weighted 1-norm of every optimised safe sequence."""
    w = np.full(nvar, p.safety_cost_weight)
    w[: 3 * p.steps] = 1.0
    return w


def _variable_bounds(
    p: PlanProblem, seqs: list[SafeSequence], nvar: int, enforce: bool
) -> np.ndarray:
    """Eq. 11 as bounds on |dv| per step and axis (mm/s); a sequence restricted to one thruster
    direction (eq. 23's H_x, H_y) gets zero bounds on the other axes."""
    scale = 1.0 if enforce else 1e3
    ub = np.empty(nvar)
    ub[: 3 * p.steps] = np.repeat(p.max_accel_mps2 * p.dt_s / build.MM, 3) * scale
    for seq in seqs:
        if seq.offset is None:
            continue
        per_axis = np.zeros(3)
        per_axis[list(seq.axes)] = p.safe_max_accel_mps2 * p.dt_s / build.MM * scale
        ub[seq.offset : seq.offset + 3 * seq.length] = np.tile(per_axis, seq.length)
    return ub


def _diagnose(
    p: PlanProblem, mode: Mode, families: tuple[str, ...], strategy: str, deadline: float
) -> str:
    """Relax one constraint family at a time, within what is left of the solve's time limit
    (``deadline``, perf_counter s); name those whose removal restores feasibility, and those
    whose trial did not finish in time."""
    culprits, undecided = [], []
    for fam in families:
        left = deadline - time.perf_counter()
        if left <= 0.0:
            undecided.append(fam)
            continue
        trial = tuple(f for f in families if f != fam)
        try:
            plan(p.with_(time_limit_s=left), mode, families=trial, strategy=strategy,
                 diagnose=False)  # fmt: skip
        except InfeasibleError:
            continue
        except SolverError:  # stopped (time limit, no convergence): no answer either way
            undecided.append(fam)
            continue
        culprits.append(fam)
    head = f"plan {p.name!r} mode {mode.name}: infeasible; "
    late = f"not decided within time_limit_s = {p.time_limit_s:g} s: {', '.join(undecided)}"
    if culprits:
        tail = f" ({late})" if undecided else ""
        return (
            f"{head}relaxing one constraint family at a time makes it feasible only without: "
            f"{', '.join(culprits)}{tail}"
        )
    if undecided:
        cleared = [f for f in families if f not in undecided]
        alone = f"none of {', '.join(cleared)} alone is at fault; " if cleared else ""
        return f"{head}which constraint family is at fault: {alone}{late}"
    return (
        f"{head}relaxing one constraint family at a time makes it feasible only without: "
        "no single family (several conflict together)"
    )


def _status(strategy: str, limited: bool, res: OptimizeResult) -> tuple[str, float]:
    """(status text, MIP gap of the final solve): 'optimal' only for a proven optimum."""
    if strategy == "fixed_faces":
        return "feasible (fixed_faces, not proven optimal)", float("nan")
    gap = float(getattr(res, "mip_gap", 0.0) or 0.0)
    if limited:
        return f"feasible (MILP stopped at iteration_time_limit_s, gap {gap:.2%})", gap
    return "optimal", gap


def _result(
    p: PlanProblem,
    mode: Mode,
    seqs: list[SafeSequence],
    s: np.ndarray,
    elapsed: float,
    iterations: int,
    n_bin: int,
    strategy: str,
    limited: bool,
    res: OptimizeResult,
) -> PlanResult:
    dv = s[: 3 * p.steps].reshape(p.steps, 3) * build.MM
    safe = {}
    for seq in seqs:
        if seq.fixed_dv_mps is not None:
            safe[seq.name] = seq.fixed_dv_mps.copy()
        elif seq.offset is not None:
            safe[seq.name] = s[seq.offset : seq.offset + 3 * seq.length].reshape(-1, 3) * build.MM
        else:
            safe[seq.name] = np.zeros((0, 3))
    costs = {k: float(np.abs(v).sum() / build.MM) for k, v in safe.items()}
    pc, by_seq, colliding = collision_report(p, mode, seqs, s)
    pc_long, by_seq_long, colliding_long = collision_report(p, mode, seqs, s, long=True)
    status, gap = _status(strategy, limited, res)
    return PlanResult(
        mode=mode.name,
        label=mode.label,
        status=status,
        strategy=strategy,
        mip_gap=gap,
        solve_time_s=elapsed,
        iterations=iterations,
        n_binaries=n_bin,
        dv_mps=dv,
        safe_dv_mps=safe,
        nominal_cost_mmps=float(np.abs(dv).sum() / build.MM),
        safety_cost_mmps=costs,
        p_col=pc,
        p_col_by_sequence=by_seq,
        p_col_overbound=p_col_overbound(p),
        colliding_failure_steps=colliding,
        p_col_long=pc_long,
        p_col_long_by_sequence=by_seq_long,
        colliding_failure_steps_long=colliding_long,
        long_horizon_unresolved_steps=unresolved_failure_steps(p, mode, seqs, s),
        problem=p,
        mode_spec=mode,
        sequences=seqs,
        signed_mmps=s,
    )


def p_col_overbound(p: PlanProblem) -> float:
    """Eq. 22: every failure at a step outside F collides."""
    T = np.array([t for t in range(p.steps) if t not in set(p.failure_steps)], int)
    return float(np.sum(failure_step_probability(p.failure_probability, T)))


def failure_step_probability(f: float, T: ArrayLike) -> np.ndarray:
    """Eq. 21, P(failure at step T | none before) = (1 - f)^T f; the paper's i = 1..N is T + 1."""
    return (1.0 - f) ** np.asarray(T, float) * f


def plan_table(p: PlanProblem, modes: Iterable[str | Mode]) -> str:
    """Table 1 of Breger & How for the given modes: costs (mm/s), P_col and solve time (s)."""
    results = [plan(p, m) for m in modes]
    rows = [
        ("", [r.mode for r in results]),
        ("Nominal cost (mm/s)", [f"{r.nominal_cost_mmps:.2f}" for r in results]),
        ("Safety cost (mm/s)", [f"{sum(r.safety_cost_mmps.values()):.2f}" for r in results]),
        ("P(collision)", [f"{r.p_col:.4f}" for r in results]),
        (f"P(coll.), >= {LONG_HORIZON_REVS} orbits", [f"{r.p_col_long:.4f}" for r in results]),
        ("Solve time (s)", [f"{r.solve_time_s:.2f}" for r in results]),
    ]
    width = max(12, *(len(r.mode) for r in results))
    return "\n".join(
        f"{name:<20}" + "".join(f"{c:>{width + 2}}" for c in cells) for name, cells in rows
    )
