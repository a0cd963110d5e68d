"""Compiled (numba) sums of ``pc_sphere``'s quadrature branches, one case at a time in a loop.

- ``hermite_expectation``: the transverse Gauss-Hermite branch, E[D1(sqrt(r^2 - x0^2 -
  x1^2))] over independent x0 ~ N(m0, s0^2), x1 ~ N(m1, s1^2), D1(h) = P(|x2| <= h);
- ``needle_outer_hermite``: the needle branch's outer Gauss-Hermite level over its split
  inner rule (``needle.needle_hermite``);
- ``polar_rule``: the polar branch (``polar.polar_pc``);
- ``cell_sum``: not a quadrature but the rigorous cell upper bound of
  ``pc_bounds.cell_bound`` (the same closed form D, summed cell by cell).

Each uses the same nodes, cuts and closed forms (D from erfc, tail-accurate) as the numpy
form it replaces and is tested equal to it (tests/safety/test_arc_scan.py): each node costs
a few erfc / exp without numpy's whole-array temporaries. One module, so that numba's disk
cache (keyed by this file) never keeps a kernel compiled against an older shared helper.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from rvops.safety.jit import contiguous, helper

_INV_SQRT2 = 1.0 / math.sqrt(2.0)


def hermite_expectation(
    m: np.ndarray, s: np.ndarray, r: np.ndarray, z: np.ndarray, w: np.ndarray
) -> np.ndarray:
    """m, s (n, 3) principal-frame means and sigmas, r (n,), rule nodes z and weights w (sum 1)."""
    out = np.empty(len(r))
    if len(r):
        _expectation(
            contiguous(m), contiguous(s), contiguous(r), contiguous(z), contiguous(w), out,
        )  # fmt: skip
    return out


@helper
def interval_mass_at(m: float, s: float, h: float) -> float:
    """P(|X| <= h), X ~ N(m, s^2) (``pc.quadrature.interval_mass`` for scalars)."""
    if not s > 0.0:
        return 1.0 if abs(m) <= h else 0.0
    if not h > 0.0:
        return 0.0
    m = abs(m)
    a = (m - h) / s
    b = (m + h) / s
    qa = 0.5 * math.erfc(abs(a) * _INV_SQRT2)
    qb = 0.5 * math.erfc(b * _INV_SQRT2)
    return qa - qb if a >= 0.0 else 1.0 - qa - qb


@helper
def _sort_in_place(a: np.ndarray, lo: int, hi: int) -> None:
    """Insertion sort of a[lo:hi] (a handful of cut points: lighter to compile than sort())."""
    for i in range(lo + 1, hi):
        v = a[i]
        j = i - 1
        while j >= lo and a[j] > v:
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = v


@numba.njit(cache=True, error_model="numpy")
def _expectation(
    m: np.ndarray, s: np.ndarray, r: np.ndarray, z: np.ndarray, w: np.ndarray, out: np.ndarray
) -> None:
    n_nodes = z.size
    for c in range(r.size):
        r2 = r[c] * r[c]
        total = 0.0
        for i in range(n_nodes):
            x0 = m[c, 0] + s[c, 0] * z[i]
            inner = 0.0
            for j in range(n_nodes):
                x1 = m[c, 1] + s[c, 1] * z[j]
                h = np.sqrt(max(r2 - x0 * x0 - x1 * x1, 0.0))
                inner += w[j] * interval_mass_at(m[c, 2], s[c, 2], h)
            total += w[i] * inner
        out[c] = total


_INV_SQRT2PI = 1.0 / math.sqrt(2.0 * math.pi)
_NEGLIGIBLE_EXP_ARG = 19.0  # exp(-2 x) < 4e-17 beyond: below half an ulp of 1
# Levels of h^2 on (0, R^2] at which ``cell_sum`` evaluates D (see ``_cell_sum``).
CELL_D_LEVELS = 256
_MAX_PIECES = 8  # the needle's inner window: 7 cuts, 8 pieces


def needle_outer_hermite(
    frame: tuple[np.ndarray, ...],
    r: np.ndarray,
    rules: tuple[tuple[np.ndarray, np.ndarray], ...],
    inner_rules: tuple[np.ndarray, np.ndarray],
    clip_sigmas: float,
    bulk_sigmas: float,
    tail_cuts: tuple[float, ...],
) -> tuple[np.ndarray, np.ndarray]:
    """(coarse, fine): the needle integral with its outer level by the two Gauss-Hermite
    ``rules`` (``needle.needle_hermite``; the inner level is ``needle.needle_inner``'s
    split rule on the chord, compiled). ``frame`` = (s1, m1, mu_u, mv0, k, sv, su) (n,) of
    ``needle.needle_frame``; ``inner_rules`` the clustered Gauss-Legendre tables
    (``quadrature.piece_rules``)."""
    (z0, w0), (z1, w1) = rules
    n = len(r)
    coarse, fine = np.empty(n), np.empty(n)
    if n:
        cols = contiguous(np.stack([np.asarray(f, float) for f in frame] + [r]))
        g_tab, w_tab = inner_rules
        c = contiguous
        _needle_outer(
            cols, c(z0), c(w0), c(z1), c(w1), c(g_tab), c(w_tab), float(clip_sigmas),
            float(bulk_sigmas), c(tail_cuts), coarse, fine,
        )  # fmt: skip
    return coarse, fine


@helper
def _needle_inner_at(
    u: float, r: float, s1: float, m1: float, mu_u: float, mv0: float, k: float, sv: float,
    g_tab: np.ndarray, w_tab: np.ndarray, clip: float, bulk: float, tail: np.ndarray,
    edges: np.ndarray,
) -> float:  # fmt: skip
    """needle.needle_inner at one outer node u: int dv p(v | u) D1(sqrt(r^2 - u^2 - v^2))."""
    chord = np.sqrt(max(r * r - u * u, 0.0))
    mv = mv0 + k * (u - mu_u)
    vlo = max(-chord, mv - clip * sv)
    vhi = max(min(chord, mv + clip * sv), vlo)
    ell = sv * sv / max(mv - chord, sv)
    n_cuts = 3 + tail.size
    edges[0] = vlo
    edges[1], edges[2], edges[3] = mv - bulk * sv, mv, mv + bulk * sv
    for q in range(tail.size):
        edges[4 + q] = chord - tail[q] * ell
    for q in range(1, n_cuts + 1):
        edges[q] = min(max(edges[q], vlo), vhi)
    edges[n_cuts + 1] = vhi
    _sort_in_place(edges, 1, n_cuts + 1)
    total = 0.0
    for q in range(n_cuts + 1):
        a, b = edges[q], edges[q + 1]
        length = b - a
        if not length > 0.0:
            continue
        pa = 1 if abs(abs(a) - chord) <= 1e-12 * chord else 0  # power 2 at a chord end, else 1
        pb = 1 if abs(abs(b) - chord) <= 1e-12 * chord else 0
        for i in range(g_tab.shape[2]):
            v = a + length * g_tab[pa, pb, i]
            h = np.sqrt(max(chord * chord - v * v, 0.0))
            zv = (v - mv) / sv
            pdf = np.exp(-0.5 * zv * zv) * _INV_SQRT2PI / sv if sv > 0.0 else 0.0
            total += length * w_tab[pa, pb, i] * pdf * interval_mass_at(m1, s1, h)
    return total


@numba.njit(cache=True, error_model="numpy")
def _needle_outer(
    cols: np.ndarray, z0: np.ndarray, w0: np.ndarray, z1: np.ndarray, w1: np.ndarray,
    g_tab: np.ndarray, w_tab: np.ndarray, clip: float, bulk: float, tail: np.ndarray,
    coarse: np.ndarray, fine: np.ndarray,
) -> None:  # fmt: skip
    edges = np.empty(5 + tail.size)
    for c in range(cols.shape[1]):
        s1, m1, mu_u, mv0, k = cols[0, c], cols[1, c], cols[2, c], cols[3, c], cols[4, c]
        sv, su, r = cols[5, c], cols[6, c], cols[7, c]
        for rule in range(2):
            z, w = (z0, w0) if rule == 0 else (z1, w1)
            total = 0.0
            for i in range(z.size):
                u = mu_u + su * z[i]
                total += w[i] * _needle_inner_at(
                    u, r, s1, m1, mu_u, mv0, k, sv, g_tab, w_tab, clip, bulk, tail, edges
                )
            if rule == 0:
                coarse[c] = total
            else:
                fine[c] = total


def polar_rule(
    m: np.ndarray,
    lam: np.ndarray,
    r: np.ndarray,
    orders: np.ndarray,
    pieces: np.ndarray,
    cut_sigmas: tuple[float, ...],
    gl_rule: tuple[np.ndarray, np.ndarray],
) -> np.ndarray:
    """P(|x| <= r) by the polar rule: principal-frame m, lam (n, 3) (ascending), r (n,), the
    angular trapezoid order and the number of uniform phi pieces of every case (n,)."""
    out = np.empty(len(r))
    if len(r):
        g, w = gl_rule
        c, i = contiguous, np.int64
        _polar(c(m), c(lam), c(r), c(orders, i), c(pieces, i), c(cut_sigmas), c(g), c(w), out)
    return out


@numba.njit(cache=True, error_model="numpy")
def _polar(
    m: np.ndarray, lam: np.ndarray, r: np.ndarray, orders: np.ndarray, pieces: np.ndarray,
    cut_sigmas: np.ndarray, g: np.ndarray, wg: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    half_pi = 0.5 * math.pi
    for c in range(r.size):
        order, n_pieces, rc = orders[c], pieces[c], r[c]
        s1, s2, s3 = np.sqrt(lam[c, 2]), np.sqrt(lam[c, 1]), np.sqrt(lam[c, 0])
        l1, l2, m1, m2, m3 = lam[c, 2], lam[c, 1], m[c, 2], m[c, 1], abs(m[c, 0])
        # phi edges: 0, the cuts where D switches on, the uniform cuts, pi/2 (sorted)
        n_edges = cut_sigmas.size + n_pieces + 1
        edges = np.empty(n_edges)
        edges[0] = 0.0
        for q in range(cut_sigmas.size):
            edges[1 + q] = np.arcsin(min(max((m3 + s3 * cut_sigmas[q]) / rc, 0.0), 1.0))
        for j in range(1, n_pieces):
            edges[cut_sigmas.size + j] = half_pi * j / n_pieces
        edges[n_edges - 1] = half_pi
        _sort_in_place(edges, 1, n_edges - 1)
        # angular terms of the plane exponent rho^2 q(t) + rho l(t) + c0 on one quadrant: the
        # nodes theta, -theta, pi - theta, pi + theta share q, and l = +-x +-y there (x = ct
        # m1 / l1, y = st m2 / l2), so their four terms are exp(rho^2 q + c0 + rho (|x| + |y|))
        # (1 + exp(-2 rho |x|)) (1 + exp(-2 rho |y|)) (orders are multiples of 4; theta = 0
        # and pi / 2 stand for two nodes each: weight 1/2)
        nq = order // 4
        quad, lx, ly, wt = np.empty(nq + 1), np.empty(nq + 1), np.empty(nq + 1), np.ones(nq + 1)
        for t in range(nq + 1):
            theta = 2.0 * math.pi * t / order
            ct, st = math.cos(theta), math.sin(theta)
            quad[t] = -0.5 * (ct * ct / l1 + st * st / l2)
            lx[t], ly[t] = abs(ct * (m1 / l1)), abs(st * (m2 / l2))
        wt[0] = wt[nq] = 0.5
        c0 = -0.5 * (m1 * m1 / l1 + m2 * m2 / l2)
        total = 0.0
        for q in range(n_edges - 1):
            length = edges[q + 1] - edges[q]
            if not length > 0.0:
                continue
            for i in range(g.size):
                phi = edges[q] + length * 0.5 * (g[i] + 1.0)
                h, rho = rc * math.sin(phi), rc * math.cos(phi)
                angular = 0.0
                for t in range(nq + 1):
                    x, y = rho * lx[t], rho * ly[t]
                    term = math.exp(rho * rho * quad[t] + c0 + x + y)
                    if x < _NEGLIGIBLE_EXP_ARG:  # else 1 + exp(-2 x) rounds to 1
                        term *= 1.0 + math.exp(-2.0 * x)
                    if y < _NEGLIGIBLE_EXP_ARG:
                        term *= 1.0 + math.exp(-2.0 * y)
                    angular += wt[t] * term
                a = angular / order / (s1 * s2)
                total += length * 0.5 * wg[i] * interval_mass_at(m3, s3, h) * h * rho * a
        out[c] = total


def cell_sum(
    m: np.ndarray, s: np.ndarray, r: np.ndarray, slack: np.ndarray, cells: int, window: float
) -> np.ndarray:
    """sum over cells of P(cell) D(h_max(cell)) (``pc_bounds.cell_bound``): principal-frame
    means m and sigmas s (n, 3) (ascending), r (n,), ``cells`` per axis over +-``window``
    sigmas; a cell of mass <= ``slack`` (n,) is counted whole (D <= 1) instead; 1 where a
    cell axis has sigma 0 (no bound)."""
    out = np.empty(len(r))
    if len(r):
        c = contiguous
        _cell_sum(c(m), c(s), c(r), c(slack), int(cells), float(window), out)
    return out


@helper
def _tail_at(z: float) -> float:
    """Q(|z|) = P(Z > |z|), tail-accurate."""
    return 0.5 * math.erfc(abs(z) * _INV_SQRT2)


@helper
def _mass_between(za: float, zb: float, qa: float, qb: float) -> float:
    """P(za <= Z <= zb) from the tails qa = Q(|za|), qb = Q(|zb|), on the far-tail side."""
    if za >= 0.0:
        return max(qa - qb, 0.0)
    if zb <= 0.0:
        return max(qb - qa, 0.0)
    return max(1.0 - qa - qb, 0.0)


@helper
def _axis_cells(
    mu: float, sigma: float, R: float, window: float, mass: np.ndarray, low: np.ndarray
) -> float:
    """Cells of x ~ N(mu, sigma^2) on [lo, hi] = [-R, R] cut to mu +- window sigma: their
    masses and the least |x| in each (filled in place); returns the mass of [-R, R] outside
    [lo, hi] (counted with D <= 1 by the caller)."""
    n = mass.size
    lo = min(max(-R, mu - window * sigma), R)
    hi = max(min(R, mu + window * sigma), lo)
    e0, z0 = lo, (lo - mu) / sigma
    q0 = _tail_at(z0)
    zl, ql = z0, q0  # the window's end tails serve the outside masses too
    for k in range(n):
        e1 = hi if k == n - 1 else lo + (hi - lo) * (k + 1) / n
        z1 = (e1 - mu) / sigma
        q1 = _tail_at(z1)
        mass[k] = _mass_between(z0, z1, q0, q1)
        low[k] = 0.0 if (e0 <= 0.0 <= e1) else min(abs(e0), abs(e1))
        e0, z0, q0 = e1, z1, q1
    zh = (hi - mu) / sigma
    qh = q0 if zh == z0 else _tail_at(zh)
    za, zb = (-R - mu) / sigma, (R - mu) / sigma
    qa = ql if za == zl else _tail_at(za)  # the window ends at -R: the same tail
    qb = qh if zb == zh else _tail_at(zb)
    return _mass_between(za, zl, qa, ql) + _mass_between(zh, zb, qh, qb)


@numba.njit(cache=True, error_model="numpy")
def _cell_sum(
    m: np.ndarray, s: np.ndarray, r: np.ndarray, slack: np.ndarray, cells: int, window: float,
    out: np.ndarray,
) -> None:  # fmt: skip
    mass0, low0, mass1, low1 = np.empty(cells), np.empty(cells), np.empty(cells), np.empty(cells)
    low1_sq = np.empty(cells)
    # per cell the slot of d_at its mass is multiplied by: 0 (0.0: outside the disc or
    # massless), 1 (1.0: light, D <= 1) or 1 + t (D at level t); deciding first and summing
    # after keeps the sum's loop free of unpredictable branches (x 1.0 and + 0.0 are exact)
    slot = np.empty(cells * cells, np.int64)
    # D is increasing in h: D(h) <= D at the next of CELL_D_LEVELS levels of h^2 above it,
    # each computed once per case if a cell needs it (-2: needed)
    d_at = np.empty(CELL_D_LEVELS + 2)
    for c in range(r.size):
        R = r[c]
        if not (s[c, 0] > 0.0 and s[c, 1] > 0.0 and R > 0.0):
            out[c] = 1.0
            continue
        total = _axis_cells(m[c, 0], s[c, 0], R, window, mass0, low0)
        total += _axis_cells(m[c, 1], s[c, 1], R, window, mass1, low1)
        for j in range(cells):
            low1_sq[j] = low1[j] * low1[j]
        for t in range(CELL_D_LEVELS + 2):
            d_at[t] = -1.0
        R2, light, m2, s2 = R * R, slack[c], m[c, 2], s[c, 2]
        step = R2 / CELL_D_LEVELS
        for k in range(cells):
            mk = mass0[k]
            row_h2 = R2 - low0[k] * low0[k]
            for j in range(cells):
                h2 = row_h2 - low1_sq[j]
                mj = mass1[j]
                valid = h2 > 0.0 and mj > 0.0
                heavy = valid and not (mk * mj <= light)
                t = 1 + min(int(math.ceil(h2 / step)), CELL_D_LEVELS) if heavy else int(valid)
                slot[k * cells + j] = t
                d_at[t] = -2.0
        for t in range(2, CELL_D_LEVELS + 2):
            if d_at[t] == -2.0:
                d_at[t] = interval_mass_at(m2, s2, math.sqrt((t - 1) * step))
        d_at[0], d_at[1] = 0.0, 1.0
        for k in range(cells):
            mk = mass0[k]
            if not mk > 0.0:
                continue
            row = 0.0
            for j in range(cells):
                t = slot[k * cells + j]
                row += (mass1[j] if t > 0 else 0.0) * d_at[t]
            total += mk * row
        out[c] = total
