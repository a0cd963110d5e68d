"""Short-arc batch least squares of position fixes through the CW dynamics.

The relative state ``x_ref`` (6,) at ``t_ref`` is fitted to K position fixes z_i (3,) with
covariances R_i, optionally with a prior on ``x_ref`` and an unknown impulse dv at ``t_burn``.
Burns are impulses on the velocity (B = [0; I3]); a fix at t_i sees the burns at t_b with
t_i < t_b <= t_ref removed (a burn at a fix's own instant is applied before that fix, as in
``rvops.estimation.filtering``):

    x(t_i) = Phi(t_i - t_ref) x_ref - sum_b [t_i < t_b] Phi(t_i - t_b) B dv_b
    z_i    = [I 0] x(t_i) + v_i,  v_i ~ N(0, R_i)

(the linearised observation model of batch least squares, Tapley, Schutz & Born 2004, ch. 4).
A prior (x_prior, P_prior) at t_ref describes the state without the unknown impulse:
x_prior = x_ref - Phi(t_ref - t_burn) B dv + e, e ~ N(0, P_prior). Rows are whitened by the
Cholesky factors of R_i (and P_prior) and solved by QR; the covariance of the estimate is
(A^T A)^-1 of the whitened design matrix A, and the cost ||b - A theta||^2 is chi-square with
rows - unknowns degrees of freedom when the model holds.

Known burns are taken as exact in the fit; their execution-error covariance, propagated to
t_ref, is added to the result (conservative: it counts the error as if it had reached every fix).
The fit has no process noise: it is meant for arcs of a few to a few tens of fixes, where
CW dynamics are accurate well below the fix noise also for the J2 filter (docs/filters.md).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from rvops.dynamics.cw import cw_stm
from rvops.dynamics.maneuvers import ImpulsiveManeuver

Prior = tuple[np.ndarray, np.ndarray]  # (x (6,), P (6, 6)) at the reference time


@dataclass(frozen=True)
class WindowFit:
    """A batch fit: state ``x`` (6,) and covariance ``P`` (6, 6) at ``t_ref_s``; ``cost``
    (chi-square with ``dof`` degrees of freedom); with an unknown burn its ``dv_mps`` (3,),
    ``dv_cov`` (3, 3) and ``burn_t_s``; ``used`` (K,) the fixes kept."""

    t_ref_s: float
    x: np.ndarray
    P: np.ndarray
    cost: float
    dof: int
    used: np.ndarray
    dv_mps: np.ndarray | None = None
    dv_cov: np.ndarray | None = None
    burn_t_s: float | None = None


def _burn_offsets(
    t_s: np.ndarray, t_ref_s: float, n_rad_s: float, burns: Sequence[ImpulsiveManeuver]
) -> np.ndarray:
    """(K, 6) sum over known burns of [t_i < t_b <= t_ref] Phi(t_i - t_b) B dv_b."""
    out = np.zeros((t_s.size, 6))
    for b in burns:
        if not b.t_s <= t_ref_s:
            continue
        before = t_s < b.t_s
        if before.any():
            out[before] += cw_stm(n_rad_s, t_s[before] - b.t_s)[:, :, 3:] @ b.dv_ric_mps
    return out


def _whitened(mat: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """L^-1 mat for cov = L L^T (batched over the leading axis)."""
    return np.linalg.solve(np.linalg.cholesky(cov), mat)


def _design(
    t_s: np.ndarray,
    z: np.ndarray,
    R: np.ndarray,
    t_ref_s: float,
    n_rad_s: float,
    burns: Sequence[ImpulsiveManeuver],
    prior: Prior | None,
    burn_t_s: float | None,
) -> tuple[np.ndarray, np.ndarray]:
    """Whitened design matrix A (rows, p) and right-hand side b (rows,)."""
    k = t_s.size
    p = 6 if burn_t_s is None else 9
    Phi = cw_stm(n_rad_s, t_s - t_ref_s)  # (K, 6, 6)
    A = np.zeros((k, 3, p))
    A[:, :, :6] = Phi[:, :3, :]
    if burn_t_s is not None:
        before = t_s < burn_t_s
        A[before, :, 6:] = -cw_stm(n_rad_s, t_s[before] - burn_t_s)[:, :3, 3:]
    b = z + _burn_offsets(t_s, t_ref_s, n_rad_s, burns)[:, :3]
    A = _whitened(A, R)
    b = _whitened(b[..., None], R)[..., 0]
    rows_A, rows_b = [A.reshape(3 * k, p)], [b.reshape(3 * k)]
    if prior is not None:
        x_prior, P_prior = prior
        Ap = np.zeros((6, p))
        Ap[:, :6] = np.eye(6)
        if burn_t_s is not None:
            Ap[:, 6:] = -cw_stm(n_rad_s, t_ref_s - burn_t_s)[:, 3:]
        rows_A.append(_whitened(Ap, P_prior))
        rows_b.append(_whitened(np.asarray(x_prior, float)[:, None], P_prior)[:, 0])
    return np.concatenate(rows_A), np.concatenate(rows_b)


def _solve(A: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray] | None:
    """Least-squares theta, its covariance and the residual cost; None if rank deficient."""
    if A.shape[0] < A.shape[1]:
        return None
    Q, U = np.linalg.qr(A)
    d = np.abs(np.diag(U))
    if not np.all(d > 1e-12 * d.max()):
        return None
    theta = np.linalg.solve(U, Q.T @ b)
    U_inv = np.linalg.inv(U)
    r = b - A @ theta
    return theta, U_inv @ U_inv.T, float(r @ r), r


def execution_covariance_at(
    t_ref_s: float,
    n_rad_s: float,
    burns: Sequence[ImpulsiveManeuver],
    after_s: float = -np.inf,
) -> np.ndarray:
    """Sum over burns in (after_s, t_ref] of Phi(t_ref - t_b) Q_b Phi^T (6, 6)."""
    out = np.zeros((6, 6))
    for b in burns:
        if after_s < b.t_s <= t_ref_s:
            Phi = cw_stm(n_rad_s, t_ref_s - b.t_s)
            out += Phi @ b.covariance_6x6() @ Phi.T
    return out


def fit_window(
    t_ref_s: float,
    t_s: ArrayLike,
    z: ArrayLike,
    R: ArrayLike,
    n_rad_s: float,
    burns: Sequence[ImpulsiveManeuver] = (),
    prior: Prior | None = None,
    burn_t_s: float | None = None,
    outlier_nis: float | None = None,
) -> WindowFit | None:
    """Batch fit of fixes t_s (K,), z (K, 3) m, R (K, 3, 3) m^2 (RIC) at ``t_ref_s`` (module doc).

    ``burns``: known ImpulsiveManeuvers; ``prior``: (x (6,), P (6, 6)) at t_ref_s or None;
    ``burn_t_s``: estimate an unknown impulse at this time too. ``outlier_nis``: drop the fix
    whose whitened residual squared is largest, if above this value, and fit once more.
    None when the fixes cannot determine the state (e.g. one fix and no prior).
    """
    t = np.asarray(t_s, dtype=float)
    zs = np.asarray(z, dtype=float).reshape(-1, 3)
    Rs = np.asarray(R, dtype=float).reshape(-1, 3, 3)
    used = np.ones(t.size, bool)
    for attempt in range(2):
        A, b = _design(t[used], zs[used], Rs[used], t_ref_s, n_rad_s, burns, prior, burn_t_s)
        solved = _solve(A, b)
        if solved is None:
            return None
        theta, cov, cost, r = solved
        per_fix = (r[: 3 * used.sum()].reshape(-1, 3) ** 2).sum(axis=1)
        if attempt == 1 or outlier_nis is None or per_fix.max() <= outlier_nis:
            break
        used[np.flatnonzero(used)[int(np.argmax(per_fix))]] = False
    P = cov[:6, :6] + execution_covariance_at(t_ref_s, n_rad_s, burns, float(t[used].min()))
    fit = WindowFit(t_ref_s, theta[:6], 0.5 * (P + P.T), cost, A.shape[0] - A.shape[1], used)
    if burn_t_s is None:
        return fit
    return WindowFit(
        fit.t_ref_s, fit.x, fit.P, fit.cost, fit.dof, used, theta[6:], cov[6:, 6:], burn_t_s
    )
