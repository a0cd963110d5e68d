"""The Cartesian branch of ``pc_sphere``: nested quadrature for the small blobs the other branches
do not take (round, far in the tail, or rank-deficient).

    P = int dx1 p(x1) int dx2 p(x2 | x1) D(h),   h = sqrt(R^2 - x1^2 - x2^2),
    D(h) = P(|x3| <= h | x1, x2) = Q((mu3 - h)/s3) - Q((mu3 + h)/s3),

with Gaussian conditionals from a semi-definite Cholesky factor and Q from erfc (differences
of tiny tails keep their relative accuracy). The frame puts e3 at the ball's point nearest to
the mean in the Mahalanobis sense, so the sharp in/out transition is along the closed-form
axis. Each 1D integral is clipped to +-CLIP_SIGMAS conditional sigmas around its mode, split
at the mode and where the inner integrand switches on, and every piece gets a Gauss-Legendre
rule clustered at its ends (power 2 at disc edges: the sqrt(h) behaviour becomes analytic;
power 4 at switch points: the boundary layer of D). A zero conditional sigma turns a level
into a point mass, so singular covariances need no special path.
"""

from __future__ import annotations

import numpy as np

from rvops.safety.pc.exits import nearest_in_ball
from rvops.safety.pc.quadrature import (
    END_DISC_EDGE,
    END_INNER_SWITCH,
    END_OUTER_SWITCH,
    END_PLAIN,
    gauss_pdf,
    interval_mass,
    piece_rules,
    quadratic_roots,
    rule_on_pieces,
)

# Gaussian mass kept around the conditional mode, in conditional sigmas: tail < exp(-50).
CLIP_SIGMAS = 10.0
# Gauss-Legendre order per piece (12 gives ~1e-5 in anisotropic sigma >> R cases, 16 <= 1e-7).
NODES_PER_PIECE = 16
# Extra plain split points at +-BULK_SIGMAS around the mode.
BULK_SIGMAS = 4.0
# Half-width of the pieces around a switch point, in layer widths.
LAYER_WIDTHS = 6.0
# Conditional sigmas below this fraction of the largest sigma are exact zeros (Cholesky of a
# rotated singular covariance leaves ~sqrt(eps) noise where the exact value is 0).
DEGENERATE_SIGMA_FRACTION = 1e-7
# Split points closer than this fraction of the interval are one point (for the clustering).
_COINCIDENT_FRACTION = 1e-9

_G, _W = piece_rules(NODES_PER_PIECE)
_OUTER_RULES = _INNER_RULES = (_G, _W)


def _frame(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal columns (e1, e2, e3) in principal coordinates, e3 towards the nearest point
    of the ball (the largest-variance principal axis, which gives the smoothest D, when that
    point is the origin), and
    the Lagrange multiplier t of that point (0 inside): the sphere's curvature adds t to the
    precision of the restricted Gaussian, narrowing it to sd / sqrt(1 + t sd^2)."""
    x, t = nearest_in_ball(m, lam, r)
    norm = np.linalg.norm(x, axis=-1, keepdims=True)
    e3 = np.where(norm > 0, x / np.where(norm > 0, norm, 1.0), np.array([0.0, 0.0, 1.0]))
    # e1: the principal axis least aligned with e3, orthogonalised (well conditioned).
    pick = np.argmin(np.abs(e3), axis=-1)
    a = np.eye(3)[pick]
    e1 = a - np.sum(a * e3, axis=-1, keepdims=True) * e3
    e1 = e1 / np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(e3, e1)
    # Rotate (e1, e2) about e3 so that e1 has the smallest variance in the plane normal to e3:
    # the outer window is then narrow and the inner function barely changes across it.
    c11 = np.sum(lam * e1 * e1, axis=-1)
    c22 = np.sum(lam * e2 * e2, axis=-1)
    c12 = np.sum(lam * e1 * e2, axis=-1)
    angle = 0.5 * np.arctan2(2.0 * c12, c11 - c22) + 0.5 * np.pi  # minor axis of the 2x2 block
    cos, sin = np.cos(angle)[..., None], np.sin(angle)[..., None]
    e1, e2 = cos * e1 + sin * e2, -sin * e1 + cos * e2
    return np.stack([e1, e2, e3], axis=-1), t


def _semidefinite_cholesky(c: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """Lower factor L with L L^T = c for PSD 3x3 c; pivots below floor are exact zeros."""
    l11 = np.sqrt(np.maximum(c[..., 0, 0], 0.0))
    l11 = np.where(l11 > floor, l11, 0.0)
    inv11 = np.where(l11 > 0, 1.0 / np.where(l11 > 0, l11, 1.0), 0.0)
    l21, l31 = c[..., 1, 0] * inv11, c[..., 2, 0] * inv11
    l22 = np.sqrt(np.maximum(c[..., 1, 1] - l21 * l21, 0.0))
    l22 = np.where(l22 > floor, l22, 0.0)
    inv22 = np.where(l22 > 0, 1.0 / np.where(l22 > 0, l22, 1.0), 0.0)
    l32 = (c[..., 2, 1] - l31 * l21) * inv22
    l33 = np.sqrt(np.maximum(c[..., 2, 2] - l31 * l31 - l32 * l32, 0.0))
    l33 = np.where(l33 > floor, l33, 0.0)
    zero = np.zeros_like(l11)
    return np.stack(
        [
            np.stack([l11, zero, zero], -1),
            np.stack([l21, l22, zero], -1),
            np.stack([l31, l32, l33], -1),
        ],
        -2,
    )


def _level_nodes(
    half: np.ndarray,
    mode: np.ndarray,
    sd: np.ndarray,
    cut_lo: np.ndarray,
    cut_hi: np.ndarray,
    has_cut: np.ndarray,
    switch_kind: int,
    rules: tuple[np.ndarray, np.ndarray] | None = None,
    layer: tuple[np.ndarray, ...] | None = None,
    t: np.ndarray | float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights of one level over the chord [-half, half] with conditional density
    sd (> 0): clipped to +-CLIP_SIGMAS*sd around the mode, split at the mode (plain) and at
    the two switch points; flattened over pieces x nodes."""
    near = np.clip(mode, -half, half)
    lo = np.maximum(-half, near - CLIP_SIGMAS * sd)
    hi = np.maximum(np.minimum(half, near + CLIP_SIGMAS * sd), lo)
    p_lo = np.where(lo <= -half, END_DISC_EDGE, END_PLAIN)
    p_hi = np.where(hi >= half, END_DISC_EDGE, END_PLAIN)
    # Plain cuts at the mode and +-BULK_SIGMAS around it keep the Gaussian bulk resolved
    # whatever clustering a far switch point imposes on its piece.
    # Absent switches collapse onto the mode (a stray plain cut near a disc edge would put the
    # edge's sqrt singularity just outside a plain-ended piece).
    cut_lo, cut_hi = np.where(has_cut, cut_lo, near), np.where(has_cut, cut_hi, near)
    # Switches a rounding error from a chord end are that end (no layer pieces beside it: they
    # would leave the end's sqrt singularity just outside a plain-ended piece).
    snap = _COINCIDENT_FRACTION * half
    at_end = [np.abs(np.abs(c) - half) <= snap for c in (cut_lo, cut_hi)]
    cut_lo = np.where(at_end[0], np.copysign(half, cut_lo), cut_lo)
    cut_hi = np.where(at_end[1], np.copysign(half, cut_hi), cut_hi)
    bulk = BULK_SIGMAS * sd
    narrow = BULK_SIGMAS * sd / np.sqrt(1.0 + t * sd * sd)
    plain = [near, near - bulk, near + bulk, near - narrow, near + narrow]
    if layer is not None:
        # Plain cuts +-LAYER_WIDTHS layer widths around each switch: the switch's erf layer
        # then fills its own pieces instead of being a boundary layer of a long one.
        width = [
            np.where(has_cut & ~e, LAYER_WIDTHS * w, 0.0)
            for w, e in zip(layer, at_end, strict=True)
        ]
        plain += [cut_lo - width[0], cut_lo + width[0], cut_hi - width[1], cut_hi + width[1]]
    cuts = np.stack([np.clip(c, lo, hi) for c in (*plain, cut_lo, cut_hi)], axis=-1)
    kind = np.where(has_cut, switch_kind, END_PLAIN)
    kinds = np.stack([np.full(lo.shape, END_PLAIN)] * len(plain) + [kind, kind], axis=-1)
    # A cut clipped onto an end takes that end's kind (its zero-length piece adds nothing).
    kinds = np.where(cuts <= lo[..., None], p_lo[..., None], kinds)
    kinds = np.where(cuts >= hi[..., None], p_hi[..., None], kinds)
    order = np.argsort(cuts, axis=-1)
    cuts = np.take_along_axis(cuts, order, axis=-1)
    kinds = np.take_along_axis(kinds, order, axis=-1)
    edges = np.concatenate([lo[..., None], cuts, hi[..., None]], axis=-1)
    ends = np.concatenate([p_lo[..., None], kinds, p_hi[..., None]], axis=-1)
    tol = _COINCIDENT_FRACTION * (hi - lo)
    ends = _strongest_among_coincident(edges, ends, tol)
    return rule_on_pieces(edges, ends, rules if rules is not None else (_G, _W))


def _strongest_among_coincident(edges: np.ndarray, ends: np.ndarray, tol: np.ndarray) -> np.ndarray:
    """Clustering powers ``ends`` with nearly coincident sorted ``edges`` (closer than ``tol``)
    all set to the strongest among them, so a plain cut a rounding error away from a disc
    edge cannot strip the edge of its clustering."""
    close = np.diff(edges, axis=-1) <= tol[..., None]  # sorted: neighbours suffice
    ends = ends.copy()
    for k in range(1, ends.shape[-1]):  # forward then backward running max within groups
        ends[..., k] = np.where(
            close[..., k - 1], np.maximum(ends[..., k], ends[..., k - 1]), ends[..., k]
        )
    for k in range(ends.shape[-1] - 2, -1, -1):
        ends[..., k] = np.where(
            close[..., k], np.maximum(ends[..., k], ends[..., k + 1]), ends[..., k]
        )
    return ends


def _with_point_mass(
    x: np.ndarray,
    w: np.ndarray,
    dens: np.ndarray,
    mean: np.ndarray,
    sd: np.ndarray,
    half: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Replace a level by a single node at its mean when its conditional sd is exactly 0."""
    if np.all(sd > 0):
        return x, w * dens
    point = (sd <= 0)[..., None]
    first = np.zeros(x.shape[-1], dtype=bool)
    first[0] = True
    inside = (np.abs(mean) <= half)[..., None]
    x = np.where(point, mean[..., None], x)
    weight = np.where(point, np.where(first & inside, 1.0, 0.0), w * dens)
    return x, weight


def _switch_layer(
    x2: np.ndarray, half: np.ndarray, alpha: np.ndarray, beta_: np.ndarray, s3: np.ndarray
) -> np.ndarray:
    """Width in x2 of D's switch-on layer at x2: s3 / |d(|alpha + beta x2| - h)/dx2|."""
    with np.errstate(divide="ignore", invalid="ignore"):
        h = np.sqrt(np.maximum(half * half - x2 * x2, 0.0))
        slope = np.abs(np.sign(alpha + beta_ * x2) * beta_ + x2 / h)
        return np.nan_to_num(s3 / slope, nan=0.0, posinf=0.0)


def _outer_layer(
    x1: np.ndarray,
    r: np.ndarray,
    a2: np.ndarray,
    b2: np.ndarray,
    a3: np.ndarray,
    b3: np.ndarray,
    chol: np.ndarray,
) -> np.ndarray:
    """LAYER_WIDTHS times the width in x1 over which the inner mass switches on at x1: the
    conditional (x2, x3) sd along the blob-centre direction over d(w - |centre|)/dx1."""
    l22, l32, l33 = chol[..., 1, 1], chol[..., 2, 1], chol[..., 2, 2]
    c2, c3 = a2 + b2 * x1, a3 + b3 * x1
    norm = np.maximum(np.hypot(c2, c3), 1e-300)
    n2, n3 = c2 / norm, c3 / norm
    sd = np.sqrt((n2 * l22 + n3 * l32) ** 2 + (n3 * l33) ** 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.sqrt(np.maximum(r * r - x1 * x1, 0.0))
        slope = np.abs(-x1 / w - (n2 * b2 + n3 * b3))
        return np.nan_to_num(LAYER_WIDTHS * sd / slope, nan=np.inf, posinf=np.inf)


def _sphere_in_frame(mu: np.ndarray, chol: np.ndarray, r: np.ndarray, t: np.ndarray) -> np.ndarray:
    """P(|x| <= r), x = mu + L z, L lower-triangular (semi-definite), r finite."""
    l11, l21, l22 = chol[..., 0, 0], chol[..., 1, 0], chol[..., 1, 1]
    l31, l32, l33 = chol[..., 2, 0], chol[..., 2, 1], chol[..., 2, 2]
    inv11 = np.where(l11 > 0, 1.0 / np.where(l11 > 0, l11, 1.0), 0.0)
    # Conditional means of x2, x3 given x1 are a + b x1.
    b2, b3 = l21 * inv11, l31 * inv11
    a2, a3 = mu[..., 1] - b2 * mu[..., 0], mu[..., 2] - b3 * mu[..., 0]
    # Outer switch: chord disc radius^2 = R^2 - x1^2 equals |(a2 + b2 x1, a3 + b3 x1)|^2.
    sw_lo, sw_hi, has_sw = quadratic_roots(
        1.0 + b2 * b2 + b3 * b3, a2 * b2 + a3 * b3, a2 * a2 + a3 * a3 - r * r
    )
    # A switch whose layer is wider than the chord is no feature (the function is smooth).
    has_sw = has_sw & (_outer_layer(sw_hi, r, a2, b2, a3, b3, chol) < r)
    x1, w1 = _level_nodes(
        r, np.zeros_like(r), l11, sw_lo, sw_hi, has_sw, END_OUTER_SWITCH, _OUTER_RULES, t=t
    )
    x1, w1 = _with_point_mass(
        x1, w1, gauss_pdf(x1, mu[..., :1], l11[..., None]), mu[..., 0], l11, r
    )
    ex = (...,) + (None,)
    half = np.sqrt(np.maximum(r[ex] ** 2 - x1 * x1, 0.0))
    mu2 = a2[ex] + b2[ex] * x1  # E[x2 | x1], sd l22
    mu3 = a3[ex] + b3[ex] * x1  # E[x3 | x1]
    # Inner mode: E[x2 | x1, x3 = t] with t the in-chord value nearest E[x3 | x1].
    v3 = (l32 * l32 + l33 * l33)[ex]
    c23 = (l22 * l32)[ex]
    gain = np.where(v3 > 0, c23 / np.where(v3 > 0, v3, 1.0), 0.0)
    mode2 = mu2 + gain * (np.clip(mu3, -half, half) - mu3)
    # x3 | x1, x2 ~ N(alpha + beta x2, l33^2); D switches on where h(x2) = |alpha + beta x2|.
    inv22 = np.where(l22 > 0, 1.0 / np.where(l22 > 0, l22, 1.0), 0.0)
    beta_ = (l32 * inv22)[ex]
    alpha = mu3 - beta_ * mu2
    s_lo, s_hi, has_s = quadratic_roots(
        1.0 + beta_ * beta_, alpha * beta_, alpha * alpha - half * half
    )
    l22e = np.broadcast_to(l22[ex], half.shape)
    layer = tuple(_switch_layer(x, half, alpha, beta_, l33[ex]) for x in (s_lo, s_hi))
    has_s = has_s & (LAYER_WIDTHS * np.minimum(layer[0], layer[1]) < half)
    x2, w2 = _level_nodes(
        half, mode2, l22e, s_lo, s_hi, has_s, END_INNER_SWITCH, _INNER_RULES, layer, t[ex]
    )
    x2, w2 = _with_point_mass(
        x2, w2, gauss_pdf(x2, mu2[..., None], l22e[..., None]), mu2, l22e, half
    )
    h = np.sqrt(np.maximum(half[..., None] ** 2 - x2 * x2, 0.0))
    d = interval_mass(alpha[..., None] + beta_[..., None] * x2, l33[ex][..., None], h)
    # l22 = 0 makes x3's conditional mean depend on x2 = mu2 only: alpha + beta x2 with beta
    # from the x1 regression is handled since l32 = 0 then (inv22 = 0).
    inner = np.sum(w2 * d, axis=-1)
    return np.sum(w1 * inner, axis=-1)


def cartesian_pc(m: np.ndarray, lam: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Nested quadrature for principal-frame mean m and eigenvalues lam."""
    frame, t = _frame(m, lam, r)
    mu = np.einsum("...ji,...j->...i", frame, m)
    c = np.einsum("...ki,...k,...kj->...ij", frame, lam, frame)
    floor = DEGENERATE_SIGMA_FRACTION * np.sqrt(np.max(lam, axis=-1))
    return _sphere_in_frame(mu, _semidefinite_cholesky(c, floor), r, t)
