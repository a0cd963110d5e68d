"""The transverse Gauss-Hermite branch of ``pc_sphere``, tried first on every case that reaches
quadrature.

In the principal frame the three axes are independent, so with the long axis x2 in closed
form P = E[D1(sqrt(R^2 - x0^2 - x1^2))], an expectation over the (x0, x1) blob. Where that
blob lies inside the chord disc by HERMITE_MARGIN_SIGMAS of its largest sigma, the integrand
is analytic over the Gaussian's bulk (its only kink, the silhouette circle, is in the far
tail) and a tensor probabilists' Gauss-Hermite rule converges geometrically; an embedded
lower-order rule must agree (as in Gauss-Kronrod), else the case goes to the split rules.
The sum is compiled (``kernels``).
"""

from __future__ import annotations

import numpy as np

from rvops.safety.pc.kernels import hermite_expectation

# Gauss-Hermite orders of the rule and
# of its embedded check, the gate (blob inside the chord disc by this many transverse sigmas)
# and the agreement the two rules must reach for the result to be accepted.
HERMITE_ORDERS = (8, 12)
HERMITE_MARGIN_SIGMAS = 5.0
HERMITE_AGREEMENT = 1e-9
HERMITE_ABS_AGREEMENT = 1e-18
# Cases per vectorised Hermite evaluation (memory: HERMITE_CHUNK * 12^2 nodes * ~10 temporaries).
HERMITE_CHUNK = 4096


def hermite_rule(order: int) -> tuple[np.ndarray, np.ndarray]:
    """Probabilists' Gauss-Hermite nodes and weights normalised to sum 1 (E[f(Z)], Z ~ N(0, 1))."""
    z, w = np.polynomial.hermite_e.hermegauss(order)
    return z, w / w.sum()


HERMITE_RULES = tuple(hermite_rule(n) for n in HERMITE_ORDERS)


def _transverse_hermite_chunk(
    m: np.ndarray, lam: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(P, accepted) by the transverse Gauss-Hermite branch (principal frame, lam ascending).

    Accepted where the two transverse axes' blob lies inside the disc |(x0, x1)| < r by
    HERMITE_MARGIN_SIGMAS of its largest sigma (the integrand's only non-smooth place, the
    silhouette circle, is then in the far Gaussian tail) and the order-8 and order-12 rules
    agree to HERMITE_AGREEMENT relative (an embedded error check, as in Gauss-Kronrod: a sharp
    D1, i.e. a long axis short compared with the chord's variation, fails it). P is the
    order-12 value.
    """
    s = np.sqrt(lam)
    margin = r - np.hypot(m[:, 0], m[:, 1]) - HERMITE_MARGIN_SIGMAS * s[:, 1]
    gate = (margin > 0.0) & (r > 0.0)
    p = np.zeros(len(r))
    accepted = np.zeros(len(r), bool)
    idx = np.nonzero(gate)[0]
    if idx.size:
        coarse, fine = (hermite_expectation(m[idx], s[idx], r[idx], *rl) for rl in HERMITE_RULES)
        ok = np.abs(fine - coarse) <= HERMITE_AGREEMENT * fine + HERMITE_ABS_AGREEMENT
        p[idx] = fine
        accepted[idx] = ok
    return p, accepted


def transverse_hermite(
    m: np.ndarray, lam: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(P, accepted) by the transverse Gauss-Hermite branch: ``_transverse_hermite_chunk`` over
    HERMITE_CHUNK-sized slices (bounds the nodes held in memory)."""
    p, accepted = np.zeros(len(r)), np.zeros(len(r), bool)
    for i in range(0, len(r), HERMITE_CHUNK):
        rows = slice(i, i + HERMITE_CHUNK)
        p[rows], accepted[rows] = _transverse_hermite_chunk(m[rows], lam[rows], r[rows])
    return p, accepted
