"""One conjunction (two objects' states and covariances at TCA) assessed four ways.

- **2D short-term Pc** (Foster & Estes 1992; CARA ``Pc2D_Foster.m`` / ``PcCircle.m``): the
  relative motion taken as a straight line through TCA, the combined position covariance
  projected on the encounter plane (normal to the relative velocity), the Gaussian integrated
  over the hard-body circle.
- **Its usage-violation indicators** as CARA's ``UsageViolationPc2D.m`` defines them (called by
  ``PcMultiStep.m``): with A the combined position covariance, T = -r'A^-1 v / v'A^-1 v the
  rectilinear time of minimum Mahalanobis distance and s_T = 1 / sqrt(v'A^-1 v) its spread,
  the conjunction lasts Ta..Tb = T -+ s_T sqrt(2) erfcinv(gamma), gamma = 1e-16;
  Extended = min(1, (Tb - Ta) / P_min), Offset = min(1, max|Ta|, |Tb| / P_min), and
  Inaccurate = 1 - exp(-|log F|), F the ratio of the curvilinear to the rectilinear
  probability-rate scale: F = (s_CL / s_RL) (v_CL / v_RL) exp((Q_RL - Q_CL) / 2), Q(t) the
  Mahalanobis distance squared + log det A along each motion, fitted by a parabola at
  T, T +- s_T (here the curvilinear motion is rvops' two-body STM, not CARA's equinoctial
  Gaussian). Violations: Extended > 0.02, Offset > 0.01, Inaccurate > 0.02 (PcMultiStep's
  defaults Pc2DExtendedCutoff, Pc2DOffsetCutoff, Pc2DInaccurateCutoff), or a covariance that
  is not positive definite.
- **The instantaneous 3D maximum**: max over the window of P(|r(t)| <= R) along the two-body
  drift (``probability.pc_sphere``).
- **The horizon Pc**: Hall's expected entries over the window (``horizon_nc``) and the Monte
  Carlo of entries (``horizon.entries_monte_carlo``) on the same two-body model.

States are inertial (m, m/s); the relative state is object 2 with respect to object 1 in
object 1's rotating RIC frame (``frames.inertial_delta_to_ric``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.special import erfcinv, ndtr

from rvops.errors import CovarianceError, InputError
from rvops.frames import inertial_delta_to_ric, ric_basis

CONJUNCTION_GAMMA = 1e-16  # Coppola's duration bound (UsageViolationPc2D ConjDurationGamma)
EXTENDED_CUTOFF = 0.02  # PcMultiStep Pc2DExtendedCutoff
OFFSET_CUTOFF = 0.01  # PcMultiStep Pc2DOffsetCutoff
INACCURATE_CUTOFF = 0.02  # PcMultiStep Pc2DInaccurateCutoff
_FOSTER_NODES = 64  # Gauss-Legendre nodes in theta per piece of the hard-body circle
FOSTER_SIGMAS = 12.0  # outer-axis density left out beyond this many sigmas (< 4e-32 of it)


def rtn_to_inertial_cov(state: ArrayLike, cov_rtn: ArrayLike) -> np.ndarray:
    """A CDM covariance (6, 6) in the object's own RTN axes (velocity block: the inertial
    velocity rotated, as CDM covariances are) to inertial axes."""
    C, _ = ric_basis(np.asarray(state, dtype=float))  # rows: R, T, N in inertial coordinates
    rot = np.zeros((6, 6))
    rot[:3, :3] = rot[3:, 3:] = C.T
    return rot @ np.asarray(cov_rtn, dtype=float) @ rot.T


def relative_ric(
    state1: ArrayLike, state2: ArrayLike, cov1_inertial: ArrayLike, cov2_inertial: ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """Object 2's state (6,) relative to object 1 in object 1's rotating RIC frame, and the
    combined covariance (6, 6) mapped there (independent objects: covariances add)."""
    s1 = np.asarray(state1, dtype=float)
    delta = np.asarray(state2, dtype=float) - s1
    jac = inertial_delta_to_ric(s1, np.eye(6)).T  # the map is linear: columns = images of e_k
    cov = np.asarray(cov1_inertial, dtype=float) + np.asarray(cov2_inertial, dtype=float)
    P = jac @ cov @ jac.T
    return inertial_delta_to_ric(s1, delta), 0.5 * (P + P.T)


def pc_2d_foster(r_m: ArrayLike, v_mps: ArrayLike, cov_pos: ArrayLike, radius_m: float) -> float:
    """Foster's 2D Pc: the relative position r (3,) at TCA, relative velocity v (3,), combined
    position covariance (3, 3), projected on the plane normal to v; P(|x| <= R) for that 2D
    Gaussian. NaN when v = 0 (no encounter plane, as CARA's PcCircle)."""
    r, v, A = (np.asarray(a, dtype=float) for a in (r_m, v_mps, cov_pos))
    speed = np.linalg.norm(v)
    if not speed > 0:
        return float("nan")
    z = v / speed
    x = r - np.dot(r, z) * z
    x = x / np.linalg.norm(x) if np.linalg.norm(x) > 0 else _any_normal(z)
    y = np.cross(z, x)
    basis = np.stack([x, y])
    mean2, cov2 = basis @ r, basis @ A @ basis.T
    return _circle_probability(mean2, cov2, radius_m)


def _any_normal(z: np.ndarray) -> np.ndarray:
    a = np.eye(3)[np.argmin(np.abs(z))]
    n = np.cross(z, a)
    return n / np.linalg.norm(n)


def _circle_probability(mean2: np.ndarray, cov2: np.ndarray, radius_m: float) -> float:
    """P(|x| <= R) for x ~ N(mean2, cov2) in 2D: in the principal axes, the inner axis in
    closed form, the outer by composite Gauss-Legendre in theta with x1 = R sin(theta) (no
    sqrt kink at the circle's ends), over the part of the circle within FOSTER_SIGMAS outer
    sigmas of the mean, split at multiples of the outer sigma about the mean and where the
    half-chord is the inner mean's distance + multiples of the inner sigma (the inner factor
    steps there when that sigma is small): one rule over the whole circle misses a density
    much narrower than R / _FOSTER_NODES (Pc 0 for a certain collision)."""
    lam, V = np.linalg.eigh(0.5 * (cov2 + cov2.T))
    if lam[0] <= 0:
        raise CovarianceError("2D Pc: the projected covariance is not positive definite")
    m = V.T @ mean2
    s1, s2 = np.sqrt(lam[1]), np.sqrt(lam[0])
    R = float(radius_m)
    lo, hi = max(-R, m[1] - FOSTER_SIGMAS * s1), min(R, m[1] + FOSTER_SIGMAS * s1)
    if not lo < hi:
        return 0.0
    k = np.array([-6.0, -3.0, -1.0, 0.0, 1.0, 3.0, 6.0])
    # where the circle's half-chord is the inner mean's distance + k inner sigmas
    chord = np.abs(m[0]) + k * s2
    chord = chord[(chord >= 0.0) & (chord < R)]
    reach = np.sqrt(R * R - chord**2)
    cuts = np.concatenate([[lo, hi], m[1] + k * s1, reach, -reach])
    edges = np.arcsin(np.unique(np.clip(cuts, lo, hi)) / R)
    a, width = edges[:-1, None], np.diff(edges)[:, None]
    t, w = np.polynomial.legendre.leggauss(_FOSTER_NODES)
    theta = a + 0.5 * width * (t + 1.0)  # (pieces, nodes)
    w = 0.5 * width * w
    x1 = R * np.sin(theta)
    half = R * np.cos(theta)
    p1 = np.exp(-0.5 * ((x1 - m[1]) / s1) ** 2) / (np.sqrt(2 * np.pi) * s1)
    inner = ndtr((half - m[0]) / s2) - ndtr((-half - m[0]) / s2)
    return float(np.sum(w * p1 * inner * half))


@dataclass(frozen=True)
class UsageViolations2D:
    """CARA's 2D-Pc usage-violation indicators (0..1) and whether each violates its cutoff."""

    extended: float
    offset: float
    inaccurate: float
    npd: bool
    tca_offset_s: float  # T, the rectilinear time of minimum Mahalanobis distance
    duration_s: float  # Tb - Ta

    @property
    def violations(self) -> tuple[str, ...]:
        out = []
        if self.npd:
            out.append("NPD")
        if self.extended > EXTENDED_CUTOFF:
            out.append("Extended")
        if self.offset > OFFSET_CUTOFF:
            out.append("Offset")
        if not self.inaccurate <= INACCURATE_CUTOFF:  # NaN (no curvilinear minimum) violates
            out.append("Inaccurate")
        return tuple(out)


def _q_function(mean: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Q = mu^T A^-1 mu + log det A along a motion: means (K, 3), covariances (K, 3, 3)."""
    a_inv = np.linalg.inv(cov)
    return np.einsum("ki,kij,kj->k", mean, a_inv, mean) + np.log(np.linalg.det(cov))


def usage_violations_2d(
    x_rel: np.ndarray,
    P_rel: np.ndarray,
    period_min_s: float,
    stm: Callable[[np.ndarray], np.ndarray],
    npd: bool = False,
) -> UsageViolations2D:
    """The indicators for the relative state x_rel (6,), covariance P_rel (6, 6) at TCA.

    ``stm(tau (K,)) -> (K, 6, 6)``: the curvilinear motion (two-body STM) for the Inaccurate
    check; ``period_min_s``: the shorter of the two orbital periods.
    """
    r, v = x_rel[:3], x_rel[3:]
    A = P_rel[:3, :3]
    a_inv = np.linalg.inv(A)
    vav = float(v @ a_inv @ v)
    if not vav > 0:
        return UsageViolations2D(1.0, 1.0, float("nan"), npd, float("nan"), float("inf"))
    T = -float(r @ a_inv @ v) / vav
    s_rl = 1.0 / np.sqrt(vav)
    half = s_rl * np.sqrt(2.0) * float(erfcinv(CONJUNCTION_GAMMA))
    ta, tb = T - half, T + half
    t = np.array([T - s_rl, T, T + s_rl])
    # rectilinear Q: the TCA covariance carried unchanged along r + v t
    q_rl = _q_function(r + np.outer(t, v), np.broadcast_to(A, (3, 3, 3)))
    phi = stm(t)
    means = phi @ x_rel
    covs = phi[:, :3] @ P_rel @ np.swapaxes(phi[:, :3], -1, -2)
    q_cl = _q_function(means[:, :3], covs)
    qdd = (q_cl[2] - 2 * q_cl[1] + q_cl[0]) / s_rl**2
    inaccurate = float("nan")
    if qdd > 0:
        b = (q_cl[2] - q_cl[0]) / (2 * s_rl)  # parabola about t[1]: q1 + b u + qdd u^2 / 2
        u0 = -b / qdd
        q_min = q_cl[1] - 0.5 * b * b / qdd
        s_cl = np.sqrt(2.0 / qdd)
        v_cl = float(np.linalg.norm((stm(np.array([T + u0])) @ x_rel)[0, 3:]))
        log_f = np.log(s_cl / s_rl) + np.log(v_cl / np.linalg.norm(v)) + 0.5 * (q_rl[1] - q_min)
        inaccurate = float(1.0 - np.exp(-abs(log_f)))
    return UsageViolations2D(
        extended=float(min(1.0, (tb - ta) / period_min_s)),
        offset=float(min(1.0, max(abs(ta), abs(tb)) / period_min_s)),
        inaccurate=inaccurate,
        npd=bool(npd),
        tca_offset_s=T,
        duration_s=tb - ta,
    )


def not_positive_definite(*covs: ArrayLike) -> bool:
    """Whether any position block (3, 3) of the given covariances is not positive definite."""
    return any(np.linalg.eigvalsh(np.asarray(c, dtype=float)[:3, :3])[0] <= 0 for c in covs)


def check_states(state1: ArrayLike, state2: ArrayLike, radius_m: float, where: str) -> None:
    """InputError naming ``where`` for non-finite states or a non-positive radius."""
    s = np.concatenate([np.ravel(state1), np.ravel(state2)])
    if s.size != 12 or not np.all(np.isfinite(s)):
        raise InputError(f"{where}: object states must be finite 6-vectors")
    if not (np.isfinite(radius_m) and radius_m > 0):
        raise InputError(f"{where}: the hard-body radius must be > 0, got {radius_m!r}")
