"""What the outputs say of the horizon probability (Hall's Nc, docs/safety.md §4): the
summary's ``horizon_probability`` and one WARN event per stretch of epochs whose horizon Pc's
error estimate exceeds ``horizon_pass.NC_ERR_LIMIT`` of it."""

from __future__ import annotations

import numpy as np

from rvops.replay.result import EpochArrays, Event

# flagged stretches closer than this are one event (a review sees one stretch, not dozens)
EVENT_GAP_S = 60.0


def nc_err_flags(epochs: EpochArrays, pc_floor: float) -> tuple[np.ndarray, np.ndarray]:
    """(relative error estimate (N,), NaN below ``pc_floor``; too large (N,) bool)."""
    from rvops.safety.horizon_pass import nc_err_relative, nc_err_too_large

    err, pc = epochs.nc_entries_err, epochs.pc_horizon_nc
    return nc_err_relative(err, pc, pc_floor), nc_err_too_large(err, pc, pc_floor)


def horizon_summary(epochs: EpochArrays, horizon_risk, model: str, pc_floor: float) -> dict | None:
    """Pass-level figures of the horizon probability: Goggin eq. 11-12 with Pc = pc_horizon_nc
    beside the instantaneous form, its peak, the model it was integrated with, and where its
    error estimate is too large (at or above ``pc_floor``: the count over every epoch, the
    largest relative error over the armed ones)."""
    from rvops.safety.horizon_pass import NC_ERR_LIMIT

    if horizon_risk is None or epochs.pc_horizon_nc is None:
        return None
    pc = epochs.pc_horizon_nc
    n = pc.size
    # NaN after the capture (not integrated, ``states.after_capture``)
    peak = int(np.nanargmax(pc)) if np.any(np.isfinite(pc)) else None
    rel, large = nc_err_flags(epochs, pc_floor)
    armed_rel = np.where(epochs.armed, rel, np.nan)
    worst = int(np.nanargmax(armed_rel)) if np.any(np.isfinite(armed_rel)) else None
    return {
        "method": "Hall 2021 3D-Nc: expected entries over the horizon + inside at the epoch",
        "model": "kepler" if model == "kepler" else "cw",
        "total_collision_probability": horizon_risk.goggin_total,
        "total_collision_probability_breger_eq21": horizon_risk.breger_exact,
        "peak_pc": None if peak is None else float(pc[peak]),
        "peak_pc_time_s": None if peak is None else float(epochs.t_s[peak]),
        "peak_nc": None if peak is None else float(np.nanmax(epochs.nc_entries)),
        "epochs_not_integrated": int(np.count_nonzero(np.isnan(pc))),
        "nc_err_limit": NC_ERR_LIMIT,
        "nc_err_pc_floor": float(pc_floor),
        "epochs_nc_err_over_limit": int(np.count_nonzero(large)),
        "fraction_nc_err_over_limit": float(np.count_nonzero(large) / n) if n else None,
        "max_nc_err_relative": None if worst is None else float(rel[worst]),
        "max_nc_err_relative_time_s": None if worst is None else float(epochs.t_s[worst]),
    }


def nc_err_events(epochs: EpochArrays, pc_floor: float) -> list[Event]:
    """One WARN event per stretch of epochs whose horizon Pc's error estimate is too large
    (``nc_err_flags``; stretches less than EVENT_GAP_S apart are one), at its start, with
    how many of its epochs are flagged and its largest relative error."""
    from rvops.safety.horizon_pass import NC_ERR_LIMIT

    if epochs.nc_entries_err is None or epochs.pc_horizon_nc is None:
        return []
    rel, large = nc_err_flags(epochs, pc_floor)
    t_s, pc, err = epochs.t_s, epochs.pc_horizon_nc, epochs.nc_entries_err
    out = []
    for first, last in flagged_stretches(t_s, large, EVENT_GAP_S):
        k = first + int(np.nanargmax(np.where(large, rel, np.nan)[first : last + 1]))
        out.append(Event(float(t_s[first]), "WARN", (
            f"horizon Pc (Hall Nc) uncertain until t = {t_s[last]:.1f} s "
            f"({np.count_nonzero(large[first : last + 1])} of {last - first + 1} epochs over "
            f"{100 * NC_ERR_LIMIT:g} %): error estimate {err[k]:.2e} on {pc[k]:.2e} "
            f"({100 * rel[k]:.0f} %) at t = {t_s[k]:.1f} s"
        )))  # fmt: skip
    return out


def flagged_stretches(t_s: np.ndarray, flags: np.ndarray, gap_s: float) -> list[tuple[int, int]]:
    """(first, last) epoch indices of the runs of flagged epochs, runs whose flagged ends are
    less than ``gap_s`` apart joined."""
    from rvops.series import true_runs

    out: list[tuple[int, int]] = []
    for first, last in true_runs(flags):
        if out and t_s[first] - t_s[out[-1][1]] < gap_s:
            out[-1] = (out[-1][0], last)
        else:
            out.append((first, last))
    return out
