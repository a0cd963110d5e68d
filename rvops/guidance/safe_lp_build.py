"""Linear maps and sparse constraint blocks of the Breger-How MILP (eq. 4-5, 8-18, 23).

Decision vector, signed part ``s`` (mm/s of delta-v per step and axis): the nominal inputs
u_0..u_{N-1} (3N), then each optimised safe sequence v_0..v_{Ns-1} (3Ns each). The solver sees
s = s_plus - s_minus with s_plus, s_minus >= 0, which turns the 1-norm cost of eq. 6 into a
linear one, followed by the Big-M binaries of eq. 9-10.

Every state of a nominal or failure trajectory at a time t is affine in s:
x(t) = Phi(t) x0 + L(t) s + (a-priori sequence term); eq. 13/15/23 are the four-case block
forms of exactly this sum, with the failure at step T cutting the nominal inputs from T on
(S(T) of eq. 13) and the safe sequence starting at T.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike
from scipy.optimize import linprog

from rvops.dynamics.cw import cw_stm
from rvops.guidance.safe_discretize import input_response
from rvops.guidance.safe_modes import SafeSequence
from rvops.guidance.safe_problem import Box, PlanProblem

MM = 1e-3  # decision variables are in mm/s; responses are per m/s
# Constraint rows G s in [lo, hi], and one generated safety cut: sample positions cp (C, 3) =
# const + Lp (C, 3, nvar) s.
Rows = tuple[np.ndarray, np.ndarray, np.ndarray]
Cut = tuple[np.ndarray, np.ndarray]


def n_signed(p: PlanProblem, seqs: list[SafeSequence]) -> int:
    return 3 * p.steps + sum(3 * s.length for s in seqs if s.offset is not None)


def _responses(p: PlanProblem, tau: np.ndarray) -> np.ndarray:
    """input_response over an array of delays, evaluated once per distinct delay (the check
    grid's delays all lie on a lattice of dt / substeps, so there are few of them)."""
    key = np.round(tau, 6)  # microsecond rounding only merges float noise of equal delays
    uniq, inverse = np.unique(key, return_inverse=True)
    R = input_response(p.n_rad_s, p.dt_s, uniq, p.thrust_model)
    return R[inverse.reshape(tau.shape)]


def trajectory_maps(
    p: PlanProblem, seq: SafeSequence | None, fail_step: ArrayLike, t_s: ArrayLike, nvar: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Affine maps of the state at times t_s (B,) after a failure at fail_step (B,) ints.

    Returns Phi (B, 6, 6) (multiply by x0), L (B, 6, nvar) on the signed mm/s vector, and
    c_fixed (B, 6), the response to a fixed a-priori sequence (zero otherwise). fail_step = N
    gives the nominal trajectory (eq. 5); otherwise nominal inputs before T (eq. 13's S(T)) and
    the safe sequence from step T (Gamma_{k-T} S(k-T, N_s) V of eq. 13/15, all four cases).
    """
    n, dt, N = p.n_rad_s, p.dt_s, p.steps
    fail_step = np.asarray(fail_step, int)
    t_s = np.asarray(t_s, float)
    B = t_s.shape[0]
    i = np.arange(N)
    Ru = _responses(p, t_s[:, None] - i * dt)  # (B, N, 6, 3)
    Ru = np.where((i[None, :] < fail_step[:, None])[..., None, None], Ru, 0.0)
    L = np.zeros((B, 6, nvar))
    L[:, :, : 3 * N] = Ru.transpose(0, 2, 1, 3).reshape(B, 6, 3 * N) * MM
    c_fixed = np.zeros((B, 6))
    if seq is not None and seq.length:
        j = np.arange(seq.length)
        tau = t_s[:, None] - (fail_step[:, None] + j) * dt
        Rv = _responses(p, tau)  # (B, Ns, 6, 3)
        if seq.fixed_dv_mps is not None:
            c_fixed = np.einsum("bjik,jk->bi", Rv, seq.fixed_dv_mps)
        else:
            assert seq.offset is not None  # an optimised sequence has its variables
            cols = slice(seq.offset, seq.offset + 3 * seq.length)
            L[:, :, cols] = Rv.transpose(0, 2, 1, 3).reshape(B, 6, 3 * seq.length) * MM
    key = np.round(t_s, 6)
    uniq, inverse = np.unique(key, return_inverse=True)
    return cw_stm(n, uniq)[inverse], L, c_fixed


def abort_grid(
    p: PlanProblem, fail_steps: ArrayLike, horizon: int, substeps: int
) -> tuple[np.ndarray, np.ndarray]:
    """Failure steps (B,) and times (B,) of the check grid: (T dt, (T + horizon) dt], substeps
    samples per step, so the abort is checked between steps as well as at them."""
    fail_steps = np.asarray(fail_steps, int)
    rel = np.arange(1, horizon * substeps + 1) * p.dt_s / substeps
    T = np.repeat(fail_steps, rel.size)
    return T, T * p.dt_s + np.tile(rel, fail_steps.size)


def nominal_maps(p: PlanProblem, nvar: int) -> tuple[np.ndarray, np.ndarray]:
    """Maps of the nominal states x_1..x_N (eq. 5)."""
    k = np.arange(1, p.steps + 1)
    Phi, L, _ = trajectory_maps(p, None, np.full(k.size, p.steps), k * p.dt_s, nvar)
    return Phi @ p.x0, L


def los_faces(p: PlanProblem) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 17: a four-sided pyramid inscribed in the LOS cone, A r <= b (4, 3), (4,)."""
    axis = p.los_axis
    helper = np.eye(3)[np.argmin(np.abs(axis))]
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    # square pyramid |e_i . d| <= t axis . d; t = tan(theta)/sqrt(2) puts its edges on the cone
    tan = np.tan(p.los_half_angle_rad) / np.sqrt(2.0)
    A = np.array([e1 - tan * axis, -e1 - tan * axis, e2 - tan * axis, -e2 - tan * axis])
    return A, A @ p.los_apex_m


def nominal_rows(p: PlanProblem, nvar: int, families: set[str]) -> Rows:
    """(G, lb, ub) rows on s for the LOS cone (eq. 17) and the terminal set (eq. 18)."""
    c, L = nominal_maps(p, nvar)
    rows, lo, hi = [], [], []
    if "los" in families:
        A, b = los_faces(p)
        for k in range(max(p.los_first_step, 1) - 1, p.steps):
            rows.append(A @ L[k, :3])
            lo.append(np.full(4, -np.inf))
            hi.append(b - A @ c[k, :3])
    if "terminal" in families:
        box = p.terminal
        vmax = p.terminal_max_speed_mps
        rows.append(L[-1])
        lo.append(np.concatenate([box.center_m - box.half_extents_m, np.full(3, -vmax)]) - c[-1])
        hi.append(np.concatenate([box.center_m + box.half_extents_m, np.full(3, vmax)]) - c[-1])
    if not rows:
        return np.zeros((0, nvar)), np.zeros(0), np.zeros(0)
    return np.vstack(rows), np.concatenate(lo), np.concatenate(hi)


def invariance_rows(p: PlanProblem, seq: SafeSequence, nvar: int) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 16 for every T in F: x_FT = A_d^{N_o} x_FT after the safe sequence ends.

    For HCW, Phi(2 pi / n) - I has rank one (only the in-track drift -6 pi (2 n x + vy) / n),
    so eq. 16 is the single row 2 x + vy / n = 0 (metres) at t = (T + N_s) dt.
    """
    T = np.asarray(p.failure_steps, int)
    Phi, L, c_fixed = trajectory_maps(p, seq, T, (T + seq.length) * p.dt_s, nvar)
    row = np.array([2.0, 0, 0, 0, 1.0 / p.n_rad_s, 0])
    const = row @ (Phi @ p.x0 + c_fixed).T
    return L.transpose(0, 2, 1) @ row, -const


def face_big_m(
    ranges: np.ndarray | None, box: Box, big_m: float
) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
    """Per-row M of eq. 9 and the faces that can never hold, from position ranges.

    ranges (C, 3, 2): min and max of each sample's position over the feasible set (None: use
    the configured big_m everywhere). Face +i needs p_i >= c_i + h_i, so M = c_i + h_i - min p_i
    keeps the relaxed row from cutting off any feasible plan; face -i symmetrically. A face is
    forced relaxed (binary fixed to 1) when the range never reaches it.
    """
    if ranges is None:
        return None, None
    upper = box.center_m + box.half_extents_m
    lower = box.center_m - box.half_extents_m
    pmin, pmax = ranges[..., 0], ranges[..., 1]
    M = np.concatenate([upper - pmin, pmax - lower], axis=-1)  # faces +x,+y,+z,-x,-y,-z
    forced = np.concatenate([pmax < upper, pmin > lower], axis=-1)
    M = np.where(np.isfinite(M), np.maximum(M, 0.0) * (1 + 1e-6) + 1e-6, big_m)
    return M, forced


def bigm_rhs(cp: np.ndarray, box: Box) -> np.ndarray:
    a, b = box.faces()
    rhs = (np.einsum("fi,ci->cf", a, cp) - b[None, :]).reshape(-1)
    return np.concatenate([rhs, np.full(cp.shape[0], 5.0)])


def bigm_block(
    Lp: np.ndarray, cp: np.ndarray, box: Box, M: np.ndarray, col0: int, ncols: int
) -> sp.csr_matrix:
    """Eq. 9-10 for C position samples p = cp + Lp s (C, 3), (C, 3, nvar): outside the box on at
    least one of its 6 faces. Sparse rows over [s+, s-, binaries]; right-hand side bigm_rhs.

    Face f: a_f . p >= b_f - M_f y_f; sum_f y_f <= 5 (at most all but one face relaxed).
    """
    a, _ = box.faces()
    C, nvar = Lp.shape[0], Lp.shape[2]
    G = -np.einsum("fi,civ->cfv", a, Lp).reshape(C * 6, nvar)
    before = sp.csr_matrix((C * 6, col0 - 2 * nvar))
    after = sp.csr_matrix((C * 6, ncols - col0 - C * 6))
    face_rows = sp.hstack([sp.csr_matrix(np.hstack([G, -G])), before, -sp.diags(M.ravel()), after])
    count = sp.hstack(
        [
            sp.csr_matrix((C, col0)),
            sp.kron(sp.eye(C), np.ones((1, 6))),
            sp.csr_matrix((C, ncols - col0 - C * 6)),
        ]
    )
    return sp.vstack([face_rows, count], format="csr")


def position_ranges(
    base: Rows,
    cuts: list[Cut],
    weights: np.ndarray,
    ub: np.ndarray,
    budget: float | None,
    cache: dict[tuple[int, float], tuple[np.ndarray, np.ndarray]] | None,
) -> list[np.ndarray] | list[None]:
    """Bound tightening for eq. 9's M: min and max (C, 3, 2) of every cut sample's position over
    the LP polytope of the nominal constraints, variable bounds and the objective cut (small
    LPs, cached per cut and budget in ``cache``). None without a budget (then the configured M
    is used)."""
    if budget is None:
        return [None] * len(cuts)
    cache = {} if cache is None else cache
    G, lo, hi = base
    nvar = weights.size
    rows = [np.hstack([G, -G]), np.concatenate([weights, weights])[None]]
    rlo: list[ArrayLike] = [lo, [-np.inf]]
    rhi: list[ArrayLike] = [hi, [budget]]
    A = np.vstack(rows)
    lb_rows, ub_rows = np.concatenate(rlo), np.concatenate(rhi)
    finite_hi, finite_lo = np.isfinite(ub_rows), np.isfinite(lb_rows)
    A_ub = np.vstack([A[finite_hi], -A[finite_lo]])
    b_ub = np.concatenate([ub_rows[finite_hi], -lb_rows[finite_lo]])
    # an (n, 2) array is linprog's sequence of (min, max) pairs (the stubs list only tuples)
    bounds = cast(
        "Sequence[tuple[float, float]]",
        np.stack([np.zeros(2 * nvar), np.concatenate([ub, ub])], axis=1),
    )
    out = []
    for cp, Lp in cuts:
        key = (id(Lp), budget)
        if key not in cache:
            rng = np.empty(cp.shape + (2,))
            for c in range(cp.shape[0]):
                for i in range(3):
                    obj = np.concatenate([Lp[c, i], -Lp[c, i]])
                    lo_i = linprog(obj, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")
                    hi_i = linprog(-obj, A_ub=A_ub, b_ub=b_ub, bounds=bounds, method="highs")
                    if lo_i.status != 0 or hi_i.status != 0:
                        rng[c, i] = (-np.inf, np.inf)
                    else:
                        rng[c, i] = (cp[c, i] + lo_i.fun, cp[c, i] - hi_i.fun)
            cache[key] = (Lp, rng)  # keeps Lp alive so its id is not reused
        out.append(cache[key][1])
    return out


def milp_rows(
    base: Rows,
    cuts: list[Cut],
    weights: np.ndarray,
    ub: np.ndarray,
    budget: float | None,
    cache: dict[tuple[int, float], tuple[np.ndarray, np.ndarray]],
    keepout: Box,
    big_m_m: float,
) -> tuple[sp.csr_matrix, np.ndarray, np.ndarray, np.ndarray]:
    """(A, lo, hi) of the nominal rows on [s+, s-] and the Big-M rows of every safety sample
    (eq. 9-10) with six face binaries each, and the binaries' lower bounds (1 where a face is
    forced by the bound tightening of ``position_ranges``)."""
    G, lo, hi = base
    nvar = weights.size
    n_cut = sum(cp.shape[0] for cp, _ in cuts)
    ncols = 2 * nvar + 6 * n_cut
    blocks: list[Any] = [sp.csr_matrix((0, ncols))]
    lbs: list[ArrayLike] = [np.empty(0)]
    ubs: list[ArrayLike] = [np.empty(0)]
    if G.shape[0]:
        zeros = sp.csr_matrix((G.shape[0], 6 * n_cut))
        blocks.append(sp.hstack([sp.csr_matrix(G), -sp.csr_matrix(G), zeros]))
        lbs.append(lo)
        ubs.append(hi)
    y_lb = np.zeros(6 * n_cut)
    col = 2 * nvar
    for (cp, Lp), rng in zip(cuts, position_ranges(base, cuts, weights, ub, budget, cache)):
        m_face, forced = face_big_m(rng, keepout, big_m_m)
        if m_face is None:
            m_face, forced = np.full((cp.shape[0], 6), big_m_m), np.zeros((cp.shape[0], 6))
        assert forced is not None  # face_big_m returns both arrays or neither
        blocks.append(bigm_block(Lp, cp, keepout, m_face, col, ncols))
        lbs.append(np.full(7 * cp.shape[0], -np.inf))
        ubs.append(bigm_rhs(cp, keepout))
        y_lb[col - 2 * nvar : col - 2 * nvar + 6 * cp.shape[0]] = forced.ravel()
        col += 6 * cp.shape[0]
    A = sp.vstack(blocks).tocsr()
    return A, np.concatenate(lbs).astype(float), np.concatenate(ubs).astype(float), y_lb
