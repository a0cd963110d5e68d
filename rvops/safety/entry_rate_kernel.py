"""Compiled sums of ``entry_rate``: the sphere-surface integrand of Hall's collision rate.

One loop per case over the quadrature nodes (numba): at each surface point R u the Gaussian
position density times nu(u) = E[(-u.v)^+ | r = R u] (Coppola 2012a eq. 31, 36, 37; CARA
``Pc3D_Hall.m``, ``Ncdot_integrand``). Parameters are in the principal frame of the position
covariance (see ``entry_rate.principal_blocks``); the split rule's frame is permuted so that
its pole is axis 0, u = (cos theta, sin theta cos psi, sin theta sin psi).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from rvops.safety.jit import EXP_ZERO_BELOW, contiguous, helper, inlined_helper

_INV_SQRT2 = 1.0 / math.sqrt(2.0)
_INV_SQRT2PI = 1.0 / math.sqrt(2.0 * math.pi)
_KINK_SAMPLES = 12  # samples over the live theta range to bracket the roots of m(theta) = 0
_KINK_ITERATIONS = 12  # Illinois steps: superlinear, to ~1e-12 of the bracket in ~6-8
_KINK_LAYER = 3.0  # extra theta splits at the kink +- this many boundary-layer widths
MAX_EDGES = 64
# Pieces whose Mahalanobis lower bound exceeds the case's surface gap^2 by more than this are
# skipped: their density is < exp(-Q_SKIP / 2) ~ 3e-17 of the peak on the sphere.
Q_SKIP = 76.0
# k above which inward_speed uses the continued fraction: below it the direct form loses only
# ~log10(k^2) digits (< 1e-13 relative at k = 8), above it more, and all where exp(-k^2 / 2)
# is subnormal. From k = 8 on, 9 + 600 / k^2 terms are exact to rounding (2.6e-16 relative
# against 400 terms on k in [8, 60]); fewer terms where fewer do, as most calls are there.
_CF_FROM = 8.0


@helper
def _mills_tail(k: float) -> float:
    """c / (k + c) of ``inward_speed``'s continued fraction (k > _CF_FROM)."""
    c = 0.0
    for n in range(9 + int(600.0 / (k * k)), 0, -1):
        c = n / (k + c)
    return c / (k + c)


@helper
def inward_speed(mean: float, var: float) -> float:
    """E[(-X)^+] for X ~ N(mean, var): s [phi(k) - k Phi(-k)], k = mean / s (Coppola eq. 37).

    For k > _CF_FROM the bracket cancels; with the Mills ratio's continued fraction Phi(-k) /
    phi(k) = 1 / (k + c), c = 1 / (k + 2 / (k + 3 / (k + ...))) (Laplace; Abramowitz & Stegun
    26.2.14), it is phi(k) c / (k + c) without cancellation."""
    if not var > 0.0:
        return max(-mean, 0.0)  # Coppola eq. 39, the s -> 0 limit
    s = math.sqrt(var)
    k = mean / s
    if k > _CF_FROM:
        log_tail = -0.5 * k * k
        if log_tail < EXP_ZERO_BELOW:
            return 0.0
        tail = math.exp(log_tail)
        return s * _INV_SQRT2PI * tail * _mills_tail(k) if tail > 0.0 else 0.0
    if k < -40.0:  # phi(k) underflows and Phi(-k) = 1 in double (k may be -inf)
        return -mean
    return s * (_INV_SQRT2PI * math.exp(-0.5 * k * k) - 0.5 * k * math.erfc(k * _INV_SQRT2))


@helper
def radial_moments(
    u0: float, u1: float, u2: float, d0: float, d1: float, d2: float,
    mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray, c: int,
) -> tuple[float, float]:  # fmt: skip
    """Conditional mean and variance of u.v at r = m + d (case c)."""
    u = (u0, u1, u2)
    dd = (d0, d1, d2)
    mean = 0.0
    var = 0.0
    for i in range(3):
        vi = mv[c, i]
        for j in range(3):
            vi += Q1[c, i, j] * dd[j]
            var += u[i] * Q2[c, i, j] * u[j]
        mean += u[i] * vi
    return mean, var


@numba.njit(cache=True, error_model="numpy")
def _hermite(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, z: np.ndarray, w: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    for c in range(r.size):
        R = r[c]
        s1 = math.sqrt(lam[c, 1])
        s2 = math.sqrt(lam[c, 2])
        norm0 = 1.0 / math.sqrt(2.0 * math.pi * lam[c, 0])
        total = 0.0
        for i in range(z.size):
            x1 = m[c, 1] + s1 * z[i]
            row = 0.0
            for j in range(z.size):
                x2 = m[c, 2] + s2 * z[j]
                h2 = R * R - x1 * x1 - x2 * x2
                if h2 <= 0.0:
                    continue
                h = math.sqrt(h2)
                g = 0.0
                for sign in (1.0, -1.0):
                    x0 = sign * h
                    dx0 = x0 - m[c, 0]
                    log_p = -0.5 * (dx0 * dx0) / lam[c, 0]
                    if log_p < EXP_ZERO_BELOW:  # p0 = 0: the term adds 0
                        continue
                    p0 = norm0 * math.exp(log_p)
                    mean, var = radial_moments(x0 / R, x1 / R, x2 / R, x0 - m[c, 0], x1 - m[c, 1],
                                        x2 - m[c, 2], mv, Q1, Q2, c)  # fmt: skip
                    g += p0 * inward_speed(mean, var)
                row += w[j] * g * R / h
            total += w[i] * row
        out[c] = total


def hermite_rate(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, z: np.ndarray, w: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """E over (x1, x2) of [1_disc (R/h) sum_+- p0(+-h) nu] by the tensor rule (z, w), (N,)."""
    out = np.empty(r.size)
    c = contiguous
    _hermite(c(lam), c(m), c(mv), c(Q1), c(Q2), c(r), c(z), c(w), out)
    return out


@helper
def _hemisphere_point(
    R: float, sign: float, d1: float, d2: float, lam: np.ndarray, m: np.ndarray,
    mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray, c: int,
) -> tuple[float, float, float]:  # fmt: skip
    """(mean, variance of u.v, log of the weight (R / h) p0) at the transverse blob's point
    (m1 + d1 s1, m2 + d2 s2) on the hemisphere x0 = sign h (case c)."""
    x1 = m[c, 1] + d1 * math.sqrt(lam[c, 1])
    x2 = m[c, 2] + d2 * math.sqrt(lam[c, 2])
    h = math.sqrt(max(R * R - x1 * x1 - x2 * x2, 1e-300))
    dx0 = sign * h - m[c, 0]
    log_w = math.log(R / h) - 0.5 * (dx0 * dx0 / lam[c, 0] + math.log(2.0 * math.pi * lam[c, 0]))
    mean, var = radial_moments(sign * h / R, x1 / R, x2 / R, dx0, x1 - m[c, 1], x2 - m[c, 2],
                               mv, Q1, Q2, c)  # fmt: skip
    return mean, var, log_w


@helper
def _root_secant(
    R: float, sign: float, mean: float, g0: float, g1: float, lam: np.ndarray,
    m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray, c: int,
) -> float:  # fmt: skip
    """The factor (>= 1) on the secant gradient g that makes the linear model vanish where
    the parabola through m at -1, 0, +1 sigma along g (towards the kink) does, if nearer."""
    norm = math.hypot(g0, g1)
    if not norm > 0.0:
        return 1.0
    e1, e2 = -math.copysign(1.0, mean) * g0 / norm, -math.copysign(1.0, mean) * g1 / norm
    mp, _, _ = _hemisphere_point(R, sign, e1, e2, lam, m, mv, Q1, Q2, c)
    mm, _, _ = _hemisphere_point(R, sign, -e1, -e2, lam, m, mv, Q1, Q2, c)
    slope, curv = -math.copysign(1.0, mean) * 0.5 * (mp - mm), (mp + mm - 2.0 * mean)
    # along t: |m(t)| = |mean| - slope t - a t^2, slope > 0 towards the kink
    a = -0.5 * curv * math.copysign(1.0, mean)
    disc = slope * slope + 4.0 * a * abs(mean)
    if a <= 0.0 or slope <= 0.0:  # straight or bending away: the linear root is the nearer
        return 1.0
    root = (math.sqrt(disc) - slope) / (2.0 * a)  # the positive root
    return max(1.0, abs(mean) / (root * norm)) if root > 0.0 else 1.0


@numba.njit(cache=True, error_model="numpy")
def _kink_content(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    for c in range(r.size):
        total = 0.0
        for sign in (1.0, -1.0):
            mean, var, log_w = _hemisphere_point(r[c], sign, 0.0, 0.0, lam, m, mv, Q1, Q2, c)
            mp, _, wp = _hemisphere_point(r[c], sign, 1.0, 0.0, lam, m, mv, Q1, Q2, c)
            mm, _, wm = _hemisphere_point(r[c], sign, -1.0, 0.0, lam, m, mv, Q1, Q2, c)
            g0, b0 = 0.5 * (mp - mm), 0.5 * (wp - wm)
            mp, _, wp = _hemisphere_point(r[c], sign, 0.0, 1.0, lam, m, mv, Q1, Q2, c)
            mm, _, wm = _hemisphere_point(r[c], sign, 0.0, -1.0, lam, m, mv, Q1, Q2, c)
            g1, b1 = 0.5 * (mp - mm), 0.5 * (wp - wm)
            scale = _root_secant(r[c], sign, mean, g0, g1, lam, m, mv, Q1, Q2, c)
            g2 = scale * scale * (g0 * g0 + g1 * g1)
            if g2 > var:  # the kink is narrower (s / |G| sigmas) than the blob
                shift = mean + scale * (g0 * b0 + g1 * b1)
                b2 = b0 * b0 + b1 * b1
                total += math.exp(log_w + 0.5 * b2) * inward_speed(abs(shift), var + g2)
        out[c] = total


def kink_content(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """(N,) the part of the transverse rule's integrand beyond nu's kink, which its
    polynomial nodes cannot see, per hemisphere where the kink is sharp on the blob's scale.

    Over the blob (x1, x2) = m + (s1 z1, s2 z2), z ~ N(0, I), the mean radial speed is
    linearised, m(z) = m_c + G.z, and the weight (R / h) p0 log-linearised, w_c exp(b.z), by
    secants over +-1 sigma (G scaled up so that m vanishes where the parabola through m at
    -1, 0, +1 sigma along G does, where that is nearer: ``_root_secant``). Where |G| > s (the kink's width s / |G| below one sigma) nu is
    the smooth branch (0 or -m) plus the far side of the kink, nu(|m|); under the model
    E[w nu(|m|)] = w_c exp(|b|^2 / 2) nu(|m_c + G.b|, s^2 + |G|^2) exactly (the Gaussian
    shifted by b; nu averaged over N(m, |G|^2) is nu with the variances added). Where
    |G| <= s, nu varies on the blob's scale or slower and the rule's orders converge
    together (their difference is the estimate)."""
    out = np.empty(r.size)
    c = contiguous
    _kink_content(c(lam), c(m), c(mv), c(Q1), c(Q2), c(r), out)
    return out


@inlined_helper
def _surface(
    R: float, ct: float, st: float, cp: float, sp: float, lam: np.ndarray, m: np.ndarray,
    mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray, log_z: np.ndarray, c: int,
) -> float:  # fmt: skip
    """R^2 sin(theta) N3(R u) nu(u), u = (ct, st cp, st sp)."""
    u1 = st * cp
    u2 = st * sp
    d0 = R * ct - m[c, 0]
    d1 = R * u1 - m[c, 1]
    d2 = R * u2 - m[c, 2]
    q = d0 * d0 / lam[c, 0] + d1 * d1 / lam[c, 1] + d2 * d2 / lam[c, 2]
    log_dens = -0.5 * q - log_z[c]
    if log_dens < EXP_ZERO_BELOW:
        return 0.0
    dens = math.exp(log_dens)
    if dens == 0.0:
        return 0.0
    mean, var = radial_moments(ct, u1, u2, d0, d1, d2, mv, Q1, Q2, c)
    return R * R * st * dens * inward_speed(mean, var)


@helper
def radial_on_circle(
    R: float, t: float, o: tuple[float, float, float], p: tuple[float, float, float],
    q: tuple[float, float, float], mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    m: np.ndarray, c: int,
) -> tuple[float, float]:  # fmt: skip
    """``radial_moments`` at u = o + p cos t + q sin t on the sphere (a circle of it)."""
    return radial_at(R, math.cos(t), math.sin(t), o, p, q, mv, Q1, Q2, m, c)


@helper
def radial_at(
    R: float, ct: float, st: float, o: tuple[float, float, float], p: tuple[float, float, float],
    q: tuple[float, float, float], mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    m: np.ndarray, c: int,
) -> tuple[float, float]:  # fmt: skip
    """``radial_on_circle`` at the angle whose cosine and sine are ct, st."""
    u0 = o[0] + p[0] * ct + q[0] * st
    u1 = o[1] + p[1] * ct + q[1] * st
    u2 = o[2] + p[2] * ct + q[2] * st
    return radial_moments(u0, u1, u2, R * u0 - m[c, 0], R * u1 - m[c, 1], R * u2 - m[c, 2],
                          mv, Q1, Q2, c)  # fmt: skip


@helper
def min_sq(lo: float, hi: float, target: float) -> float:
    """min over x in [lo, hi] of (x - target)^2."""
    if target < lo:
        return (lo - target) * (lo - target)
    if target > hi:
        return (target - hi) * (target - hi)
    return 0.0


@helper
def _piece_qmin(
    R: float, ta: float, tb: float, ca: float, cb: float, sa: float, sb: float,
    cp: float, sp: float, lam: np.ndarray, m: np.ndarray, c: int,
) -> float:  # fmt: skip
    """A lower bound on the Mahalanobis q over theta in [ta, tb] (cos, sin at the ends given)."""
    s_lo = min(sa, sb)
    s_hi = 1.0 if ta <= 0.5 * math.pi <= tb else max(sa, sb)
    q = min_sq(R * cb, R * ca, m[c, 0]) / lam[c, 0]
    a1, b1 = R * s_lo * cp, R * s_hi * cp
    q += min_sq(min(a1, b1), max(a1, b1), m[c, 1]) / lam[c, 1]
    a2, b2 = R * s_lo * sp, R * s_hi * sp
    q += min_sq(min(a2, b2), max(a2, b2), m[c, 2]) / lam[c, 2]
    return q


@helper
def _illinois(
    R: float, o: tuple[float, float, float], p: tuple[float, float, float],
    q: tuple[float, float, float], mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    m: np.ndarray, c: int, a: float, b: float, fa: float, fb: float,
) -> float:  # fmt: skip
    """The root of m(t) (``radial_on_circle``) in [a, b] (fa, fb of opposite signs): regula falsi with the
    Illinois modification (Dowell & Jarratt 1971), stopped at 1e-12 of the bracket."""
    tol = 1e-12 * (b - a)
    side = 0
    for _ in range(_KINK_ITERATIONS):
        x = b - fb * (b - a) / (fb - fa) if fb != fa else 0.5 * (a + b)
        fx, _ = radial_on_circle(R, x, o, p, q, mv, Q1, Q2, m, c)
        if (fx < 0.0) == (fb < 0.0):
            b, fb = x, fx
            if side == -1:
                fa *= 0.5
            side = -1
        else:
            a, fa = x, fx
            if side == 1:
                fb *= 0.5
            side = 1
        if abs(b - a) <= tol or fx == 0.0:
            return x
    return 0.5 * (a + b)


@helper
def node_trig_at(a: float, width: float, x: np.ndarray, out: np.ndarray) -> np.ndarray:
    """out (K, 2) = the cosines and sines of the nodes a + width x; returns out."""
    for k in range(x.size):
        t = a + width * x[k]
        out[k, 0], out[k, 1] = math.cos(t), math.sin(t)
    return out


@helper
def sample_trig(t_lo: float, t_hi: float, out: np.ndarray) -> None:
    """out (S + 1, 2) = the cosines and sines of ``kink_edges``' samples t_lo + k (t_hi -
    t_lo) / S, k = 0..S."""
    samples = out.shape[0] - 1
    step = (t_hi - t_lo) / samples
    for k in range(samples + 1):
        t = t_lo if k == 0 else t_lo + k * step
        out[k, 0], out[k, 1] = math.cos(t), math.sin(t)


@helper
def kink_edges(
    R: float, o: tuple[float, float, float], p: tuple[float, float, float],
    q: tuple[float, float, float], mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    m: np.ndarray, c: int, t_lo: float, t_hi: float, trig: np.ndarray, edges: np.ndarray,
    n: int,
) -> int:  # fmt: skip
    """Append to edges[:n] the roots of m(t) (``radial_on_circle``) in [t_lo, t_hi], bracketed
    by S steps (trig (S + 1, 2): ``sample_trig`` of them), and their boundary layers' bounds;
    returns the new count. Callers pass the count through int(): a literal argument compiles
    a specialisation of its own."""
    samples = trig.shape[0] - 1
    step = (t_hi - t_lo) / samples
    prev, _ = radial_at(R, trig[0, 0], trig[0, 1], o, p, q, mv, Q1, Q2, m, c)
    for k in range(1, samples + 1):
        cur, _ = radial_at(R, trig[k, 0], trig[k, 1], o, p, q, mv, Q1, Q2, m, c)
        if (prev < 0.0) != (cur < 0.0) and n + 3 <= MAX_EDGES:
            th = t_lo + k * step
            n = root_edges(R, o, p, q, mv, Q1, Q2, m, c, th, step, prev, cur, t_lo, t_hi, edges, n)
        prev = cur
    return n


@helper
def root_edges(
    R: float, o: tuple[float, float, float], p: tuple[float, float, float],
    q: tuple[float, float, float], mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    m: np.ndarray, c: int, th: float, step: float, prev: float, cur: float, t_lo: float,
    t_hi: float, edges: np.ndarray, n: int,
) -> int:  # fmt: skip
    """Append to edges[:n] the root of m(t) in [th - step, th] (m there: prev, cur, of
    opposite signs) and its boundary layer's bounds, clipped to [t_lo, t_hi]; returns n + 3."""
    root = _illinois(R, o, p, q, mv, Q1, Q2, m, c, th - step, th, prev, cur)
    _, var = radial_on_circle(R, root, o, p, q, mv, Q1, Q2, m, c)
    slope = abs(cur - prev) / step
    layer = _KINK_LAYER * math.sqrt(max(var, 0.0)) / slope if slope > 0.0 else 0.0
    edges[n] = root
    edges[n + 1] = min(max(root - layer, t_lo), t_hi)
    edges[n + 2] = min(max(root + layer, t_lo), t_hi)
    return n + 3


@helper
def sort_edges(edges: np.ndarray, n: int) -> None:
    for i in range(1, n):  # insertion sort (n <= MAX_EDGES, mostly sorted)
        key = edges[i]
        j = i - 1
        while j >= 0 and edges[j] > key:
            edges[j + 1] = edges[j]
            j -= 1
        edges[j + 1] = key


@helper
def _theta_integral(
    R: float, ps: float, lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray,
    Q2: np.ndarray, log_z: np.ndarray, th: np.ndarray, cth: np.ndarray, sth: np.ndarray,
    node_trig: np.ndarray, kink_trig: np.ndarray, kink_range: np.ndarray, q_floor: float,
    x: np.ndarray, w_hi: np.ndarray, w_lo: np.ndarray, c: int, edges: np.ndarray,
) -> tuple[float, float]:  # fmt: skip
    """(hi, lo) int over theta at fixed psi by the nested rule (x, w_hi, w_lo) on pieces split
    at the density features th (cos cth, sin sth; node_trig (n_th - 1, K, 2): the cosines and
    sines of the nodes of [th_j, th_j+1], the same at every psi) and at the kink of nu (its
    samples' ``sample_trig`` kept in kink_trig for the theta range kink_range (2,), often
    the same at the next psi); pieces with a negligible density bound (``Q_SKIP``) are
    skipped."""
    cp = math.cos(ps)
    sp = math.sin(ps)
    n = th.size
    t_lo, t_hi = math.pi, 0.0
    for k in range(n - 1):
        if th[k + 1] - th[k] > 1e-15 and _piece_qmin(
            R, th[k], th[k + 1], cth[k], cth[k + 1], sth[k], sth[k + 1], cp, sp, lam, m, c
        ) <= q_floor:  # fmt: skip
            t_lo, t_hi = min(t_lo, th[k]), max(t_hi, th[k + 1])
    if t_hi <= t_lo:
        return 0.0, 0.0
    for k in range(n):
        edges[k] = th[k]
    o, pole = (0.0, 0.0, 0.0), (1.0, 0.0, 0.0)  # u(theta) = pole cos theta + (0, cp, sp) sin theta
    if not (kink_range[0] == t_lo and kink_range[1] == t_hi):
        sample_trig(t_lo, t_hi, kink_trig)
        kink_range[0], kink_range[1] = t_lo, t_hi
    n = kink_edges(R, o, pole, (0.0, cp, sp), mv, Q1, Q2, m, c, t_lo, t_hi, kink_trig, edges, n)
    sort_edges(edges, int(n))
    hi = 0.0
    lo = 0.0
    ca, sa = math.cos(edges[0]), math.sin(edges[0])
    last_t, last_f = -1.0, 0.0  # the previous piece's end node (Clenshaw-Curtis has both ends)
    base = 0  # the last density-feature piece starting at or before the piece
    for p in range(n - 1):
        a = edges[p]
        width = edges[p + 1] - a
        while base < th.size - 2 and th[base + 1] <= a:
            base += 1
        whole = th[base] == a and th[base + 1] == edges[p + 1]  # not split at a kink
        if whole:
            cb, sb = cth[base + 1], sth[base + 1]
        else:
            cb, sb = math.cos(edges[p + 1]), math.sin(edges[p + 1])
        live = (
            width > 1e-15
            and _piece_qmin(R, a, a + width, ca, cb, sa, sb, cp, sp, lam, m, c) <= q_floor
        )
        ca, sa = cb, sb
        if not live:
            continue
        f = 0.0
        for k in range(x.size):
            t = a + width * x[k]
            if k == 0 and t == last_t:
                f = last_f
            else:
                if whole:
                    ct, st = node_trig[base, k, 0], node_trig[base, k, 1]
                else:
                    ct, st = math.cos(t), math.sin(t)
                f = _surface(R, ct, st, cp, sp, lam, m, mv, Q1, Q2, log_z, c)
            hi += width * w_hi[k] * f
            lo += width * w_lo[k] * f
        last_t, last_f = a + width, f
    return hi, lo


@numba.njit(cache=True, error_model="numpy")
def _split(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, log_z: np.ndarray, gap2: np.ndarray, th_edges: np.ndarray,
    ps_edges: np.ndarray, periodic: np.ndarray, x: np.ndarray, w_hi: np.ndarray,
    w_lo: np.ndarray, n_periodic: int, out: np.ndarray,
) -> None:  # fmt: skip
    edges = np.empty(MAX_EDGES)
    n_th = th_edges.shape[1]
    cth = np.empty(n_th)
    sth = np.empty(n_th)
    node_trig = np.empty((n_th - 1, x.size, 2))
    kink_trig = np.empty((_KINK_SAMPLES + 1, 2))
    kink_range = np.full(2, np.nan)
    for c in range(r.size):
        R = r[c]
        q_floor = gap2[c] + Q_SKIP
        th = th_edges[c]
        for k in range(n_th):
            cth[k] = math.cos(th[k])
            sth[k] = math.sin(th[k])
        for j in range(n_th - 1):
            node_trig_at(th[j], th[j + 1] - th[j], x, node_trig[j])
        acc_hi = 0.0
        acc_mid = 0.0  # the fine theta rule on the coarse psi rule's nodes
        acc_lo = 0.0
        if periodic[c]:  # trapezoid on n_periodic nodes, nested with every other one
            step = 2.0 * math.pi / n_periodic
            for k in range(n_periodic):
                f_hi, f_lo = _theta_integral(R, k * step, lam, m, mv, Q1, Q2, log_z, th, cth,
                                             sth, node_trig, kink_trig, kink_range, q_floor, x,
                                             w_hi, w_lo, c, edges)  # fmt: skip
                acc_hi += step * f_hi
                if k % 2 == 0:
                    acc_mid += 2.0 * step * f_hi
                    acc_lo += 2.0 * step * f_lo
        else:
            last_p, last_hi, last_lo = -1e300, 0.0, 0.0  # shared end node of adjacent pieces
            for p in range(ps_edges.shape[1] - 1):
                a = ps_edges[c, p]
                width = ps_edges[c, p + 1] - a
                if width <= 0.0:
                    continue
                f_hi, f_lo = 0.0, 0.0
                for k in range(x.size):
                    psi = a + width * x[k]
                    if k == 0 and psi == last_p:
                        f_hi, f_lo = last_hi, last_lo
                    else:
                        f_hi, f_lo = _theta_integral(R, psi, lam, m, mv, Q1, Q2, log_z, th,
                                                     cth, sth, node_trig, kink_trig, kink_range,
                                                     q_floor, x, w_hi, w_lo, c,
                                                     edges)  # fmt: skip
                    acc_hi += width * w_hi[k] * f_hi
                    acc_mid += width * w_lo[k] * f_hi
                    acc_lo += width * w_lo[k] * f_lo
                last_p, last_hi, last_lo = a + width, f_hi, f_lo
        out[c, 0] = acc_hi
        out[c, 1] = acc_mid
        out[c, 2] = acc_lo


def split_rate(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, log_z: np.ndarray, gap2: np.ndarray, th_edges: np.ndarray,
    ps_edges: np.ndarray, periodic: np.ndarray, x: np.ndarray, w_hi: np.ndarray,
    w_lo: np.ndarray, n_periodic: int,
) -> np.ndarray:  # fmt: skip
    """(N, 3) split product-rule rates: the nested rule (x, w_hi, w_lo) on [0, 1] for every
    theta piece and psi piece, or n_periodic trapezoid nodes in psi (nested with every other
    one); columns: the fine rule in both, the fine theta rule on the coarse psi rule, the
    coarse rule in both."""
    out = np.empty((r.size, 3))
    c = contiguous
    periodic = contiguous(periodic, bool)
    _split(c(lam), c(m), c(mv), c(Q1), c(Q2), c(r), c(log_z), c(gap2), c(th_edges), c(ps_edges),
           periodic, c(x), c(w_hi), c(w_lo), int(n_periodic), out)  # fmt: skip
    return out
