"""The rigorous fast exits of ``pc_sphere`` and the Mahalanobis-nearest point of the ball.

Negligible: every point of the ball is at least the Mahalanobis distance d_M from the mean,
so P <= P(chi^2_3 >= d_M^2); a lower bound on d_M^2 comes from weak Lagrange duality (valid
for any multiplier, so whether or not the secular iteration converged). Certain: the
Mahalanobis ball of radius (R - |m|) / sigma_max around the mean lies inside the sphere, so
1 - P <= P(chi^2_3 >= D^2).
"""

from __future__ import annotations

import numpy as np

from rvops.safety.pc.quadrature import upper_tail

# Newton steps of the secular equation (it places the frame and split points, not the answer).
_SECULAR_NEWTON_STEPS = 30
_SECULAR_CONVERGED = 1e-12  # |Newton step| in log t below which the iteration stops

# Fast exit "negligible": return 0 when the rigorous upper bound on P is below this (the
# specification asks for 1e-15 absolute below P = 1e-12).
NEGLIGIBLE_BOUND = 1e-16
# Fast exit "certain": return the midpoint 1 - b/2 when the rigorous bound b on 1 - P is below
# this (error <= b/2 = 1e-7 absolute, i.e. <= 1e-7 relative since P >= 1 - 2e-7).
CERTAIN_BOUND = 2e-7
# Conservative factor on the dual bound (covers rounding in its O(1)-term sum).
_BOUND_SAFETY = 1.0 - 1e-12


def nearest_in_ball(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Point of the ball |x| <= r nearest to m in the Mahalanobis metric of diag(lam), and the
    Lagrange multiplier t of that point (0 inside).

    Outside the ball x_i = m_i / (1 + t lam_i) with |x| = r (Lagrange condition); t is found by
    Newton on G(u) = log|x|^2 - 2 log r in u = log t (smooth, slope -> -2 for large u).
    """
    m2 = m * m
    m2_lam = m2 * lam  # loop invariant: (m2 lam) t q^3 is the product's left-to-right order
    norm2 = np.sum(m2, axis=-1)
    outside = norm2 > r * r
    lam_ref = np.maximum(np.max(lam, axis=-1), 1e-300)
    ratio = np.sqrt(norm2) / np.maximum(r, 1e-300)
    u = np.log(np.maximum(ratio - 1.0, 1e-12) / lam_ref)
    log_r2 = 2.0 * np.log(np.maximum(r, 1e-300))
    with np.errstate(all="ignore"):
        for _ in range(_SECULAR_NEWTON_STEPS):
            t = np.exp(u)[..., None]
            q = 1.0 / (1.0 + t * lam)
            s0 = np.maximum(np.sum(m2 * q * q, axis=-1), 1e-300)
            slope = np.minimum(-2.0 * np.sum(m2_lam * t * q**3, axis=-1) / s0, -1e-300)
            step = (np.log(s0) - log_r2) / slope  # NaN (inf / inf): no step; +-inf: +-5 below
            step = np.where(outside & ~np.isnan(step), step, 0.0)
            u = np.minimum(np.maximum(u - np.minimum(np.maximum(step, -5.0), 5.0), -700.0), 700.0)
            # Converged everywhere (quadratic convergence: the next step would be ~1e-24).
            if not np.any(np.abs(step) > _SECULAR_CONVERGED):
                break
        x = m / (1.0 + np.exp(u)[..., None] * lam)
    return np.where(outside[..., None], x, m), np.where(outside, np.exp(u), 0.0)


def chi2_3_sf(x: np.ndarray) -> np.ndarray:
    """P(chi^2_3 >= x) = 2 Q(sqrt x) + sqrt(2/pi) sqrt(x) exp(-x/2) (closed form, tail-accurate)."""
    x = np.minimum(np.maximum(x, 0.0), 1e300)  # inf -> huge: same 0, no inf * 0
    s = np.sqrt(x)
    return 2.0 * upper_tail(s) + np.sqrt(2.0 / np.pi) * s * np.exp(-0.5 * x)


def mahalanobis_gap_squared(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> np.ndarray:
    """A rigorous lower bound on d_M^2 = min over |x| <= r of (x - m)^T diag(lam)^-1 (x - m).

    Weak Lagrange duality: for ANY t >= 0,
        d_M^2 >= min_x (x - m)^T L^-1 (x - m) + t (|x|^2 - r^2)
              = t (sum_i m_i^2 / (1 + t lam_i) - r^2)           (minimiser x_i = m_i/(1 + t lam_i)),
    so the bound holds whether or not the secular Newton iteration converged (it only makes it
    tight; at the converged t it equals d_M^2). lam_i = 0 is allowed (the term is t m_i^2).
    """
    _, t = nearest_in_ball(m, lam, r)
    with np.errstate(over="ignore", invalid="ignore"):
        g = t * (np.sum(m * m / (1.0 + t[..., None] * lam), axis=-1) - r * r)
    return np.maximum(np.nan_to_num(g, nan=0.0, posinf=np.finfo(float).max), 0.0) * _BOUND_SAFETY


def fast_exits(
    m: np.ndarray, lam: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(negligible, certain, certain_value) from rigorous chi^2_3 bounds.

    Negligible: every point of the ball has Mahalanobis distance >= d_M from the mean, so the
    ball lies in {(x - m)^T S^-1 (x - m) >= d_M^2}, whose mass is P(chi^2_3 >= d_M^2) (the
    squared Mahalanobis distance of a 3D Gaussian is chi^2_3; for singular S the mass sits on a
    subspace where the same bound holds with the pseudo-inverse, which the dual form covers).
    Certain: the Mahalanobis ball {m + S^(1/2) u, |u| <= D} has |x| <= |m| + sigma_max D, so
    with D = (r - |m|) / sigma_max it lies inside the sphere and P >= F_chi2_3(D^2).
    """
    upper = chi2_3_sf(mahalanobis_gap_squared(m, lam, r))
    sigma_max = np.sqrt(np.max(lam, axis=-1))
    clearance = r - np.linalg.norm(m, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth = clearance / sigma_max
    depth = np.where(sigma_max > 0, depth, np.where(clearance > 0, np.inf, 0.0))
    outside_mass = np.where(depth > 0, chi2_3_sf(np.where(depth > 0, depth, 0.0) ** 2), 1.0)
    certain = outside_mass < CERTAIN_BOUND
    return upper < NEGLIGIBLE_BOUND, certain, 1.0 - 0.5 * outside_mass
