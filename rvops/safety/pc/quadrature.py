"""What every quadrature branch of ``pc_sphere`` shares: tail-accurate Gaussian interval masses,
the covariance's principal frame, Gauss-Legendre rules clustered at piece ends (through the
incomplete-beta map) and chunked evaluation that bounds the nodes held in memory."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.special import beta, betainc, erfc, ndtr

# Cases evaluated together in pc_sphere (memory: ~PC_CHUNK * 9000 nodes * ~20 temporaries).
PC_CHUNK = 16
# End-point clustering powers: 1 = none (clip ends, the mode), 2 = disc edge and outer switch
# (sqrt(x - a) behaviour becomes analytic), 4 = inner switch (boundary layer of D; even, so a
# switch merged with a disc edge keeps the sqrt analytic).
END_PLAIN, END_DISC_EDGE, END_OUTER_SWITCH, END_INNER_SWITCH = 1, 2, 2, 4
_MAX_POWER = 4

_SQRT2 = np.sqrt(2.0)
_SQRT2PI = np.sqrt(2.0 * np.pi)


def piece_rules(n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """GL nodes/weights on (0, 1) mapped through x = I_s(p, q) (regularised incomplete beta),
    whose Jacobian ~ s^(p-1) at 0 and (1-s)^(q-1) at 1; tables indexed [p-1, q-1, node]."""
    s, w = np.polynomial.legendre.leggauss(n_nodes)
    s, w = 0.5 * (s + 1.0), 0.5 * w
    g = np.empty((_MAX_POWER, _MAX_POWER, n_nodes))
    wg = np.empty((_MAX_POWER, _MAX_POWER, n_nodes))
    for p in range(1, _MAX_POWER + 1):
        for q in range(1, _MAX_POWER + 1):
            g[p - 1, q - 1] = betainc(p, q, s)
            wg[p - 1, q - 1] = w * s ** (p - 1) * (1.0 - s) ** (q - 1) / beta(p, q)
    return g, wg


def upper_tail(x: np.ndarray) -> np.ndarray:
    """Q(x) = P(Z > x), relative-accurate for large positive x."""
    return 0.5 * erfc(x / _SQRT2)


def interval_mass(m: np.ndarray, s: np.ndarray, h: np.ndarray) -> np.ndarray:
    """P(|X| <= h) for X ~ N(m, s^2), accurate in the tails; s = 0 gives the indicator."""
    m = np.abs(m)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = (m - h) / s
        b = (m + h) / s
    qa, qb = upper_tail(np.abs(a)), upper_tail(b)
    # a >= 0: both ends on the same side of the mean, a difference of two small tails;
    # a < 0: the interval covers the mean, 1 minus two tails.
    out = np.where(a >= 0.0, qa - qb, 1.0 - qa - qb)
    point_mass = (m <= h).astype(float)
    return np.where(s > 0.0, np.where(h > 0.0, out, 0.0), point_mass)


def standard_normal_mass(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Standard normal mass of [lo, hi], computed on the side of the far tail (no cancellation)."""
    # lo > 0: ndtr(-lo) - ndtr(-hi) (both in the upper tail), else ndtr(hi) - ndtr(lo): the
    # same two ndtr per interval, written once with the sign s
    s = np.where(lo > 0.0, -1.0, 1.0)
    return s * (ndtr(s * hi) - ndtr(s * lo))


def gauss_pdf(x: np.ndarray, m: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Normal density N(m, s^2) at x; 0 where s = 0 (the point mass is handled by the caller)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        z = (x - m) / s
        return np.where(s > 0, np.exp(-0.5 * z * z) / (s * _SQRT2PI), 0.0)


def quadratic_roots(
    a2: np.ndarray, a1: np.ndarray, a0: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Real roots of a2 x^2 + 2 a1 x + a0 = 0 (a2 > 0), sorted, and whether they exist."""
    disc = a1 * a1 - a2 * a0
    has = disc > 0
    sq = np.sqrt(np.maximum(disc, 0.0))
    # Stable form: q = -(a1 + sign(a1) sq); roots q / a2 and a0 / q.
    q = -(a1 + np.copysign(sq, a1))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = q / a2
        r2 = np.where(q != 0, a0 / q, -r1)
    return np.minimum(r1, r2), np.maximum(r1, r2), has


def principal(mean: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal-frame mean and eigenvalues (clipped at 0)."""
    lam, vec = np.linalg.eigh(cov)
    return principal_from(mean, lam, vec)


def principal_from(
    mean: np.ndarray, lam: np.ndarray, vec: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``principal`` from the covariance's eigendecomposition (lam, vec = np.linalg.eigh)."""
    m = np.einsum("...ji,...j->...i", vec, mean)
    return m, np.maximum(lam, 0.0)


def nonempty_pieces(length: np.ndarray, *arrays: np.ndarray) -> list[np.ndarray]:
    """``length`` and ``arrays`` (..., K) with each row's non-empty pieces (length > 0) first,
    cut to as many pieces as the fullest row has (the rest add nothing to a sum)."""
    order = np.argsort(length <= 0, axis=-1, kind="stable")
    keep = max(int(np.max(np.sum(length > 0, axis=-1), initial=1)), 1)
    order = order[..., :keep]
    return [np.take_along_axis(a, order, -1) for a in (length, *arrays)]


def rule_on_pieces(
    edges: np.ndarray, powers: np.ndarray, rules: tuple[np.ndarray, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """Nodes/weights over sorted edges (..., K+1), clustered at each edge with its power
    (``piece_rules`` tables), flattened over pieces x nodes; empty pieces are dropped."""
    g_tab, w_tab = rules
    length, start, p_left, p_right = nonempty_pieces(
        np.diff(edges, axis=-1), edges[..., :-1], powers[..., :-1], powers[..., 1:]
    )
    g = g_tab[p_left - 1, p_right - 1]
    w = w_tab[p_left - 1, p_right - 1]
    x = start[..., None] + length[..., None] * g
    shape = x.shape[:-2] + (x.shape[-2] * x.shape[-1],)
    return x.reshape(shape), (length[..., None] * w).reshape(shape)


def chunked(
    fn: Callable[[np.ndarray, np.ndarray, np.ndarray], np.ndarray],
    m: np.ndarray,
    lam: np.ndarray,
    r: np.ndarray,
) -> np.ndarray:
    """fn over PC_CHUNK-sized slices (bounds the nodes held in memory)."""
    return np.concatenate(
        [np.zeros(0)]
        + [
            fn(m[i : i + PC_CHUNK], lam[i : i + PC_CHUNK], r[i : i + PC_CHUNK])
            for i in range(0, len(r), PC_CHUNK)
        ]
    )
