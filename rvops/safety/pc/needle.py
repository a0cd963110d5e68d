"""The needle branch of ``pc_sphere``: cases with sigma_2 < 0.1 R and sigma_3 > 0 that are not
small round or far-tail blobs (``sphere`` routes).

The LONG axis x1 is in closed form (D1(h) = P(|x1| <= h): smooth for needles, exact
whatever its shape); the (x2, x3) blob is integrated in a plane frame (u, v) rotated so that v
points at the blob centre. Outer level: first by Gauss-Hermite with an embedded check
(``needle_hermite``; smooth unless the chord end crosses the conditional mean within the
blob), else split pieces (``needle_split``): +-10 sigma, split at the mean, +-3 sigma and
where the chord end crosses the conditional mean of v. Inner level over the chord clipped to
+-10 sigma, split at the conditional mean +-3 sigma and in the tail, clustered at chord ends.
"""

from __future__ import annotations

import numpy as np

from rvops.safety.pc.hermite import HERMITE_ABS_AGREEMENT, HERMITE_AGREEMENT, HERMITE_RULES
from rvops.safety.pc.kernels import needle_outer_hermite
from rvops.safety.pc.quadrature import (
    END_DISC_EDGE,
    END_PLAIN,
    gauss_pdf,
    interval_mass,
    piece_rules,
    quadratic_roots,
    rule_on_pieces,
)

# Gauss-Legendre orders per piece, outer (u) and inner (v) levels.
NEEDLE_OUTER_NODES, NEEDLE_INNER_NODES = 16, 16
# Window half-width in sigmas (dropped Gaussian mass < 2e-23 relative) and bulk cuts.
NEEDLE_CLIP_SIGMAS = 10.0
NEEDLE_BULK_SIGMAS = 3.0
# Pieces +-this many layer widths around each outer switch point.
NEEDLE_LAYER_WIDTHS = 4.0
# Inner cuts at these multiples of the tail decay length before the chord end.
NEEDLE_TAIL_CUTS = (0.5, 2.0, 8.0, 32.0)
_NEEDLE_OUTER_RULES = piece_rules(NEEDLE_OUTER_NODES)
_NEEDLE_INNER_RULES = piece_rules(NEEDLE_INNER_NODES)


def _window_edges(
    lo: np.ndarray, hi: np.ndarray, chord: np.ndarray, cuts: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Edges [lo, sorted cuts clipped to [lo, hi], hi] and their clustering powers: 2 where an
    edge is a chord end (|edge| = chord: sqrt behaviour there becomes analytic), else 1."""
    cuts = np.sort(np.clip(cuts, lo[..., None], hi[..., None]), axis=-1)
    edges = np.concatenate([lo[..., None], cuts, hi[..., None]], axis=-1)
    at_end = np.abs(np.abs(edges) - chord[..., None]) <= 1e-12 * chord[..., None]
    return edges, np.where(at_end, END_DISC_EDGE, END_PLAIN)


def needle_frame(
    m: np.ndarray, lam: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Long axis (s1, m1) and the (u, v) plane of a needle: u ~ N(mu_u, su^2),
    v | u ~ N(mv0 + k (u - mu_u), sv^2), with v along the plane mean (mean (0, rho0)) and u
    across it (mu_u = 0)."""
    s1, m1 = np.sqrt(lam[..., 2]), m[..., 2]
    l2, l3, p2, p3 = lam[..., 1], lam[..., 0], m[..., 1], m[..., 0]
    rho0 = np.hypot(p2, p3)
    safe = np.where(rho0 > 0, rho0, 1.0)
    cth, sth = np.where(rho0 > 0, p2 / safe, 0.0), np.where(rho0 > 0, p3 / safe, 1.0)
    # u = -sth x2 + cth x3, v = cth x2 + sth x3 (v along the plane mean).
    a = sth * sth * l2 + cth * cth * l3
    c = sth * cth * (l3 - l2)
    return s1, m1, np.zeros_like(rho0), rho0, c / a, np.sqrt(l2 * l3 / a), np.sqrt(a)


def needle_inner(
    u: np.ndarray,
    r: np.ndarray,
    s1: np.ndarray,
    m1: np.ndarray,
    mu_u: np.ndarray,
    mv0: np.ndarray,
    k: np.ndarray,
    sv: np.ndarray,
) -> np.ndarray:
    """int dv p(v | u) D1(sqrt(r^2 - u^2 - v^2)) at outer nodes u (..., Q): the chord
    |v| <= sqrt(r^2 - u^2) clipped to +-10 conditional sigmas, split at the conditional mean
    +-3 sigma, clustered at chord ends."""
    ex = (...,) + (None,)
    chord = np.sqrt(np.maximum(r[ex] ** 2 - u * u, 0.0))
    mv = mv0[ex] + k[ex] * (u - mu_u[ex])
    sve = np.broadcast_to(sv[ex], u.shape)
    vlo = np.maximum(-chord, mv - NEEDLE_CLIP_SIGMAS * sve)
    vhi = np.maximum(np.minimum(chord, mv + NEEDLE_CLIP_SIGMAS * sve), vlo)
    bulk = NEEDLE_BULK_SIGMAS * sve
    # Where the chord end lies in the conditional tail (mv > chord), the integrand decays from
    # the end over l = sv^2 / (mv - chord): geometric cuts at chord - (0.5, 2, 8, 32) l keep each
    # piece within a few e-folds (the mass there is all of the inner integral).
    ell = sve * sve / np.maximum(mv - chord, sve)
    tail = [chord - f * ell for f in NEEDLE_TAIL_CUTS]
    v_edges, v_powers = _window_edges(
        vlo, vhi, chord, np.stack([mv - bulk, mv, mv + bulk, *tail], -1)
    )
    v, wv = rule_on_pieces(v_edges, v_powers, _NEEDLE_INNER_RULES)
    h = np.sqrt(np.maximum(chord[..., None] ** 2 - v * v, 0.0))
    d1 = interval_mass(m1[ex][..., None], s1[ex][..., None], h)
    return np.sum(wv * gauss_pdf(v, mv[..., None], sve[..., None]) * d1, axis=-1)


def needle_split(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> np.ndarray:
    """P(|x| <= r) for a needle (principal axes; l1 >= R^2/9, l2, l3 < (0.1 R)^2, l3 > 0):

        P = int du p(u) int dv p(v | u) D1(sqrt(r^2 - u^2 - v^2)),  D1(h) = P(|x1| <= h),

    with the long axis x1 in closed form (D1 smooth on the scale sigma_1 >~ R) and (u, v) the
    (x2, x3) plane rotated so that v points at the plane mean (``needle_frame``); inner rule
    in ``needle_inner``. Outer: +-10 sigma window, split at the mean, +-3 sigma and at the two
    points where the chord end crosses the conditional mean (where the inner mass switches
    on; the "outer switch" of ``cartesian``), +-4 layer widths."""
    s1, m1, mu_u, mv0, k, sv, su = needle_frame(m, lam)
    lo = np.maximum(-r, mu_u - NEEDLE_CLIP_SIGMAS * su)
    hi = np.minimum(r, mu_u + NEEDLE_CLIP_SIGMAS * su)
    # chord end meets the conditional mean: r^2 - (w + mu_u)^2 = (mv0 + k w)^2, w = u - mu_u
    rt_lo, rt_hi, has = quadratic_roots(1.0 + k * k, mu_u + mv0 * k, mu_u**2 + mv0**2 - r * r)
    cuts = [mu_u, mu_u - NEEDLE_BULK_SIGMAS * su, mu_u + NEEDLE_BULK_SIGMAS * su]
    for w in (rt_lo, rt_hi):
        root = mu_u + w
        with np.errstate(divide="ignore", invalid="ignore"):
            chord = np.sqrt(np.maximum(r * r - root * root, 0.0))
            width = np.nan_to_num(sv / np.abs(-root / chord - k), nan=0.0, posinf=0.0)
        root = np.where(has, root, mu_u)
        width = np.where(has, NEEDLE_LAYER_WIDTHS * width, 0.0)
        cuts += [root, root - width, root + width]
    edges, powers = _window_edges(lo, hi, r, np.stack(cuts, axis=-1))
    u, wu = rule_on_pieces(edges, powers, _NEEDLE_OUTER_RULES)
    wu = wu * gauss_pdf(u, mu_u[..., None], su[..., None])
    return np.sum(wu * needle_inner(u, r, s1, m1, mu_u, mv0, k, sv), axis=-1)


def needle_hermite(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P, accepted): the needle integral with the OUTER (across-the-mean) level by
    Gauss-Hermite instead of split pieces (the inner stays ``needle_inner``). The outer
    integrand is smooth where the chord end c(u) = sqrt(r^2 - u^2) and the conditional mean
    rho0 + k u do not cross within the blob (small k: principal axes of the blob roughly
    along and across the mean), which covers blobs straddling the silhouette circle, the
    cases the transverse Hermite branch rejects. Accepted where orders 8 and 12 agree to
    HERMITE_AGREEMENT relative; P is the order-12 value. Compiled
    (``kernels.needle_outer_hermite``: the same inner rule as ``needle_inner``)."""
    coarse, fine = needle_outer_hermite(
        needle_frame(m, lam), r, HERMITE_RULES, _NEEDLE_INNER_RULES,
        NEEDLE_CLIP_SIGMAS, NEEDLE_BULK_SIGMAS, NEEDLE_TAIL_CUTS,
    )  # fmt: skip
    ok = np.abs(fine - coarse) <= HERMITE_AGREEMENT * fine + HERMITE_ABS_AGREEMENT
    return fine, ok


def needle_pc(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Needle branch: the outer level by Gauss-Hermite where its check accepts, else split."""
    if len(r) == 0:
        return np.zeros(0)
    p, accepted = needle_hermite(m, lam, r)
    rest = ~accepted
    if rest.any():
        p[rest] = needle_split(m[rest], lam[rest], r[rest])
    return p
