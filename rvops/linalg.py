"""Small linear-algebra helpers shared by the telemetry readers, the filters and the safety
assessment: the covariance check, the PSD square root and the scaled unscented transform."""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal, NoReturn

import numpy as np
from numpy.typing import ArrayLike

from rvops.errors import ConfigError, CovarianceError

# Eigenvalues above -PSD_RTOL x the largest are rounding, not indefiniteness.
PSD_RTOL = 1e-9
# Asymmetry |P - P^T| up to SYMMETRY_RTOL x the largest |entry| is rounding (e.g. a rotation).
SYMMETRY_RTOL = 1e-9


def check_covariance(
    cov: ArrayLike,
    label: str,
    what: str = "covariance",
    *,
    dim: int = 3,
    batched: bool = False,
    require: Literal["definite", "semidefinite", "symmetric"] = "definite",
    element: Callable[[int], str] | None = None,
) -> np.ndarray:
    """``cov`` as a symmetrised float array if it is a usable covariance, else CovarianceError
    "<label>: <what> <problem>".

    Shape (dim, dim), or (..., dim, dim) with ``batched``; finite; symmetric to
    SYMMETRY_RTOL; and, by ``require``: "definite" (Cholesky succeeds: a measurement or filter
    covariance), "semidefinite" (eigenvalues >= -PSD_RTOL x the largest: a predicted,
    possibly singular one) or "symmetric" (no definiteness test). In a batch the message
    also names the first offending matrix: ``element(flat index)``, by default "at index
    (i, j, ...)".
    """
    try:
        P = np.asarray(cov, dtype=float)
    except (TypeError, ValueError):
        raise CovarianceError(f"{label}: {what} is not numeric") from None
    if P.shape[-2:] != (dim, dim) or (not batched and P.ndim != 2):
        expected = f"(..., {dim}, {dim})" if batched else f"({dim}, {dim})"
        raise CovarianceError(f"{label}: {what} must have shape {expected}, got {P.shape}")
    flat = P.reshape(-1, dim, dim)

    def fail(bad: np.ndarray, problem: str) -> NoReturn:
        _fail_at(P.shape, bad, f"{label}: {what}", problem, element)

    if not np.isfinite(P).all():
        fail(~np.isfinite(flat).all(axis=(1, 2)), "has non-finite entries")
    scale = np.maximum(np.abs(flat).max(axis=(1, 2)), 1e-300)
    asymmetric = np.abs(flat - np.swapaxes(flat, 1, 2)).max(axis=(1, 2)) > SYMMETRY_RTOL * scale
    if asymmetric.any():
        fail(asymmetric, "is not symmetric")
    sym = 0.5 * (P + np.swapaxes(P, -1, -2))
    problem = _definiteness_problem(sym.reshape(-1, dim, dim), require)
    if problem is not None:
        fail(*problem)
    return sym


def _fail_at(
    shape: tuple[int, ...],
    bad: np.ndarray,
    subject: str,
    problem: str,
    element: Callable[[int], str] | None = None,
) -> NoReturn:
    """CovarianceError "<subject> <where> <problem>" naming the first offender of ``bad``
    (flat over the batch dimensions of ``shape``)."""
    i = int(np.argmax(bad))
    if element is not None:
        where = f" {element(i)}"
    elif len(shape) > 2:
        where = f" at index {tuple(int(j) for j in np.unravel_index(i, shape[:-2]))}"
    else:
        where = ""
    raise CovarianceError(f"{subject}{where} {problem}")


def semidefinite_eigh(
    cov: ArrayLike, label: str, what: str = "covariance", *, dim: int = 3
) -> tuple[np.ndarray, np.ndarray]:
    """``check_covariance(cov, label, what, dim=dim, batched=True, require="semidefinite")``
    that keeps the eigendecomposition its test computes, for callers that work in the
    principal frame (one decomposition per covariance, not one to check and one to use):
    ascending eigenvalues (..., dim) and eigenvectors (..., dim, dim) of ``cov`` as given
    (``np.linalg.eigh``, which reads the lower triangle). The test is on the symmetrised
    matrix's eigenvalues, which are those same ones wherever ``cov`` is exactly symmetric;
    only the others (asymmetric by rounding) are decomposed again for it."""
    sym = check_covariance(cov, label, what, dim=dim, batched=True, require="symmetric")
    P = np.asarray(cov, dtype=float)
    lam, vec = np.linalg.eigh(P)
    tested = lam.reshape(-1, dim)
    asymmetric = np.any(sym != P, axis=(-2, -1)).reshape(-1)
    if asymmetric.any():
        tested = tested.copy()
        tested[asymmetric] = np.linalg.eigvalsh(sym.reshape(-1, dim, dim)[asymmetric])
    problem = _semidefinite_problem(tested)
    if problem is not None:
        bad, text = problem
        _fail_at(sym.shape, bad, f"{label}: {what}", text)
    return lam, vec


def _semidefinite_problem(eig: np.ndarray) -> tuple[np.ndarray, str] | None:
    """(offending matrices (n,) bool, problem text) of ascending eigenvalues (n, d), or None."""
    bad = eig[:, 0] < -PSD_RTOL * np.maximum(eig[:, -1], 1e-300)
    if bad.any():
        i = int(np.argmax(bad))
        return bad, f"is not positive semi-definite (eigenvalue {eig[i, 0]:.3g})"
    return None


def _definiteness_problem(
    flat: np.ndarray, require: Literal["definite", "semidefinite", "symmetric"]
) -> tuple[np.ndarray, str] | None:
    """(offending matrices (n,) bool, problem text) of symmetric (n, d, d), or None."""
    if require == "definite":
        try:
            np.linalg.cholesky(flat)
        except np.linalg.LinAlgError:
            lam_min = np.linalg.eigvalsh(flat)[:, 0]
            i = int(np.argmin(lam_min))
            return (
                np.arange(lam_min.size) == i,
                f"is not positive definite (smallest eigenvalue {lam_min[i]:.3g})",
            )
    elif require == "semidefinite":
        return _semidefinite_problem(np.linalg.eigvalsh(flat))
    return None


def psd_sqrt(P: ArrayLike, label: str = "covariance") -> np.ndarray:
    """A matrix square root L (L L^T = P) of a symmetric positive semi-definite (n, n) P.

    The lower Cholesky factor where P is definite, else V sqrt(max(w, 0)) from the
    eigendecomposition (singular P); CovarianceError naming ``label`` if P is indefinite.
    """
    P = np.asarray(P, dtype=float)
    try:
        return np.linalg.cholesky(P)
    except np.linalg.LinAlgError:
        w, V = np.linalg.eigh(0.5 * (P + P.T))
        if w.min() < -PSD_RTOL * max(abs(w.max()), 1e-300):
            raise CovarianceError(
                f"{label}: covariance is not positive semi-definite (eig {w.min():.3g})"
            ) from None
        return V * np.sqrt(np.clip(w, 0.0, None))


def sigma_weights(
    n: int, alpha: float, beta: float, kappa: float
) -> tuple[float, np.ndarray, np.ndarray]:
    """(lambda, Wm (2n+1,), Wc (2n+1,)) of the scaled unscented transform for an n-state.

    Wan & van der Merwe 2000, eq. 15 (after Julier 2002): lambda = alpha^2 (n + kappa) - n,
    Wm_0 = lambda / (n + lambda), Wc_0 = Wm_0 + 1 - alpha^2 + beta, Wm_i = Wc_i =
    1 / (2 (n + lambda)). alpha = 1, beta = 0 is Julier & Uhlmann's 1997 symmetric set
    (W_0 = kappa / (n + kappa)).
    """
    lam = alpha**2 * (n + kappa) - n
    if n + lam <= 0.0:
        raise ConfigError(f"unscented transform: alpha^2 (n + kappa) must be > 0, got {n + lam}")
    Wm = np.full(2 * n + 1, 0.5 / (n + lam))
    Wc = Wm.copy()
    Wm[0] = lam / (n + lam)
    Wc[0] = Wm[0] + 1.0 - alpha**2 + beta
    return lam, Wm, Wc


def sigma_points(
    x: ArrayLike, P: ArrayLike, lam: float, label: str = "unscented transform"
) -> np.ndarray:
    """Sigma points (2n+1, n) of x (n,), P (n, n): x, x + the columns of sqrt((n + lambda) P),
    x - the same columns (Wan & van der Merwe 2000, eq. 15; ``psd_sqrt``, so a singular P
    is allowed). ``label`` names the caller in a CovarianceError."""
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    L = psd_sqrt((n + lam) * np.asarray(P, dtype=float), label)
    return np.concatenate([x[None, :], x + L.T, x - L.T])


def unscented_moments(
    Y: np.ndarray, Wm: np.ndarray, Wc: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Weighted mean (m,) and covariance (m, m) of transformed sigma points Y (2n+1, m)."""
    mean = Wm @ Y
    dY = Y - mean
    return mean, (Wc[:, None] * dY).T @ dY
