"""The stages after the filter, batch by batch: assess -> monitor -> fault exposure -> risk ->
the batch's AnalysisResult, with every stage's state carried from the batch before.

A pass filtered (``FilteredPass``: the filter's per-epoch output in a ``ColumnStore``, in
memory or spilled) is cut into batches of epochs; ``PassBatches.batch`` runs the stage
functions of ``rvops.replay.stages`` on one (with the carries of the integrity monitor, the
safety monitor, the risk window and the running totals) and returns the batch's result,
which a sink takes: ``Collector`` joins them into the in-memory result of the whole pass
(``analyze_pass``), the output writers write them as they come (``analyze_file``) and
``PassScalars`` keeps only what the summary and the review aids need. Batch by batch equals
the whole pass at once (tests/replay/test_streaming.py).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import numpy as np

from rvops.replay.assemble import (
    PassModels,
    batch_epochs,
    compared_models,
    pass_result,
    predicted_arcs,
)
from rvops.replay.column_store import ColumnStore
from rvops.replay.events import batch_events
from rvops.replay.options import AnalysisOptions
from rvops.replay.read import PassInput
from rvops.replay.result import (
    AnalysisResult,
    EpochArrays,
    MeasurementSeries,
    NavigationSeries,
    PredictedArcs,
)
from rvops.replay.stages import (
    ASSESS_BATCH_EPOCHS,
    Estimates,
    assess,
    assessment_config_for,
    exposure_start,
    fault_exposure_batch,
    fix_verdicts,
    horizon,
    horizon_pc,
    instantaneous_pc,
    model_choice,
    model_disagreement,
    model_warnings,
    monitor_batch,
    navigation_integrity_batch,
    risk,
)
from rvops.safety.states import SafetyState, after_capture

# Epochs per batch of a streamed pass: a multiple of the assessment's block, so that every
# block (and its Monte Carlo seed) is the whole pass's.
STREAM_BATCH_EPOCHS = 2 * ASSESS_BATCH_EPOCHS

EPOCH_COLUMNS = {
    "t_s": ("f8", ()),
    "x": ("f8", (6,)),
    "P": ("f8", (6, 6)),
    "nis": ("f8", ()),
    "accepted": ("?", ()),
    "nav_event": ("i1", ()),
}
# a fix's verdict: the gate's (filter re-run) or its onboard estimate's (``stages.fix_verdicts``)
MEASUREMENT_COLUMNS = {"t_s": ("f8", ()), "position_m": ("f8", (3,)), "accepted": ("?", ()),
                       "nis": ("f8", ())}  # fmt: skip


@dataclass
class FilteredPass:
    """A pass after the filter: its input (metadata, origin, the telemetry kept), the epochs'
    estimates, the measurements (one per epoch when the filter re-ran, else their own store)
    and what the filter loop found over the whole pass."""

    pass_input: PassInput
    epochs: ColumnStore  # EPOCH_COLUMNS
    measurements: ColumnStore  # MEASUREMENT_COLUMNS
    maneuver_epochs_s: np.ndarray  # burns applied or detected, sorted
    unapplied_maneuvers: int = 0
    nav_events: list = field(default_factory=list)
    detected_maneuvers: list = field(default_factory=list)
    reprocessed: bool = True  # the filter re-ran (measurements <-> epochs, gate verdicts)


def filtered_in_memory(pass_input: PassInput, estimates: Estimates, reprocessed: bool):
    """The FilteredPass of a pass read and filtered in memory (``stages.estimate``)."""
    epochs = ColumnStore(EPOCH_COLUMNS, spill=False)
    n = estimates.t_s.size
    nav = np.zeros(n, np.int8) if estimates.nav_event is None else estimates.nav_event
    epochs.append(
        t_s=estimates.t_s, x=estimates.x, P=estimates.P, nis=estimates.nis,
        accepted=estimates.accepted, nav_event=nav,
    )  # fmt: skip
    measurements = ColumnStore(MEASUREMENT_COLUMNS, spill=False)
    m = pass_input.telemetry.measurements
    t_fix = np.array([x.t_s for x in m], dtype=float)
    if reprocessed:
        accepted, nis = estimates.accepted, estimates.nis
    else:
        accepted, nis = fix_verdicts(t_fix, estimates.t_s, estimates.accepted, estimates.nis)
    measurements.append(
        t_s=t_fix, position_m=np.array([x.z for x in m], dtype=float).reshape(-1, 3),
        accepted=accepted, nis=nis,
    )  # fmt: skip
    return FilteredPass(
        pass_input, epochs, measurements, estimates.maneuver_epochs_s,
        estimates.unapplied_maneuvers, list(estimates.nav_events),
        list(estimates.detected_maneuvers), reprocessed,
    )  # fmt: skip


class PassBatches:
    """The stages after the filter over a FilteredPass, one batch of epochs at a time."""

    def __init__(self, fp: FilteredPass, options: AnalysisOptions, quiet: bool = True) -> None:
        self.fp, self.options = fp, options
        meta = fp.pass_input.metadata
        self.chief = meta.chief_orbit()
        self.assessment_config = assessment_config_for(meta, options)
        self.n = fp.epochs.rows
        t_last = float(fp.epochs.read(self.n - 1, self.n)["t_s"][0]) if self.n else -np.inf
        self.t_first: float | None = None
        self.integrity = None
        self.monitor = None
        self.exposure_carry = exposure_start(fp.maneuver_epochs_s, t_last)
        self.risk_carry = self.horizon_carry = None
        self.exposure = None
        self.total_risk = None
        self.models = PassModels(model_choice(meta, options), model_warnings(meta, options))
        self.previous_state: str | None = None
        self.aborts: list = []
        self.events: list[tuple] = []
        self.quiet = quiet
        self._bar = None

    def ranges(self, batch_epochs: int) -> Iterable[tuple[int, int]]:
        """(start, stop) of the batches; at least one (an empty pass has one empty batch)."""
        starts = range(0, self.n, batch_epochs) if self.n else [0]
        return [(s, min(self.n, s + batch_epochs)) for s in starts]

    def batch(self, start: int, stop: int) -> AnalysisResult:
        """The result of epochs start..stop-1 (after every earlier batch, in order)."""
        fp, options = self.fp, self.options
        cols = fp.epochs.read(start, stop)
        estimates = Estimates(
            cols["t_s"], cols["x"], cols["P"], cols["nis"], cols["accepted"],
            fp.maneuver_epochs_s, fp.unapplied_maneuvers,
            cols["nav_event"] if fp.reprocessed else None,
        )  # fmt: skip
        if self.t_first is None and estimates.t_s.size:
            self.t_first = float(estimates.t_s[0])
        cfg = self.assessment_config
        integrity, self.integrity = navigation_integrity_batch(
            estimates, options.config, self.integrity
        )
        assessment = assess(estimates, self.chief, cfg, first_epoch=start, bar=self._bar)
        captured_before = self.monitor is not None and self.monitor.captured
        monitor_result, self.monitor = monitor_batch(
            estimates, assessment, self.chief, cfg, integrity, self.monitor
        )
        exposure, self.exposure_carry = fault_exposure_batch(
            estimates, fp.pass_input.metadata, options,
            monitor_result.states == SafetyState.CAPTURED, self.exposure_carry,
        )  # fmt: skip
        total_risk = risk(instantaneous_pc(assessment.pc_max), exposure, self.risk_carry)
        self.risk_carry, self.exposure, self.total_risk = total_risk.carry, exposure, total_risk
        # the collision question ends at the capture: later epochs are not integrated
        ended = after_capture(monitor_result.states, captured_before)
        horizon_result = horizon(estimates, self.chief, cfg, options.config, self._bar, ended)
        self._horizon_risk(horizon_result, exposure)
        disagreement = model_disagreement(
            estimates, self.chief, cfg, assessment, options.config, start, ended
        )
        self.models = replace(self.models, compared=compared_models(disagreement))
        epochs = batch_epochs(
            fp.pass_input, options, estimates, integrity, cfg, assessment, monitor_result,
            exposure, total_risk, self.t_first, horizon_result=horizon_result,
            disagreement=disagreement,
        )  # fmt: skip
        measurements = self._measurements(start, stop, estimates)
        aborts = list(monitor_result.aborts)
        self.aborts += aborts
        self.events.append(batch_events(epochs, measurements, aborts, self.previous_state))
        if len(epochs):
            self.previous_state = str(epochs.state[-1])
        arcs = predicted_arcs(assessment, options.config, self.n, start)
        return self._result(epochs, measurements, arcs, aborts, [], [])

    def _horizon_risk(self, horizon_result, exposure) -> None:
        """The total risk with the horizon probability so far (its own carry), when on."""
        if horizon_result is None:
            return
        n = horizon_result.nc.size
        h = risk(horizon_pc(horizon_result, n), exposure, self.horizon_carry)
        self.horizon_carry = h.carry
        self.models = replace(self.models, horizon_risk=h)

    def _measurements(self, start: int, stop: int, estimates: Estimates) -> MeasurementSeries:
        """The batch's measurements: the epochs' own when the filter re-ran; else a share of
        the measurement store in proportion (its last batch takes the rest)."""
        fp = self.fp
        if fp.reprocessed:
            m = fp.measurements.read(start, stop)
        else:
            rows = fp.measurements.rows
            lo = rows * start // self.n if self.n else 0
            hi = rows if stop >= self.n else rows * stop // self.n
            m = fp.measurements.read(lo, hi)
        return MeasurementSeries(m["t_s"], m["position_m"], m["accepted"], m["nis"])

    def _result(self, epochs, measurements, arcs, aborts, nav_events, detected, events=None):
        assert self.exposure is not None
        return pass_result(
            self.fp.pass_input,
            self.options,
            assessment_config=self.assessment_config,
            exposure=self.exposure,
            total_risk=self.total_risk,
            epochs=epochs,
            measurements=measurements,
            arcs=arcs,
            aborts=aborts,
            nav_events=nav_events,
            detected_maneuvers=detected,
            unapplied_maneuvers=self.fp.unapplied_maneuvers,
            events=events or [],
            models=self.models,
        )

    def pass_result(self, epochs, measurements, arcs) -> AnalysisResult:
        """The pass's result once every batch was run: ``epochs``, ``measurements`` and
        ``arcs`` from the sink (the whole arrays, or only the summary's)."""
        fp = self.fp
        return self._result(
            epochs, measurements, arcs, list(self.aborts), list(fp.nav_events),
            list(fp.detected_maneuvers), self.events,
        )  # fmt: skip

    def run(self, sinks: list, batch_epochs: int) -> None:
        """Every batch in order, each given to every sink's ``add``."""
        from rvops.progress import progress_bar

        # one step per epoch and stage: the assessment, then the horizon Nc when it is on
        stages = 2 if self.options.config.horizon_nc else 1
        desc = "assess + horizon Nc" if stages == 2 else "assess"
        with progress_bar(stages * self.n, desc, self.quiet, unit="step") as bar:
            self._bar = bar
            for start, stop in self.ranges(batch_epochs):
                result = self.batch(start, stop)
                for sink in sinks:
                    sink.add(result)
                del result  # released before the next batch is assessed, not after it
        self._bar = None


class Collector:
    """A sink that joins the batches' epochs, measurements and arcs (the whole pass in memory)."""

    def __init__(self) -> None:
        self.parts: list[AnalysisResult] = []

    def add(self, batch: AnalysisResult) -> None:
        self.parts.append(batch)

    def result(self, batches: PassBatches) -> AnalysisResult:
        parts = self.parts
        if len(parts) == 1:
            p = parts[0]
            return batches.pass_result(p.epochs, p.measurements, p.arcs)
        offsets = np.cumsum([0, *(len(p.epochs) for p in parts)])[:-1]
        epochs = _join_epochs([p.epochs for p in parts])
        measurements = MeasurementSeries(
            *(np.concatenate([getattr(p.measurements, f) for p in parts])
              for f in ("t_s", "position_m", "accepted", "nis"))
        )  # fmt: skip
        arcs = PredictedArcs(
            np.concatenate([p.arcs.epoch_index + o for p, o in zip(parts, offsets, strict=True)]),
            *(np.concatenate([getattr(p.arcs, f) for p in parts])
              for f in ("positions_m", "pc_max_center_m", "pc_max_cov_m2", "along_center_m",
                        "along_cov_m2"))
        )  # fmt: skip
        return batches.pass_result(epochs, measurements, arcs)


def _join_epochs(parts: list[EpochArrays]) -> EpochArrays:
    values = {}
    for name in EpochArrays.__dataclass_fields__:
        first = getattr(parts[0], name)
        if first is None:
            values[name] = None
        elif name == "navigation":
            values[name] = NavigationSeries(
                *(np.concatenate([getattr(p.navigation, f) for p in parts])
                  for f in NavigationSeries.__dataclass_fields__)
            )  # fmt: skip
        else:
            values[name] = np.concatenate([getattr(p, name) for p in parts])
    return EpochArrays(**values)


# The epoch columns the summary, the review aids and the report line read; the others of the
# pass result of ``PassScalars`` are placeholders that take no memory.
SUMMARY_EPOCH_FIELDS = ("t_s", "x", "range_m", "pc_max", "state", "armed", "in_risk_window")
# kept when the stage ran (None otherwise): the horizon figures and the model comparison
OPTIONAL_SUMMARY_FIELDS = (
    "nc_entries", "nc_entries_err", "pc_horizon_nc", "pc_other_model", "model_disagreement",
)  # fmt: skip


class PassScalars:
    """A sink that keeps only what the summary, the review aids and the report line need:
    a few values per epoch (``SUMMARY_EPOCH_FIELDS``, the navigation integrity series) and
    the measurements' gate verdicts.

    Each column is allocated once for the pass's ``n_epochs`` rows (at the first batch, with
    the batch's dtype) and every batch is copied into its rows: the pass's columns are held
    once, and never joined from the batches' parts (which would hold them twice at the end
    and leave the parts' freed blocks scattered over the heap)."""

    def __init__(self, n_epochs: int) -> None:
        self.n = n_epochs
        self.rows = 0
        self.filled: dict[str, int] = {}  # rows given per column (an optional one: every batch)
        self.kept: dict[str, np.ndarray] = {}
        self.navigation: dict[str, np.ndarray] = {}
        self.accepted: list[np.ndarray] = []

    def add(self, batch: AnalysisResult) -> None:
        e = batch.epochs
        rows = slice(self.rows, self.rows + len(e))
        for name in (*SUMMARY_EPOCH_FIELDS, *OPTIONAL_SUMMARY_FIELDS):
            values = getattr(e, name)
            if values is not None:
                # one shared str object per state name, not one per epoch
                values = _shared_strings(values) if name == "state" else values
                _column(self.kept, name, self.n, values)[rows] = values
                self.filled[name] = self.filled.get(name, 0) + len(e)
        for name in _NAVIGATION_KEPT:
            values = getattr(e.navigation, name)
            _column(self.navigation, name, self.n, values)[rows] = values
        self.rows = rows.stop
        self.accepted.append(batch.measurements.accepted)

    def result(self, batches: PassBatches) -> AnalysisResult:
        """The pass's result (the columns are handed over: the sink is spent)."""
        if self.rows != self.n:
            raise ValueError(f"PassScalars: {self.rows} epochs added of the pass's {self.n}")
        partial = [name for name, rows in self.filled.items() if rows != self.n]
        if partial:
            raise ValueError(f"PassScalars: columns {partial} missing from some batches")
        kept, self.kept = self.kept, {}
        navigation_kept, self.navigation = self.navigation, {}
        n = self.n
        navigation = NavigationSeries(**navigation_kept, event=_absent(n, (), ""))
        epochs = EpochArrays(
            t_s=kept["t_s"], x=kept["x"], P=_absent(n, (6, 6)), range_m=kept["range_m"],
            pc_max=kept["pc_max"], pc_max_time_s=_absent(n), pc_indicator=_absent(n, (), ""),
            projection_distance_sigma=_absent(n), mahalanobis_distance=_absent(n),
            pc_mad=_absent(n), ellipsoid_distance_m=_absent(n), pc_box=_absent(n),
            horizon_pc=_absent(n), state=kept["state"], p_fault=_absent(n),
            in_risk_window=kept["in_risk_window"], p_ct=_absent(n),
            total_cumulative=_absent(n), nis=_absent(n), accepted=_absent(n, (), True),
            maneuver=_absent(n, (), False), truth_x=None, state_reason=_absent(n, (), ""),
            armed=kept["armed"], in_corridor=_absent(n, (), False), navigation=navigation,
            pc_inside_now=None if "pc_horizon_nc" not in kept else _absent(n),
            **{name: kept.get(name) for name in OPTIONAL_SUMMARY_FIELDS},
        )  # fmt: skip
        accepted = np.concatenate(self.accepted)
        self.accepted = []
        m = accepted.size
        measurements = MeasurementSeries(_absent(m), _absent(m, (3,)), accepted, _absent(m))
        return batches.pass_result(epochs, measurements, PredictedArcs.empty())


def _column(columns: dict[str, np.ndarray], name: str, n: int, values: np.ndarray) -> np.ndarray:
    """The pass's column ``name`` of ``n`` rows shaped as ``values``' rows (made at its first
    batch; every batch's values have its dtype, so that nothing is cast on the way in)."""
    if name not in columns:
        columns[name] = np.empty((n, *values.shape[1:]), dtype=values.dtype)
    column = columns[name]
    if values.dtype != column.dtype or values.shape[1:] != column.shape[1:]:
        raise ValueError(
            f"PassScalars: column {name} is {values.dtype} {values.shape[1:]} in this batch, "
            f"{column.dtype} {column.shape[1:]} in the first"
        )
    return column


# the navigation series but its per-epoch event names (the summary lists the events themselves)
_NAVIGATION_KEPT = tuple(f for f in NavigationSeries.__dataclass_fields__ if f != "event")


def _shared_strings(values: np.ndarray) -> np.ndarray:
    """``values`` (str objects) as an object array whose equal strings are one object."""
    names, codes = np.unique(np.asarray(values, dtype=str), return_inverse=True)
    shared = np.array([sys.intern(str(name)) for name in names], dtype=object)
    return shared[codes.reshape(-1)]


def _absent(n: int, shape: tuple = (), value=np.nan) -> np.ndarray:
    """A read-only placeholder column of ``n`` rows that takes no memory."""
    dtype = object if isinstance(value, str) else None
    return np.broadcast_to(np.array(value, dtype=dtype), (n, *shape))
