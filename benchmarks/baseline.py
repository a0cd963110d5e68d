"""A competent vectorised numpy/scipy implementation of the per-epoch assessment, written
independently of rvops (it imports nothing from rvops), for ``rvops bench`` to compare with.

What an engineer fluent in numpy would write for the same question, on the same inputs:

- the HCW state-transition matrix on the grid (closed form, once per grid), means Φ x and
  position covariances Φ_r P Φ_rᵀ for a batch of epochs by ``einsum`` (``predict``);
- Goggin's three indicators at every grid point (1-σ projection distance, Mahalanobis
  distance, Chan's MAD from a batched ``eigh``) and their extrema (``indicators``);
- Pc = P(|r| <= R) by a product Gauss–Legendre rule in the covariance's principal frame: the
  axis of largest σ in closed form (erf), the other two by ``GL_NODES`` × ``GL_NODES``
  Gauss–Legendre nodes on the chord window clipped to ±``WINDOW_SIGMAS`` σ (``pc_gl``);
- the signed distance from the target to the 3σ ellipsoid by Eberly's bisection, vectorised
  over every grid point (``ellipsoid_distance``).

``assess_instants`` evaluates Pc at the indicator instants and their ±1 neighbours (what
rvops reports without its whole-grid check), ``assess_grid`` also at every grid point that a
simple rigorous bound cannot exclude (the maximum rvops's whole-grid check certifies).
``covariance_floor`` is the least any method must do: one ``einsum`` forming every covariance
on the grid.
"""

from __future__ import annotations

import numpy as np
from scipy.special import erf, ndtr

K_3SIGMA = 14.157  # Posch's 3-sigma scale of the 3D ellipsoid
GL_NODES = 64
WINDOW_SIGMAS = 8.0
BISECTION_STEPS, NEWTON_STEPS = 40, 4  # Eberly's secular equation: bracket, then converge
CHUNK_POINTS = 256  # Pc cases per Gauss-Legendre block (memory: 64 x 64 nodes each)
_GL_X, _GL_W = np.polynomial.legendre.leggauss(GL_NODES)


def hcw_stm(n: float, tau: np.ndarray) -> np.ndarray:
    """Clohessy-Wiltshire state-transition matrices (G, 6, 6), x radial, y along-track."""
    s, c = np.sin(n * tau), np.cos(n * tau)
    phi = np.zeros(tau.shape + (6, 6))
    phi[:, 0, 0], phi[:, 0, 3], phi[:, 0, 4] = 4 - 3 * c, s / n, 2 * (1 - c) / n
    phi[:, 1, 0], phi[:, 1, 1] = 6 * (s - n * tau), 1.0
    phi[:, 1, 3], phi[:, 1, 4] = -2 * (1 - c) / n, (4 * s - 3 * n * tau) / n
    phi[:, 2, 2], phi[:, 2, 5] = c, s / n
    phi[:, 3, 0], phi[:, 3, 3], phi[:, 3, 4] = 3 * n * s, c, 2 * s
    phi[:, 4, 0], phi[:, 4, 3], phi[:, 4, 4] = -6 * n * (1 - c), -2 * s, 4 * c - 3
    phi[:, 5, 2], phi[:, 5, 5] = -n * s, c
    return phi


def grid_times(period_s: float, horizon_revs: float, grid_points: int) -> np.ndarray:
    return np.linspace(0.0, horizon_revs * period_s, grid_points)


def predict(x: np.ndarray, P: np.ndarray, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Means (B, G, 3) and position covariances (B, G, 3, 3) of B epochs on the grid."""
    pr = phi[:, :3, :]
    means = np.einsum("gij,bj->bgi", pr, x)
    covs = np.einsum("gij,bjk,glk->bgil", pr, P, pr, optimize=True)
    return means, covs


def covariance_floor(P: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """The numpy floor: every position covariance on the grid by one einsum."""
    pr = phi[:, :3, :]
    return np.einsum("gij,bjk,glk->bgil", pr, P, pr, optimize=True)


def principal(covs: np.ndarray, means: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues (ascending), eigenvectors and the mean in the principal frame (one eigh)."""
    lam, vec = np.linalg.eigh(covs)
    return np.maximum(lam, 0.0), vec, np.einsum("...ji,...j->...i", vec, means)


def indicators(
    means: np.ndarray, covs: np.ndarray, lam: np.ndarray, m: np.ndarray, radius_m: float
) -> np.ndarray:
    """Grid indices (B, 3) of min projection distance, min Mahalanobis distance, max MAD
    (``lam``, ``m``: the principal frame of every point)."""
    rho2 = np.einsum("...i,...i->...", means, means)
    quad = np.einsum("...i,...ij,...j->...", means, covs, means)
    dp = rho2 / np.sqrt(quad)  # |rho| / sqrt(r^T C r), r = rho / |rho| (Goggin eq. 1)
    mahal2 = np.sum(m * m / lam, axis=-1)  # Goggin eq. 2
    mu = np.sum(lam + m * m, -1)  # Chan's MAD, Goggin eq. 3-9
    mu2 = 2 * np.sum(lam**2 + 2 * lam * m * m, -1)
    mu3 = 8 * np.sum(lam**3 + 3 * lam**2 * m * m, -1)
    dof = 8 * mu2**3 / mu3**2
    chi2 = dof + np.sqrt(2 * dof / mu2) * (radius_m**2 - mu)
    with np.errstate(invalid="ignore"):
        t = (np.cbrt(chi2 / dof) - (1 - 2 / (9 * dof))) / np.sqrt(2 / (9 * dof))
    return np.stack(
        [dp.argmin(-1), mahal2.argmin(-1), np.nan_to_num(t, nan=-np.inf).argmax(-1)], -1
    )


def pc_gl(means: np.ndarray, covs: np.ndarray, radius_m: float) -> np.ndarray:
    """P(|r| <= R), r ~ N(mean, cov), for (n, 3), (n, 3, 3) by the principal-frame product
    Gauss-Legendre rule (module docstring)."""
    lam, _, m = principal(covs, means)
    return pc_gl_principal(m, lam, radius_m)


def pc_gl_principal(m: np.ndarray, lam: np.ndarray, radius_m: float) -> np.ndarray:
    """``pc_gl`` from the principal frame (n, 3) (ascending eigenvalues), in blocks of
    CHUNK_POINTS cases."""
    out = np.empty(len(m))
    for i in range(0, len(m), CHUNK_POINTS):
        out[i : i + CHUNK_POINTS] = _pc_gl_block(
            m[i : i + CHUNK_POINTS], lam[i : i + CHUNK_POINTS], radius_m
        )
    return out


def _window(lo: np.ndarray, hi: np.ndarray, m: np.ndarray, s: np.ndarray):
    """[lo, hi] clipped to m +- WINDOW_SIGMAS s: nodes (..., GL) and weights (..., GL)."""
    a = np.maximum(lo, m - WINDOW_SIGMAS * s)
    b = np.maximum(np.minimum(hi, m + WINDOW_SIGMAS * s), a)
    half = 0.5 * (b - a)
    return (0.5 * (a + b))[..., None] + half[..., None] * _GL_X, half[..., None] * _GL_W


def _pc_gl_block(m: np.ndarray, lam: np.ndarray, R: float) -> np.ndarray:
    # axes 0, 1 (smallest sigmas) by quadrature, axis 2 in closed form
    s = np.sqrt(np.maximum(lam, 1e-300))
    x, wx = _window(np.full(len(m), -R), np.full(len(m), R), m[:, 0], s[:, 0])  # (n, Q)
    chord = np.sqrt(np.maximum(R * R - x * x, 0.0))
    y, wy = _window(-chord, chord, m[:, 1, None], s[:, 1, None])  # (n, Q, Q)
    h = np.sqrt(np.maximum(chord[..., None] ** 2 - y * y, 0.0))
    sq2 = np.sqrt(2.0) * s[:, 2, None, None]
    inner = 0.5 * (erf((h - m[:, 2, None, None]) / sq2) + erf((h + m[:, 2, None, None]) / sq2))
    py = np.exp(-0.5 * ((y - m[:, 1, None, None]) / s[:, 1, None, None]) ** 2) / (
        np.sqrt(2 * np.pi) * s[:, 1, None, None]
    )
    px = np.exp(-0.5 * ((x - m[:, 0, None]) / s[:, 0, None]) ** 2) / (
        np.sqrt(2 * np.pi) * s[:, 0, None]
    )
    return np.einsum("nq,nq,nqp,nqp,nqp->n", wx, px, wy, py, inner)


def ellipsoid_distance(lam: np.ndarray, m: np.ndarray, k: float = K_3SIGMA) -> np.ndarray:
    """Signed distance from the origin to the surface {r: (r - m)^T C^-1 (r - m) = k}, negative
    inside, by Eberly's secular equation (bisection, vectorised over every case), from the
    principal frame (``lam`` ascending, ``m`` the mean in it)."""
    e = np.sqrt(k * lam)  # semi-axes, ascending
    e2 = e * e
    y = np.abs(m)  # the origin relative to the centre, in the axes frame (by symmetry)
    with np.errstate(divide="ignore", invalid="ignore"):
        inside = np.sum((y / e) ** 2, -1) < 1.0
        # F(t) = sum (e_i y_i / (t + e_i^2))^2 - 1, decreasing; the nearest point is
        # x_i = e_i^2 y_i / (t + e_i^2) at its root: t > 0 outside, -e_min^2 < t < 0 inside.
        ey = e * y
        lo = np.where(inside, -e2[..., 0], 0.0)
        hi = np.where(inside, 0.0, np.linalg.norm(ey, axis=-1))
        for _ in range(BISECTION_STEPS):
            t = 0.5 * (lo + hi)
            f = np.sum((ey / (t[..., None] + e2)) ** 2, -1) - 1.0
            lo, hi = np.where(f > 0, t, lo), np.where(f > 0, hi, t)
        # Newton from the left end (F(lo) >= 0; F convex: monotone convergence), where finite
        t = np.where(lo > -e2[..., 0], lo, 0.5 * (lo + hi))
        for _ in range(NEWTON_STEPS):
            q = ey / (t[..., None] + e2)
            f = np.sum(q * q, -1) - 1.0
            df = -2.0 * np.sum(q * q / (t[..., None] + e2), -1)
            step = np.where(np.isfinite(f / df) & (df < 0), f / df, 0.0)
            t = np.clip(t - step, lo, hi)
        x = e2 * y / (t[..., None] + e2)
        # Inside with y_min = 0 (the origin on the minor axes' plane): F has no root above
        # -e_min^2 when the point's projection falls inside the section; the nearest point is
        # then on that section's boundary (Eberly's degenerate case).
        xd = e2[..., 1:] * y[..., 1:] / (e2[..., 1:] - e2[..., :1])
        rest = 1.0 - np.sum((xd / e[..., 1:]) ** 2, -1)
        degenerate = inside & (y[..., 0] == 0.0) & (rest > 0.0)
        x_deg = np.concatenate([(e[..., 0] * np.sqrt(np.maximum(rest, 0.0)))[..., None], xd], -1)
    x = np.where(degenerate[..., None], x_deg, np.nan_to_num(x))
    d = np.linalg.norm(x - y, axis=-1)
    return np.where(inside, -d, d)


def _instants_max(means, m, lam, idx, radius_m):
    """Max Pc over the indicator instants idx (B, 3) and their +-1 neighbours."""
    B, G = means.shape[:2]
    cand = np.clip(idx[:, :, None] + np.arange(-1, 2), 0, G - 1).reshape(B, -1)
    b = np.repeat(np.arange(B), cand.shape[1])
    pc = pc_gl_principal(m[b, cand.ravel()], lam[b, cand.ravel()], radius_m).reshape(B, -1)
    return pc.max(-1)


def assess_instants(x, P, phi, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(max Pc over the indicator instants and their +-1 neighbours, min ellipsoid distance over
    the grid) of B epochs: the work rvops does without its whole-grid check."""
    means, covs = predict(x, P, phi)
    lam, _, m = principal(covs, means)
    idx = indicators(means, covs, lam, m, radius_m)
    return _instants_max(means, m, lam, idx, radius_m), ellipsoid_distance(lam, m).min(-1)


def chi2_3_sf(x: np.ndarray) -> np.ndarray:
    """P(chi^2_3 >= x)."""
    s = np.sqrt(np.maximum(x, 0.0))
    return 2.0 * ndtr(-s) + np.sqrt(2.0 / np.pi) * s * np.exp(-0.5 * s * s)


def assess_grid(x, P, phi, radius_m: float, floor: float) -> tuple[np.ndarray, np.ndarray, int]:
    """(max Pc over the whole grid, min ellipsoid distance, Pc evaluations): what rvops's
    default certifies with its whole-grid check (the maximum wherever it is >= ``floor``).

    After the indicator instants, every grid point is evaluated whose simple rigorous bound
    P <= P(chi^2_3 >= (M - R / sigma_min)^2) (the ball lies outside the Mahalanobis ball of
    radius M - R / sigma_min around the mean) exceeds max(floor, the instants' maximum)."""
    means, covs = predict(x, P, phi)
    lam, _, m = principal(covs, means)
    idx = indicators(means, covs, lam, m, radius_m)
    best = _instants_max(means, m, lam, idx, radius_m)
    mahal = np.sqrt(np.sum(m * m / np.maximum(lam, 1e-300), -1))
    gap = np.maximum(mahal - radius_m / np.sqrt(np.maximum(lam[..., 0], 1e-300)), 0.0)
    bi, gi = np.nonzero(chi2_3_sf(gap * gap) > np.maximum(best, floor)[:, None])
    if bi.size:
        pc = pc_gl_principal(m[bi, gi], lam[bi, gi], radius_m)
        np.maximum.at(best, bi, pc)
    return best, ellipsoid_distance(lam, m).min(-1), int(bi.size)
