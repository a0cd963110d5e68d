"""Free-drift prediction of the relative state and its position covariance over a horizon.

At every epoch rvops asks "if the chaser stopped manoeuvring now, where would it go?"
(Goggin & Spencer 2018, "Collision Probability"; Posch et al., sec. 3.1). This module answers
it on a grid of relative times tau in [0, horizon], for a whole batch of epochs at once:

- ``"cw"``: the HCW state-transition matrix. Phi(tau) depends only on the chief's mean motion
  and the grid, so it is computed once per configuration (``prediction_grid``) and applied to
  B epochs as one batched matrix product: means (B, G, 6), position covariances (B, G, 3, 3).
- ``"roe"``: Posch eq. 1-4 (ROE with J2 and differential drag) through
  ``rvops.dynamics.roe.roe_predict``, one call per epoch (its contract is per epoch).
- ``"kepler"``: the linearised two-body STM about the chief's own orbit, valid for any
  eccentricity (``rvops.dynamics.kepler``); Phi depends on the epoch (the chief's anomaly), so
  it is evaluated per epoch. Chosen over cw/roe on eccentric chiefs
  (``rvops.dynamics.relative_models``).
- Goggin's unscented-transform re-evaluation: sigma points of (x, P) pushed through the
  nonlinear inertial J2 dynamics (``rvops.dynamics.orbit.propagate_relative``, all sigma
  points as one stacked ODE system) to selected instants, then recombined.
"""

from __future__ import annotations

from contextlib import AbstractContextManager, nullcontext
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING, Any, Literal, get_args

import numpy as np
from numpy.typing import ArrayLike

from rvops.bodies import ChiefOrbit
from rvops.dynamics.cw import cw_stm
from rvops.errors import ConfigError
from rvops.linalg import sigma_points, sigma_weights
from rvops.safety.invariants import COV_PAIRS, cov_to_pairs

if TYPE_CHECKING:  # orbit is imported where the unscented re-evaluation needs it
    from rvops.dynamics.orbit import DragModel

# Free-drift prediction models: closed-form HCW, ROE with J2 (Posch eq. 1-2), or the two-body
# STM about an eccentric chief (rvops.dynamics.kepler; chosen by rvops.dynamics.relative_models).
PredictionModel = Literal["cw", "roe", "kepler"]
PREDICTION_MODELS: tuple[PredictionModel, ...] = get_args(PredictionModel)
# OpenBLAS multithreads a GEMM above m n k = 4 x 65536 (its GEMM_MULTITHREAD_THRESHOLD x
# SMP_THRESHOLD_MIN); our batch products are ~40 MFlop, where thread start-up and, on a
# loaded machine, oversubscription cost 10-50x the single-thread time (measured: 0.4 ms vs
# 0.02 ms per epoch at load 8 on 2 cores). Large batches therefore run BLAS single-threaded.
_BLAS_THREAD_THRESHOLD = 4 * 65536


@lru_cache(maxsize=1)
def _blas_controller() -> Any:
    try:
        from threadpoolctl import ThreadpoolController
    except ImportError:  # optional: without it BLAS keeps its default threading
        return None
    return ThreadpoolController()


def single_threaded_blas(batch_epochs: int, grid_points: int) -> AbstractContextManager[Any]:
    """Context limiting BLAS to one thread when a batch's products would multithread."""
    controller = _blas_controller()
    if controller is None or batch_epochs * grid_points * 6 * 36 <= _BLAS_THREAD_THRESHOLD:
        return nullcontext()
    return controller.limit(limits=1, user_api="blas")


@dataclass(frozen=True)
class PredictionGrid:
    """Relative times ``tau_s`` (G,) and the HCW STM on them (G, 6, 6) for one mean motion."""

    mean_motion_rad_s: float
    tau_s: np.ndarray
    phi: np.ndarray
    phi_pos: np.ndarray  # position rows of Phi (G, 3, 6), contiguous: r(tau) = Phi_r x0
    phi_pos_t: np.ndarray  # their transposes (G, 6, 3), contiguous
    phi_pos_flat_t: np.ndarray  # (6, 3 G): positions of B epochs as ONE product x @ it
    # weights[(k, l), g] = Phi[g, i, k] Phi[g, j, l] (+ the (l, k) term for k < l) for the
    # p-th pair (i, j) of invariants.COV_PAIRS and the 21 upper-triangle entries (k, l) of
    # the symmetric P: C_ij(tau_g) = sum_kl Phi_ik P_kl Phi_jl becomes one matrix product
    # (B, n_p) @ (n_p, G) per pair for a whole batch (no small-matrix loops, no (B, G, 3, 6)
    # temporary). Only the n_p entries (k, l) whose weight is nonzero somewhere on the grid
    # are kept: HCW decouples the cross-track motion, so 42 of the 126 (pair, entry) weights
    # are nonzero; the dropped ones are exact zeros, the sums are unchanged.
    cov_blocks: tuple[tuple[np.ndarray, np.ndarray], ...]  # per pair: (entries (n_p,), (n_p, G))


_UPPER = np.triu_indices(6)  # the 21 distinct entries of a symmetric 6x6 matrix


@lru_cache(maxsize=32)
def _cached_grid(mean_motion_rad_s: float, horizon_s: float, grid_points: int) -> PredictionGrid:
    tau = np.linspace(0.0, horizon_s, grid_points)
    phi = cw_stm(mean_motion_rad_s, tau)
    phi_pos = np.ascontiguousarray(phi[:, :3, :])
    phi_pos_t = np.ascontiguousarray(np.swapaxes(phi_pos, 1, 2))
    w = np.stack([np.einsum("gk,gl->gkl", phi_pos[:, i], phi_pos[:, j]) for i, j in COV_PAIRS])
    w = w + np.where(np.eye(6, dtype=bool), 0.0, np.swapaxes(w, -1, -2))  # P_kl = P_lk folded
    weights = np.swapaxes(w[..., _UPPER[0], _UPPER[1]], 1, 2)  # (6 pairs, 21, G)
    blocks = []
    for pair_weights in weights:
        entries = np.nonzero(np.any(pair_weights != 0.0, axis=1))[0]
        blocks.append((entries, np.ascontiguousarray(pair_weights[entries])))
    phi_pos_flat_t = np.ascontiguousarray(phi_pos.reshape(3 * grid_points, 6).T)
    arrays = (tau, phi, phi_pos, phi_pos_t, phi_pos_flat_t, *(a for b in blocks for a in b))
    for a in arrays:
        a.setflags(write=False)
    return PredictionGrid(
        mean_motion_rad_s, tau, phi, phi_pos, phi_pos_t, phi_pos_flat_t, tuple(blocks)
    )


def prediction_grid(
    chief: ChiefOrbit, horizon_revs: float = 1.0, grid_points: int = 1000
) -> PredictionGrid:
    """The (cached) grid of ``grid_points`` instants over ``horizon_revs`` chief periods."""
    if not (np.isfinite(horizon_revs) and horizon_revs > 0):
        raise ConfigError(f"assessment: horizon_revs must be > 0, got {horizon_revs!r}")
    if int(grid_points) < 2:
        raise ConfigError(f"assessment: grid_points must be >= 2, got {grid_points!r}")
    horizon_s = float(horizon_revs) * chief.period_s
    return _cached_grid(chief.mean_motion_rad_s, horizon_s, int(grid_points))


def predict_cw(x: ArrayLike, P: ArrayLike, grid: PredictionGrid) -> tuple[np.ndarray, np.ndarray]:
    """HCW free drift of B epochs: x (B, 6) m, m/s; P (B, 6, 6) -> means (B, G, 6), C_r (B, G, 3, 3).

    C_r(tau) = Phi_r(tau) P Phi_r(tau)^T (linear covariance propagation, Goggin "simplified
    model"); only the position block is formed, never the (B, G, 6, 6) covariance.
    """
    x = np.asarray(x, dtype=float)
    P = np.asarray(P, dtype=float)
    G = grid.tau_s.size
    means = (x @ grid.phi.reshape(G * 6, 6).T).reshape(-1, G, 6)  # one BLAS product
    tmp = (grid.phi_pos.reshape(G * 3, 6) @ P).reshape(-1, G, 3, 6)  # Phi_r P, batched BLAS
    cov = tmp @ grid.phi_pos_t  # (B, G, 3, 3)
    return means, 0.5 * (cov + np.swapaxes(cov, -1, -2))


def predict_cw_arc(
    x: ArrayLike, P: ArrayLike, grid: PredictionGrid
) -> tuple[np.ndarray, np.ndarray]:
    """HCW free drift as mean positions (B, G, 3) and distinct position-covariance entries
    (B, 6, G).

    Same r(tau) = Phi_r x and C_r(tau) = Phi_r P Phi_r^T as ``predict_cw``, as BLAS products
    for the batch (one for the positions, one per covariance entry); the (B, 6, G) layout
    (invariants.COV_PAIRS order) feeds ``indicators.Arc`` directly.
    """
    x = np.asarray(x, dtype=float)
    P = np.asarray(P, dtype=float)
    B, G = x.shape[0], grid.tau_s.size
    means = (x @ grid.phi_pos_flat_t).reshape(B, G, 3)
    P_sym = 0.5 * (P + np.swapaxes(P, -1, -2))  # symmetric input -> exactly symmetric output
    upper = P_sym[:, _UPPER[0], _UPPER[1]]  # (B, 21)
    cov6 = np.empty((B, 6, G))
    for p, (entries, weights) in enumerate(grid.cov_blocks):
        np.matmul(upper[:, entries], weights, out=cov6[:, p])
    return means, cov6


def predict_roe(
    t0_s: ArrayLike,
    x: np.ndarray,
    P: np.ndarray,
    chief: ChiefOrbit,
    grid: PredictionGrid,
    **roe_kwargs: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """Posch's ROE + J2 + drag prediction for B epochs (loops over epochs: per-epoch contract)."""
    from rvops.dynamics.roe import roe_predict

    t0_s = np.atleast_1d(np.asarray(t0_s, dtype=float))
    B, G = x.shape[0], grid.tau_s.size
    means = np.empty((B, G, 6))
    cov = np.empty((B, G, 3, 3))
    for b in range(B):
        m, c = roe_predict(
            x[b], P[b], chief, t0_s[b] + grid.tau_s, t0_s[b], position_block=True, **roe_kwargs
        )
        means[b] = m
        cov[b] = c
    return means, cov


_KEPLER_EPOCHS = 32  # epochs per two-body STM evaluation (bounds its (32, G, 6, 6) temporaries)


def predict_kepler(
    t0_s: ArrayLike, x: np.ndarray, P: np.ndarray, chief: ChiefOrbit, grid: PredictionGrid
) -> tuple[np.ndarray, np.ndarray]:
    """Two-body free drift about the chief's own (eccentric) orbit for B epochs: the chief's
    state at each epoch t0_s (B,) is propagated from the run epoch, Phi(tau) is the linearised
    relative STM about it (``kepler.kepler_relative_stm``). Means (B, G, 6), C_r (B, G, 3, 3)."""
    from rvops.dynamics.kepler import chief_two_body_state, kepler_relative_stm

    t0_s = np.broadcast_to(np.asarray(t0_s, dtype=float), (x.shape[0],))
    B, G = x.shape[0], grid.tau_s.size
    means, cov = np.empty((B, G, 6)), np.empty((B, G, 3, 3))
    chief_states = chief_two_body_state(chief, t0_s)
    for s in range(0, B, _KEPLER_EPOCHS):
        sl = slice(s, min(B, s + _KEPLER_EPOCHS))
        phi = kepler_relative_stm(
            chief.body.mu_m3_s2, chief_states[sl, None, :], grid.tau_s[None, :]
        )
        means[sl] = np.einsum("bgij,bj->bgi", phi, x[sl])
        phi_r = phi[:, :, :3, :]
        c = phi_r @ P[sl][:, None] @ np.swapaxes(phi_r, -1, -2)
        cov[sl] = 0.5 * (c + np.swapaxes(c, -1, -2))
    return means, cov


def predict(
    t0_s: ArrayLike,
    x: np.ndarray,
    P: np.ndarray,
    chief: ChiefOrbit,
    grid: PredictionGrid,
    model: str = "cw",
    *,
    arc_layout: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Dispatch on ``model`` (``PREDICTION_MODELS``); returns means (B, G, 6) and C_r
    (B, G, 3, 3), or with ``arc_layout`` the mean positions (B, G, 3) and C_r's distinct
    entries cov6 (B, 6, G) for ``indicators.Arc``."""
    if model == "cw":
        return predict_cw_arc(x, P, grid) if arc_layout else predict_cw(x, P, grid)
    if model == "roe":
        means, cov = predict_roe(t0_s, x, P, chief, grid)
    elif model == "kepler":
        means, cov = predict_kepler(t0_s, x, P, chief, grid)
    else:
        raise ConfigError(
            f"assessment: unknown prediction model {model!r}; known: {', '.join(PREDICTION_MODELS)}"
        )
    return (means[..., :3], np.moveaxis(cov_to_pairs(cov), -1, 1)) if arc_layout else (means, cov)


def unscented_states(
    t0_s: float,
    x: np.ndarray,
    P: np.ndarray,
    chief: ChiefOrbit,
    tau_s: ArrayLike,
    j2: bool = True,
    drag: DragModel | None = None,
    kappa: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Goggin's UT re-evaluation: mean (K, 6) and covariance (K, 6, 6) of the relative state
    (m, m/s) at tau_s (K,) after epoch t0_s.

    The 2n+1 sigma points of (x, P) at epoch t0_s are integrated through the nonlinear
    inertial dynamics (J2, optional drag) as one stacked system, and recombined at each
    requested relative time (Julier & Uhlmann 1997: mean = sum W chi, C = sum W dchi dchi^T).
    """
    from rvops.dynamics.orbit import propagate_relative

    tau = np.atleast_1d(np.asarray(tau_s, dtype=float))
    t_grid = np.unique(np.concatenate([[0.0], tau]))
    # Julier & Uhlmann's symmetric set: alpha = 1, beta = 0 (W_0 = kappa / (n + kappa))
    lam, w_mean, w_cov = sigma_weights(6, 1.0, 0.0, kappa)
    chi = sigma_points(x, P, lam, "unscented transform")
    states = propagate_relative(chief, chi, t0_s + t_grid, j2=j2, drag=drag, t0_s=t0_s)
    at_tau = states[:, np.searchsorted(t_grid, tau)]  # (2n+1, K, 6)
    mean = np.einsum("s,ski->ki", w_mean, at_tau)
    d = at_tau - mean
    return mean, np.einsum("s,ski,skj->kij", w_cov, d, d)


def unscented_positions_epochs(
    t0_s: ArrayLike,
    x: ArrayLike,
    P: ArrayLike,
    chief: ChiefOrbit,
    tau_s: ArrayLike,
    j2: bool = True,
    kappa: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The positions of ``unscented_states`` for E epochs at once: means (E, T, 3) m and covariances
    (E, T, 3, 3) m^2 at the relative times tau_s (T,) after each epoch t0_s (E,) from x
    (E, 6), P (E, 6, 6). Every epoch's sigma points are integrated in ONE stacked system
    (``orbit.propagate_relative_epochs``; no drag)."""
    from rvops.dynamics.orbit import propagate_relative_epochs

    x = np.asarray(x, dtype=float)
    P = np.asarray(P, dtype=float)
    tau = np.atleast_1d(np.asarray(tau_s, dtype=float))
    t_grid = np.unique(np.concatenate([[0.0], tau]))
    lam, w_mean, w_cov = sigma_weights(6, 1.0, 0.0, kappa)  # Julier & Uhlmann's symmetric set
    chi = np.stack([sigma_points(xe, Pe, lam, "unscented transform") for xe, Pe in zip(x, P)])
    states = propagate_relative_epochs(chief, chi, t0_s, t_grid, j2=j2)  # (E, 2n+1, T', 6)
    pos = states[:, :, np.searchsorted(t_grid, tau), :3]  # (E, 2n+1, T, 3)
    mean = np.einsum("s,eski->eki", w_mean, pos)
    d = pos - mean[:, None]
    return mean, np.einsum("s,eski,eskj->ekij", w_cov, d, d)
