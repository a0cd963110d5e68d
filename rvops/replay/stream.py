"""Reading and filtering a pass as a stream: records -> batches of measurements -> the filter
loop (``FilterLoop``, its state carried) -> per-epoch estimates spilled to a ``ColumnStore``.

Nothing of a record is kept once it has been filtered: the measurements go, their estimates
(t, x, P, NIS, gate verdict, navigation event) and positions are written to anonymous
temporary files; the burns, the telemetry events, the truth samples (seven numbers each)
and the counts stay in memory. A batch is filtered once ``STREAM_BATCH_EPOCHS`` fixes are
pending and a record later than the last of them has been read, so every burn at or before
a fix (the records come in log-time order) is known when the fix is filtered. The result
is the ``FilteredPass`` that ``rvops.replay.batches`` assesses batch by batch: the same as
``stages.estimate`` on the pass read whole (tests/replay/test_streaming.py).
"""

from __future__ import annotations

from array import array
from pathlib import Path

import numpy as np

from rvops.replay.batches import (
    EPOCH_COLUMNS,
    MEASUREMENT_COLUMNS,
    STREAM_BATCH_EPOCHS,
    FilteredPass,
)
from rvops.replay.column_store import ColumnStore
from rvops.replay.options import AnalysisOptions
from rvops.replay.read import (
    Origin,
    PassInput,
    Telemetry,
    add_maneuver_file,
    maneuver_source_given,
    open_reader,
    reader_origin,
    require_data,
    two_maneuver_sources,
)
from rvops.replay.stages import (
    detects_maneuvers,
    filter_for,
    fix_verdicts,
    onboard_arrays,
    onboard_fix_test,
    recovery_config,
)


class _StreamFilter:
    """The filter side of a streamed pass: pending fixes, the loop, the stores."""

    def __init__(self, pass_input: PassInput, options: AnalysisOptions, batch_epochs: int):
        from rvops.estimation.filtering import FilterLoop

        self.options, self.batch_epochs = options, batch_epochs
        self.reprocess = options.estimates == "reprocess"
        self.pending: list = []
        self.onboard_fixes: list = []  # fixes not yet tested against an onboard estimate
        self.applied: list[np.ndarray] = []
        self.nav_events: list = []
        self.detected: list = []
        self.loop = None
        if self.reprocess:
            telemetry, cfg = pass_input.telemetry, options.config
            recovery = recovery_config(cfg, detect=detects_maneuvers(telemetry, cfg))
            self.loop = FilterLoop(filter_for(pass_input, options), telemetry.maneuvers, recovery)
        self.epochs = ColumnStore(EPOCH_COLUMNS, spill=True)  # last: nothing after can fail
        self.measurements = ColumnStore(MEASUREMENT_COLUMNS, spill=True)

    def close(self) -> None:
        """Close the stores' files (a pass that failed: the FilteredPass never owns them)."""
        self.epochs.close()
        self.measurements.close()

    def due(self, t_s: float | None) -> bool:
        """A full batch is pending and the stream has passed its last fix."""
        return (
            len(self.pending) >= self.batch_epochs
            and t_s is not None
            and t_s > self.pending[-1].t_s
        )

    def flush(self) -> None:
        """Filter the pending fixes (or store the pending onboard estimates)."""
        if not self.pending:
            return
        pending, self.pending = self.pending, []
        if not self.reprocess:
            t, x, P = onboard_arrays(pending)
            # the fixes up to the last estimate are read (log-time order); later ones wait
            fixes = [m for m in self.onboard_fixes if m.t_s <= t[-1]]
            self.onboard_fixes = [m for m in self.onboard_fixes if m.t_s > t[-1]]
            nis, accepted = onboard_fix_test(t, x, P, fixes, self.options)
            self.epochs.append(
                t_s=t, x=x, P=P, nis=nis, accepted=accepted, nav_event=np.zeros(t.size, np.int8)
            )
            t_fix = np.array([m.t_s for m in fixes], dtype=float)
            self.add_measurements(fixes, *fix_verdicts(t_fix, t, accepted, nis))
            return
        assert self.loop is not None
        h = self.loop.run(pending)
        self.epochs.append(
            t_s=h.t_s, x=h.x, P=h.P, nis=h.nis, accepted=h.accepted, nav_event=h.nav_event
        )
        self.add_measurements(pending, h.accepted, h.nis)
        self.applied.append(h.maneuver_epochs_s)
        self.nav_events += h.nav_events
        self.detected += h.detected_maneuvers

    def add_measurements(self, measurements: list, accepted: np.ndarray, nis: np.ndarray) -> None:
        self.measurements.append(
            t_s=np.array([m.t_s for m in measurements], dtype=float),
            position_m=np.array([m.z for m in measurements], dtype=float).reshape(-1, 3),
            accepted=accepted, nis=nis,
        )  # fmt: skip

    def finish(self, pass_input: PassInput) -> FilteredPass:
        self.flush()
        if self.onboard_fixes:  # after the last onboard estimate: nothing to test them against
            n = len(self.onboard_fixes)
            self.add_measurements(self.onboard_fixes, np.ones(n, bool), np.full(n, np.nan))
            self.onboard_fixes = []
        unapplied = 0
        detected = np.array([d.t_s for d in self.detected])
        burns = np.sort(np.concatenate([*self.applied, np.zeros(0), detected]))
        if self.loop is not None:
            unapplied = len(self.loop.finish())
        else:
            burns = np.array([m.t_s for m in pass_input.telemetry.maneuvers])
        return FilteredPass(
            pass_input, self.epochs, self.measurements, burns, unapplied,
            self.nav_events, self.detected, self.reprocess,
        )  # fmt: skip


def stream_filtered_pass(
    path: str | Path, options: AnalysisOptions, batch_epochs: int = STREAM_BATCH_EPOCHS
) -> FilteredPass:
    """Read and filter one MCAP pass as a stream (module doc); raises the reader's error (one
    line naming file and record) on bad input, as ``read_file`` + ``estimate`` do."""
    path = Path(path)
    with open_reader(path, options) as reader:
        telemetry = Telemetry(maneuvers_given=maneuver_source_given(options))
        if options.maneuvers is not None:
            add_maneuver_file(telemetry, options, path)
        provisional = PassInput(reader.metadata, telemetry, Origin(path, "", path.stem, {}))
        stream = _StreamFilter(provisional, options, batch_epochs)
        try:
            pass_input = _read_into(reader, stream, telemetry, options, path)
            require_data(pass_input, options)
            return stream.finish(pass_input)
        except BaseException:
            stream.close()
            raise


def _read_into(reader, stream: _StreamFilter, telemetry: Telemetry, options, path: Path):
    """Every record of ``reader`` into the stream (fixes and estimates, filtered batch by
    batch) and the telemetry kept (burns, truth, events); the PassInput read."""
    from rvops.progress import progress_bar

    total = sum(reader.summary.message_counts.values()) or None
    truth = (array("d"), array("d"))  # t_s, x: seven numbers per sample
    with progress_bar(total, "read", options.quiet, unit="msg") as bar:
        for rec in reader.iter_records():
            bar.update(1)
            t_s = getattr(rec, "t_s", None)
            if stream.due(t_s):
                stream.flush()
            _take(rec, telemetry, stream, truth, options, path)
    if truth[0]:
        telemetry.truth_t = np.frombuffer(truth[0], dtype=float).copy()
        telemetry.truth_x = np.frombuffer(truth[1], dtype=float).reshape(-1, 6).copy()
    return PassInput(reader.metadata, telemetry, reader_origin(reader, path))


def _take(rec, telemetry: Telemetry, stream: _StreamFilter, truth: tuple, options, path) -> None:
    """Sort one validated record (``read.collect``'s kinds): fixes and onboard estimates to
    the stream, burns to the filter loop, the rest to the telemetry kept."""
    from rvops.telemetry.records import (
        EventRecord,
        ManeuverRecord,
        MeasurementRecord,
        OnboardEstimateRecord,
        TruthRecord,
        to_impulsive_maneuver,
        to_position_measurement,
    )

    telemetry.odd.note_record(rec)
    if isinstance(rec, MeasurementRecord):
        m = to_position_measurement(rec, validated=True)
        telemetry.streamed_measurements += 1
        if stream.reprocess:
            stream.pending.append(m)
        else:
            stream.onboard_fixes.append(m)
    elif isinstance(rec, ManeuverRecord):
        if options.maneuvers is not None:
            raise two_maneuver_sources(options, path)
        if rec.executed:
            burn = to_impulsive_maneuver(rec)
            telemetry.maneuvers.append(burn)
            if stream.loop is not None:
                stream.loop.add_burns([burn])
        else:
            telemetry.not_executed.append(rec)
    elif isinstance(rec, TruthRecord):
        truth[0].append(rec.t_s)
        truth[1].extend(np.asarray(rec.state_ric(), dtype=float))
    elif isinstance(rec, OnboardEstimateRecord):
        telemetry.streamed_onboard += 1
        if not stream.reprocess:
            stream.pending.append(rec)
    elif isinstance(rec, EventRecord):
        telemetry.events.append(rec)
