"""The compiled quadrature sums of ``pc_sphere`` (``rvops.safety.pc.kernels``) against their
numpy forms: the same nodes and cuts evaluated with whole-array temporaries. The numpy forms
are checked against independent oracles in test_probability.py (they were the branches
before being compiled); here the loops must give the same numbers."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from rvops.safety.pc.hermite import HERMITE_RULES
from rvops.safety.pc.kernels import needle_outer_hermite
from rvops.safety.pc.needle import (
    NEEDLE_BULK_SIGMAS,
    NEEDLE_CLIP_SIGMAS,
    NEEDLE_INNER_NODES,
    NEEDLE_TAIL_CUTS,
    needle_frame,
    needle_hermite,
    needle_inner,
)
from rvops.safety.pc.polar import (
    POLAR_ANGULAR_ORDERS,
    POLAR_CUTS_SIGMAS,
    POLAR_NODES_PER_PIECE,
    _polar_modes,
    _polar_pieces,
    polar_plane_pc,
)
from rvops.safety.pc.quadrature import interval_mass, nonempty_pieces, piece_rules

# Same sums in another order: agreement to rounding, relative.
REL = 1e-12
_POLAR_GL = np.polynomial.legendre.leggauss(POLAR_NODES_PER_PIECE)


def polar_group_numpy(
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
    rule, exponentially convergent; order from _polar_modes). The numpy form of the compiled
    ``kernels.polar_rule``: whole-batch temporaries, one angular order for the batch."""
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


def _polar_cases(rng, n):
    """Principal-frame polar cases (sigma_2 >= 0.1 R): pancakes, blobs, far and near means."""
    s = np.sort(10 ** rng.uniform(-3, 1.5, (n, 3)), axis=1)
    s[:, 1] = np.maximum(s[:, 1], 0.1 + 0.05 * rng.random(n))
    s[:, 2] = np.maximum(s[:, 2], s[:, 1])
    m = rng.normal(0, 1, (n, 3)) * (0.5 + s * rng.uniform(0, 4, (n, 1)))
    return m, s * s, np.ones(n)


def test_compiled_polar_rule_matches_numpy_form():
    m, lam, r = _polar_cases(np.random.default_rng(8), 240)
    got = polar_plane_pc(m, lam, r)
    orders = np.array(POLAR_ANGULAR_ORDERS)
    pick = np.minimum(np.searchsorted(orders, _polar_modes(m, lam, r)), len(orders) - 1)
    pieces = _polar_pieces(m, lam, r)
    ref = np.array([
        polar_group_numpy(m[i : i + 1], lam[i : i + 1], r[i : i + 1], int(orders[pick[i]]), pieces[i : i + 1])[0]
        for i in range(len(r))
    ])  # fmt: skip
    assert (ref > 1e-12).sum() > 100  # mostly cases that matter
    np.testing.assert_allclose(got, ref, rtol=REL, atol=1e-300)


def _needle_hermite_numpy(m, lam, r):
    """(coarse, fine) of ``needle_hermite`` with numpy: the outer Gauss-Hermite rules over
    ``needle_inner`` (the inner rule of the split needle branch)."""
    s1, m1, mu_u, mv0, k, sv, su = needle_frame(m, lam)
    values = []
    for z, w in HERMITE_RULES:
        u = mu_u[:, None] + su[:, None] * z
        values.append(np.sum(w * needle_inner(u, r, s1, m1, mu_u, mv0, k, sv), axis=-1))
    return values


def test_compiled_needle_hermite_matches_numpy_form():
    rng = np.random.default_rng(3)
    n = 300
    lam = np.sort(
        np.stack([10 ** rng.uniform(-6, -2, n), 10 ** rng.uniform(-6, -2, n),
                  10 ** rng.uniform(-1, 3, n)], 1), 1,
    )  # fmt: skip
    m = rng.normal(size=(n, 3)) * np.array([0.3, 1.0, 3.0])
    r = np.ones(n)
    ref_coarse, ref_fine = _needle_hermite_numpy(m, lam, r)
    coarse, fine = needle_outer_hermite(
        needle_frame(m, lam), r, HERMITE_RULES, piece_rules(NEEDLE_INNER_NODES),
        NEEDLE_CLIP_SIGMAS, NEEDLE_BULK_SIGMAS, NEEDLE_TAIL_CUTS,
    )  # fmt: skip
    assert (ref_fine > 1e-12).sum() > 100
    np.testing.assert_allclose(coarse, ref_coarse, rtol=REL, atol=1e-300)
    np.testing.assert_allclose(fine, ref_fine, rtol=REL, atol=1e-300)
    p, _ = needle_hermite(m, lam, r)
    np.testing.assert_array_equal(p, fine)
