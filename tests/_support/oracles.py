"""Independent reference implementations for the safety tests (never used by rvops itself).

- ``isotropic_pc``: the closed form for r ~ N(mu, s^2 I) (pc-references.md), tail-accurate.
- ``ruben_pc``: gx2's Ruben series (Das, arXiv 2404.05062), exact positive series; converges
  fast only for mild anisotropy (rate 1 - lambda_min/lambda_max), so used for cond <= ~30.
- ``nested_quad_pc``: scipy adaptive quadrature in the principal frame (x1 outer, x2 inner,
  x3 by erfc differences), with break points at the chord features; slow but independent of
  rvops' fixed rules, frame choice and clipping.
- ``polar_quad_pc``: scipy adaptive quadrature in (rho, theta) about the thinnest axis (closed
  form); the oracle for the polar branch (sigma_2 >~ 0.1 R).
- ``needle_quad_pc``: adaptive quadrature over the small (x2, x3) blob with the longest axis in
  closed form; the oracle for needles (nested_quad_pc loses ~1e-5 on thin needles).
- ``brute_force_ellipsoid_distance``: dense surface parametrisation + local refinement.
- ``thin_axis_entry_rate``: Hall's entry rate by brute force with the thinnest position axis
  as the pole (Archimedes: dA = R dz dpsi), composite Gauss-Legendre in z over +-14 thin sigmas
  x a dense psi trapezoid; resolves blobs of any thinness, no clipping.
- ``inward_speed_reference``: E[(-X)^+] for X ~ N(m, var) by its closed form (Coppola 2012a
  eq. 37, eq. 39 at var = 0), vectorised, for the brute-force rate quadratures.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import integrate, optimize
from scipy.special import erfc


def _q(x):
    return 0.5 * erfc(x / np.sqrt(2.0))


def isotropic_pc(sigma: float, d: float, radius: float) -> float:
    """P(|r| <= R), r ~ N(mu, sigma^2 I), |mu| = d (closed form; centred branch at d ~ 0)."""
    a = radius / sigma
    if d / sigma < 1e-6:
        # d -> 0: erf(a/sqrt2) - sqrt(2/pi) a exp(-a^2/2)
        return float(1.0 - 2.0 * _q(a) - np.sqrt(2.0 / np.pi) * a * np.exp(-0.5 * a * a))
    lo, hi = (d - radius) / sigma, (d + radius) / sigma
    # P = Q(lo) - Q(hi) - sigma/(d sqrt(2 pi)) [exp(-lo^2/2) - exp(-hi^2/2)]
    gauss = (
        sigma
        / (d * np.sqrt(2.0 * np.pi))
        * np.exp(-0.5 * lo * lo)
        * -np.expm1(-0.5 * (hi * hi - lo * lo))
    )
    if lo > 0:
        return float(_q(lo) - _q(hi) - gauss)
    return float(1.0 - _q(-lo) - _q(hi) - gauss)


def principal(mean, cov):
    lam, vec = np.linalg.eigh(np.asarray(cov, float))
    return vec.T @ np.asarray(mean, float), np.maximum(lam, 0.0)


def ruben_pc(mean, cov, radius: float) -> float:
    import gx2

    m, lam = principal(mean, cov)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return float(gx2.cdf(radius**2, lam, np.ones(3), m**2 / lam, 0.0, 0.0, method="ruben"))


def _interval_mass(m, s, h):
    m = abs(m)
    if h <= 0:
        return 0.0
    a, b = (m - h) / s, (m + h) / s
    return _q(a) - _q(b) if a >= 0 else 1.0 - _q(-a) - _q(b)


def nested_quad_pc(mean, cov, radius: float, epsrel: float = 1e-11) -> float:
    """Adaptive nested quadrature: x1 outer, x2 inner, x3 closed form (principal axes with
    x3 the smallest variance). Integration limits clipped to +-12 sigma of each coordinate."""
    m, lam = principal(mean, cov)
    s = np.sqrt(lam)
    (m3, m1, m2), (s3, s1, s2) = m[[0, 2, 1]], s[[0, 2, 1]]

    def pdf(x, mu, sd):
        return np.exp(-0.5 * ((x - mu) / sd) ** 2) / (sd * np.sqrt(2.0 * np.pi))

    def inner(x1):
        w2 = radius**2 - x1 * x1
        if w2 <= 0:
            return 0.0
        w = np.sqrt(w2)
        lo, hi = max(-w, m2 - 12 * s2), min(w, m2 + 12 * s2)
        if lo >= hi:
            return 0.0
        pts = [
            p
            for p in (m2, np.sqrt(max(w2 - m3 * m3, 0)), -np.sqrt(max(w2 - m3 * m3, 0)))
            if lo < p < hi
        ]
        f = lambda x2: pdf(x2, m2, s2) * _interval_mass(m3, s3, np.sqrt(max(w2 - x2 * x2, 0.0)))  # noqa: E731
        return integrate.quad(f, lo, hi, points=pts or None, epsabs=0, epsrel=epsrel, limit=400)[0]

    lo, hi = max(-radius, m1 - 12 * s1), min(radius, m1 + 12 * s1)
    if lo >= hi:
        return 0.0
    rho = np.hypot(m2, m3)
    edge = np.sqrt(max(radius**2 - rho**2, 0.0))
    # Tangent points: where the inner chord's switch points (h = |m3|) merge.
    tangent = np.sqrt(max(radius**2 - m3 * m3, 0.0))
    pts = [p for p in (m1, edge, -edge, tangent, -tangent) if lo < p < hi]
    f = lambda x1: pdf(x1, m1, s1) * inner(x1)  # noqa: E731
    return integrate.quad(f, lo, hi, points=pts or None, epsabs=0, epsrel=epsrel, limit=400)[0]


def polar_quad_pc(mean, cov, radius: float, epsrel: float = 1e-11) -> float:
    """Polar-coordinate oracle (for sigma_1, sigma_2 >~ R/10, where the angular integrand is
    smooth): principal axes, x3 = smallest variance in closed form,
        P = int_0^R D(rho) rho A(rho) drho,   A(rho) = int_0^2pi p1(rho cos t) p2(rho sin t) dt,
    D(rho) = P(|x3| <= sqrt(R^2 - rho^2)); radial break at the switch radius sqrt(R^2 - m3^2)
    and +-8 layer widths around it. Independent of the Cartesian nesting of nested_quad_pc."""
    m, lam = principal(mean, cov)
    s = np.sqrt(lam)
    m3, s3 = m[0], s[0]
    (m1, m2), (s1, s2) = m[[2, 1]], s[[2, 1]]

    def ang(rho):
        f = lambda t: np.exp(  # noqa: E731
            -0.5 * ((rho * np.cos(t) - m1) / s1) ** 2 - 0.5 * ((rho * np.sin(t) - m2) / s2) ** 2
        )
        peak = np.arctan2(m2, m1) % (2 * np.pi)
        pts = [p for p in (peak, np.pi / 2, np.pi, 1.5 * np.pi) if 0 < p < 2 * np.pi]
        val = integrate.quad(f, 0, 2 * np.pi, points=pts, epsabs=0, epsrel=epsrel, limit=400)[0]
        return val / (2 * np.pi * s1 * s2)

    def g(rho):
        return _interval_mass(m3, s3, np.sqrt(max(radius**2 - rho**2, 0.0))) * rho * ang(rho)

    rs = np.sqrt(max(radius**2 - m3 * m3, 0.0))
    width = s3 * abs(m3) / max(rs, 1e-300)
    pts = sorted({p for k in (-8, -2, 0, 2, 8) for p in [rs + k * width] if 0 < p < radius})
    return integrate.quad(g, 0, radius, points=pts or None, epsabs=0, epsrel=epsrel, limit=400)[0]


def needle_quad_pc(mean, cov, radius: float, epsrel: float = 1e-11) -> float:
    """Needle oracle (for sigma_1 >~ R >> sigma_2, sigma_3): principal axes, the LARGEST
    variance x1 in closed form (smooth there), adaptive quadrature over the small (x2, x3)
    blob, unrotated: outer x2 (middle), inner x3 (smallest), limits +-12 sigma clipped to the
    chord; break points at the means and where the chord end meets the x3 mean. Differs from
    nested_quad_pc (which puts the smallest axis in closed form and can miss the blob-scale
    curvature of a thin needle's cross-section) and from rvops' rotated fixed rules."""
    m, lam = principal(mean, cov)
    s = np.sqrt(lam)
    (mb, ma, m1), (sb, sa, s1) = m, s

    def pdf(x, mu, sd):
        return np.exp(-0.5 * ((x - mu) / sd) ** 2) / (sd * np.sqrt(2.0 * np.pi))

    def inner(xa):
        w2 = radius**2 - xa * xa
        if w2 <= 0:
            return 0.0
        w = np.sqrt(w2)
        lo, hi = max(-w, mb - 12 * sb), min(w, mb + 12 * sb)
        if lo >= hi:
            return 0.0
        f = lambda xb: pdf(xb, mb, sb) * _interval_mass(m1, s1, np.sqrt(max(w2 - xb * xb, 0.0)))  # noqa: E731
        pts = [p for p in (mb,) if lo < p < hi]
        return integrate.quad(f, lo, hi, points=pts or None, epsabs=0, epsrel=epsrel, limit=400)[0]

    lo, hi = max(-radius, ma - 12 * sa), min(radius, ma + 12 * sa)
    if lo >= hi:
        return 0.0
    edge = np.sqrt(max(radius**2 - mb * mb, 0.0))
    pts = [p for p in (ma, edge, -edge) if lo < p < hi]
    f = lambda xa: pdf(xa, ma, sa) * inner(xa)  # noqa: E731
    return integrate.quad(f, lo, hi, points=pts or None, epsabs=0, epsrel=epsrel, limit=400)[0]


def brute_force_ellipsoid_distance(point, center, half_sizes, rotation, n_grid: int = 150) -> float:
    """Signed distance from point to the ellipsoid surface {center + R diag(a) u, |u| = 1}:
    dense (theta, phi) grid, then Nelder-Mead refinement from the best grid points."""
    a = np.asarray(half_sizes, float)
    y = np.asarray(rotation, float).T @ (np.asarray(point, float) - np.asarray(center, float))

    def surf(th, ph):
        return np.stack(
            [a[0] * np.sin(th) * np.cos(ph), a[1] * np.sin(th) * np.sin(ph), a[2] * np.cos(th)], -1
        )

    th, ph = np.meshgrid(
        np.linspace(0, np.pi, n_grid), np.linspace(-np.pi, np.pi, 2 * n_grid), indexing="ij"
    )
    d2 = np.sum((surf(th, ph) - y) ** 2, axis=-1)
    best = np.argsort(d2, axis=None)[:3]
    dist = np.inf
    for k in best:
        i, j = np.unravel_index(k, d2.shape)
        res = optimize.minimize(
            lambda v: np.sum((surf(v[0], v[1]) - y) ** 2),
            [th[i, j], ph[i, j]],
            method="Nelder-Mead",
            options={"xatol": 1e-13, "fatol": 1e-28, "maxiter": 4000},
        )
        dist = min(dist, np.sqrt(res.fun))
    inside = np.sum((y / a) ** 2) < 1.0
    return float(-dist if inside else dist)


def inward_speed_reference(m, var):
    """E[(-X)^+] for X ~ N(m, var): s [phi(k) - k Phi(-k)], k = m / s; max(-m, 0) at s = 0."""
    s = np.sqrt(np.maximum(var, 0))
    k = np.where(s > 0, m / np.where(s > 0, s, 1), 0)
    val = s * (np.exp(-0.5 * k * k) / np.sqrt(2 * np.pi) - 0.5 * k * erfc(k / np.sqrt(2)))
    return np.where(s > 0, np.maximum(val, 0), np.maximum(-m, 0))


def thin_axis_entry_rate(mean, cov, radius, n_panels=80, n_gl=16, n_psi=8192, width=14.0):
    """Entry rate (1/s) into |r| <= radius for (r, v) ~ N(mean, cov): R int dz int dpsi of
    N3(x) E[(-u.v)^+ | x], z along the thinnest axis of A (its sharp factor, resolved by
    n_panels x n_gl Gauss-Legendre nodes), psi about it by the trapezoid rule; A^-1 from the
    eigendecomposition (no clip: any eigenvalue > 0)."""
    A, B, C = cov[:3, :3], cov[3:, :3], cov[3:, 3:]
    lam, V = np.linalg.eigh(A)
    e3, e1, e2 = V[:, 0], V[:, 1], V[:, 2]
    s3 = np.sqrt(lam[0])
    m3 = mean[:3] @ e3
    lo, hi = max(-radius, m3 - width * s3), min(radius, m3 + width * s3)
    if hi <= lo:
        return 0.0
    q1 = B @ (V / lam) @ V.T
    q2 = C - q1 @ B.T
    q2 = 0.5 * (q2 + q2.T)
    log_z = 0.5 * np.sum(np.log(2 * np.pi * lam))
    x, w = np.polynomial.legendre.leggauss(n_gl)
    edges = np.linspace(lo, hi, n_panels + 1)
    half = 0.5 * np.diff(edges)[:, None]
    z = (0.5 * (edges[:-1, None] + edges[1:, None]) + half * x).ravel()
    wz = (half * w).ravel()
    psi = np.arange(n_psi) * 2 * np.pi / n_psi
    ring = np.cos(psi)[None, :, None] * e1 + np.sin(psi)[None, :, None] * e2
    total = 0.0
    for i in range(0, z.size, 64):
        zz = z[i : i + 64, None, None]
        pos = np.sqrt(np.maximum(radius**2 - zz**2, 0.0)) * ring + zz * e3
        u, d = pos / radius, pos - mean[:3]
        dv = d @ V
        q = np.sum(dv * dv / lam, -1)
        m = np.einsum("...i,...i->...", u, mean[3:] + d @ q1.T)
        var = np.einsum("...i,ij,...j->...", u, q2, u)
        f = radius * np.exp(-0.5 * q - log_z) * inward_speed_reference(m, var)
        total += np.sum(f.sum(1) * (2 * np.pi / n_psi) * wz[i : i + 64])
    return float(total)
