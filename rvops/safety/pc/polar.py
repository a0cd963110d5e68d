"""The polar branch of ``pc_sphere`` (middle principal sigma >= ``POLAR_MIN_SIGMA`` R).

One principal axis x3 is in closed form, D(h) = P(|x3| <= h) from erfc, the thinnest or,
where that costs fewer nodes (needles whose two thin axes are both >= POLAR_MIN_SIGMA R:
their plane is nearly round), the longest; the other two axes' (x1, x2) plane is integrated in polar coordinates: P = int D(sqrt(R^2 - rho^2)) rho A(rho)
drho with A the angular integral of the plane density (periodic: trapezoid rule, order from a
Fourier-mode bound), in phi (h = R sin phi, rho = R cos phi), Gauss-Legendre on pieces split
where D switches on and on uniform pieces sized by the log-integrand's slope. The sphere is
exact (D depends on rho only), so pancakes and condition numbers to 1e8+ need nothing special.
"""

from __future__ import annotations

import numpy as np

from rvops.safety.pc.kernels import polar_rule

# Cases whose polar plane's smaller sigma is >= POLAR_MIN_SIGMA R (the angular integrand at
# fixed rho is then a smooth periodic function with few Fourier modes).
POLAR_MIN_SIGMA = 0.1
# Principal-frame axis order (ascending lam) that puts the longest axis in the closed-form slot.
_LONG_AXIS_CLOSED = [2, 0, 1]

# Gauss-Legendre order per piece of the h = sqrt(R^2 - rho^2) integral (pieces split at
# |m3| + k s3, where D changes; D is an erf, analytic on each piece). 12 agrees with 16 to
# 2e-10 on 1,557 realistic and generic cases (8: 3e-6), at 3/4 of the cost.
POLAR_NODES_PER_PIECE = 12
POLAR_CUTS_SIGMAS = (-8.0, -3.0, 0.0, 3.0, 8.0)
# Trapezoid orders available for the angular integral (chosen per case from its mode count).
POLAR_ANGULAR_ORDERS = (16, 24, 32, 48, 64, 96, 128, 192, 256, 384, 512, 768, 1024)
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


def _polar_pieces(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Number of uniform phi pieces: the log-integrand's slope in phi is at most
    kappa = r |grad E| <= r |(m1/l1, m2/l2)| + r^2 / l2 (E the plane exponent, |x| <= r), and
    POLAR_NODES_PER_PIECE-point Gauss-Legendre integrates exp(kappa phi) over a piece of length
    L to ~1e-15 while kappa L <= POLAR_PIECE_SLOPE (measured <= 2e-14 on 600 cases)."""
    kappa = r * np.hypot(m[..., 2] / lam[..., 2], m[..., 1] / lam[..., 1]) + r * r / lam[..., 1]
    return np.maximum(np.ceil(0.5 * np.pi * kappa / POLAR_PIECE_SLOPE), 4).astype(int)


def _plan(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(angular order, uniform phi pieces) of every case: ``_polar_modes``, ``_polar_pieces``."""
    orders = np.array(POLAR_ANGULAR_ORDERS)
    pick = np.minimum(np.searchsorted(orders, _polar_modes(m, lam, r)), len(orders) - 1)
    return orders[pick], _polar_pieces(m, lam, r)


def polar_plane_pc(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The polar rule with axis 0 of (m, lam) in closed form and the plane of axes 2, 1
    (lam[..., 2] >= lam[..., 1]): each case with its own angular order and number of uniform
    phi pieces (``_plan``), by the compiled ``kernels.polar_rule``."""
    orders, pieces = _plan(m, lam, r)
    return polar_rule(m, lam, r, orders, pieces, POLAR_CUTS_SIGMAS, _POLAR_GL)


def polar_pc(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Polar branch over a batch (principal frame, lam ascending): the thinnest axis in closed
    form, or the longest where the two others are both >= POLAR_MIN_SIGMA R and that plane
    needs fewer nodes (angular order x phi pieces; the same integral, the same rule)."""
    order, pieces = _plan(m, lam, r)
    m_alt, lam_alt = m[:, _LONG_AXIS_CLOSED], lam[:, _LONG_AXIS_CLOSED]
    alt = np.nonzero(np.sqrt(lam[:, 0]) >= POLAR_MIN_SIGMA * r)[0]
    order_alt, pieces_alt = _plan(m_alt[alt], lam_alt[alt], r[alt])
    n_cuts = len(POLAR_CUTS_SIGMAS)
    cheaper = order_alt * (pieces_alt + n_cuts) < order[alt] * (pieces[alt] + n_cuts)
    swap = alt[cheaper]
    m, lam = m.copy(), lam.copy()
    m[swap], lam[swap] = m_alt[swap], lam_alt[swap]
    order[swap], pieces[swap] = order_alt[cheaper], pieces_alt[cheaper]
    return polar_rule(m, lam, r, order, pieces, POLAR_CUTS_SIGMAS, _POLAR_GL)
