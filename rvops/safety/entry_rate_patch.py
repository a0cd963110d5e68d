"""The patch rule of ``entry_rate``: Gauss-Hermite in the tangent plane at the density's peak.

For a position density that is small against the sphere (a blob crossing the surface, the
rendezvous encounter of a well-tracked chaser), the mass on the sphere sits in one patch
around the Mahalanobis-nearest surface point x_t. With the dual multiplier t of the surface
gap (``sphere_bounds.surface_dual``), on the sphere q(x) = (x - m)^T Lambda^-1 (x - m) =
g(t) + (x - x_t)^T D (x - x_t), D = Lambda^-1 + t I, exactly; so the patch is, to second
order, the Gaussian of the tangent coordinates s (basis E at x_t) with precision E^T D E.

Parametrise the sphere by s in the tangent plane through the origin: x = s1 e1 + s2 e2 +- h n,
h = sqrt(R^2 - |s|^2), n = x_t / |x_t|, dA = (R / h) ds1 ds2 per hemisphere (exact, both
hemispheres). Then, with w the patch Gaussian,

    Ndot = int_{|s| < R} g(s) ds = E_w[g / w],  g = (R / h) sum_+- N3(x+-; m, Lambda) nu(x+-),

a smooth expectation when the patch is small against R: tensor Gauss-Hermite of orders 8 and
12 (``entry_rate.HERMITE_ORDERS``), accepted by the caller when they agree. The rule is used
only where the ellipsoid (x - x_t)^T D (x - x_t) <= Q_PATCH lies within PATCH_CAP R of x_t
(D positive definite): outside it the density on the sphere is below exp(-Q_PATCH / 2) of its
peak, so the sphere beyond the nodes carries at most the closed-form rate bound times
exp(-Q_PATCH / 2), which the error estimate includes.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from rvops.safety.entry_rate_kernel import inward_speed, radial_moments
from rvops.safety.jit import EXP_ZERO_BELOW, contiguous, helper

Q_PATCH = 76.0  # Mahalanobis^2 above the gap beyond which the sphere's density is ignored
PATCH_CAP = 0.5  # the patch's radius (at Q_PATCH) as a fraction of R at most


def patch_gate(lam: np.ndarray, t: np.ndarray, r: np.ndarray) -> np.ndarray:
    """(N,) bool: the patch at Q_PATCH is an ellipsoid (D > 0) within PATCH_CAP R of its
    centre, so a rule on it sees the whole sphere's mass but exp(-Q_PATCH / 2)."""
    D = 1.0 / lam + t[:, None]
    ok = np.all(D > 0, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        reach = np.sqrt(Q_PATCH / np.where(ok[:, None], D, 1.0).min(1))
    return ok & (reach <= PATCH_CAP * r) & (r > 0)


def _frame(m: np.ndarray, lam: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The patch's normal n (N, 3) and tangent basis E (N, 3, 2) at x_t = m / (1 + t lam)."""
    x_t = m / (1.0 + t[:, None] * lam)
    norm = np.linalg.norm(x_t, axis=1)
    n = np.where(norm[:, None] > 0, x_t / np.where(norm > 0, norm, 1.0)[:, None], [1.0, 0, 0])
    helper = np.where(np.abs(n[:, :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1, axis=1)[:, None]
    return n, np.stack([e1, np.cross(n, e1)], 2)


@helper
def _patch_sum(
    c: int, z: np.ndarray, w: np.ndarray, lam: np.ndarray, m: np.ndarray, mv: np.ndarray,
    Q1: np.ndarray, Q2: np.ndarray, r: np.ndarray, n: np.ndarray, E: np.ndarray,
    L: np.ndarray, log_norm: np.ndarray,
) -> float:  # fmt: skip
    """E_w[g / w] for case c by the tensor Gauss-Hermite rule (z, w)."""
    R = r[c]
    total = 0.0
    for i in range(z.size):
        for j in range(z.size):
            s0 = L[c, 0, 0] * z[i]
            s1 = L[c, 1, 0] * z[i] + L[c, 1, 1] * z[j]
            h2 = R * R - s0 * s0 - s1 * s1
            if h2 <= 0.0:
                continue
            h = math.sqrt(h2)
            log_inv_w = 0.5 * (z[i] * z[i] + z[j] * z[j]) + log_norm[c]
            g = 0.0
            for sign in (1.0, -1.0):
                x0 = E[c, 0, 0] * s0 + E[c, 0, 1] * s1 + sign * h * n[c, 0]
                x1 = E[c, 1, 0] * s0 + E[c, 1, 1] * s1 + sign * h * n[c, 1]
                x2 = E[c, 2, 0] * s0 + E[c, 2, 1] * s1 + sign * h * n[c, 2]
                d0, d1, d2 = x0 - m[c, 0], x1 - m[c, 1], x2 - m[c, 2]
                q = d0 * d0 / lam[c, 0] + d1 * d1 / lam[c, 1] + d2 * d2 / lam[c, 2]
                log_dens = log_inv_w - 0.5 * q
                if not log_dens >= EXP_ZERO_BELOW:  # the far hemisphere, mostly: adds 0
                    continue
                dens = math.exp(log_dens)
                if not dens > 0.0:
                    continue
                mean, var = radial_moments(x0 / R, x1 / R, x2 / R, d0, d1, d2, mv, Q1, Q2, c)
                g += dens * inward_speed(mean, var)
            total += w[i] * w[j] * g * R / h
    return total


@numba.njit(cache=True, error_model="numpy")
def _patch(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, n: np.ndarray, E: np.ndarray, L: np.ndarray, log_norm: np.ndarray,
    z_lo: np.ndarray, w_lo: np.ndarray, z_hi: np.ndarray, w_hi: np.ndarray, out: np.ndarray,
) -> None:  # fmt: skip
    for c in range(r.size):
        out[c, 0] = _patch_sum(c, z_lo, w_lo, lam, m, mv, Q1, Q2, r, n, E, L, log_norm)
        out[c, 1] = _patch_sum(c, z_hi, w_hi, lam, m, mv, Q1, Q2, r, n, E, L, log_norm)


def patch_rate(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, t: np.ndarray, rules: tuple[tuple[np.ndarray, np.ndarray], ...],
) -> np.ndarray:  # fmt: skip
    """(N, 2) the patch rule's rate by the two Gauss-Hermite rules (nodes z, weights w summing
    to 1; the lower order first) for N cases in the principal frame of A
    (``entry_rate.Blocks``) with the surface gap's dual multiplier t (N,), for cases that pass
    ``patch_gate``."""
    n, E = _frame(m, lam, t)
    S = np.linalg.inv(np.einsum("nia,ni,nib->nab", E, 1.0 / lam + t[:, None], E))
    L = np.linalg.cholesky(0.5 * (S + np.swapaxes(S, -1, -2)))
    # 1 / w(s) at a node is exp(|z|^2 / 2 + log_norm), w the patch Gaussian; N3's own norm
    log_norm = np.log(2.0 * np.pi * L[:, 0, 0] * L[:, 1, 1]) - 0.5 * np.log(
        (2 * np.pi) ** 3 * lam.prod(1)
    )
    out = np.empty((r.size, 2))
    c = contiguous
    (z_lo, w_lo), (z_hi, w_hi) = rules
    _patch(c(lam), c(m), c(mv), c(Q1), c(Q2), c(r), c(n), c(E), c(L), c(log_norm),
           c(z_lo), c(w_lo), c(z_hi), c(w_hi), out)  # fmt: skip
    return out
