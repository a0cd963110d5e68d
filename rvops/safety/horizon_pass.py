"""The deterministic horizon probability at every epoch of a pass (Hall's Nc per epoch).

For each epoch's estimate (x, P) the expected number of entries into the hard-body sphere
over the prediction horizon [0, horizon_s] of free drift (``horizon_nc.expected_entries``),
with the relative-motion model of the assessment: HCW on a circular chief (one STM for all
epochs), or the two-body STM about an eccentric chief (one chief state per epoch). ROE runs
use HCW or two-body here (``circular_enough``): J2 is not in the horizon Nc, as it is not in
the horizon Monte Carlo.

Where the Nc's own error estimate (``HorizonNc.nc_err``) exceeds NC_ERR_LIMIT of the horizon
Pc it bounds, and that Pc is one a decision could read (at or above a floor), the epoch's
horizon Pc is not trustworthy to its stated accuracy (``nc_err_too_large``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from rvops.bodies import ChiefOrbit
from rvops.dynamics.cw import cw_stm
from rvops.dynamics.kepler import chief_two_body_state, kepler_relative_stm
from rvops.safety.horizon_nc import HorizonNc, Stm, expected_entries, shared_stm

# initial integration intervals per revolution, refined where needed (expected_entries'
# hide test sends the intervals that could hold a crossing down; those that cannot are
# accepted at level 0 from their three nodes, so a coarser grid costs a hold epoch less)
GRID_PER_REV = 16
EPOCHS_PER_CALL = 64  # epochs integrated together (bounds the refinement's memory)
NC_ERR_LIMIT = 0.1  # relative error estimate of the horizon Pc above which the outputs say so


def pass_stm(chief: ChiefOrbit, t_s: np.ndarray, model: str) -> Stm:
    """The STM provider for epochs at t_s: HCW (``cw``, also for ``roe`` runs) or two-body."""
    if model == "kepler":
        chief_states = chief_two_body_state(chief, t_s)
        mu = chief.body.mu_m3_s2
        return lambda idx, tau: kepler_relative_stm(mu, chief_states[idx], tau)
    n = chief.mean_motion_rad_s
    return shared_stm(lambda tau: cw_stm(n, tau))


def horizon_over_epochs(
    t_s: ArrayLike,
    x: ArrayLike,
    P: ArrayLike,
    chief: ChiefOrbit,
    horizon_revs: float,
    radius_m: float,
    model: str = "cw",
    rtol: float = 1e-3,
    progress: Callable[[int], object] | None = None,
) -> HorizonNc:
    """``HorizonNc`` (N,) for the epochs t_s (N,) with estimates x (N, 6), P (N, 6, 6);
    ``progress(k)`` is called as each k epochs are done (a progress bar's ``update``)."""
    t_s = np.atleast_1d(np.asarray(t_s, dtype=float))
    x = np.asarray(x, dtype=float).reshape(-1, 6)
    P = np.asarray(P, dtype=float).reshape(-1, 6, 6)
    revs = float(horizon_revs)
    tau = np.linspace(0.0, revs * chief.period_s, max(2, int(np.ceil(GRID_PER_REV * revs)) + 1))
    parts = []
    evals = 0
    for s in range(0, t_s.size, EPOCHS_PER_CALL):
        sl = slice(s, s + EPOCHS_PER_CALL)
        r = expected_entries(x[sl], P[sl], pass_stm(chief, t_s[sl], model), tau, radius_m, rtol)
        parts.append(r)
        evals += r.n_rate_evals
        if progress is not None:
            progress(r.nc.size)
    if not parts:
        empty = np.zeros(0)
        return HorizonNc(empty, empty, empty, empty, empty, 0)

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(p, name) for p in parts])

    return HorizonNc(
        cat("nc"), cat("nc_err"), cat("p_inside_start"), cat("peak_rate_per_s"),
        cat("peak_rate_tau_s"), evals,
    )  # fmt: skip


def nc_err_relative(nc_err: ArrayLike, pc_horizon: ArrayLike, pc_floor: float) -> np.ndarray:
    """(N,) nc_err / pc_horizon where the horizon Pc is at or above ``pc_floor`` (> 0), NaN
    elsewhere: the Nc's error estimate relative to the Pc it bounds (the clip of the Pc at 1
    can only make the Pc's own error smaller)."""
    err, pc = np.asarray(nc_err, dtype=float), np.asarray(pc_horizon, dtype=float)
    read = pc >= pc_floor
    return np.where(read, err / np.where(read, pc, 1.0), np.nan)


def nc_err_too_large(
    nc_err: ArrayLike, pc_horizon: ArrayLike, pc_floor: float, limit: float | None = None
) -> np.ndarray:
    """(N,) bool: the horizon Pc is at or above ``pc_floor`` and its Nc error estimate exceeds
    ``limit`` of it (NC_ERR_LIMIT unless given; False where not computed)."""
    limit = NC_ERR_LIMIT if limit is None else limit
    return nc_err_relative(nc_err, pc_horizon, pc_floor) > limit
