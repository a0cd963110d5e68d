"""The Rerun recording of an analysed pass: columnar logging, batch by batch, and the parts
that need the whole pass.

Entity paths, styles and series are ``rvops.replay.recording_layout`` (documented in
``docs/recording-layout.md``). Every series is sent with ``send_columns`` (one call per entity,
~100x faster than per-row logging); styles, the target and whole trajectories are static.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from scipy.spatial.transform import Rotation

from rvops.replay import recording_layout as layout
from rvops.replay.blueprint import review_blueprint
from rvops.replay.column_store import ColumnStore
from rvops.replay.file_pipe import piped_to
from rvops.replay.rerun_review import COLOR_COV_DISPLAY, E_COV_DISPLAY, log_review_aids
from rvops.replay.result import AnalysisResult
from rvops.replay.review import pass_description, review_frame
from rvops.replay.state_style import state_colors_rgba, state_label
from rvops.replay.tables import summary
from rvops.replay.versions import RECORDING_LAYOUT_VERSION
from rvops.safety.states import STATE_NAMES

# What the recording keeps per epoch for the parts logged at the end (float32 as logged), and
# the epochs per call when those are logged.
KEPT_COLUMNS = {"t_s": ("f8", ()), "pos": ("f4", (3,)), "half": ("f8", (3,)), "quat": ("f4", (4,)),
                "trace": ("f8", ())}  # fmt: skip
TRUTH_COLUMNS = {"pos": ("f4", (3,))}
WHOLE_PASS_SLICE_ROWS = 4000


def ellipsoid_axes(cov: np.ndarray, k: float) -> tuple[np.ndarray, np.ndarray]:
    """Half sizes (..., 3) and xyzw quaternions (..., 4) of {r: r' C^-1 r <= k}.

    Eigen-decomposition C = V diag(w) V': semi-axis i has length sqrt(k w_i) along column i
    of V; V is made a proper rotation (det +1) so it maps the ellipsoid's local axes onto
    those columns, which is what Rerun's ``half_sizes`` + ``quaternions`` pair means.
    """
    cov = np.asarray(cov, dtype=float)
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    w, V = np.linalg.eigh(cov)
    V = V.copy()
    V[..., :, 2] *= np.sign(np.linalg.det(V))[..., None]
    half = np.sqrt(k * np.clip(w, 0.0, None))
    flat = V.reshape(-1, 3, 3)
    quat = Rotation.from_matrix(flat).as_quat().reshape((*V.shape[:-2], 4))  # xyzw = Rerun
    return half, quat


def log10_pc(pc: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.maximum(np.log10(np.clip(pc, 0.0, 1.0)), layout.LOG10_PC_FLOOR)


def _times(result: AnalysisResult, t_s: np.ndarray) -> list[rr.TimeColumn]:
    utc = (result.epoch_utc_ns + np.round(t_s * 1e9).astype(np.int64)).astype("datetime64[ns]")
    return [rr.TimeColumn("utc", timestamp=utc), rr.TimeColumn("met", duration=t_s)]


def _ones(n: int) -> np.ndarray:
    return np.ones(n, dtype=np.int64)


def state_changes(states: np.ndarray) -> np.ndarray:
    """Indices where the state differs from the previous epoch (always includes 0)."""
    if states.size == 0:
        return np.zeros(0, dtype=np.int64)
    return np.flatnonzero(np.r_[True, states[1:] != states[:-1]])


def blueprint(result: AnalysisResult) -> rrb.Blueprint:
    """The default layout for reviewing ``result`` (``rvops.replay.blueprint``)."""
    return review_blueprint(review_frame(result, summary(result)))


def write_recording(result: AnalysisResult, path: str | Path) -> None:
    """Write the whole recording of ``result`` to ``path`` (an .rrd), blueprint embedded: one
    batch of ``RecordingWriter``."""
    with RecordingWriter(path, result) as writer:
        writer.add(result)
        writer.finish(result)


class RecordingWriter:
    """The recording of a pass written batch by batch (``with RecordingWriter(path, first)``:
    ``add(batch)`` for each batch result in epoch order, then ``finish(result)`` with the pass
    result, whose per-epoch arrays need only the summary's columns).

    Each batch's series go out as columns at once (Rerun's file sink writes them as they
    come); what needs the whole pass (the trajectories, the display-scaled ellipsoid, the
    events, the review aids, the blueprint) is logged by ``finish`` from a few values per
    epoch spilled to anonymous temporaries (``ColumnStore``), in slices: a pass's length
    costs no memory. Rerun's file sink writes through a pipe that Python copies into ``path``
    (``file_pipe.piped_to``): a full disk or a file-size limit is an OSError here, where
    Rerun would only log it (or hang), and the file is byte for byte what Rerun writes.
    """

    def __init__(self, path: str | Path, first: AnalysisResult) -> None:
        self.path = path
        self.rec = rr.RecordingStream(layout.APPLICATION_ID, recording_id=first.run_id or None)
        self.previous_state: str | None = None
        self.kept = ColumnStore(KEPT_COLUMNS, spill=True)
        self.truth = ColumnStore(TRUTH_COLUMNS, spill=True)
        self.rejected: list[np.ndarray] = []
        self.arcs_logged = self.along_logged = False
        self._pipe = None

    def __enter__(self) -> RecordingWriter:
        self._pipe = piped_to(self.path)
        pipe = self._pipe.__enter__()
        try:  # save inside: an interrupt during it must still close the pipe (disconnect)
            self.rec.save(str(pipe))
        except BaseException:
            self.close(*sys.exc_info())
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close(*exc)

    def close(self, *exc) -> None:
        """End the recording (once): the file is complete, or its write error (an OSError
        naming the file) is raised."""
        self.kept.close()
        self.truth.close()
        pipe, self._pipe = self._pipe, None
        if pipe is None:
            return
        try:
            self.rec.disconnect()
        finally:
            try:
                pipe.__exit__(*(exc or (None, None, None)))
            except OSError as error:
                error.filename = error.filename or str(self.path)
                raise

    def add(self, batch: AnalysisResult) -> None:
        """Log one batch of epochs (and of measurements)."""
        rec = self.rec
        _log_series(rec, batch)
        half, quat = _log_geometry(rec, batch)
        e = batch.epochs
        self.kept.append(
            t_s=e.t_s, pos=e.x[:, :3], half=half, quat=quat,
            trace=np.trace(e.P[:, :3, :3], axis1=1, axis2=2),
        )  # fmt: skip
        if e.truth_x is not None:
            self.truth.append(pos=e.truth_x[:, :3])
        m = batch.measurements
        self.rejected.append(m.position_m[~m.accepted].astype(np.float32))
        _log_measurements(rec, batch)
        _log_arcs(rec, batch)
        n_arcs = int(batch.arcs.epoch_index.shape[0])
        self.arcs_logged |= n_arcs > 0
        self.along_logged |= n_arcs > 0 and int(batch.arcs.along_center_m.shape[1]) > 0
        self.previous_state = _log_states(rec, batch, self.previous_state)

    def finish(self, result: AnalysisResult, pass_summary: dict | None = None) -> None:
        """The parts of the recording that need the whole pass (``pass_summary``:
        ``tables.summary(result)``, computed here when not given); then flush."""
        rec = self.rec
        pass_summary = summary(result) if pass_summary is None else pass_summary
        trace = self.kept.read(0, self.kept.rows, ("trace",))["trace"]
        frame = review_frame(result, pass_summary, trace)
        _log_properties(rec, result)
        _log_statics(rec, result)
        _log_whole_pass_geometry(rec, result, self.kept, self.truth, frame.ellipsoid_scale)
        _log_rejected(rec, np.concatenate(self.rejected) if self.rejected else None)
        _log_arc_styles(rec, self.arcs_logged, self.along_logged)
        _log_events(rec, result)
        log_review_aids(rec, result, frame, pass_description(result, pass_summary, frame))
        rec.send_blueprint(review_blueprint(frame), make_active=False, make_default=True)
        rec.flush()


def _log_properties(rec: rr.RecordingStream, result: AnalysisResult) -> None:
    rec.send_recording_name(f"{result.run_id} {result.scenario} ({result.model})".strip())
    rec.send_recording_start_time_nanos(int(result.epoch_utc_ns))
    cfg = result.config
    rec.send_property(
        "run",
        rr.AnyValues(
            scenario=result.scenario,
            run_id=result.run_id,
            model=result.model,
            estimates=result.estimates,
            rvops_version=result.rvops_version,
            recording_layout_version=RECORDING_LAYOUT_VERSION,
            input_file=str(result.input_path),
            input_sha256=result.input_sha256,
            epochs=len(result.epochs),
        ),
    )
    rec.send_property(
        "thresholds",
        rr.AnyValues(
            warning_threshold=cfg["warning_threshold"],
            consecutive_warnings=cfg["consecutive_warnings"],
            ellipsoid_k=cfg["ellipsoid_k"],
            horizon_revs=cfg["horizon_revs"],
            grid_points=cfg["grid_points"],
            hardbody_radius_m=result.hardbody_radius_m,
            p_fault_per_observation=result.p_fault_per_observation,
            p_fault_per_maneuver=result.p_fault_per_maneuver,
        ),
    )


def _log_statics(rec: rr.RecordingStream, result: AnalysisResult) -> None:
    rec.log(layout.E_WORLD, layout.VIEW_COORDINATES, static=True)
    rec.log(
        layout.E_HARDBODY,
        rr.Ellipsoids3D(
            centers=[[0.0, 0.0, 0.0]],
            radii=[result.hardbody_radius_m],
            colors=[layout.COLOR_HARDBODY],
            fill_mode=rr.components.FillMode.Solid,
            labels=[f"hard body R = {result.hardbody_radius_m:g} m"],
            show_labels=False,  # it would cover the estimate's label at capture; /about names it
        ),
        static=True,
    )
    rec.log(
        layout.E_BOX,
        rr.Boxes3D(half_sizes=[result.box_half_extents_m], colors=[layout.COLOR_BOX]),
        static=True,
    )
    for entity, (name, color) in layout.SCALARS.items():
        rec.log(entity, rr.SeriesLines(names=name, colors=[color]), static=True)
    for entity, (name, color) in layout.SPARSE_SCALARS.items():
        rec.log(
            entity, rr.SeriesPoints(names=name, colors=[color], marker_sizes=[2.0]), static=True
        )
    rec.log(
        layout.E_STATUS,
        rr.StateConfiguration(
            values=list(STATE_NAMES),
            labels=[state_label(n) for n in STATE_NAMES],
            colors=state_colors_rgba(STATE_NAMES),
        ),
        static=True,
    )


def _send_scalar(rec, result: AnalysisResult, entity: str, t_s: np.ndarray, v: np.ndarray) -> None:
    keep = np.isfinite(v)
    if not np.any(keep):
        return
    rec.send_columns(
        entity, indexes=_times(result, t_s[keep]), columns=rr.Scalars.columns(scalars=v[keep])
    )


def _log_series(rec: rr.RecordingStream, result: AnalysisResult) -> None:
    epochs = result.epochs
    t = epochs.t_s
    series = {
        "metrics/log10_pc/max": log10_pc(epochs.pc_max),
        "metrics/log10_pc/mad": log10_pc(epochs.pc_mad),
        "metrics/log10_pc/box": log10_pc(epochs.pc_box),
        "metrics/log10_pc/horizon": np.where(
            np.isfinite(epochs.horizon_pc), log10_pc(epochs.horizon_pc), np.nan
        ),
        "metrics/log10_pc/horizon_nc": (
            np.full(len(epochs), np.nan)
            if epochs.pc_horizon_nc is None
            else log10_pc(epochs.pc_horizon_nc)
        ),
        "metrics/log10_pc/other_model": (
            np.full(len(epochs), np.nan)
            if epochs.pc_other_model is None
            else log10_pc(epochs.pc_other_model)
        ),
        "metrics/log10_pc/threshold": np.full(
            len(epochs), np.log10(result.config["warning_threshold"])
        ),
        "metrics/pc/max": epochs.pc_max,
        "metrics/pc/total_cumulative": epochs.total_cumulative,
        "metrics/distance/range_m": epochs.range_m,
        "metrics/distance/ellipsoid_distance_m": epochs.ellipsoid_distance_m,
        "metrics/sigma/projection_distance_sigma": epochs.projection_distance_sigma,
        "metrics/sigma/mahalanobis_distance": epochs.mahalanobis_distance,
        "metrics/statistics/nis": epochs.nis,
        "metrics/statistics/nis_window_mean": epochs.navigation.nis_window_mean,
        "metrics/statistics/nis_window_limit": epochs.navigation.nis_window_limit,
    }
    if epochs.truth_x is not None:
        series["metrics/filter/position_error_m"] = np.linalg.norm(
            epochs.x[:, :3] - epochs.truth_x[:, :3], axis=-1
        )
    for entity, values in series.items():
        _send_scalar(rec, result, entity, t, np.asarray(values, dtype=float))


def _log_geometry(rec: rr.RecordingStream, result: AnalysisResult) -> tuple:
    """The estimate, its 3-sigma ellipsoid and the truth at every epoch of a batch (columns);
    returns the ellipsoids' (half sizes, float32 quaternions) for the display-scaled copy."""
    epochs = result.epochs
    n = len(epochs)
    half, quat = ellipsoid_axes(epochs.P[:, :3, :3], result.config["ellipsoid_k"])
    quat = quat.astype(np.float32)
    if n == 0:
        return half, quat
    times = _times(result, epochs.t_s)
    pos = epochs.x[:, :3].astype(np.float32)
    rec.send_columns(
        layout.E_ESTIMATE,
        indexes=times,
        columns=rr.Points3D.columns(
            positions=pos, colors=np.tile(layout.COLOR_ESTIMATE, (n, 1))
        ).partition(_ones(n)),
    )
    rec.send_columns(
        layout.E_COV,
        indexes=times,
        columns=rr.Ellipsoids3D.columns(
            centers=pos, half_sizes=half.astype(np.float32), quaternions=quat
        ).partition(_ones(n)),
    )
    if epochs.truth_x is not None:
        truth = epochs.truth_x[:, :3].astype(np.float32)
        rec.send_columns(
            layout.E_TRUTH,
            indexes=times,
            columns=rr.Points3D.columns(positions=truth).partition(_ones(n)),
        )
    return half, quat


def _log_whole_pass_geometry(
    rec: rr.RecordingStream,
    result: AnalysisResult,
    kept: ColumnStore,
    truth: ColumnStore,
    ellipsoid_scale: float,
) -> None:
    """Styles, the display-scaled ellipsoid (its scale comes from the whole pass; sent
    ``WHOLE_PASS_SLICE_ROWS`` epochs at a time) and the trajectories, from ``kept``."""
    n = kept.rows
    if n == 0:
        return
    rec.log(layout.E_COV, rr.Ellipsoids3D.from_fields(colors=[layout.COLOR_ELLIPSOID]), static=True)
    # The same ellipsoid enlarged so that it can be seen at the scale of the scene.
    for start in range(0, n, WHOLE_PASS_SLICE_ROWS):
        part = kept.read(start, start + WHOLE_PASS_SLICE_ROWS, ("t_s", "pos", "half", "quat"))
        rec.send_columns(
            E_COV_DISPLAY,
            indexes=_times(result, part["t_s"]),
            columns=rr.Ellipsoids3D.columns(
                centers=part["pos"],
                half_sizes=(ellipsoid_scale * part["half"]).astype(np.float32),
                quaternions=part["quat"],
            ).partition(_ones(part["t_s"].size)),
        )
    rec.log(
        E_COV_DISPLAY,
        rr.Ellipsoids3D.from_fields(
            colors=[COLOR_COV_DISPLAY],
            labels=[f"3σ ×{ellipsoid_scale:g} (display scale)"],
            show_labels=True,
        ),
        static=True,
    )
    pos = kept.read(0, n, ("pos",))["pos"]
    rec.log(layout.E_EST_TRAJ, rr.LineStrips3D([pos], colors=[layout.COLOR_ESTIMATE]), static=True)
    if truth.rows:
        rec.log(layout.E_TRUTH, rr.Points3D.from_fields(colors=[layout.COLOR_TRUTH]), static=True)
        rec.log(
            layout.E_TRUE_TRAJ,
            rr.LineStrips3D([truth.read(0, truth.rows)["pos"]], colors=[layout.COLOR_TRUTH]),
            static=True,
        )


def _log_measurements(rec: rr.RecordingStream, result: AnalysisResult) -> None:
    measurements = result.measurements
    n = int(measurements.t_s.shape[0])
    if n == 0:
        return
    colors = np.where(
        measurements.accepted[:, None], layout.COLOR_ACCEPTED, layout.COLOR_REJECTED
    ).astype(np.uint8)
    rec.send_columns(
        layout.E_MEAS,
        indexes=_times(result, measurements.t_s),
        columns=rr.Points3D.columns(
            positions=measurements.position_m.astype(np.float32), colors=colors
        ).partition(_ones(n)),
    )


def _log_rejected(rec: rr.RecordingStream, rejected: np.ndarray | None) -> None:
    if rejected is not None and rejected.size:
        # All rejected measurements stay visible (static) so outliers are seen at any time.
        rec.log(
            layout.E_MEAS_REJ,
            rr.Points3D(rejected, colors=[layout.COLOR_REJECTED], radii=[-4.0]),
            static=True,
        )


def _log_arcs(rec: rr.RecordingStream, result: AnalysisResult) -> None:
    arcs = result.arcs
    n_arcs = int(arcs.epoch_index.shape[0])
    if n_arcs == 0:
        return
    times = _times(result, result.epochs.t_s[arcs.epoch_index])
    rec.send_columns(
        layout.E_ARC,
        indexes=times,
        columns=rr.LineStrips3D.columns(strips=arcs.positions_m.astype(np.float32)).partition(
            _ones(n_arcs)
        ),
    )
    k = result.config["ellipsoid_k"]
    _send_ellipsoids(
        rec,
        layout.E_ARC_MAXPC,
        times,
        arcs.pc_max_center_m,
        arcs.pc_max_cov_m2,
        k,
        _ones(n_arcs),
    )
    j = int(arcs.along_center_m.shape[1])
    if j == 0:
        return
    _send_ellipsoids(
        rec, layout.E_ARC_ALONG, times, arcs.along_center_m.reshape(-1, 3),
        arcs.along_cov_m2.reshape(-1, 3, 3), k, np.full(n_arcs, j, dtype=np.int64),
    )  # fmt: skip


def _log_arc_styles(rec: rr.RecordingStream, arcs: bool, along: bool) -> None:
    """The static styles of the predicted arcs and their ellipsoids (when any was logged)."""
    if arcs:
        rec.log(layout.E_ARC, rr.LineStrips3D.from_fields(colors=[layout.COLOR_ARC]), static=True)
        rec.log(
            layout.E_ARC_MAXPC,
            rr.Ellipsoids3D.from_fields(colors=[layout.COLOR_MAX_PC]),
            static=True,
        )
    if along:
        rec.log(
            layout.E_ARC_ALONG,
            rr.Ellipsoids3D.from_fields(colors=[layout.COLOR_ALONG]),
            static=True,
        )


def _send_ellipsoids(rec, entity, times, centers, covs, k, partition) -> None:
    """k-sigma ellipsoids of covs (n, 3, 3) at centers (n, 3), ``partition`` rows per time."""
    half, quat = ellipsoid_axes(covs, k)
    rec.send_columns(
        entity,
        indexes=times,
        columns=rr.Ellipsoids3D.columns(
            centers=centers.astype(np.float32),
            half_sizes=half.reshape(-1, 3).astype(np.float32),
            quaternions=quat.reshape(-1, 4).astype(np.float32),
        ).partition(partition),
    )


def _log_states(
    rec: rr.RecordingStream, result: AnalysisResult, previous: str | None
) -> str | None:
    """The state changes of a batch (``previous``: the last state before it); returns the
    batch's last state."""
    epochs = result.epochs
    if len(epochs) == 0:
        return previous
    idx = state_changes(epochs.state)
    if previous is not None and idx.size and str(epochs.state[0]) == previous:
        idx = idx[1:]
    if idx.size:
        rec.send_columns(
            layout.E_STATUS,
            indexes=_times(result, epochs.t_s[idx]),
            columns=rr.StateChange.columns(state=[str(s) for s in epochs.state[idx]]),
        )
    return str(epochs.state[-1])


def _log_events(rec: rr.RecordingStream, result: AnalysisResult) -> None:
    if not result.events:
        return
    events = sorted(result.events, key=lambda ev: ev.t_s)
    t = np.array([ev.t_s for ev in events], dtype=float)
    rec.send_columns(
        layout.E_EVENTS,
        indexes=_times(result, t),
        columns=rr.TextLog.columns(
            text=[ev.text for ev in events], level=[ev.level for ev in events]
        ),
    )
