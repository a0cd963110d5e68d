"""Posch's adaptive time stepping for the ellipsoid-distance scan (Posch et al., sec. 4.1.3).

The signed distance d(tau) from the target to the 3-sigma ellipsoid surface drives the step:
kappa = |d / K| (K a distance scale, Posch: K = 5), bounded to [kappa_min, kappa_max] so that
a large distance never jumps over a close approach, and

    t_step(kappa) = t_Sim kappa / (n_sO n_O) = t_O kappa / n_sO       (Posch sec. 4.1.3)

with t_O the orbital period, n_O the number of predicted orbits and n_sO the nominal steps
per orbit. Far from the target the scan takes kappa_max nominal steps at once; near it, finer
ones. Posch notes the global minimum can still be missed; rvops then re-scans ("fine
re-scan") with a bounded Brent search between the neighbours of every coarse local minimum
that could still hide a smaller value than the best found (see ``_rescan``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import minimize_scalar

from rvops.errors import ConfigError
from rvops.safety.ellipsoid import K_3SIGMA_3D, ellipsoid_distance


@dataclass(frozen=True)
class StepResult:
    min_distance_m: float
    tau_min_s: float
    evaluations: int
    coarse_evaluations: int
    tau_s: np.ndarray  # every evaluated instant, in evaluation order
    distance_m: np.ndarray


def adaptive_min_distance(
    distance_fn: Callable[[np.ndarray], np.ndarray],
    horizon_s: float,
    period_s: float,
    steps_per_orbit: int = 200,
    scale_m: float = 5.0,
    kappa_min: float = 0.25,
    kappa_max: float = 20.0,
    refine_tol_s: float | None = None,
) -> StepResult:
    """Minimum over [0, horizon_s] of ``distance_fn`` (tau (k,) s -> d (k,) m) by Posch stepping.

    ``refine_tol_s`` (default: a twentieth of the nominal step) ends the Brent re-scan.
    """
    if not (0 < kappa_min <= kappa_max) or scale_m <= 0 or steps_per_orbit < 1:
        raise ConfigError(
            "adaptive stepping: need 0 < kappa_min <= kappa_max, scale_m > 0, steps_per_orbit >= 1"
        )
    nominal = period_s / steps_per_orbit  # t_O / n_sO
    tol = nominal / 20.0 if refine_tol_s is None else refine_tol_s
    taus: list[float] = []
    ds: list[float] = []
    tau = 0.0
    while True:
        d = float(distance_fn(np.array([tau]))[0])
        taus.append(tau)
        ds.append(d)
        if tau >= horizon_s:
            break
        kappa = min(max(abs(d / scale_m), kappa_min), kappa_max)  # kappa = |d / K|, bounded
        tau = min(tau + nominal * kappa, horizon_s)
    taus_a, ds_a = np.asarray(taus), np.asarray(ds)
    t_best, d_best, extra_t, extra_d = _rescan(distance_fn, taus_a, ds_a, tol)
    taus_all = np.concatenate([taus_a, extra_t])
    ds_all = np.concatenate([ds_a, extra_d])
    return StepResult(
        float(d_best), float(t_best), int(taus_all.size), int(taus_a.size), taus_all, ds_all
    )


def _rescan(
    fn: Callable[[np.ndarray], np.ndarray], taus: np.ndarray, ds: np.ndarray, tol: float
) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Fine re-scan: bounded Brent search between the neighbours of coarse local minima.

    Each coarse local minimum gets an estimate of the lowest value between its neighbours
    (parabola vertex, or half the smaller adjacent rise below the sample, whichever is
    lower); they are refined from the lowest estimate up while it can beat the best found.
    """
    nb_lo = np.r_[ds[0], ds[:-1]]
    nb_hi = np.r_[ds[1:], ds[-1]]
    local = np.nonzero((ds <= nb_lo) & (ds <= nb_hi))[0]
    # d(tau) has kinks (the ellipsoid's nearest point jumps between sides), where a parabola
    # is optimistic about smoothness: also allow a dip of half the smaller adjacent rise.
    rise = np.minimum(nb_lo - ds, nb_hi - ds)[local]
    estimate = np.minimum(_parabola_minimum(taus, ds, local), ds[local] - 0.5 * rise)
    b = int(np.argmin(ds))
    t_best, d_best = taus[b], ds[b]
    ts: list[float] = []
    vs: list[float] = []
    for j in np.argsort(estimate):
        i = local[j]
        if estimate[j] >= d_best:
            break
        lo, hi = taus[max(i - 1, 0)], taus[min(i + 1, taus.size - 1)]
        if hi - lo <= tol:
            continue
        t, d = _brent(fn, lo, hi, tol, ts, vs)
        if d < d_best:
            t_best, d_best = t, d
    return t_best, d_best, np.asarray(ts, dtype=float), np.asarray(vs, dtype=float)


def _parabola_minimum(taus: np.ndarray, ds: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Vertex value of the parabola through samples idx-1, idx, idx+1 (ends: the sample)."""
    estimate = ds[idx].astype(float).copy()
    inner = (idx > 0) & (idx < taus.size - 1)
    i = idx[inner]
    t0, t1, t2 = taus[i - 1], taus[i], taus[i + 1]
    d0, d1, d2 = ds[i - 1], ds[i], ds[i + 1]
    # divided differences: d = d1 + a (t - t1) + c (t - t1)^2 ... via Newton form
    s01 = (d1 - d0) / (t1 - t0)
    s12 = (d2 - d1) / (t2 - t1)
    c = (s12 - s01) / (t2 - t0)
    with np.errstate(divide="ignore", invalid="ignore"):
        # slope at t1 of the interpolating parabola: s01 + c (t1 - t0)
        a = s01 + c * (t1 - t0)
        vertex = np.where(c > 0, d1 - a * a / (4 * c), d1)
    estimate[inner] = np.minimum(vertex, d1)
    return estimate


def _brent(
    fn: Callable[[np.ndarray], np.ndarray],
    lo: float,
    hi: float,
    tol: float,
    ts: list[float],
    vs: list[float],
) -> tuple[float, float]:
    """Bounded Brent minimisation of fn on [lo, hi]; every evaluation is recorded."""

    def f(t: float) -> float:
        v = float(fn(np.array([t]))[0])
        ts.append(t)
        vs.append(v)
        return v

    res = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": tol})
    return float(res.x), float(res.fun)


def cw_ellipsoid_distance_fn(
    x: ArrayLike, P: ArrayLike, mean_motion_rad_s: float, k: float = K_3SIGMA_3D
) -> Callable[[ArrayLike], np.ndarray]:
    """tau (m,) s -> signed target-to-ellipsoid distance (m,) m for HCW free drift of (x, P)."""
    from rvops.dynamics.cw import cw_stm

    x = np.asarray(x, dtype=float)
    P = np.asarray(P, dtype=float)

    def distance(tau: ArrayLike) -> np.ndarray:
        phi_r = cw_stm(mean_motion_rad_s, np.asarray(tau, dtype=float))[:, :3, :]
        mean = phi_r @ x
        cov = phi_r @ P @ np.swapaxes(phi_r, -1, -2)
        return ellipsoid_distance(np.zeros(3), mean, cov, k)

    return distance
