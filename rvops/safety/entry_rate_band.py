"""Compiled band rule of ``entry_rate``: the sphere integral for a thin position covariance.

Parameters in the principal frame permuted so that the thinnest axis is axis 0 (the pole).
With z = x0 and psi the angle about the pole, x = (z, rho cos psi, rho sin psi), rho =
sqrt(R^2 - z^2), the sphere's area element is exactly R dz dpsi (Archimedes' hat-box theorem)
and the density factorises, N3(x) = p0(z) p12(x1, x2), so

    Ndot = E over z ~ N(m0, lam0) of [ R int_0^2pi p12(x1, x2) nu(x / R) dpsi ],

an expectation over the thin axis of a function that varies on the scale of the other axes
(and of R), not of sqrt(lam0): a Gauss-Hermite rule in z converges fast. Per z node the psi
integral is split at the caller's edges (the density's patch on the circle) and where the
mean radial velocity changes sign (nu's kink, ``entry_rate_kernel.kink_edges``), with the
nested Clenshaw-Curtis rules on every piece; pieces whose density bound is negligible are
skipped, and while the circle's error estimate is above its target the pieces above their
share of it are halved (``_circle_integral``). The psi integral is smooth in z even where nu
has a kink in psi (nu vanishes at the kink), which is what the z rule needs.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from rvops.safety.entry_rate_kernel import (
    MAX_EDGES,
    Q_SKIP,
    inward_speed,
    kink_edges,
    min_sq,
    node_trig_at,
    radial_moments,
    sample_trig,
    sort_edges,
)
from rvops.safety.jit import contiguous, helper, inlined_helper

_KINK_SAMPLES = 4  # samples per live base piece of psi to bracket the roots of m(psi) = 0
PSI_REFINEMENTS = 3  # halvings of the psi pieces whose error estimate is above their share
_TWO_PI = 2.0 * math.pi
# Per case, of each base piece: the trig ranges of [a, b] and of [a, a + (b - a)] (the same
# but for rounding; each loop keeps its own), the samples' and the nodes' cosines and sines
BasePieces = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@helper
def _cos_range(a: float, b: float) -> tuple[float, float]:
    """(min, max) of cos over [a, b] (b - a <= 2 pi)."""
    ca, cb = math.cos(a), math.cos(b)
    lo, hi = min(ca, cb), max(ca, cb)
    if _TWO_PI * math.ceil(a / _TWO_PI) <= b:
        hi = 1.0
    if math.pi + _TWO_PI * math.ceil((a - math.pi) / _TWO_PI) <= b:
        lo = -1.0
    return lo, hi


@helper
def _trig_ranges(a: float, b: float, out: np.ndarray) -> None:
    """out[:] = (min, max) of cos and of sin over [a, b]."""
    out[0], out[1] = _cos_range(a, b)
    out[2], out[3] = _cos_range(a - 0.5 * math.pi, b - 0.5 * math.pi)


@helper
def _arc_qmin(rho: float, rng: np.ndarray, lam: np.ndarray, m: np.ndarray, c: int) -> float:
    """A lower bound on the transverse Mahalanobis q12 over an arc of the circle rho (rng: its
    ``_trig_ranges``)."""
    return (min_sq(rho * rng[0], rho * rng[1], m[c, 1]) / lam[c, 1]
            + min_sq(rho * rng[2], rho * rng[3], m[c, 2]) / lam[c, 2])  # fmt: skip


@inlined_helper
def _integrand(
    R: float, z: float, rho: float, cp: float, sp: float, lam: np.ndarray, m: np.ndarray,
    mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray, log_n12: float, c: int,
) -> float:  # fmt: skip
    """R p12 nu at the angle of cosine cp and sine sp on the circle of radius rho at height z."""
    d1 = rho * cp - m[c, 1]
    d2 = rho * sp - m[c, 2]
    dens = math.exp(-0.5 * (d1 * d1 / lam[c, 1] + d2 * d2 / lam[c, 2]) - log_n12)
    if not dens > 0.0:
        return 0.0
    mean, var = radial_moments(z / R, rho * cp / R, rho * sp / R, z - m[c, 0], d1, d2, mv, Q1,
                               Q2, c)  # fmt: skip
    return R * dens * inward_speed(mean, var)


@inlined_helper
def _nested(
    R: float, z: float, rho: float, a: float, width: float, f0: float, lam: np.ndarray,
    m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray, log_n12: float,
    x: np.ndarray, w: np.ndarray, c: int, trig: np.ndarray,
) -> tuple[float, float, float]:  # fmt: skip
    """(value, error estimate, integrand at the end) of the nested rules on [a, a + width],
    f0 the integrand at a (NaN: evaluate it); trig (K, 2): the cosines and sines of the nodes
    a + width x (``node_trig_at``)."""
    hi = 0.0
    mid = 0.0
    lo = 0.0
    f = 0.0
    for k in range(x.size):
        if k == 0 and f0 == f0:
            f = f0
        else:
            f = _integrand(R, z, rho, trig[k, 0], trig[k, 1], lam, m, mv, Q1, Q2, log_n12, c)
        hi += w[0, k] * f
        mid += w[1, k] * f
        lo += w[2, k] * f
    return width * hi, width * _extrapolated_error(hi, mid, lo), f


@helper
def _base_pieces(ps: np.ndarray, x: np.ndarray, cache: BasePieces) -> None:
    """Fill ``cache`` for the base pieces [ps[j], ps[j + 1]] of one case: what every circle
    of the band computes again at the same angles (``_circle_integral``)."""
    kink_rng, piece_rng, kink_trig, node_trig = cache
    for j in range(ps.size - 1):
        a, b = ps[j], ps[j + 1]
        _trig_ranges(a, b, kink_rng[j])
        width = b - a
        _trig_ranges(a, a + width, piece_rng[j])
        sample_trig(a, b, kink_trig[j])
        node_trig_at(a, width, x, node_trig[j])


@helper
def _circle_integral(
    R: float, z: float, rho: float, qz: float, q_floor: float, lam: np.ndarray,
    m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray, log_n12: float,
    ps: np.ndarray, cache: BasePieces, x: np.ndarray, w: np.ndarray, c: int,
    edges: np.ndarray, pieces: np.ndarray, rng: np.ndarray, scratch: np.ndarray, target: float,
) -> tuple[float, float]:  # fmt: skip
    """(value, error estimate) of R int p12 nu dpsi on the circle at height z (qz: its
    Mahalanobis^2) by the nested rules (x, w (3, K): n = 6, 3, 2) on every piece; while the
    estimate is above ``target`` of the value, the pieces above their share of it are
    halved (PSI_REFINEMENTS times at most; work space: ``pieces`` (P, 4), ``rng`` (4,),
    ``scratch`` (K, 2)). The base pieces' trigonometry comes from ``cache``
    (``_base_pieces``)."""
    kink_rng, piece_rng, kink_trig, node_trig = cache
    o = (z / R, 0.0, 0.0)
    p = (0.0, rho / R, 0.0)
    q = (0.0, 0.0, rho / R)
    n = 0
    for k in range(ps.size):
        edges[n] = ps[k]
        n += 1
    for k in range(ps.size - 1):
        if ps[k + 1] > ps[k] and qz + _arc_qmin(rho, kink_rng[k], lam, m, c) <= q_floor:
            n = kink_edges(R, o, p, q, mv, Q1, Q2, m, c, ps[k], ps[k + 1], kink_trig[k], edges,
                           int(n))  # fmt: skip
    sort_edges(edges, int(n))
    total = 0.0
    err = 0.0
    count = 0
    last_t, last_f = -1e300, 0.0  # the previous piece's end node (Clenshaw-Curtis has both ends)
    base = 0  # the last base piece starting at or before the piece
    for j in range(n - 1):
        a = edges[j]
        width = edges[j + 1] - a
        if width <= 1e-15:
            continue
        while base < ps.size - 2 and ps[base + 1] <= a:
            base += 1
        whole = ps[base] == a and ps[base + 1] == edges[j + 1]  # not split at a kink
        if whole:
            arc = piece_rng[base]
        else:
            _trig_ranges(a, a + width, rng)
            arc = rng
        if qz + _arc_qmin(rho, arc, lam, m, c) > q_floor:
            continue
        f0 = last_f if a == last_t else math.nan
        trig = node_trig[base] if whole else node_trig_at(a, width, x, scratch)
        value, e, last_f = _nested(R, z, rho, a, width, f0, lam, m, mv, Q1, Q2, log_n12, x, w,
                                   c, trig)  # fmt: skip
        last_t = a + width
        pieces[count, 0], pieces[count, 1], pieces[count, 2], pieces[count, 3] = a, width, value, e
        count += 1
        total += value
        err += e
    for _ in range(PSI_REFINEMENTS):
        if err <= target * total or count == 0:
            break
        share = target * total / count
        live = count
        for j in range(live):
            if pieces[j, 3] <= share or count + 1 > pieces.shape[0]:
                continue
            a, half, parent = pieces[j, 0], 0.5 * pieces[j, 1], pieces[j, 2]
            total -= parent
            err -= pieces[j, 3]
            halves = 0.0
            for h, slot in ((0, j), (1, count)):
                trig = node_trig_at(a + h * half, half, x, scratch)
                v, e, _ = _nested(R, z, rho, a + h * half, half, math.nan, lam, m, mv, Q1, Q2,
                                  log_n12, x, w, c, trig)  # fmt: skip
                pieces[slot, 0], pieces[slot, 1], pieces[slot, 2], pieces[slot, 3] = (
                    a + h * half, half, v, e,
                )  # fmt: skip
                halves += v
            # the halves' estimates can agree by chance where the parent's did not: each half
            # keeps at least half the change from the parent (adaptive quadrature's estimate)
            change = 0.5 * abs(halves - parent)
            for slot in (j, count):
                pieces[slot, 3] = max(pieces[slot, 3], change)
                total += pieces[slot, 2]
                err += pieces[slot, 3]
            count += 1
    return total, err


@helper
def _extrapolated_error(hi: float, mid: float, lo: float) -> float:
    """The error of the highest of three nested Clenshaw-Curtis rules (n = 6, 3, 2
    intervals) for a piece where they converge geometrically, E(n) ~ C rho^-n: E(3) ~ |hi -
    mid|, E(2) ~ |hi - lo|, so E(6) ~ E(3) (E(3) / E(2))^3; one factor of the ratio is
    dropped as a margin, and the ratio is at most 1 (no convergence seen: E(3) itself)."""
    e_mid = abs(hi - mid)
    e_lo = abs(hi - lo)
    if e_lo <= e_mid:
        return e_mid
    ratio = e_mid / e_lo
    return e_mid * ratio * ratio


@helper
def _earlier_node(z: np.ndarray, k: int) -> int:
    """The first index before k with the node z[k], or -1."""
    for j in range(k):
        if z[j] == z[k]:
            return j
    return -1


@numba.njit(cache=True, error_model="numpy")
def _band(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, gap2: np.ndarray, ps_edges: np.ndarray, z: np.ndarray, wz_hi: np.ndarray,
    wz_lo: np.ndarray, x: np.ndarray, w: np.ndarray, target: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    edges = np.empty(MAX_EDGES)
    pieces = np.empty((8 * MAX_EDGES, 4))
    rng = np.empty(4)
    scratch = np.empty((x.size, 2))
    circle = np.empty((z.size, 2))  # (value, error estimate) per z node
    n_base = ps_edges.shape[1] - 1
    cache = (np.empty((n_base, 4)), np.empty((n_base, 4)),
             np.empty((n_base, _KINK_SAMPLES + 1, 2)), np.empty((n_base, x.size, 2)))  # fmt: skip
    for c in range(r.size):
        R = r[c]
        _base_pieces(ps_edges[c], x, cache)
        s0 = math.sqrt(lam[c, 0])
        q_floor = gap2[c] + Q_SKIP
        log_n12 = math.log(2.0 * math.pi * math.sqrt(lam[c, 1] * lam[c, 2]))
        hi, lo_z, err_psi = 0.0, 0.0, 0.0
        for k in range(z.size):
            zk = m[c, 0] + s0 * z[k]
            if abs(zk) >= R:
                continue
            shared = _earlier_node(z, k)  # the two z rules share the node 0: one circle
            if shared >= 0:
                g, g_err = circle[shared, 0], circle[shared, 1]
            else:
                rho = math.sqrt(R * R - zk * zk)
                g, g_err = _circle_integral(R, zk, rho, z[k] * z[k], q_floor, lam, m, mv, Q1,
                                            Q2, log_n12, ps_edges[c], cache, x, w, c, edges,
                                            pieces, rng, scratch, target[c])  # fmt: skip
            circle[k, 0], circle[k, 1] = g, g_err
            hi += wz_hi[k] * g
            lo_z += wz_lo[k] * g
            err_psi += wz_hi[k] * g_err
        out[c, 0] = hi
        out[c, 1] = lo_z
        out[c, 2] = err_psi


def band_rate(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, gap2: np.ndarray, ps_edges: np.ndarray, z: np.ndarray, wz_hi: np.ndarray,
    wz_lo: np.ndarray, x: np.ndarray, w: np.ndarray, psi_target: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """(N, 3): the band rule's rate (the z rule wz_hi), the same with the lower z rule wz_lo
    (nodes z: both rules' standard-normal nodes, each weight 0 on the other's), and the psi
    rule's error estimate (``_extrapolated_error``) summed alike; ps_edges (N, E) psi split
    points over one turn, x (K,) and w (3, K) the nested Clenshaw-Curtis rules on [0, 1]
    (n = 6, 3, 2 intervals); ``psi_target`` (N,): the relative error estimate per circle the
    halvings of its pieces aim at (inf: none)."""
    out = np.empty((r.size, 3))
    c = contiguous
    _band(c(lam), c(m), c(mv), c(Q1), c(Q2), c(r), c(gap2), c(ps_edges), c(z), c(wz_hi),
          c(wz_lo), c(x), c(w), c(psi_target), out)  # fmt: skip
    return out
