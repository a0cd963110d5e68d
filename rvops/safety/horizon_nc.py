"""Deterministic horizon probability: Hall's expected number of sphere entries over a window.

Hall's 3D-Nc (JSR 58(3) 2021; CARA ``Pc3D_Hall.m``) integrates the collision rate
(``entry_rate.entry_rate``) over the window:

    Nc = int_{tau_0}^{tau_1} Ndot(tau) dtau,   (x(tau), P(tau)) = (Phi x0, Phi P0 Phi^T),

the expected number of ENTRIES into the hard-body sphere, for any linear relative-motion
model Phi (HCW, or the two-body STM of ``rvops.dynamics.kepler`` on eccentric chiefs).
Entry semantics, as CARA's Monte Carlo: a sample that is inside at tau_0 has not entered;
its mass is reported separately (``p_inside_start``, the instantaneous Pc at tau_0).

Bounds (Hall 2021: Pc = Nc for an isolated encounter, Pc <= Nc in general, since the
expected count is at least the probability of one or more):

    P(>= 1 entry) <= Nc,    P(inside at some tau) <= p_inside_start + Nc,

and both are clipped at 1 (as ``Pc3D_Hall.m`` returns min(1, Nc)). They are equalities when no
trajectory enters twice in the window; a double entry needs an exit and a return within
the window (the Monte Carlo of ``horizon.py`` counts both and is the check).

Time integration: adaptive Simpson on the caller's grid (its nodes and midpoints, then the
quarter points of each interval; Lyness's correction (S2 - S1) / 15). The error estimate of
an interval is |S2 - S1| / (rho - 1), rho the ratio of its parent's S2 - S1 to its and its
sibling's summed S2 - S1 (Romberg's ratio of successive differences), clipped to [2, 16]:
Lyness's |S2 - S1| / 15 where the rule converges as h^4, more where the differences shrink
more slowly (on an entry of the long pass they shrink 3.5x per halving on a 14 s
interval, where |S2 - S1| / 15 is 3.6x short of the error); rho = 16 on the initial grid. The tolerance's scale is
each epoch's Nc as estimated at the current level (what is accepted plus the smaller of S1
and S2 of every interval still refined), so that the coarse grid's estimate of a peak it
misses does not shrink the tolerance. An interval is halved, up to MAX_LEVELS times, where:

- the estimate exceeds its share of the tolerance (rtol of its own value plus its length's
  share of a tenth of rtol over that scale);
- the rate rises by more than STEEP_RATIO inside it and it matters (its largest rate times
  its length exceeds that share): a front the estimate cannot see;
- anything is integrated in it and the mean moves more than MAHALANOBIS_STEP position
  sigmas across it (a peak of the rate skipped by the samples fools the estimate), or
  RESOLVED_STEP where it matters;
- it matters and the second difference of log f at its inner nodes exceeds LOG_CURVATURE:
  (step / width)^2 for a peak Gaussian in time, so that samples half a width apart at most
  integrate it (composite Boole on a Gaussian: 3e-4 relative at half a width, 2 % at one
  width with the estimate then short of the error). Five samples of an under-resolved peak
  can make S1 and S2 agree by chance; these two tests catch it where the estimate cannot;
- its nodes see no rate (all screened out) but the mean moves close enough to the sphere
  between them that the rate bound there, times the interval's length, exceeds its share of
  the tolerance (a crossing shorter than the grid step). Where it does not, the interval is
  accepted with that bound as its error; an interval whose nodes a, m, b see no rate is
  tested so before its quarter points are evaluated.

Points whose rigorous rate bound (``entry_rate.rate_upper_bound``) is below the floor are
not integrated (rate 0): the dropped mass is at most ``nc_floor``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import ConfigError, InputError
from rvops.safety.entry_rate import screened_rate

# stm(epoch index (M,), tau (M,)) -> Phi (M, 6, 6); a node set is a dict of per-node arrays
Stm = Callable[[np.ndarray, np.ndarray], np.ndarray]
Node = dict[str, np.ndarray]
# The finest step, period / (16 * 2^40), resolves any crossing: a 1 m sphere crossed at
# 3 km/s for 0.3 ms needs ~25 levels on a LEO revolution (an interval that still needs
# splitting at the last level is accepted with its whole value as its error)
MAX_LEVELS = 40
STEEP_RATIO = 1e3
MAHALANOBIS_STEP = 6.0  # position sigmas the mean may move across an integrated interval
RESOLVED_STEP = 4.0  # the same across an interval that matters
LOG_CURVATURE = 0.25  # largest |second difference of log f| in an interval that matters
_BATCH = 4096  # rate evaluations per call (memory of the (M, 6, 6) temporaries)


@dataclass(frozen=True)
class HorizonNc:
    """Per epoch (B,): expected entries, the error estimate (the time integration's plus the
    sphere rule's, integrated over the window), start-inside mass, and
    the peak rate with its time."""

    nc: np.ndarray
    nc_err: np.ndarray
    p_inside_start: np.ndarray
    peak_rate_per_s: np.ndarray
    peak_rate_tau_s: np.ndarray
    n_rate_evals: int

    def placed(self, at: np.ndarray) -> HorizonNc:
        """These results (M,) at the True entries of ``at`` (N,) bool with M True; NaN at the
        others (epochs not integrated)."""

        def spread(v: np.ndarray) -> np.ndarray:
            out = np.full(at.shape, np.nan)
            out[at] = v
            return out

        return HorizonNc(
            spread(self.nc), spread(self.nc_err), spread(self.p_inside_start),
            spread(self.peak_rate_per_s), spread(self.peak_rate_tau_s), self.n_rate_evals,
        )  # fmt: skip

    @property
    def pc_entries(self) -> np.ndarray:
        """min(1, Nc): CARA's 3D-Nc Pc, the probability of >= 1 entry when entries don't repeat."""
        return np.minimum(self.nc, 1.0)

    @property
    def pc_horizon(self) -> np.ndarray:
        """min(1, p_inside_start + Nc): P(inside at some time), same proviso."""
        return np.minimum(self.p_inside_start + self.nc, 1.0)


def _moments(
    x0: np.ndarray, P0: np.ndarray, phi: np.ndarray, idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Means (M, 6) and covariances (M, 6, 6) at the pairs (epoch idx, Phi)."""
    mean = np.einsum("mij,mj->mi", phi, x0[idx])
    cov = phi @ P0[idx] @ np.swapaxes(phi, -1, -2)
    return mean, 0.5 * (cov + np.swapaxes(cov, -1, -2))


def _nodes(
    x0: np.ndarray, P0: np.ndarray, stm: Stm, idx: np.ndarray, tau: np.ndarray,
    radius_m: float, floor_rate: float,
) -> Node:  # fmt: skip
    """Rate, its error, mean position, surface gap, the gap at which the rate bound reaches
    the floor, the mean's Mahalanobis speed and A^-1, at (epoch, tau) pairs."""
    parts = []
    for s in range(0, idx.size, _BATCH):
        sl = slice(s, s + _BATCH)
        mean, cov = _moments(x0, P0, stm(idx[sl], tau[sl]), idx[sl])
        sr = screened_rate(mean, cov, radius_m, floor_rate)
        a_inv = np.einsum("nij,nj,nkj->nik", sr["V"], 1.0 / sr["lam"], sr["V"])
        v = mean[:, 3:]
        parts.append({
            "f": sr["rate"], "e": sr["err"], "pruned": sr["pruned"], "pos": mean[:, :3],
            "gap": np.sqrt(sr["gap2"]), "a_inv": a_inv, "log_c": sr["log_c"],
            "speed": np.sqrt(np.maximum(np.einsum("mi,mij,mj->m", v, a_inv, v), 0.0)),
        })  # fmt: skip
    return (
        parts[0]
        if len(parts) == 1
        else {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    )


def _hidden_mass(a: Node, m: Node, b: Node) -> np.ndarray:
    """A bound on the entries that could hide inside [a, m] and [m, b] between nodes whose
    rate is screened out: the interval's length times the closed-form rate bound at the
    smallest surface gap it can reach.

    The Mahalanobis distance g to the surface is 1-Lipschitz in that norm (a distance to a
    set): along the straight step of length L (the larger of the two nodes' measures of it)
    from p to q, a point l from p has g >= max(g_p - l, g_q - (L - l)), whose smallest value
    is (g_p + g_q - L) / 2, exact for a step straight at the surface. That needs
    |g_p - g_q| <= L; where the gaps differ by more, the covariance changed across the step
    (one metric does not describe it) and min(g_p, g_q) - L is taken. The bound's factor is
    the larger of the two nodes'. Both are checked against the dense integral of the
    closed-form bound on random drifts, fast crossings, grazing passes and slow drifts over
    long steps (tests/safety/test_horizon_nc.py).
    """
    mass = np.zeros(a["f"].size)
    for p, q in ((a, m), (m, b)):
        d = q["pos"] - p["pos"]
        move2 = np.maximum(*(np.einsum("mi,mij,mj->m", d, n["a_inv"], d) for n in (p, q)))
        move, g_p, g_q = np.sqrt(np.maximum(move2, 0.0)), p["gap"], q["gap"]
        # the smallest gap a 1-Lipschitz distance can reach between nodes move apart; where
        # the nodes' gaps differ by more than move the metric changed across the interval,
        # and the smaller gap less move is taken
        lipschitz = np.abs(g_p - g_q) <= move
        gap = np.where(lipschitz, 0.5 * (g_p + g_q - move), np.minimum(g_p, g_q) - move)
        gap = np.maximum(gap, 0.0)
        log_c = np.maximum(p["log_c"], q["log_c"])
        mass += (q["tau"] - p["tau"]) * np.exp(np.minimum(log_c - 0.5 * gap**2, 700.0))
    return mass


def _check(
    x0: ArrayLike, P0: ArrayLike, tau_s: ArrayLike, radius_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    P0 = np.asarray(P0, dtype=float).reshape(-1, 6, 6)
    tau = np.asarray(tau_s, dtype=float)
    if x0.shape[-1] != 6 or P0.shape[0] != x0.shape[0]:
        raise InputError(
            f"expected_entries: x0 (B, 6) and P0 (B, 6, 6), got {x0.shape}, {P0.shape}"
        )
    if tau.ndim != 1 or tau.size < 2 or np.any(np.diff(tau) <= 0):
        raise ConfigError("expected_entries: tau_s must be increasing with >= 2 points")
    if not (np.isfinite(radius_m) and radius_m > 0):
        raise ConfigError(f"expected_entries: radius_m must be > 0, got {radius_m!r}")
    return x0, P0, tau


def _take(node: Node, sel: np.ndarray | slice) -> Node:
    return {k: v[sel] for k, v in node.items()}


def _take_all(nodes: tuple[Node, ...], sel: np.ndarray) -> tuple[Node, ...]:
    return tuple(_take(n, sel) for n in nodes)


def _join(x: Node, y: Node) -> Node:
    return {k: np.concatenate([x[k], y[k]]) for k in x}


def _grid_intervals(
    evaluate: Callable[[np.ndarray, np.ndarray], Node], tau: np.ndarray, B: int
) -> tuple[Node, Node, Node, np.ndarray, np.ndarray]:
    """The grid's intervals for B epochs, evaluated at their ends and midpoints (a, m, b),
    and each epoch's largest rate there with its time."""
    grid_tau = np.sort(np.concatenate([tau, 0.5 * (tau[1:] + tau[:-1])]))
    n = grid_tau.size
    grid = evaluate(np.repeat(np.arange(B), n), np.tile(grid_tau, B))
    peak = grid["f"].reshape(B, n).max(axis=1)
    peak_tau = grid_tau[grid["f"].reshape(B, n).argmax(axis=1)]
    k = np.arange(B * n) % n
    a, m, b = (_take(grid, (k % 2 == 0) & (k != n - 1)), _take(grid, k % 2 == 1),
               _take(grid, (k % 2 == 0) & (k != 0)))  # fmt: skip
    return a, m, b, peak, peak_tau


def expected_entries(
    x0: ArrayLike,
    P0: ArrayLike,
    stm: Stm,
    tau_s: ArrayLike,
    radius_m: float,
    rtol: float = 1e-3,
    nc_floor: float = 1e-12,
) -> HorizonNc:
    """Hall's Nc over tau_s[0]..tau_s[-1] for B epochs (x0 (B, 6), P0 (B, 6, 6) at tau = 0).

    ``stm(epoch_index (M,), tau (M,)) -> (M, 6, 6)``: the model's Phi(tau) for each pair (an
    HCW or two-body STM; epochs of one chief may share it: ``shared_stm``). ``tau_s`` (G,)
    increasing, the initial integration grid (refined where needed). ``rtol``: target
    relative accuracy of each epoch's Nc (absolute ``nc_floor`` below). The inside-at-start
    mass is the instantaneous Pc at tau_s[0] (``probability.pc_sphere``).
    """
    x0, P0, tau = _check(x0, P0, tau_s, radius_m)
    B = x0.shape[0]
    window = tau[-1] - tau[0]
    floor_rate = nc_floor / window
    evaluate = lambda ep, t: _nodes(x0, P0, stm, ep, t, radius_m, floor_rate) | {"ep": ep, "tau": t}  # noqa: E731
    a, m, b, peak, peak_tau = _grid_intervals(evaluate, tau, B)
    n_evals = (2 * tau.size - 1) * B
    p0 = _inside_at_start(x0, P0, stm, tau[0], radius_m)
    h = b["tau"] - a["tau"]
    nc, nc_err = np.zeros(B), np.zeros(B)
    estimate = np.maximum(np.bincount(a["ep"], h / 6 * (a["f"] + 4 * m["f"] + b["f"]), B), nc_floor)
    # the share of the absolute tolerance per second: a tenth of rtol spread over the window
    share = lambda ep: (0.1 * rtol * estimate[ep] + nc_floor) / window  # noqa: E731
    # per interval: its parent's S2 - S1 (NaN on the grid) and its pair of siblings
    parent_d, pair = np.full(h.size, np.nan), np.arange(h.size)
    for level in range(MAX_LEVELS + 1):
        allowed = share(a["ep"]) * (b["tau"] - a["tau"])
        a, m, b, parent_d, pair = _accept_unseen(a, m, b, parent_d, pair, allowed, nc_err)
        if a["ep"].size == 0:
            break
        q1, q3 = _quarter_points(evaluate, a, b, peak, peak_tau)
        n_evals += 2 * a["ep"].size
        h, s1, s2 = _simpson_pair(a, q1, m, q3, b)
        # the tolerance's scale: what is accepted plus this level's estimate of the rest (the
        # smaller of the two rules: a peak on a node is over-weighted on a coarse interval)
        estimate = np.maximum(nc + np.bincount(a["ep"], np.minimum(s1, s2), B), nc_floor)
        # Lyness 1969: the error of s2 for smooth rates, at the convergence ratio observed from
        # the parent (``_simpson_error``), plus what could hide between unseen nodes
        time_err = _simpson_error(s2 - s1, parent_d, pair) + _hidden_unseen((a, q1, m, q3, b))
        # each interval may err by rtol of its own share, plus its share of a tenth of rtol
        # spread over the window: the total stays within 1.1 rtol Nc + nc_floor
        tol = rtol * np.abs(s2) + share(a["ep"]) * h
        needs = _needs_split((a, q1, m, q3, b), h, time_err, tol)
        split = needs & (level < MAX_LEVELS)
        done = ~split
        np.add.at(nc, a["ep"][done], (s2 + (s2 - s1) / 15.0)[done])
        # the sphere rule's own error (its two embedded rules' difference), integrated alike
        rule_err = _composite_simpson(h, (a, q1, m, q3, b), "e")
        np.add.at(nc_err, a["ep"][done], (time_err + rule_err)[done])
        # an interval the last level leaves unresolved: its value, plus the rate bound at the
        # smallest gap its mean can reach times its length (what the samples may have missed)
        if level == MAX_LEVELS and np.any(needs):
            last = _take_all((a, q1, m, q3, b), needs)
            np.add.at(nc_err, a["ep"][needs], np.abs(s2[needs]) + _bound_between(*last))
        a, m, b, parent_d, pair = _halves(split, (a, q1, m, q3, b), s2 - s1)
    return HorizonNc(np.maximum(nc, 0.0), nc_err, p0, peak, peak_tau, n_evals)


def _inside_at_start(
    x0: np.ndarray, P0: np.ndarray, stm: Stm, tau0: float, radius_m: float
) -> np.ndarray:
    """(B,) the instantaneous Pc at tau0: the mass inside the sphere, which has not entered."""
    from rvops.safety.probability import pc_sphere

    B = x0.shape[0]
    start = _moments(x0, P0, stm(np.arange(B), np.full(B, tau0)), np.arange(B))
    return pc_sphere(start[0][:, :3], start[1][:, :3, :3], radius_m)


def _bound_between(a: dict, q1: dict, m: dict, q3: dict, b: dict) -> np.ndarray:
    """(N,) ``_hidden_mass`` over both halves of each interval, whatever its nodes' rates."""
    return _hidden_mass(a, q1, m) + _hidden_mass(m, q3, b)


def _hidden_unseen(nodes: tuple[dict, dict, dict, dict, dict]) -> np.ndarray:
    """(N,) where all five nodes of an interval are screened out, the bound on what could
    hide between them (``_hidden_mass`` on each half); 0 elsewhere."""
    a, q1, m, q3, b = nodes
    unseen = a["pruned"] & q1["pruned"] & m["pruned"] & q3["pruned"] & b["pruned"]
    return np.where(unseen, _bound_between(a, q1, m, q3, b), 0.0)


def _accept_unseen(
    a: dict, m: dict, b: dict, parent_d: np.ndarray, pair: np.ndarray, allowed: np.ndarray,
    nc_err: np.ndarray,
) -> tuple[dict, dict, dict, np.ndarray, np.ndarray]:  # fmt: skip
    """Accept the intervals that see no rate at a, m, b and where what could hide between
    them is within ``allowed`` (their share of the tolerance): 0, with that bound added to
    their epoch's ``nc_err`` (in place), and without their quarter points (the test that
    would stop refining them, one level early). The rest is returned."""
    hidden = _hidden_mass(a, m, b)
    keep = ~(a["pruned"] & m["pruned"] & b["pruned"] & (hidden <= allowed))
    np.add.at(nc_err, a["ep"][~keep], hidden[~keep])
    return _take(a, keep), _take(m, keep), _take(b, keep), parent_d[keep], pair[keep]


def _quarter_points(
    evaluate: Callable, a: dict, b: dict, peak: np.ndarray, peak_tau: np.ndarray
) -> tuple[dict, dict]:
    """The nodes at the quarter points of every interval (a, b), evaluated in one call; the
    epochs' peak rates updated in place."""
    n = a["ep"].size
    tau = np.concatenate([0.75 * a["tau"] + 0.25 * b["tau"], 0.25 * a["tau"] + 0.75 * b["tau"]])
    both = evaluate(np.concatenate([a["ep"], a["ep"]]), tau)
    _update_peak(peak, peak_tau, both)
    return _take(both, slice(0, n)), _take(both, slice(n, None))


def _simpson_pair(
    a: dict, q1: dict, m: dict, q3: dict, b: dict
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(h, S1, S2) of the rate over each interval: Simpson on a, m, b and the composite
    Simpson on the five nodes."""
    h = b["tau"] - a["tau"]
    s1 = h / 6.0 * (a["f"] + 4.0 * m["f"] + b["f"])
    return h, s1, _composite_simpson(h, (a, q1, m, q3, b), "f")


def _composite_simpson(
    h: np.ndarray, nodes: tuple[dict, dict, dict, dict, dict], key: str
) -> np.ndarray:
    """The composite Simpson rule of the nodes' ``key`` over intervals of length ``h``."""
    a, q1, m, q3, b = nodes
    return h / 12.0 * (a[key] + 4.0 * q1[key] + 2.0 * m[key] + 4.0 * q3[key] + b[key])


def _halves(
    split: np.ndarray, nodes: tuple[dict, dict, dict, dict, dict], d: np.ndarray
) -> tuple[dict, dict, dict, np.ndarray, np.ndarray]:
    """The two halves (a, m, b) of every interval ``split`` (its five ``nodes``), each with
    its parent's S2 - S1 ``d`` and the index of its pair of siblings."""
    a, q1, m, q3, b = nodes
    parent_d = np.tile(d[split], 2)
    pair = np.tile(np.arange(np.count_nonzero(split)), 2)
    left, right = (_take(x, split) for x in (a, q1, m)), (_take(x, split) for x in (m, q3, b))
    a, m, b = (_join(x, y) for x, y in zip(left, right))
    return a, m, b, parent_d, pair


def _simpson_error(d: np.ndarray, parent_d: np.ndarray, pair: np.ndarray) -> np.ndarray:
    """(N,) the error estimate of S2 from d = S2 - S1 of each interval: |d| / (rho - 1), rho
    the ratio of its parent's S2 - S1 to its siblings' summed S2 - S1 (the two siblings' S1
    sum to the parent's S2, so rho is the Romberg table's ratio of successive differences),
    clipped to [2, 16]. Where the rule converges as h^4 (rho = 16) it is Lyness's |d| / 15;
    where the differences shrink more slowly (the rate not yet smooth on the step) it is
    the remainder of a geometric series at the observed ratio, which Lyness's understates.
    Intervals of the initial grid (no parent) take rho = 16."""
    siblings = np.abs(np.bincount(pair, d)[pair])
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.abs(parent_d) / siblings
    rho = np.where(np.isnan(parent_d) | (siblings == 0.0), 16.0, rho)
    return np.abs(d) / (np.clip(rho, 2.0, 16.0) - 1.0)


def _needs_split(
    five: tuple[Node, ...], h: np.ndarray, time_err: np.ndarray, tol: np.ndarray
) -> np.ndarray:
    """Which intervals (nodes a, q1, m, q3, b) are halved (see the module docstring)."""
    unseen = np.logical_and.reduce([x["pruned"] for x in five])
    # a front (the rate rising by STEEP_RATIO inside one interval that matters) is split
    # whatever the estimate says: Lyness's estimate assumes a resolved, smooth rate
    f5 = np.stack([x["f"] for x in five])
    matters = f5.max(0) * h > tol
    steep = (f5.max(0) > STEEP_RATIO * f5.min(0)) & matters
    # resolution: where anything is integrated, each quarter step moves the mean by at most
    # MAHALANOBIS_STEP / 4 sigmas (RESOLVED_STEP / 4 where it matters), and a peak the samples
    # see is sampled at most half its width apart (LOG_CURVATURE)
    speed = np.max(np.stack([x["speed"] for x in five]), 0)
    coarse = ~unseen & (speed * h > MAHALANOBIS_STEP) | matters & (speed * h > RESOLVED_STEP)
    return (time_err > tol) | steep | coarse | (_log_curvature(f5) > LOG_CURVATURE) & matters


def _log_curvature(f5: np.ndarray) -> np.ndarray:
    """(N,) the largest |second difference of log f| over the three inner nodes of each
    interval (f5 (5, N)) where the rate is positive at all three: (step / width)^2 for a rate
    Gaussian in time of that width."""
    log_f = np.log(np.where(f5 > 0, f5, 1.0))
    curv = np.abs(log_f[:-2] - 2.0 * log_f[1:-1] + log_f[2:])
    seen = (f5[:-2] > 0) & (f5[1:-1] > 0) & (f5[2:] > 0)
    return np.max(np.where(seen, curv, 0.0), 0)


def _update_peak(peak: np.ndarray, peak_tau: np.ndarray, m: Node) -> None:
    """Raise each epoch's peak rate (and its time) with the new evaluations."""
    order = np.lexsort((m["f"], m["ep"]))
    ep = m["ep"][order]
    best = order[np.r_[ep[1:] != ep[:-1], True]]
    better = m["f"][best] > peak[m["ep"][best]]
    peak[m["ep"][best][better]] = m["f"][best][better]
    peak_tau[m["ep"][best][better]] = m["tau"][best][better]


def shared_stm(phi_of_tau: Callable[[np.ndarray], np.ndarray]) -> Stm:
    """An ``stm`` for epochs that share one model: phi_of_tau(tau (M,)) -> (M, 6, 6)."""
    return lambda idx, tau: phi_of_tau(tau)
