"""Hall's collision rate: the expected number of entries into the hard-body sphere per second.

For a relative state (r, v) ~ N([mu_r, mu_v], [[A, B^T], [B, C]]) at one instant, the rate at
which probability enters the sphere |r| = R through its surface is (Hall, "Expected Collision
Rates for Tracked Satellites", JSR 58(3) 2021; the 3D-Nc integrand of CARA's
``Pc3D_Hall.m``, ``Ncdot_integrand``, after Coppola 2012a eq. 31, 36, 37)

    Ndot = R^2 \\oint N3(R u; mu_r, A) nu(u) dOmega,
    nu(u) = E[(-u.v)^+ | r = R u] = s [phi(k) - k Phi(-k)],  k = m / s,
    m = u.(mu_v + B A^-1 (R u - mu_r)),  s^2 = u^T (C - B A^-1 B^T) u,

the inward flux of the position density through the surface, each point weighted by the mean
inward radial speed of the trajectories there (nu -> max(0, -m) when s = 0, Coppola eq. 39).
``exits=True`` gives the outward flux (v -> -v); entries - exits = d/dt P(|r| <= R), an
identity the tests use.

The sphere integral, in the principal frame of A (eigenvalues l1 >= l2 >= l3, mean m):

1. Transverse Gauss-Hermite (needles and small blobs inside the chord disc). With the long
   axis x1 as the pole, each hemisphere x1 = +-h(x2, x3), h = sqrt(R^2 - x2^2 - x3^2), has
   dA = (R / h) dx2 dx3 and the density factorises, so
   Ndot = E over (x2, x3) ~ N of [1_{rho < R} (R/h) sum_+- p1(+-h) nu(+-h, x2, x3)],
   a smooth expectation when the (x2, x3) blob lies inside the disc by HERMITE_MARGIN sigmas
   and nu has no sharp kink in it: tensor Gauss-Hermite of orders 8 and 12, the estimate
   their difference plus the integrand beyond nu's kink (``entry_rate_kernel.kink_content``),
   accepted when it is within HERMITE_AGREEMENT of the rate.
2. Patch rule (small blobs on the surface: the patch of the density on the sphere, out to
   Mahalanobis^2 76 above the gap, within R / 2 of its peak). Gauss-Hermite of orders 8 and
   12 in the tangent plane at the Mahalanobis-nearest surface point, weighted by the
   Lagrangian's Gaussian there; the sphere beyond the patch is bounded (closed-form bound x
   exp(-38)) and added to the estimate; accepted when the orders agree to 1e-7
   (``entry_rate_patch``).
3. Band rule (thin covariances, sqrt(l3) <= BAND_THIN R, the band clear of the poles by
   BAND_MARGIN thin sigmas). With the thin axis x3 as the pole, z = x3 and psi the angle
   about it, the area element is R dz dpsi (Archimedes) and the density factorises, so
   Ndot = E over z ~ N(m3, l3) of [R int p12 nu dpsi]: Gauss-Hermite of orders 3 and 5 in z
   (the psi integral varies on the scale of the other axes, not of sigma_3), and per z node
   Clenshaw-Curtis pieces in psi split about each local minimum of the transverse
   Mahalanobis distance on the band's circle (at most two) at multiples of its angular
   sigma, every 40 degrees, and at nu's kinks +-3 boundary-layer widths. The psi error
   estimate extrapolates the nested rules' (n = 6, 3, 2 intervals) differences assuming
   geometric convergence, with one factor of the ratio as a margin; where a circle's
   estimate is above BAND_PSI_TARGET x BAND_AGREEMENT of its integral and the surface gap
   is within BAND_REFINE_GAP2, the pieces above their share are halved (at most three
   times), each half's estimate then at least half its parent's change (the halves' nested
   rules can agree by chance near an unresolved kink: 3x short on 1 of 12 measured cases
   without it). The z estimate is the two orders' difference. Accepted when the estimate is
   <= BAND_AGREEMENT of the rate (``entry_rate_band``).
4. Split product rule (the rest; ``entry_rate_split``). Spherical coordinates (theta, psi) about a pole axis: the
   long axis when the transverse blob is compact (sigma_2 < POLE_SWITCH R), else the thin
   axis (pancakes: the sharp factor is then p3 along the pole), or, where no axis is sharp
   (sigma_3 >= BROAD_POLE R), the principal axis nearest the gradient of the conditional
   mean radial speed (``entry_rate_split._kink_pole``: nu's kink then crosses the meridians steeply, far
   from the pole; where it passes the pole within a small angle, the theta integral jumps
   across that angle in psi and the trapezoid in psi converges only as ~h^2.5). theta is split at
   the images of the pole Gaussian's mean +-(2, 5) sigma and of the transverse blob's radius
   +-(2, 5) sigma (both caps), around the density's peak on the sphere (the Mahalanobis-
   nearest surface point), at multiples of pi/4 and, per psi node, where the radial
   mean velocity changes sign (nu's kink) +-3 boundary-layer widths; psi at the peak's angle
   +-(1, 2.5, 6) of the patch's angular sigma, or (blob around the pole, broad blobs) a periodic
   trapezoid rule: PERIODIC_NODES nodes, or for the broad cases the fewest of
   PERIODIC_LADDER whose nested psi rules agree to SPLIT_AGREEMENT (the integral is analytic in
   psi there: the error falls ~100x per doubling from 16 nodes on the diffuse covariances of a
   lost filter). Pieces whose density bound is negligible are skipped. Clenshaw-Curtis
   (7 nodes) on each piece, with the nested 4-node rule as the check. The error estimate is
   the psi rule's difference (the 7-node theta rule on all psi nodes and on every other one)
   plus the theta rule's (7 against 4 nodes on the coarse psi nodes): kept apart, since the
   two can cancel. A kink passing within a small angle of the thin-axis pole (sigma_3 <
   BROAD_POLE R) is a feature of that width in psi that 32 and 64 nodes can miss alike: the
   estimate can then fall short of the error (2x measured at sigma_3 = 0.07 R).

All four are compiled (numba, ``entry_rate_kernel``, ``entry_rate_patch``, ``entry_rate_band``). The small-HBR limit pi R^2 N3(0) E|...|
(CARA's ``Ncdot_SmallHBR``) is NOT used: rendezvous has R comparable to sigma.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import CovarianceError, InputError
from rvops.safety import entry_rate_kernel as kernel
from rvops.safety.entry_rate_band import band_rate
from rvops.safety.entry_rate_patch import Q_PATCH, patch_gate, patch_rate
from rvops.safety.entry_rate_split import CC, CC_ORDER, clenshaw_curtis, split_rule
from rvops.safety.flow_bound import flow_bound, worth_trying
from rvops.safety.sphere_bounds import (
    SHELLS,
    ellipsoid_areas,
    inward_speed_bound,
    max_eig_sym3,
    surface_dual,
)

# Eigenvalues of A clipped below (CLIP_FRACTION R)^2, as CARA clips at (Fclip HBR)^2 with
# Fclip = 1e-4 (Pc3D_Hall.m, CovRemEigValClip), so that the rules resolve the density. The
# clipped covariance's rate can differ from the true one by O(1) (measured against a
# brute-force quadrature: 4.9 against 0.53 for a blob 3e-5 R thin along the surface normal,
# its mean two thin sigmas outside), so where the clip acts the error estimate carries a
# rigorous bound on the difference (``_clip_err``).
CLIP_FRACTION = 1e-4
# The eigenvalue floor of the true covariance's rate bound in ``_clip_err`` (A may be singular)
BOUND_CLIP_FRACTION = 1e-12
HERMITE_ORDERS = (8, 12)
HERMITE_MARGIN = 5.0  # transverse sigmas between the blob's edge and the chord disc's rim
HERMITE_AGREEMENT = 1e-7  # relative agreement of the two Gauss-Hermite orders to accept
BAND_THIN = 0.05  # sqrt(lam_3) / R at or below which the band rule is tried
BAND_MARGIN = 6.0  # thin-axis sigmas between the band's edge and the pole
BAND_ORDERS = (3, 5)  # Gauss-Hermite orders across the band
BAND_AGREEMENT = 1e-4  # relative agreement of the band rule's lower rules to accept it
BAND_PSI_TARGET = 0.5  # of BAND_AGREEMENT: the psi estimate per circle its halvings aim at
# Surface gap (Mahalanobis^2) beyond which the band rule's psi pieces are not halved (the split
# rule answers where the first pass is not tight): out there the circle integral varies
# exponentially in z and the two z orders can agree while both miss (16x short measured at
# gap2 = 55 once halvings had settled psi). Within it, 32 of 32 measured cases held.
BAND_REFINE_GAP2 = 36.0
# Above this x the floor on its coarse rungs, ``flow_bound`` stops: the fine rungs took it from
# at most ~40x the floor to below it on the measured approach cases (1e17x and more after the
# burn, where it drops nothing)
FLOW_GIVE_UP = 1e12
_BAND_PSI_WIDTHS = (-6.0, -4.0, -2.5, -1.5, -0.5, 0.5, 1.5, 2.5, 4.0, 6.0)
_CIRCLE_SAMPLES = 64


def _gauss_hermite(n: int) -> tuple[np.ndarray, np.ndarray]:
    z, w = np.polynomial.hermite_e.hermegauss(n)
    return z, w / w.sum()


_GH = tuple(_gauss_hermite(n) for n in HERMITE_ORDERS)
_BAND_Z = np.concatenate([_gauss_hermite(n)[0] for n in BAND_ORDERS])
_BAND_W_LO = np.concatenate([_gauss_hermite(BAND_ORDERS[0])[1], np.zeros(BAND_ORDERS[1])])
_BAND_W_HI = np.concatenate([np.zeros(BAND_ORDERS[0]), _gauss_hermite(BAND_ORDERS[1])[1]])
# the band rule's three nested Clenshaw-Curtis rules on the 7 nodes: n = 6, 3, 2 intervals
_BAND_CC = (CC[0], np.stack([CC[1], CC[2], np.zeros(CC_ORDER + 1)]))
_BAND_CC[1][2, ::3] = clenshaw_curtis(2)[1]


def _check(
    mean: ArrayLike, cov: ArrayLike, radius_m: ArrayLike
) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, ...]]:
    mean = np.asarray(mean, dtype=float)
    cov = np.asarray(cov, dtype=float)
    if mean.shape[-1:] != (6,) or cov.shape[-2:] != (6, 6):
        raise InputError(
            f"entry_rate: mean (..., 6) and cov (..., 6, 6), got {mean.shape}, {cov.shape}"
        )
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
        raise InputError("entry_rate: mean and covariance must be finite")
    r = np.asarray(radius_m, dtype=float)
    if np.any(~np.isfinite(r)) or np.any(r < 0):
        raise InputError(f"entry_rate: radius_m must be finite and >= 0, got {radius_m!r}")
    shape = np.broadcast_shapes(mean.shape[:-1], cov.shape[:-2], r.shape)
    return (
        np.broadcast_to(mean, shape + (6,)).reshape(-1, 6),
        np.broadcast_to(cov, shape + (6, 6)).reshape(-1, 6, 6),
        np.broadcast_to(r, shape).reshape(-1),
        shape,
    )


class Blocks(NamedTuple):
    """The integrand's parameters in the principal frame of A (N cases): eigenvalues lam
    (N, 3) descending (clipped), mean m (N, 3), mean velocity mv (N, 3), Q1 = B A^-1 and
    Q2 = C - B A^-1 B^T (N, 3, 3; rows velocity, columns position)."""

    lam: np.ndarray
    m: np.ndarray
    mv: np.ndarray
    Q1: np.ndarray
    Q2: np.ndarray


def principal_blocks(
    mean: np.ndarray, cov: np.ndarray, radius_m: np.ndarray, exits: bool = False,
    clip_fraction: float = CLIP_FRACTION,
) -> tuple[Blocks, np.ndarray]:  # fmt: skip
    """``Blocks`` for N flat cases and the frame's axes V (N, 3, 3) as columns, the
    eigenvalues clipped below (clip_fraction R)^2."""
    A = 0.5 * (cov[:, :3, :3] + np.swapaxes(cov[:, :3, :3], -1, -2))
    lam, V = np.linalg.eigh(A)
    if np.any(lam[:, 0] < -1e-9 * np.maximum(lam[:, -1], 1e-300)):
        raise CovarianceError("entry_rate: position covariance is not positive semi-definite")
    lam, V = lam[:, ::-1], V[:, :, ::-1]
    lam = np.maximum(lam, (clip_fraction * np.maximum(radius_m, 1e-300))[:, None] ** 2)
    Vt = np.swapaxes(V, -1, -2)
    m = np.einsum("nij,nj->ni", Vt, mean[:, :3])
    mv = np.einsum("nij,nj->ni", Vt, mean[:, 3:])
    Bp = Vt @ cov[:, 3:, :3] @ V  # cov(v, r) in the frame
    Cp = Vt @ cov[:, 3:, 3:] @ V
    Q1 = Bp / lam[:, None, :]  # B Lambda^-1
    Q2 = Cp - Q1 @ np.swapaxes(Bp, -1, -2)
    Q2 = 0.5 * (Q2 + np.swapaxes(Q2, -1, -2))
    if exits:
        mv, Q1 = -mv, -Q1
    return Blocks(lam, m, mv, Q1, Q2), V


def _bound(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, gap2: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(bound, log C): the rate bound C exp(-gap2 / 2) = area x peak surface density x max nu."""
    # |Q1|_2^2 = lambda_max(Q1^T Q1); upper bounds keep the rate bound rigorous
    q1 = np.sqrt(np.maximum(max_eig_sym3(np.swapaxes(Q1, -1, -2) @ Q1), 0.0))
    s_max = np.sqrt(np.maximum(max_eig_sym3(Q2), 0.0))
    nu_max = np.linalg.norm(mv, axis=1) + q1 * (np.linalg.norm(m, axis=1) + r) + s_max
    with np.errstate(divide="ignore"):
        log_c = np.log(4.0 * np.pi * r**2 * nu_max) - 0.5 * np.log((2 * np.pi) ** 3 * lam.prod(1))
    return np.exp(log_c - 0.5 * gap2), log_c


def _local_bound(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, gap2: np.ndarray, t: np.ndarray, loose: np.ndarray,
) -> np.ndarray:  # fmt: skip
    """A rate bound <= ``loose`` (``_bound``'s) from shells of the density around its peak.

    With the dual multiplier t of the surface gap (``sphere_bounds.surface_dual``), on the
    sphere q(x) = (x - m)^T Lambda^-1 (x - m) equals the Lagrangian q(x) + t (|x|^2 - R^2) =
    g(t) + (x - x_t)^T D (x - x_t), D = Lambda^-1 + t I, x_t = m / (1 + t lambda) (exact).
    So the shell gap2 + K_(k-1) < q <= gap2 + K_k lies in the ellipsoid (x - x_t)^T D
    (x - x_t) <= K_k + (gap2 - g), where the density is <= exp(-K_(k-1) / 2) of its bound in
    ``_bound``, the conditional mean of u.v (u = x / R), (x^T (mv - Q1 m) + x^T Q1 x) / R, is
    at least its value at x_t minus the linear and quadratic terms' largest change over the
    ellipsoid, nu is at most ``inward_speed_bound`` of that and lambda_max(Q2) (nu decreases in
    the mean and grows with the variance), and the area is at most that of the sphere inside
    the ellipsoid's bounding box (``box_area_bound``). Beyond the last shell: loose exp(-K_last / 2).
    """
    D = 1.0 / lam + t[:, None]
    ok = np.all(D > 0, axis=1)
    D = np.where(ok[:, None], D, 1.0)
    dh = 1.0 / np.sqrt(D)
    x_t = m / (1.0 + t[:, None] * lam)
    g = t * (np.sum(m * m / (1.0 + t[:, None] * lam), 1) - r**2)
    extra = np.maximum(gap2 - g, 0.0) + 1e-9 * (np.abs(g) + gap2 + 1.0)
    b = mv - np.einsum("nij,nj->ni", Q1, m)
    q1x = np.einsum("nij,nj->ni", Q1, x_t)
    grad = b + q1x + np.einsum("nji,nj->ni", Q1, x_t)  # of x^T b + x^T Q1 x at x_t
    mu0 = (np.sum(x_t * b, 1) + np.sum(x_t * q1x, 1)) / r
    S = 0.5 * (Q1 + np.swapaxes(Q1, -1, -2)) * dh[:, :, None] * dh[:, None, :]
    c_quad = np.maximum(np.maximum(max_eig_sym3(S), max_eig_sym3(-S)), 0.0) / r
    c_lin = np.linalg.norm(dh * grad, axis=1) / r
    s2_max = np.maximum(max_eig_sym3(Q2), 0.0)
    q1 = np.sqrt(np.maximum(max_eig_sym3(np.swapaxes(Q1, -1, -2) @ Q1), 0.0))
    nu_max = np.linalg.norm(mv, axis=1) + q1 * (np.linalg.norm(m, axis=1) + r) + np.sqrt(s2_max)
    k_eff = SHELLS[None, :] + extra[:, None]  # (N, K)
    z = np.sqrt(k_eff)
    mu_lo = mu0[:, None] - z * c_lin[:, None] - k_eff * c_quad[:, None]
    nu = np.minimum(inward_speed_bound(mu_lo, s2_max[:, None]), nu_max[:, None])
    area = ellipsoid_areas(x_t, D, r, k_eff)
    sphere = 4.0 * np.pi * r**2
    inner_k = np.exp(-0.5 * np.r_[0.0, SHELLS[:-1]]) * area * nu
    with np.errstate(divide="ignore", invalid="ignore"):
        factor = inner_k.sum(1) / (sphere * nu_max) + np.exp(-0.5 * SHELLS[-1])
    factor = np.where(ok & np.isfinite(factor), factor * (1.0 + 1e-9), 1.0)
    return loose * np.minimum(factor, 1.0)


def rate_upper_bound(mean: ArrayLike, cov: ArrayLike, radius_m: ArrayLike) -> np.ndarray:
    """A rigorous upper bound on the entry rate (...): area x peak surface density x max nu,
    localised (``_local_bound``), or for thin covariances (``_thin``) ``flow_bound``'s where
    it is smaller (the screen's bounds)."""
    mean, cov, r, shape = _check(mean, cov, radius_m)
    blocks, _ = principal_blocks(mean, cov, r)
    gap2, t = surface_dual(blocks.m, blocks.lam, r)
    loose = _bound(*blocks, r, gap2)[0]
    bound = _local_bound(*blocks, r, gap2, t, loose)
    thin = np.nonzero(_thin(blocks.lam, r))[0]
    few = Blocks(*(b[thin] for b in blocks))
    bound[thin] = np.minimum(bound[thin], flow_bound(*few, r[thin]))
    return bound.reshape(shape)


def _thin(lam: np.ndarray, r: np.ndarray) -> np.ndarray:
    """(N,) bool: sqrt(lam_3) <= BAND_THIN R, the covariances the band rule and the outflow
    bound are tried on."""
    return np.sqrt(lam[:, 2]) <= BAND_THIN * r


def _clip_err(
    mean: np.ndarray, cov: np.ndarray, r: np.ndarray, lam: np.ndarray, rate: np.ndarray,
    err: np.ndarray, exits: bool = False,
) -> np.ndarray:  # fmt: skip
    """(N,) a bound on |true rate - clipped rate| where an eigenvalue of A was clipped (lam:
    the clipped ones), 0 elsewhere. The true rate lies in [0, its rigorous bound] (``_bound``,
    ``_local_bound`` with the eigenvalues floored at (BOUND_CLIP_FRACTION R)^2 only), the
    clipped one in [0, rate + err]: the difference is at most the larger of the two."""
    out = np.zeros(r.size)
    idx = np.nonzero((lam[:, 2] <= (CLIP_FRACTION * r) ** 2) & (r > 0))[0]
    if idx.size:
        blocks, _ = principal_blocks(mean[idx], cov[idx], r[idx], exits, BOUND_CLIP_FRACTION)
        gap2, t = surface_dual(blocks.m, blocks.lam, r[idx])
        loose = _bound(*blocks, r[idx], gap2)[0]
        true_bound = _local_bound(*blocks, r[idx], gap2, t, loose)
        out[idx] = np.maximum(np.nan_to_num(true_bound, nan=np.inf), rate[idx] + err[idx])
    return out


def screened_rate(
    mean: ArrayLike, cov: ArrayLike, radius_m: float, floor_rate: float
) -> dict[str, np.ndarray]:
    """The entry rate where its bounds reach ``floor_rate`` (0 elsewhere), for N flat cases,
    with what an adaptive time integration needs: ``rate``, ``err``, ``pruned`` (the closed-
    form bound of ``_bound`` below the floor and no clip error (``_clip_err``) reaching it;
    ``err`` includes that error), ``gap2`` (surface gap), ``log_c`` (that bound
    = exp(log_c - gap2 / 2)), and the position covariance's ``lam`` (N, 3) and axes ``V``
    (N, 3, 3). Where only the localised bound (``_local_bound``) or the outflow bound
    (``flow_bound``, tried before the costly rules, ``_rate``) is below the floor the rate is
    0 too, but the point is not ``pruned``: its closed-form bound is what the integration's
    test for crossings between points extrapolates."""
    mean, cov, r, _ = _check(mean, cov, radius_m)
    (lam, m, mv, Q1, Q2), V = principal_blocks(mean, cov, r)
    gap2, t = surface_dual(m, lam, r)
    bound, log_c = _bound(lam, m, mv, Q1, Q2, r, gap2)
    live = (bound >= floor_rate) & (r > 0)
    idx = np.nonzero(live)[0]
    if idx.size:
        sub = (lam[idx], m[idx], mv[idx], Q1[idx], Q2[idx], r[idx], gap2[idx], t[idx])
        local = _local_bound(*sub, bound[idx])
        idx, local = idx[local >= floor_rate], local[local >= floor_rate]
    rate, err = np.zeros(r.size), np.zeros(r.size)
    if idx.size:
        blocks = Blocks(lam[idx], m[idx], mv[idx], Q1[idx], Q2[idx])
        rate[idx], err[idx] = _rate(blocks, r[idx], gap2[idx], t[idx], (floor_rate, local))
    clip_err = _clip_err(mean, cov, r, lam, rate, err)
    err = np.maximum(err, clip_err)
    live |= (clip_err > 0) & (clip_err >= floor_rate)  # integrated even where the rate is 0
    return {"rate": rate, "err": err, "pruned": ~live, "gap2": gap2, "log_c": log_c,
            "lam": lam, "V": V}  # fmt: skip


def _hermite(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(rate, err, accepted) of the transverse Gauss-Hermite rule."""
    s = np.sqrt(lam)
    rho0 = np.hypot(m[:, 1], m[:, 2])
    gate = (rho0 + HERMITE_MARGIN * s[:, 1] < r) & (r > 0)
    rate, err = np.zeros(r.size), np.full(r.size, np.inf)
    idx = np.nonzero(gate)[0]
    if idx.size:
        args = (lam[idx], m[idx], mv[idx], Q1[idx], Q2[idx], r[idx])
        coarse, fine = (kernel.hermite_rate(*args, *rule) for rule in _GH)
        # both orders can agree by chance across nu's kink; its far side bounds what they miss
        # (computed only where the orders agree: elsewhere the rule is declined anyway)
        diff = np.abs(fine - coarse)
        agree = np.nonzero(diff <= HERMITE_AGREEMENT * fine + 1e-300)[0]
        if agree.size:
            diff[agree] += kernel.kink_content(*(a[agree] for a in args))
        rate[idx], err[idx] = fine, diff
    accepted = gate & (err <= HERMITE_AGREEMENT * rate + 1e-300)
    return rate, err, accepted


def _circle_edges(lam_p: np.ndarray, m_p: np.ndarray, r: np.ndarray) -> np.ndarray:
    """psi split points (N, E) sorted over [0, 2 pi] for the band rule (pole axis 0): about
    each local minimum of the transverse Mahalanobis q(psi) on the band's middle circle (at
    most two: q is a trigonometric polynomial of degree 2), found on _CIRCLE_SAMPLES samples
    and refined by a parabola, at multiples _BAND_PSI_WIDTHS of its angular sigma
    sqrt(2 / q''); and every 40 degrees."""
    rho = np.sqrt(np.maximum(r**2 - m_p[:, 0] ** 2, 0.0))[:, None]
    h = 2.0 * np.pi / _CIRCLE_SAMPLES
    psi = h * np.arange(_CIRCLE_SAMPLES)
    q = ((rho * np.cos(psi) - m_p[:, 1:2]) ** 2 / lam_p[:, 1:2]
         + (rho * np.sin(psi) - m_p[:, 2:3]) ** 2 / lam_p[:, 2:3])  # fmt: skip
    prev, nxt = np.roll(q, 1, axis=1), np.roll(q, -1, axis=1)
    curv = prev - 2.0 * q + nxt
    is_min = (q <= prev) & (q < nxt) & (curv > 0)
    # the two lowest local minima (a degree-2 trigonometric polynomial has at most two)
    order = np.argsort(np.where(is_min, q, np.inf), axis=1)[:, :2]
    ok = np.take_along_axis(is_min, order, 1)
    c2 = np.take_along_axis(curv, order, 1)
    dq = np.take_along_axis(prev - nxt, order, 1)
    safe = np.where(ok, c2, 1.0)
    centre = psi[order] + h * np.clip(0.5 * dq / safe, -1.0, 1.0)
    sigma = np.minimum(h * np.sqrt(2.0 / safe), np.pi / 9.0)
    around = centre[:, :, None] + sigma[:, :, None] * np.asarray(_BAND_PSI_WIDTHS)
    around = np.where(ok[:, :, None], np.mod(around, 2.0 * np.pi), 0.0).reshape(r.size, -1)
    fixed = np.broadcast_to(np.linspace(0.0, 2.0 * np.pi, 10), (r.size, 10))
    return np.sort(np.concatenate([around, fixed], 1), axis=1)


def _band_rule(
    lam: np.ndarray, m: np.ndarray, mv: np.ndarray, Q1: np.ndarray, Q2: np.ndarray,
    r: np.ndarray, gap2: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(rate, err) of the band rule (``entry_rate_band``) for thin cases: the thinnest axis
    as the pole, psi split about the density's peak on the sphere; err is the sum of the
    difference to the lower z rule plus the psi rule's extrapolated error estimate."""
    perm = np.array([2, 0, 1])
    lam_p, m_p, mv_p = lam[:, perm], m[:, perm], mv[:, perm]
    Q1_p, Q2_p = Q1[:, perm][:, :, perm], Q2[:, perm][:, :, perm]
    ps = _circle_edges(lam_p, m_p, r)
    target = np.where(gap2 <= BAND_REFINE_GAP2, BAND_PSI_TARGET * BAND_AGREEMENT, np.inf)
    out = band_rate(lam_p, m_p, mv_p, Q1_p, Q2_p, r, gap2, ps, _BAND_Z, _BAND_W_HI,
                    _BAND_W_LO, *_BAND_CC, target)  # fmt: skip
    return out[:, 0], np.abs(out[:, 0] - out[:, 1]) + out[:, 2]


def _patch(
    blocks: Blocks, r: np.ndarray, gap2: np.ndarray, t: np.ndarray, ok: np.ndarray,
    rate: np.ndarray, err: np.ndarray,
) -> None:  # fmt: skip
    """The patch rule (``entry_rate_patch``) where the transverse rule declined and the patch
    is small against R: accepted (``ok``, ``rate``, ``err`` updated in place) when its two
    orders agree; its estimate adds the sphere beyond the patch (closed-form bound x
    exp(-Q_PATCH / 2))."""
    idx = np.nonzero(~ok & patch_gate(blocks.lam, t, r))[0]
    if idx.size == 0:
        return
    sub = Blocks(*(b[idx] for b in blocks))
    coarse, fine = patch_rate(*sub, r[idx], t[idx], _GH).T
    beyond = _bound(*sub, r[idx], gap2[idx])[0] * np.exp(-0.5 * Q_PATCH)
    p_err = np.abs(fine - coarse) + beyond
    good = p_err <= HERMITE_AGREEMENT * fine + 1e-300
    rate[idx[good]], err[idx[good]] = fine[good], p_err[good]
    ok[idx[good]] = True


def _rate(
    blocks: Blocks, r: np.ndarray, gap2: np.ndarray, t: np.ndarray,
    screen: tuple[float, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(rate, err) from the principal-frame blocks: Gauss-Hermite where accepted, else the
    patch rule where the patch is small and the rule accepted, else the band rule where the
    covariance is thin and the rule accepted, else split. ``screen`` (floor rate, each
    case's best rate bound so far): before the band and split rules, 0 (no error) where the
    outflow bound (``flow_bound``, on thin covariances where ``worth_trying``: on the thick
    ones of conjunctions it dropped 26 of 278 for 7-9 % more CPU) is below the floor."""
    rate, err, ok = _hermite(*blocks, r)
    _patch(blocks, r, gap2, t, ok, rate, err)
    thin_cov = _thin(blocks.lam, r)
    if screen is not None:
        floor_rate, bound = screen
        idx = np.nonzero(~ok & thin_cov)[0]
        sub = Blocks(*(b[idx] for b in blocks))
        tried = np.nonzero(worth_trying(*sub, r[idx], t[idx], bound[idx], floor_rate))[0]
        if tried.size:
            few = Blocks(*(b[tried] for b in sub))
            give_up = FLOW_GIVE_UP * floor_rate
            drop = idx[tried[flow_bound(*few, r[idx[tried]], give_up) < floor_rate]]
            rate[drop], err[drop], ok[drop] = 0.0, 0.0, True
    s3 = np.sqrt(blocks.lam[:, 2])
    thin = ~ok & thin_cov & (np.abs(blocks.m[:, 2]) + BAND_MARGIN * s3 < r)
    idx = np.nonzero(thin)[0]
    if idx.size:
        sub = Blocks(*(b[idx] for b in blocks))
        b_rate, b_err = _band_rule(*sub, r[idx], gap2[idx])
        good = b_err <= BAND_AGREEMENT * b_rate + 1e-300
        rate[idx[good]], err[idx[good]] = b_rate[good], b_err[good]
        ok[idx[good]] = True
    rest = ~ok
    if np.any(rest):
        sub = Blocks(*(b[rest] for b in blocks))
        rate[rest], err[rest] = split_rule(*sub, r[rest], gap2[rest])
    return rate, err


def entry_rate(
    mean: ArrayLike, cov: ArrayLike, radius_m: ArrayLike, exits: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Expected entries per second into |r| <= radius_m (Hall 2021), and its error estimate.

    mean (..., 6) [m, m/s], cov (..., 6, 6): the Gaussian relative state at one instant (a
    predicted one: x = Phi x0, P = Phi P0 Phi^T). radius_m (...) m. Returns (rate, err), each
    (...), 1/s; err is the rule's error estimate (module docstring: embedded rules' differences,
    extrapolated for the band rule's psi integral), and where an eigenvalue of A is below
    (CLIP_FRACTION R)^2 at least a rigorous bound on the clip's effect (``_clip_err``).
    ``exits`` gives the outward rate instead.
    """
    mean, cov, r, shape = _check(mean, cov, radius_m)
    rate, err = np.zeros(r.size), np.zeros(r.size)
    live = r > 0
    if np.any(live):
        blocks, _ = principal_blocks(mean[live], cov[live], r[live], exits)
        gap2, t = surface_dual(blocks.m, blocks.lam, r[live])
        rate[live], err[live] = _rate(blocks, r[live], gap2, t)
        err[live] = np.maximum(err[live], _clip_err(mean[live], cov[live], r[live], blocks.lam,
                                                    rate[live], err[live], exits))  # fmt: skip
    return rate.reshape(shape), err.reshape(shape)
