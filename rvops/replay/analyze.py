"""The replay pipeline: read → estimate → assess → monitor → risk → result (→ outputs).

One code path, two entries: ``analyze_run(path, options)`` opens an MCAP and streams its
validated records, ``analyze_records(metadata, records, options)`` validates records already
in memory (a simulated pass, for trade studies) with the reader's own policies; both run
``analyze_pass`` on what was read and return an AnalysisResult without writing anything.
``write_outputs(result, out_rrd)`` writes ``OUT.rrd``, ``OUT.epochs.parquet`` and
``OUT.summary.json`` together (all or none). The stages are public functions of
``rvops.replay.read``, ``rvops.replay.stages`` and ``rvops.replay.assemble``; this module
only composes them (as ``rvops.trade.fault_predict`` composes the ones it needs).

Models: ``simplified`` = CW Kalman filter + CW prediction (Goggin's simplified model);
``hifi`` = J2 unscented filter + ROE prediction with J2 (Posch eq. 1-2; without differential
drag, eq. 3: the run metadata carries no drag model) + Goggin's unscented re-evaluation through
the nonlinear J2 dynamics at the instants the indicators select.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from rvops.atomic import atomic_group, check_outputs
from rvops.replay.allocators import release_freed_memory
from rvops.replay.batches import (
    STREAM_BATCH_EPOCHS,
    Collector,
    PassBatches,
    PassScalars,
    filtered_in_memory,
)
from rvops.replay.options import AnalysisOptions
from rvops.replay.output_set import manifest, output_paths
from rvops.replay.read import PassInput, read_file, read_records
from rvops.replay.result import AnalysisResult
from rvops.replay.stages import estimate
from rvops.telemetry.memory import MEMORY_SOURCE


def analyze_run(path: str | Path, options: AnalysisOptions | None = None) -> AnalysisResult:
    """Analyse one MCAP pass in memory (no output files) and return its AnalysisResult.

    Open + read (the reader validates every message) -> ``analyze_pass``. Raises the specific
    rvops.errors exception (one line naming file and record) on bad input.
    """
    options = options or AnalysisOptions()
    return analyze_pass(read_file(path, options), options)


def analyze_records(
    metadata,
    records: Iterable,
    options: AnalysisOptions | None = None,
    *,
    source: str = MEMORY_SOURCE,
) -> AnalysisResult:
    """Analyse a pass given in memory: ``metadata`` (RunMetadata) and ``records`` (the record
    dataclasses ``open_run(...).iter_records()`` yields, in time order), e.g. a simulated pass.

    The records get the reader's validation (``RecordStream``; errors name ``source`` and the
    record, e.g. "<memory> /rvops/relative_position #12") and then ``analyze_pass``.
    ``source`` is the result's input name; ``input_sha256`` is the hash of the metadata and
    records (``RecordStream.sha256``), not of a file. ``options.topic``, ``frame`` and
    ``recover`` concern reading files and are not used.
    """
    options = options or AnalysisOptions()
    return analyze_pass(read_records(metadata, records, options, source=source), options)


def analyze_pass(pass_input: PassInput, options: AnalysisOptions) -> AnalysisResult:
    """Every stage after reading, in order, on one pass held in memory: the filter, then the
    later stages as one batch (``rvops.replay.batches``) joined into the pass's result."""
    estimates = estimate(pass_input, options)
    fp = filtered_in_memory(pass_input, estimates, options.estimates == "reprocess")
    batches = PassBatches(fp, options, options.quiet)
    collector = Collector()
    batches.run([collector], max(fp.epochs.rows, 1))
    return collector.result(batches)


# ---------------------------------------------------------------- outputs


class OutputWriters:
    """The recording and the epoch table of one pass written batch by batch (a sink of
    ``PassBatches``), into the temporaries of an ``atomic_group``. A write error names its
    file; when the epoch table fails the recording is ended first, so that a disk the
    recording filled is reported on the recording (as when the files were written in turn)."""

    def __init__(self, rrd: Path, parquet: Path) -> None:
        self.rrd, self.parquet = rrd, parquet
        self.recording = self.table = None

    def __enter__(self) -> OutputWriters:
        return self

    def add(self, batch: AnalysisResult) -> None:
        from rvops.replay.rerun_log import RecordingWriter
        from rvops.replay.tables import EpochTableWriter

        if self.recording is None:
            self.recording = RecordingWriter(self.rrd, batch).__enter__()
            self.table = EpochTableWriter(self.parquet, batch).__enter__()
        self.recording.add(batch)
        self._table(lambda table: table.add(batch))

    def _table(self, action) -> None:
        try:
            action(self.table)
        except OSError as error:
            error.filename = error.filename or str(self.parquet)
            self.recording.close()  # its own error first, if it has one
            raise

    def finish(self, result: AnalysisResult, pass_summary: dict) -> None:
        """What needs the whole pass (``pass_summary``: ``tables.summary(result)``); then the
        files are complete."""
        assert self.recording is not None
        self.recording.finish(result, pass_summary)
        self.recording.close()
        self._table(lambda table: table.__exit__(None, None, None))
        self.table = None

    def __exit__(self, *exc) -> None:
        try:
            if self.recording is not None:
                self.recording.close(*exc)
        finally:
            if self.table is not None:
                self.table.__exit__(*exc)


def write_outputs(result: AnalysisResult, out_rrd: str | Path) -> tuple[Path, Path, Path]:
    """Write the recording, the epoch table and, last, the summary with their sizes and
    hashes (``output_set``): all three appear or none, and a reader can tell a set whose
    files do not belong together. ``result`` is one batch of ``OutputWriters``."""
    from rvops.replay.tables import summary as pass_summary

    finals = output_paths(Path(out_rrd))
    doc = pass_summary(result)
    with atomic_group(list(finals)) as written:
        with OutputWriters(*written[:2]) as writers:
            writers.add(result)
            writers.finish(result, doc)
        _write_summary(result, doc, finals, written)
    return finals


def _write_summary(result, doc: dict, finals, written: tuple[Path, Path, Path]) -> None:
    """The summary ``doc`` (computed once for the recording and the file) with the output
    set's manifest."""
    from rvops.replay.tables import write_summary

    rrd, parquet, summary = written
    outputs = manifest({"recording": (finals[0], rrd), "epoch_table": (finals[1], parquet)})
    write_summary(result, summary, outputs, doc)


def stream_outputs(
    path: Path, out_rrd: Path, options: AnalysisOptions, batch_epochs: int = STREAM_BATCH_EPOCHS
) -> tuple[AnalysisResult, tuple[Path, Path, Path]]:
    """``rvops analyze`` of an MCAP as a stream: read and filter (``stream.stream_filtered_pass``:
    bad input is found before any output is opened), then assess, monitor and write batch by
    batch into the output set's temporaries, the summary last. The result holds only the
    summary's per-epoch columns (``batches.PassScalars``)."""
    from rvops.replay.stream import stream_filtered_pass
    from rvops.replay.tables import summary as pass_summary

    fp = stream_filtered_pass(path, options, batch_epochs)
    try:
        finals = output_paths(Path(out_rrd))
        batches = PassBatches(fp, options, options.quiet)
        scalars = PassScalars(batches.n)
        with atomic_group(list(finals)) as written:
            with OutputWriters(*written[:2]) as writers:
                batches.run([writers, scalars], batch_epochs)
                result = scalars.result(batches)
                doc = pass_summary(result)
                writers.finish(result, doc)
            _write_summary(result, doc, finals, written)
    finally:
        fp.epochs.close()
        fp.measurements.close()
    return result, finals


@dataclass(frozen=True)
class AnalyzedFile:
    """What ``analyze_file`` did: the result and the three files it wrote."""

    result: AnalysisResult
    rrd: Path
    parquet: Path
    summary: Path

    def report_line(self) -> str:
        """One line for the operator: epochs, final state, peak Pc, total, files written."""
        r = self.result
        e = r.epochs
        final = e.state[-1] if len(e) else "-"
        peak = float(e.pc_max.max()) if len(e) else 0.0
        return (
            f"{r.input_path}: {len(e)} epochs, final state {final}, peak Pc {peak:.3g}, total "
            f"collision probability {r.totals['goggin_eq12']:.3g} (P_F "
            f"{r.p_fault_per_observation:g} per observation); wrote {self.rrd}, "
            f"{self.parquet.name}, {self.summary.name}"
        )

    def warning_lines(self) -> list[str]:
        """The operator warnings of the pass, one line each: recovered damage, odd input, a
        pass that never armed the monitor, navigation that never became healthy."""
        r = self.result
        lines = [r.recovered] if r.recovered else []
        lines += r.input_warning_lines
        if len(r.epochs) and not r.epochs.armed.any():
            lines.append(
                "the pass ended before the monitor armed (it arms arm_after_revs = "
                f"{r.config['arm_after_revs']:g} revolutions after the first fix): its states "
                "are the filter's start-up, not a collision verdict"
            )
        navigation = self.navigation_warning()
        return [*lines, navigation] if navigation else lines

    def navigation_warning(self) -> str | None:
        """One line when the pass's navigation never became healthy (else None)."""
        from rvops.estimation.integrity import describe
        from rvops.replay.tables import became_healthy

        e = self.result.epochs
        if len(e) == 0 or became_healthy(e):
            return None
        window = int(self.result.config["nis_window_fixes"])
        reason = describe(e.navigation, len(e) - 1, window) or "integrity tests failed"
        return (
            f"navigation never became healthy ({reason}): the collision verdict of this pass "
            "is not trusted"
        )


def analyze_file(
    path: str | Path,
    out_rrd: str | Path | None,
    options: AnalysisOptions,
    chief_oem: str | Path | None = None,
    other_inputs: Sequence[str | Path | None] = (),
) -> AnalyzedFile:
    """``rvops analyze``: analyse one MCAP and write its outputs (default OUT = INPUT.rrd).

    With ``chief_oem``, ``path`` is the deputy's CCSDS OEM and the pass is the pair's
    relative motion (``rvops.replay.oem_pair``). The outputs are checked before the
    analysis: writable, and none of them the input or one of ``other_inputs`` (the --config
    file, the chief's OEM).
    """
    release_freed_memory()  # before the output libraries load
    path = Path(path)
    out_rrd = out_rrd or path.with_suffix(".rrd")
    check_outputs(output_paths(Path(out_rrd)), [path, *other_inputs])
    if chief_oem is None:
        result, (rrd, parquet, summary) = stream_outputs(path, Path(out_rrd), options)
        return AnalyzedFile(result, rrd, parquet, summary)
    from rvops.replay.oem_pair import read_oem_pair

    result = analyze_pass(read_oem_pair(path, Path(chief_oem), options), options)
    rrd, parquet, summary = write_outputs(result, out_rrd)
    return AnalyzedFile(result, rrd, parquet, summary)
