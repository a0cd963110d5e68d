"""The epoch table (``OUT.epochs.parquet``, polars) and the pass summary (``OUT.summary.json``).

Column and field meanings are documented in ``docs/recording-layout.md``; the versions below
go up when a column or field is renamed, removed or changes its meaning.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl

from rvops.replay.result import AnalysisResult, EpochArrays, utc_iso
from rvops.replay.summary_schema import validate_summary
from rvops.replay.versions import (
    EPOCH_TABLE_LAYOUT_VERSION,
    SUMMARY_SCHEMA_VERSION,
    layout_versions,
)
from rvops.safety.monitor import AbortRecommendation
from rvops.safety.states import STATE_NAMES, worst_state

# Parquet key-value metadata of the epoch table (docs/recording-layout.md).
EPOCH_TABLE_LAYOUT_KEY = "rvops.epoch_table_layout_version"
EPOCH_TABLE_UNITS_KEY = "rvops.units"
EPOCH_TABLE_INPUT_KEY = "rvops.input_sha256"
_AXES = ("x", "y", "z", "vx", "vy", "vz")
# The 15 off-diagonal entries of the symmetric 6x6 covariance (upper triangle, row by row):
# with the 6 variances, all 21 distinct entries.
COV_OFF_DIAGONAL = tuple((i, j) for i in range(6) for j in range(i + 1, 6))


def covariance_column(i: int, j: int) -> str:
    """Epoch-table column of P[i, j]: ``var_x`` on the diagonal, ``cov_x_vy`` off it."""
    return f"var_{_AXES[i]}" if i == j else f"cov_{_AXES[i]}_{_AXES[j]}"


def _covariance_unit(i: int, j: int) -> str:
    return {0: "m^2", 1: "m^2/s", 2: "m^2/s^2"}[(i >= 3) + (j >= 3)]


# Unit of every column (the parquet carries this map as JSON under EPOCH_TABLE_UNITS_KEY);
# "1" = dimensionless, "" = text or boolean.
EPOCH_TABLE_UNITS: dict[str, str] = {
    "t_s": "s",
    "utc": "UTC",
    **{f"{a}_hat": ("m" if i < 3 else "m/s") for i, a in enumerate(_AXES)},
    **{covariance_column(i, i): _covariance_unit(i, i) for i in range(6)},
    **{covariance_column(i, j): _covariance_unit(i, j) for i, j in COV_OFF_DIAGONAL},
    "range_m": "m",
    "pc_max": "1",
    "pc_max_time_s": "s",
    "pc_indicator": "",
    "projection_distance_sigma": "sigma",
    "mahalanobis_distance": "sigma",
    "pc_mad": "1",
    "ellipsoid_distance_m": "m",
    "pc_box": "1",
    "horizon_pc": "1",
    "nc_entries": "1",
    "nc_entries_err": "1",
    "pc_inside_now": "1",
    "pc_horizon_nc": "1",
    "pc_other_model": "1",
    "model_disagreement": "",
    "state": "",
    "p_fault": "1",
    "in_risk_window": "",
    "p_ct": "1",
    "total_cumulative": "1",
    "nis": "1",
    "accepted": "",
    "maneuver": "",
    "position_error_m": "m",
    "state_reason": "",
    "armed": "",
    "in_corridor": "",
    "nis_window_mean": "1",
    "nis_window_limit": "1",
    "rejected_run": "1",
    "rejected_fraction": "1",
    "time_since_accepted_s": "s",
    "covariance_growth": "1",
    "nav_reasons": "",
    "nav_event": "",
}


def epoch_table(result: AnalysisResult) -> pl.DataFrame:
    """One row per epoch: time, estimate, its full covariance (21 entries), risk indicators,
    state."""
    epochs = result.epochs
    utc_ns = result.epoch_utc_ns + np.round(epochs.t_s * 1e9).astype(np.int64)
    cols: dict[str, Any] = {
        "t_s": epochs.t_s,
        "utc": pl.Series("utc", utc_ns, dtype=pl.Int64).cast(pl.Datetime("ns", "UTC")),
    }
    cols |= {f"{a}_hat": epochs.x[:, i] for i, a in enumerate(_AXES)}
    cols |= {covariance_column(i, i): epochs.P[:, i, i] for i in range(6)}
    cols |= {
        "range_m": epochs.range_m,
        "pc_max": epochs.pc_max,
        "pc_max_time_s": epochs.pc_max_time_s,
        "pc_indicator": pl.Series("pc_indicator", epochs.pc_indicator.astype(str), dtype=pl.Utf8),
        "projection_distance_sigma": epochs.projection_distance_sigma,
        "mahalanobis_distance": epochs.mahalanobis_distance,
        "pc_mad": epochs.pc_mad,
        "ellipsoid_distance_m": epochs.ellipsoid_distance_m,
        "pc_box": epochs.pc_box,
        "horizon_pc": epochs.horizon_pc,
        **horizon_nc_columns(epochs),
        **disagreement_columns(epochs),
        "state": pl.Series("state", epochs.state.astype(str), dtype=pl.Utf8),
        "state_reason": pl.Series("state_reason", epochs.state_reason.astype(str), dtype=pl.Utf8),
        "armed": epochs.armed.astype(bool),
        "in_corridor": epochs.in_corridor.astype(bool),
        "p_fault": epochs.p_fault,
        "in_risk_window": epochs.in_risk_window.astype(bool),
        "p_ct": epochs.p_ct,
        "total_cumulative": epochs.total_cumulative,
        "nis": epochs.nis,
        "accepted": epochs.accepted.astype(bool),
        "maneuver": epochs.maneuver.astype(bool),
    }
    cols |= {covariance_column(i, j): epochs.P[:, i, j] for i, j in COV_OFF_DIAGONAL}
    nav = epochs.navigation
    cols |= {
        "nis_window_mean": nav.nis_window_mean,
        "nis_window_limit": nav.nis_window_limit,
        "rejected_run": nav.rejected_run.astype(np.int64),
        "rejected_fraction": nav.rejected_fraction,
        "time_since_accepted_s": nav.time_since_accepted_s,
        "covariance_growth": nav.covariance_growth,
        "nav_reasons": nav.reasons.astype(np.int64),
        "nav_event": pl.Series("nav_event", nav.event.astype(str), dtype=pl.Utf8),
    }
    if epochs.truth_x is not None:
        cols["position_error_m"] = position_error_m(epochs)
    return pl.DataFrame(cols)


def horizon_nc_columns(epochs: EpochArrays) -> dict[str, np.ndarray]:
    """The horizon Nc series (docs/safety.md), NaN where not computed."""
    nan = np.full(len(epochs), np.nan)
    return {
        name: nan if getattr(epochs, name) is None else getattr(epochs, name)
        for name in ("nc_entries", "nc_entries_err", "pc_inside_now", "pc_horizon_nc")
    }


def disagreement_columns(epochs: EpochArrays) -> dict[str, np.ndarray]:
    """The other predictor's peak Pc (NaN where not compared) and the disagreement flag."""
    n = len(epochs)
    other, flag = epochs.pc_other_model, epochs.model_disagreement
    return {
        "pc_other_model": np.full(n, np.nan) if other is None else other,
        "model_disagreement": np.zeros(n, bool) if flag is None else flag.astype(bool),
    }


def position_error_m(epochs: EpochArrays) -> np.ndarray:
    """|x̂ - x_true| position part, or NaN everywhere without truth."""
    if epochs.truth_x is None:
        return np.full(len(epochs), np.nan)
    return np.linalg.norm(epochs.x[:, :3] - epochs.truth_x[:, :3], axis=-1)


def _first_time(epochs: EpochArrays, mask: np.ndarray) -> float | None:
    idx = np.flatnonzero(mask)
    return float(epochs.t_s[idx[0]]) if idx.size else None


def time_on_collision_trajectory_s(epochs: EpochArrays, pc_level: float) -> float:
    """Total time (s) of the epochs whose Pc >= ``pc_level``, each lasting until the next epoch.

    The last epoch has no successor and counts for the median epoch spacing.
    """
    if len(epochs) == 0:
        return 0.0
    return float(np.sum(epoch_durations_s(epochs)[epochs.pc_max >= pc_level]))


def epoch_durations_s(epochs: EpochArrays) -> np.ndarray:
    """(N,) how long each epoch's values hold: until the next epoch; the last one the median
    epoch spacing."""
    dt = np.diff(epochs.t_s)
    return np.append(dt, float(np.median(dt)) if dt.size else 0.0)


def _peak(epochs: EpochArrays, mask: np.ndarray) -> tuple[float | None, float | None]:
    """(max Pc, its time) over the epochs in ``mask`` (None, None if there are none; the
    time is None when the max is 0)."""
    idx = np.flatnonzero(mask & np.isfinite(epochs.pc_max))
    if idx.size == 0:
        return None, None
    k = idx[int(np.argmax(epochs.pc_max[idx]))]
    peak = float(epochs.pc_max[k])
    # a peak of 0 has no instant: every epoch shares it
    return peak, (float(epochs.t_s[k]) if peak > 0.0 else None)


def pass_worst_state(epochs: EpochArrays) -> str | None:
    """The most severe state of the pass (``rvops.safety.states.SEVERITY``) over the armed
    epochs: the start-up CAUTION of a converging filter is not a verdict on the pass (as for
    ``peak_pc``); NAV_DEGRADED counts at any epoch."""
    state = epochs.state.astype(str)
    return worst_state(state[epochs.armed | (state == "NAV_DEGRADED")]) or worst_state(state)


def time_in_states_s(epochs: EpochArrays) -> dict[str, float]:
    """Seconds spent in each state that occurs (``epoch_durations_s``), in state order."""
    dur = epoch_durations_s(epochs)
    state = epochs.state.astype(str)
    return {s: float(dur[state == s].sum()) for s in STATE_NAMES if np.any(state == s)}


def became_healthy(epochs: EpochArrays) -> bool:
    """Was the navigation healthy at some armed epoch (after the filter's start-up)? A pass
    that ends before the monitor is armed (a short hold) is judged at its last epoch: the
    integrity tests run from the first fix, so a clean short pass is healthy and one locked
    out by the gate is degraded there."""
    degraded = epochs.navigation.degraded
    if not np.any(epochs.armed):
        return bool(len(epochs)) and not bool(degraded[-1])
    return bool(np.any(~degraded & epochs.armed))


def navigation_summary(result: AnalysisResult) -> dict[str, Any]:
    """The navigation part of the summary: degraded time, rejections, recoveries."""
    epochs = result.epochs
    nav = epochs.navigation
    dur = epoch_durations_s(epochs)
    degraded = nav.degraded
    n_meas = int(result.measurements.t_s.shape[0])
    return {
        "degraded_time_s": float(dur[degraded].sum()),
        "degraded_epochs": int(np.count_nonzero(degraded)),
        "first_degraded_time_s": _first_time(epochs, degraded),
        "ever_healthy": became_healthy(epochs),
        "final_healthy": bool(not degraded[-1]) if len(epochs) else False,
        "rejected_fix_fraction": result.rejected_count / n_meas if n_meas else 0.0,
        "events": [{"t_s": ev.t_s, "kind": ev.name, "text": ev.text} for ev in result.nav_events],
        "detected_maneuvers": [
            {
                "t_s": d.t_s,
                "detected_t_s": d.detected_t_s,
                "dv_ric_mps": [float(v) for v in d.dv_ric_mps],
                "dv_sigma_mps": [float(v) for v in np.sqrt(np.diag(d.dv_cov))],
                "statistic": d.statistic,
            }
            for d in result.detected_maneuvers
        ],
    }


def verdict(result: AnalysisResult) -> dict[str, Any]:
    """The pass's verdict fields of the summary: worst state, time per state, navigation."""
    navigation = navigation_summary(result)
    armed = result.epochs.armed
    return {
        "worst_state": pass_worst_state(result.epochs),
        # 0: the pass ended before the monitor armed; its states are the filter's start-up
        "armed_time_s": float(epoch_durations_s(result.epochs)[armed].sum()),
        "time_in_state_s": time_in_states_s(result.epochs),
        "nav_degraded_time_s": navigation["degraded_time_s"],
        "rejected_fix_fraction": navigation["rejected_fix_fraction"],
        "navigation": navigation,
        "abort_recommendation_count": len(result.aborts),
    }


def summary(result: AnalysisResult) -> dict[str, Any]:
    """The pass summary: DESIGN.md's fields plus both total-probability formulas and counts."""
    epochs = result.epochs
    cfg = result.config
    n = len(epochs)
    peak_pc, peak_t = _peak(epochs, epochs.armed)
    unarmed_pc, unarmed_t = _peak(epochs, ~epochs.armed)
    out: dict[str, Any] = {
        **_identity(result),
        "epochs": n,
        "total_collision_probability": result.totals.get("goggin_eq12"),
        "total_collision_probability_formulas": dict(result.totals),
        "peak_pc": peak_pc,
        "peak_pc_time_s": peak_t,
        "peak_pc_unarmed": unarmed_pc,
        "peak_pc_unarmed_time_s": unarmed_t,
        "time_on_collision_trajectory_s": time_on_collision_trajectory_s(
            epochs, cfg["collision_trajectory_pc"]
        ),
        "first_caution_time_s": _first_time(epochs, epochs.state == "CAUTION"),
        "first_warning_time_s": _first_time(epochs, epochs.state == "WARNING"),
        "abort_time_s": _first_time(epochs, epochs.state == "ABORT"),
        "captured_time_s": _first_time(epochs, epochs.state == "CAPTURED"),
        "final_state": str(epochs.state[-1]) if n else None,
        **verdict(result),
        "abort_recommendations": [_abort_entry(a) for a in result.aborts],
        "rejected_measurements": result.rejected_count,
        "measurements": int(result.measurements.t_s.shape[0]),
        "skipped_records": dict(result.skipped),
        "recovered": result.recovered,
        "lost_messages": result.lost_messages,
        "input_warnings": dict(result.input_warnings),
        "risk_window_epochs": int(np.count_nonzero(epochs.in_risk_window)),
        "p_fault_per_observation": result.p_fault_per_observation,
        "p_fault_per_maneuver": result.p_fault_per_maneuver,
        "hardbody_radius_m": result.hardbody_radius_m,
        "box_half_extents_m": [float(v) for v in result.box_half_extents_m],
        "period_s": result.period_s,
        "horizon_probability": result.horizon,
        "model_validity": dict(result.model_validity),
        "model_disagreement": result.model_disagreement,
        "config": cfg,
    }
    return _json_clean(out)


def _identity(result: AnalysisResult) -> dict[str, Any]:
    """What the summary is of: versions, input, run, model, epoch and chief."""
    return {
        "schema_version": SUMMARY_SCHEMA_VERSION,
        "input": str(result.input_path),
        "input_sha256": result.input_sha256,
        "run_id": result.run_id,
        "scenario": result.scenario,
        "model": result.model,
        "estimates": result.estimates,
        "rvops_version": result.rvops_version,
        "layout_versions": layout_versions(),
        "epoch_utc": utc_iso(result.epoch_utc_ns),
        "central_body": result.central_body,
        "chief_orbit": dict(result.chief_elements),
    }


def _abort_entry(a: AbortRecommendation) -> dict[str, Any]:
    return {
        "t_s": a.t_s,
        "candidate": a.candidate,
        "found": a.found,
        "dv_ric_mps": [float(v) for v in a.dv_ric_mps],
        "dv_mps": a.dv_mps,
        "predicted_pc_max": a.predicted_pc_max,
    }


def _json_clean(v: Any) -> Any:
    """NaN/inf -> None (JSON has neither); numpy scalars -> Python; dates -> ISO text."""
    if isinstance(v, dict):
        return {k: _json_clean(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_clean(x) for x in v]
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, dt.datetime | dt.date):  # TOML dates in the config's [run] table
        return v.isoformat()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def epoch_table_metadata(result: AnalysisResult) -> dict[str, str]:
    """The parquet key-value metadata: layout version, units per column, the input's hash
    and the run (run-level values only: a writer in batches can write it first)."""
    return {
        EPOCH_TABLE_LAYOUT_KEY: str(EPOCH_TABLE_LAYOUT_VERSION),
        EPOCH_TABLE_UNITS_KEY: json.dumps(EPOCH_TABLE_UNITS),
        EPOCH_TABLE_INPUT_KEY: result.input_sha256,
        "rvops.input": str(result.input_path),
        "rvops.run_id": result.run_id,
        "rvops.epoch_utc": utc_iso(result.epoch_utc_ns),
        "rvops.central_body": result.central_body,
        "rvops.frame": "RIC (x radial out, y in-track, z cross-track), target at the origin",
        "rvops.rvops_version": result.rvops_version,
    }


def write_epoch_table(result: AnalysisResult, path: Path) -> None:
    """The epoch table of ``result``: one batch of ``EpochTableWriter``."""
    with EpochTableWriter(path, result) as writer:
        writer.add(result)


class EpochTableWriter:
    """The epoch table written batch by batch: one parquet row group per ``add(batch)``
    (pyarrow's ParquetWriter), the run-level key-value metadata of the first batch.

    The row groups go to an anonymous temporary file and are copied into ``path`` when the
    writer closes: the output folder receives the table after the recording is complete, as
    when the files were written one after the other (a full disk is reported on the file
    that filled it). Python writes both files, so a full disk or a file-size limit is an
    OSError."""

    def __init__(self, path: Path, first: AnalysisResult) -> None:
        self.path, self.metadata = Path(path), epoch_table_metadata(first)
        self._file = None
        self._writer = None

    def __enter__(self) -> EpochTableWriter:
        self._file = tempfile.TemporaryFile(prefix="rvops-")  # closed by __exit__
        return self

    def add(self, batch: AnalysisResult) -> None:
        import pyarrow.parquet as pq

        table = epoch_table(batch).to_arrow()
        if self._writer is None:
            schema = table.schema.with_metadata(self.metadata)
            self._writer = pq.ParquetWriter(self._file, schema, compression="zstd")
        self._writer.write_table(table.cast(self._writer.schema), row_group_size=len(table) or 1)

    def __exit__(self, *exc) -> None:
        failed = bool(exc) and exc[0] is not None
        assert self._file is not None
        try:
            writer, self._writer = self._writer, None
            if writer is not None:
                try:
                    writer.close()
                except Exception:
                    if not failed:  # after a failure the table is discarded: the first error
                        raise
            if failed:
                return
            if writer is None:
                raise ValueError("EpochTableWriter: no batch was added")
            self._file.seek(0)
            with open(self.path, "wb") as out:
                shutil.copyfileobj(self._file, out, 1 << 20)
        finally:
            self._file.close()


def write_summary(
    result: AnalysisResult, path: Path, outputs: dict | None = None, doc: dict | None = None
) -> None:
    """The summary JSON (``doc``: ``summary(result)``, computed here when not given) with
    ``outputs`` (the output set's manifest, ``replay.output_set``), checked against its
    published schema before it is written."""
    doc = summary(result) if doc is None else doc
    doc = doc | ({"outputs": outputs} if outputs is not None else {})
    validate_summary(doc, str(path))
    path.write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
