"""The polar branch of ``pc_sphere`` (middle principal sigma >= ``sphere.POLAR_MIN_SIGMA`` R).

The thinnest principal axis x3 is in closed form, D(h) = P(|x3| <= h) from erfc; the
(x1, x2) plane is integrated in polar coordinates: P = int D(sqrt(R^2 - rho^2)) rho A(rho)
drho with A the angular integral of the plane density (periodic: trapezoid rule, order from a
Fourier-mode bound), in phi (h = R sin phi, rho = R cos phi), Gauss-Legendre on pieces split
where D switches on and on uniform pieces sized by the log-integrand's slope. The sphere is
exact (D depends on rho only), so pancakes and condition numbers to 1e8+ need nothing special.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rvops.safety.pc.quadrature import PC_CHUNK, interval_mass, nonempty_pieces

# Gauss-Legendre order per piece of the h = sqrt(R^2 - rho^2) integral (pieces split at
# |m3| + k s3, where D changes; D is an erf, analytic on each piece). 12 agrees with 16 to
# 2e-10 on 1,557 realistic and generic cases (8: 3e-6), at 3/4 of the cost.
POLAR_NODES_PER_PIECE = 12
POLAR_CUTS_SIGMAS = (-8.0, -3.0, 0.0, 3.0, 8.0)
# Trapezoid orders available for the angular integral (chosen per case from its mode count).
POLAR_ANGULAR_ORDERS = (16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512, 768, 1024)
# Nodes (cases x phi nodes x angles) per evaluated block: bounds memory (~16 MB a temporary).
POLAR_MAX_NODES = 2_000_000
# Largest log-slope x length of a uniform phi piece (see _polar_pieces).
POLAR_PIECE_SLOPE = 12.0
_POLAR_GL = np.polynomial.legendre.leggauss(POLAR_NODES_PER_PIECE)


def _polar_modes(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Trapezoid order for the angular integral over rho <= r (aliasing error < ~1e-8 rel.).

    In the (x1, x2) plane the exponent is const + z cos(t - phi) - w cos(2 t) with
    z = rho |(m1/l1, m2/l2)| and w = rho^2 (1/l2 - 1/l1)/4 (l1 >= l2). The trapezoid rule with
    N points errs by the Fourier modes at multiples of N; those of exp(z cos) are
    I_k(z)/I_0(z) ~ exp(-k^2/(2z)) (< 2e-8 for k > 6 sqrt z; (z/2)^k/k! for small z, covered
    by the constant), those of exp(w cos 2t) sit at 2j with j > 6 sqrt w; the product's modes
    add. Measured: <= 2e-14 against a 12-sigma-cut, 20-node, 3-slope reference on 600 cases.
    """
    l1, l2 = lam[..., 2], lam[..., 1]
    z = r * np.hypot(m[..., 2] / l1, m[..., 1] / l2)
    w = 0.25 * r * r * (1.0 / l2 - 1.0 / l1)
    return 6.0 + 6.0 * np.sqrt(z) + 2.0 * (3.0 + 6.0 * np.sqrt(w))


def _polar_group(
    m: np.ndarray,
    lam: np.ndarray,
    r: np.ndarray,
    order: int,
    pieces: ArrayLike,
    n_max: int | None = None,
) -> np.ndarray:
    """P(|x| <= r) in principal coordinates with the thinnest axis x3 in closed form and polar
    coordinates (rho, t) in the (x1, x2) plane:

        P = int_0^r D(h(rho)) rho A(rho) drho,  h = sqrt(r^2 - rho^2),  D(h) = P(|x3| <= h),
        A(rho) = int_0^2pi p1(rho cos t) p2(rho sin t) dt,

    integrated in phi with h = r sin(phi), rho = r cos(phi) (integrand r^2 sin cos D A): both
    maps have slope <= r, so D's erf layer (width s3 in h) and A's features (width >= sigma_2
    in rho) keep their widths, and both ends are analytic (D sin(phi) at h = 0; A is even in
    rho at rho = 0). D depends on h only (the sphere is exact); A is periodic in t (trapezoid
    rule, exponentially convergent; order from _polar_modes)."""
    s = np.sqrt(lam)
    m3, s3 = np.abs(m[..., 0]), s[..., 0]
    d_cuts = np.arcsin(
        np.clip((m3[..., None] + s3[..., None] * np.array(POLAR_CUTS_SIGMAS)) / r[..., None], 0, 1)
    )
    # Uniform cuts pi/2 j / pieces (j < pieces) per case, padded with pi/2 up to n_max pieces.
    pieces = np.broadcast_to(np.asarray(pieces), r.shape)[..., None]
    n_max = int(np.max(pieces)) if n_max is None else n_max
    j = np.arange(1, n_max)
    u_cuts = np.where(j < pieces, 0.5 * np.pi * j / pieces, 0.5 * np.pi)
    cuts = np.sort(np.concatenate([d_cuts, u_cuts], axis=-1), axis=-1)
    edges = np.concatenate(
        [np.zeros_like(r)[..., None], cuts, np.full(r.shape + (1,), 0.5 * np.pi)], axis=-1
    )
    # Drop the pieces that are empty in every case of the batch (clipped cuts).
    length, start = nonempty_pieces(np.diff(edges, axis=-1), edges[..., :-1])
    g, wg = _POLAR_GL
    phi = (start[..., None] + length[..., None] * 0.5 * (g + 1.0)).reshape(len(r), -1)
    wphi = (length[..., None] * 0.5 * wg).reshape(len(r), -1)
    h = r[..., None] * np.sin(phi)
    rho = r[..., None] * np.cos(phi)
    d = interval_mass(m3[..., None], s3[..., None], h)
    theta = 2.0 * np.pi * np.arange(order) / order
    cos, sin = np.cos(theta), np.sin(theta)
    # Exponent -((rho cos - m1)^2/l1 + (rho sin - m2)^2/l2)/2 = rho^2 q(t) + rho l(t) + c0.
    l1, l2, m1, m2 = lam[..., 2:3], lam[..., 1:2], m[..., 2:3], m[..., 1:2]
    quad = -0.5 * (cos * cos / l1 + sin * sin / l2)  # (n, order)
    lin = cos * (m1 / l1) + sin * (m2 / l2)
    c0 = -0.5 * (m1 * m1 / l1 + m2 * m2 / l2)  # (n, 1)
    e = (rho * rho)[..., None] * quad[:, None, :] + rho[..., None] * lin[:, None, :]
    a = np.mean(np.exp(e + c0[..., None]), axis=-1) / (s[..., 2] * s[..., 1])[..., None]
    return np.sum(wphi * d * h * rho * a, axis=-1)


def _polar_pieces(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Number of uniform phi pieces: the log-integrand's slope in phi is at most
    kappa = r |grad E| <= r |(m1/l1, m2/l2)| + r^2 / l2 (E the plane exponent, |x| <= r), and
    POLAR_NODES_PER_PIECE-point Gauss-Legendre integrates exp(kappa phi) over a piece of length
    L to ~1e-15 while kappa L <= POLAR_PIECE_SLOPE (measured <= 2e-14 on 600 cases)."""
    kappa = r * np.hypot(m[..., 2] / lam[..., 2], m[..., 1] / lam[..., 1]) + r * r / lam[..., 1]
    return np.maximum(np.ceil(0.5 * np.pi * kappa / POLAR_PIECE_SLOPE), 4).astype(int)


def polar_pc(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Polar branch over a batch: cases grouped by angular order and number of phi pieces."""
    orders = np.array(POLAR_ANGULAR_ORDERS)
    pick = np.minimum(np.searchsorted(orders, _polar_modes(m, lam, r)), len(orders) - 1)
    pieces = _polar_pieces(m, lam, r)
    # Group by angular order and by piece count rounded up to a power of two (each case keeps
    # its own uniform cuts; the group's spare cuts are empty pieces), so a batch splits into
    # few groups.
    bucket = 2 ** np.ceil(np.log2(pieces)).astype(int)
    out = np.empty(len(r))
    for k, n_max in set(zip(pick.tolist(), bucket.tolist(), strict=True)):
        idx = np.nonzero((pick == k) & (bucket == n_max))[0]
        nodes = (len(POLAR_CUTS_SIGMAS) + n_max) * POLAR_NODES_PER_PIECE * int(orders[k])
        chunk = max(1, min(PC_CHUNK, POLAR_MAX_NODES // nodes))
        for i in range(0, len(idx), chunk):
            j = idx[i : i + chunk]
            out[j] = _polar_group(m[j], lam[j], r[j], int(orders[k]), pieces[j], n_max)
    return out
