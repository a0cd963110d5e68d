"""Rigorous bounds on the signed distance from the target to the k-sigma ellipsoid, and its
exact minimum over a predicted arc by branch and bound (Posch sec. 4.2, Eberly's distance).

The numpy bounds here are the reference implementations of the compiled per-point kernel in
``arc_scan`` (tests/safety/test_arc_scan.py checks the two agree); the assessment's hot path
uses the kernel through ``Arc.scan``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rvops.safety.arc_scan import supporting_planes_at
from rvops.safety.eberly import ellipsoid_distance_at
from rvops.safety.indicators import Arc
from rvops.safety.invariants import INVARIANT_ERR_PLAIN, ArcInvariants


def ellipsoid_distance_bounds(
    mean: ArrayLike, cov: ArrayLike, k: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cheap rigorous bounds (lower, upper, M) on the signed target-to-ellipsoid distance.

    mean (..., 3) m, cov (..., 3, 3) m^2; see ``ellipsoid_bounds_from`` and
    ``supporting_planes`` (both applied here).
    """
    invariants = ArcInvariants.of(mean, cov)
    lower, upper, M = ellipsoid_bounds_from(invariants, k)
    return np.maximum(lower, supporting_planes(invariants, k)), upper, M


def ellipsoid_bounds_from(
    invariants: ArcInvariants, k: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bounds (lower, upper) on the signed distance from the origin to the k-ellipsoid surface
    and the Mahalanobis distance M of the origin, from the shared invariants.

    lambda_min >= det / tr(adj C) (since lambda_mid lambda_max <= the sum of principal 2x2
    minors), lambda_max <= tr. Outside (M > sqrt k) the surface point on the segment
    mean->origin gives d <= |rho| (1 - sqrt(k) / M) and whitening gives
    d >= (M - sqrt k) sqrt(lambda_min), and supporting planes normal to rho and to C^-1 rho
    give d >= u . rho - sqrt(k u^T C u); inside, d >= |rho| (1 - sqrt(k) / M) (ray through the
    origin), d >= -sqrt(k min_i C_ii) (minor semi-axis, Rayleigh) and
    d <= -(sqrt k - M) sqrt(lambda_min); always |rho| - sqrt(k lambda_max) <= d <=
    |rho| - sqrt(k lambda_min) (the ellipsoid lies between the balls of radii sqrt(k lambda)).
    Both are widened by the invariants' rounding error (``ArcInvariants.distance_margin``);
    where it is not small (``ArcInvariants.trusted``) only |rho| - sqrt(k tr C) and
    -sqrt(k min_i C_ii) remain below and nothing above.
    """
    rho = np.sqrt(invariants.rho2)
    M = np.sqrt(invariants.M2)
    sk = np.sqrt(k)
    with np.errstate(divide="ignore", invalid="ignore"):
        sqrt_lam_min = np.sqrt(
            np.clip(np.nan_to_num(invariants.det / invariants.tr_adj), 0.0, None)
        )
        ray = np.where(M > 0, rho * (1.0 - sk / M), -np.inf)
    outside = sk < M
    # inside: the chord through the origin along a unit u meets the surface within
    # (sqrt(b^2 + q (k - M^2)) - |b|) / q, q = u^T C^-1 u, b = u^T C^-1 rho; u = the axes
    inside_lower = np.maximum(ray, -np.sqrt(k * invariants.min_diag))
    with np.errstate(divide="ignore", invalid="ignore"):
        slack = np.clip(k - invariants.M2, 0.0, None)
        for A_ii, v_i in zip(
            (invariants.adj[0], invariants.adj[3], invariants.adj[5]), invariants.v
        ):
            q, b = A_ii / invariants.det, np.abs(v_i / invariants.det)
            chord = (np.sqrt(b * b + q * slack) - b) / q
            inside_lower = np.maximum(inside_lower, np.nan_to_num(-chord, nan=-np.inf))
    lower = np.maximum(
        rho - np.sqrt(k * invariants.tr), np.where(outside, (M - sk) * sqrt_lam_min, inside_lower)
    )
    upper = np.minimum(np.where(outside, ray, -(sk - M) * sqrt_lam_min), rho - sk * sqrt_lam_min)
    # rounding of the invariants: widen by their error, or keep only the det-free bounds
    trusted = invariants.trusted
    lower = np.where(trusted, lower, np.maximum(
        rho - np.sqrt(k * invariants.tr), -np.sqrt(k * invariants.min_diag)))  # fmt: skip
    upper = np.where(trusted, upper, np.inf)
    margin = invariants.distance_margin(k)
    return lower - margin, upper + margin, M


def supporting_planes(invariants: ArcInvariants, k: float) -> np.ndarray:
    """max over a few unit u of u . rho - sqrt(k u^T C u) <= the signed distance.

    The ellipsoid lies in the half-space u . r >= u . rho - sqrt(k u^T C u) for every unit u,
    so the origin is at least that far from it (and, inside, at most that far from the
    surface). The maximum over u is the distance itself, attained at u ∝ (C + l I)^-1 rho for
    the Lagrange multiplier l of the nearest point; we try u = rho, u = C^-1 rho (l = 0, inf)
    and u = adj(C + l I) rho = adj(C) rho + l (tr C rho - C rho) + l^2 rho (3x3 identity) at
    two estimates of l (isotropic nearest point l = s |rho| / sqrt(k) - s^2 with s^2 the
    variance along rho, resp. |rho|^2 / M^2).
    """
    sk = np.sqrt(k)
    rho2, M2 = invariants.rho2, invariants.M2
    a, b, c, d, e, f = invariants.c
    best = np.full(rho2.shape, -np.inf)
    # where the invariants are not trusted, u^T C u and u . rho are widened by their rounding
    # error (|u|^T |C| |u| <= tr C |u|^2), so any u still gives a bound
    slack = np.where(invariants.trusted, 0.0, INVARIANT_ERR_PLAIN)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        s_rho = invariants.quad / rho2
        s_fis = rho2 / M2
        lams = (0.0, None, np.sqrt(s_rho * rho2 / k) - s_rho, np.sqrt(s_fis * rho2 / k) - s_fis)
        for lam in lams:
            if lam is None:
                u = invariants.m
            else:
                lam = np.clip(np.nan_to_num(lam), 0.0, None)
                u = tuple(
                    v_i + lam * (invariants.tr * m_i - u_i) + lam * lam * m_i
                    for v_i, m_i, u_i in zip(invariants.v, invariants.m, invariants.u)
                )
            un = np.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
            uCu = (a * u[0] * u[0] + d * u[1] * u[1] + f * u[2] * u[2]
                   + 2.0 * (b * u[0] * u[1] + c * u[0] * u[2] + e * u[1] * u[2]))  # fmt: skip
            urho = u[0] * invariants.m[0] + u[1] * invariants.m[1] + u[2] * invariants.m[2]
            uCu = np.where(slack > 0, uCu + slack * invariants.tr * un * un, uCu)
            urho = np.where(slack > 0, urho - slack * np.sqrt(rho2) * un, urho)
            plane = (urho - sk * np.sqrt(np.clip(uCu, 0.0, None))) / un
            best = np.maximum(best, np.nan_to_num(plane, nan=-np.inf, posinf=-np.inf))
    return best - np.where(slack > 0, 0.0, invariants.distance_margin(k))


def _within(lower: np.ndarray, cutoff: np.ndarray) -> np.ndarray:
    """lower <= cutoff up to a rounding allowance (the bounds and Eberly's value are computed
    differently, so a point equal to the minimum must not be pruned by its last ulp)."""
    return lower <= cutoff + 1e-12 * (np.abs(cutoff) + 1.0)


def order_by_epoch(epoch: np.ndarray, values: np.ndarray, epochs: int) -> np.ndarray:
    """``np.lexsort((values, epoch))`` (stable: by epoch, then value, then position) as two
    stable sorts, the epoch's a radix sort on 16-bit keys where ``epochs`` fits (~2x faster
    than lexsort on the ~10^4 screened points of a batch)."""
    by_value = np.argsort(values, kind="stable")
    keys = epoch[by_value]
    if epochs <= np.iinfo(np.int16).max:
        keys = keys.astype(np.int16)
    return by_value[np.argsort(keys, kind="stable")]


def rank_in_epoch(epoch: np.ndarray) -> np.ndarray:
    """Position of every entry within its run of equal values of the sorted ``epoch``."""
    if epoch.size == 0:
        return np.zeros(0, np.int64)
    starts = np.flatnonzero(np.r_[True, epoch[1:] != epoch[:-1]])
    counts = np.diff(np.r_[starts, epoch.size])
    return np.arange(epoch.size) - np.repeat(starts, counts)


def min_ellipsoid_distance(
    arc: Arc, k: float, radius_m: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact min over the grid of the signed ellipsoid distance, evaluating few points.

    Branch and bound: Eberly's distance is evaluated at the points with the lowest rigorous
    lower bounds (2, 8, 32, ... per epoch and round, all epochs in one call); every exact
    value is an upper bound on the minimum, and a point whose lower bound exceeds the best
    value found (+ a rounding allowance) cannot hold the minimum and is dropped. The points
    that survive the first screen are kept as a list sorted by bound within each epoch, so a
    round touches only them (not the B x G grid).
    """
    scan = arc.scan(radius_m, k)
    B = arc.shape[0]
    cutoff = scan.ellipsoid_upper.min(1)  # rigorous: the minimum is <= every upper bound
    bi, gi = np.nonzero(_within(scan.ellipsoid_lower, cutoff[:, None]))
    # second stage: the supporting-plane bounds, only where the cheap bounds do not prune
    lower = np.maximum(
        scan.ellipsoid_lower[bi, gi], supporting_planes_at(arc.means, arc.cov6, bi, gi, k)
    )
    keep = _within(lower, cutoff[bi])
    bi, gi, lower = bi[keep], gi[keep], lower[keep]
    order = order_by_epoch(bi, lower, B)  # by epoch, then by lower bound
    bi, gi, lower = bi[order], gi[order], lower[order]
    rank = rank_in_epoch(bi)  # position within its epoch
    best = np.full(B, np.inf)  # smallest Eberly value so far
    idx = np.zeros(B, np.int64)
    start, per_round = 0, 2
    while bi.size:
        sel = rank < start + per_round  # the next lowest bounds of every live epoch
        d = ellipsoid_distance_at(arc.means, arc.cov6, bi[sel], gi[sel], k)
        eb, eg = bi[sel], gi[sel]
        first = np.lexsort((d, eb))  # each epoch's smallest d comes first in its run
        first = first[np.r_[True, eb[first][1:] != eb[first][:-1]]]
        better = d[first] < best[eb[first]]
        best[eb[first][better]] = d[first][better]
        idx[eb[first][better]] = eg[first][better]
        cutoff = np.minimum(cutoff, best)
        rest = ~sel & _within(lower, cutoff[bi])
        bi, gi, lower, rank = bi[rest], gi[rest], lower[rest], rank[rest]
        start, per_round = start + per_round, per_round * 4
    hit = np.asarray((k >= scan.mahalanobis2).any(1))
    return best, idx, hit
