"""The split product rule of ``entry_rate`` (rule 4 of its module docstring, which describes
it): the pole axis, the theta and psi split points and the psi trapezoid's ladder, around the
compiled sum ``entry_rate_kernel.split_rate``; and the nested Clenshaw-Curtis rule it shares
with the band rule.
"""

from __future__ import annotations

import numpy as np

from rvops.safety import entry_rate_kernel as kernel
from rvops.safety.sphere_bounds import surface_dual

POLE_SWITCH = 0.5  # sigma_2 / R above which the pole is the thin axis
# sigma_3 / R at or above which no axis needs to be the pole: it is then the principal axis
# nearest the kink gradient b, and the psi trapezoid starts at the fewest of PERIODIC_LADDER
# (below 0.1 the thin density is not resolved about that pole: 1e-2 relative errors)
BROAD_POLE = 0.1
CC_ORDER = 6  # Clenshaw-Curtis intervals per piece (7 nodes), checked by the nested 4-node rule
PERIODIC_NODES = 64  # psi trapezoid nodes (checked by every other one)
PERIODIC_LADDER = (16, 32, PERIODIC_NODES)  # broad cases: doubled until the rule agrees
SPLIT_AGREEMENT = 1e-3  # relative agreement of a broad case's psi rules to stop doubling
_THETA_SIGMAS = (-5.0, -2.0, 0.0, 2.0, 5.0)
_PSI_WIDTHS = (-6.0, -2.5, -1.0, 0.0, 1.0, 2.5, 6.0)
_PERIODIC_BELOW = 3.0  # blob radius / tangential sigma below which psi is periodic


def surface_peak(
    m: np.ndarray, lam: np.ndarray, radius_m: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The density's peak on |x| = R, approximately: the dual minimiser x_i = m_i / (1 + t
    lam_i) scaled onto the sphere (N, 3), and the curvature diag(1/lam_i + t) (N, 3) of the
    Lagrangian there (u^T diag u is 1 / sigma^2 of the patch along a tangent u; t < 0 when the
    mean is inside, which widens the patch)."""
    _, t = surface_dual(m, lam, radius_m)
    x = m / (1.0 + t[:, None] * lam)
    norm = np.linalg.norm(x, axis=1)
    fallback = np.where(np.linalg.norm(m, axis=1)[:, None] > 0, m, np.array([1.0, 0.0, 0.0]))
    x = np.where(norm[:, None] > 0, x, fallback)
    return x * (radius_m / np.linalg.norm(x, axis=1))[:, None], 1.0 / lam + t[:, None]


def _patch_sigmas(
    peak: np.ndarray, curvature: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The patch's sigmas (N,) along the theta and psi directions at the peak (pole axis 0)."""
    theta = np.arccos(np.clip(peak[:, 0] / r, -1, 1))
    psi = np.arctan2(peak[:, 2], peak[:, 1])
    e_theta = np.stack(
        [-np.sin(theta), np.cos(theta) * np.cos(psi), np.cos(theta) * np.sin(psi)], 1
    )
    e_psi = np.stack([np.zeros_like(psi), -np.sin(psi), np.cos(psi)], 1)
    sig = [
        1.0 / np.sqrt(np.maximum(np.sum(e * e * curvature, 1), 1e-300)) for e in (e_theta, e_psi)
    ]
    return sig[0], sig[1]


def _theta_edges(
    lam_p: np.ndarray, m_p: np.ndarray, r: np.ndarray, compact: np.ndarray, rho0: np.ndarray,
    sig_rho: np.ndarray, peak: np.ndarray, sig_theta: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """theta split points (N, E) sorted in [0, pi] (see the module docstring)."""
    k = np.asarray(_THETA_SIGMAS)
    theta_peak = np.arccos(np.clip(peak[:, 0] / r, -1, 1))
    w = np.minimum(sig_theta / r, np.pi / 8)  # the patch's angular sigma along theta
    around = theta_peak[:, None] + w[:, None] * np.array([-5.0, -2.5, -1.0, 1.0, 2.5, 5.0])
    cos_t = np.clip((m_p[:, 0, None] + k * np.sqrt(lam_p[:, 0, None])) / r[:, None], -1, 1)
    sin_t = (rho0[:, None] + k * sig_rho[:, None]) / r[:, None]
    valid = compact[:, None] & (sin_t >= 0) & (sin_t <= 1)
    asin = np.where(valid, np.arcsin(np.clip(sin_t, 0, 1)), 0.0)
    fixed = np.broadcast_to(np.pi * np.arange(5) / 4, (r.size, 5))
    edges = np.concatenate([np.arccos(cos_t), asin, np.where(valid, np.pi - asin, 0.0), fixed,
                            np.clip(around, 0.0, np.pi), theta_peak[:, None]], 1)  # fmt: skip
    return np.sort(edges, axis=1)


def _psi_edges(
    peak: np.ndarray, sig_t: np.ndarray, compact: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """psi split points (N, 10) over one turn about the density's peak on the sphere (sig_t:
    the patch's sigma along psi), and the periodic flag (N,)."""
    rho0 = np.hypot(peak[:, 1], peak[:, 2])
    safe = np.where(rho0 > 0, rho0, 1.0)
    periodic = ~compact | (rho0 < _PERIODIC_BELOW * sig_t) | (rho0 == 0)
    psi0 = np.arctan2(peak[:, 2], peak[:, 1])
    width = np.minimum(sig_t / safe, np.pi / 9.0)
    inner = psi0[:, None] + np.asarray(_PSI_WIDTHS) * width[:, None]
    outer = psi0[:, None] + np.pi * np.array([-1.0, 1.0])
    edges = np.sort(np.concatenate([inner, outer], 1), axis=1)
    uniform = np.linspace(0.0, 2 * np.pi, edges.shape[1])
    return np.where(periodic[:, None], uniform, edges), periodic


def split_rule(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, gap2: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(rate, err) of the split product rule in (theta, psi) for every case given."""
    compact = np.sqrt(lam[:, 1]) < POLE_SWITCH * r
    broad = ~compact & (np.sqrt(lam[:, 2]) >= BROAD_POLE * r)
    perm = np.where(compact[:, None], np.array([0, 1, 2]), np.array([2, 0, 1]))
    perm = np.where(broad[:, None], _kink_pole(m, mv, Q1), perm)
    lam_p = np.take_along_axis(lam, perm, 1)
    m_p = np.take_along_axis(m, perm, 1)
    mv_p = np.take_along_axis(mv, perm, 1)
    Q1_p = np.take_along_axis(np.take_along_axis(Q1, perm[:, :, None], 1), perm[:, None, :], 2)
    Q2_p = np.take_along_axis(np.take_along_axis(Q2, perm[:, :, None], 1), perm[:, None, :], 2)
    rho0 = np.hypot(m_p[:, 1], m_p[:, 2])
    safe = np.where(rho0 > 0, rho0, 1.0)
    sig_rho = np.where(
        rho0 > 0, np.sqrt((m_p[:, 1] ** 2 * lam_p[:, 1] + m_p[:, 2] ** 2 * lam_p[:, 2]) / safe**2),
        np.sqrt(lam_p[:, 1]),
    )  # fmt: skip
    peak, curvature = surface_peak(m_p, lam_p, r)
    sig_theta, sig_psi = _patch_sigmas(peak, curvature, r)
    th = _theta_edges(lam_p, m_p, r, compact, rho0, sig_rho, peak, sig_theta)
    ps, periodic = _psi_edges(peak, sig_psi, compact)
    log_z = 0.5 * np.log((2 * np.pi) ** 3 * lam_p.prod(1))
    hi, err = np.zeros(r.size), np.zeros(r.size)
    # broad cases: the trapezoid in psi converges geometrically once the kink keeps clear of
    # the pole, so it is doubled only until the nested rules agree; the rest take the most
    pending = np.nonzero(broad)[0]
    for n_psi in PERIODIC_LADDER:
        if n_psi == PERIODIC_LADDER[-1]:
            pending = np.union1d(pending, np.nonzero(~broad)[0])
        if pending.size == 0:
            continue
        i = pending
        h, mid, lo = kernel.split_rate(
            lam_p[i], m_p[i], mv_p[i], Q1_p[i], Q2_p[i], r[i], log_z[i], gap2[i], th[i], ps[i],
            periodic[i], *CC, n_psi,
        ).T  # fmt: skip
        # psi's and theta's own differences, apart: together they can cancel where the psi
        # rule converges slowly (a kink passing near the pole)
        hi[pending], err[pending] = h, np.abs(h - mid) + np.abs(mid - lo)
        # more psi nodes only where the psi rule's own difference is what does not agree
        pending = pending[np.abs(h - mid) > SPLIT_AGREEMENT * h + 1e-300]
    return hi, err


def _kink_pole(m: np.ndarray, mv: np.ndarray, Q1: np.ndarray) -> np.ndarray:
    """(N, 3) the axis permutation whose pole is the principal axis nearest the gradient b =
    mv - Q1 m of the conditional mean radial speed u.b + R u^T Q1 u: nu's kink (where it
    vanishes) then runs near the equator and crosses every meridian steeply (at least
    asin(1 / sqrt 3) from the pole where the linear term rules). Where it passes near the
    pole, the theta integral changes on that distance's scale in psi and the trapezoid in
    psi converges only algebraically (~h^2.5)."""
    b = mv - np.einsum("nij,nj->ni", Q1, m)
    axis = np.argmax(np.abs(b), axis=1)
    return np.array([[0, 1, 2], [1, 2, 0], [2, 0, 1]])[axis]


def clenshaw_curtis(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights of the (n + 1)-point Clenshaw-Curtis rule on [0, 1] (Waldvogel 2006,
    BIT 46, eq. 2.1: exact for polynomials of degree n, n + 1 for n even)."""
    k = np.arange(n + 1)
    j = np.arange(1, n // 2 + 1)
    b = np.where(2 * j == n, 1.0, 2.0)
    w = 1.0 - np.sum(b / (4.0 * j**2 - 1.0) * np.cos(2.0 * np.outer(k, j) * np.pi / n), axis=1)
    w *= np.where((k == 0) | (k == n), 1.0, 2.0) / n
    return 0.5 * (1.0 - np.cos(k * np.pi / n)), 0.5 * w


def _nested_rule(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The (n + 1)-point Clenshaw-Curtis rule and the n/2 rule on its even nodes (weights 0 on
    the odd ones): one set of evaluations, two estimates."""
    x, w_hi = clenshaw_curtis(n)
    w_lo = np.zeros_like(w_hi)
    w_lo[::2] = clenshaw_curtis(n // 2)[1]
    return x, w_hi, w_lo


CC = _nested_rule(CC_ORDER)  # nodes, weights, weights of the nested rule on [0, 1]
