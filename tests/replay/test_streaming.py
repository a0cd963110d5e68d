"""``rvops analyze`` as a stream (``analyze.stream_outputs``: read and filter in batches, then
assess, monitor and write batch by batch) gives the outputs of the analysis held in memory
(``analyze_run`` + ``write_outputs``): the epoch table column by column, the recording
entity by entity read back with RrdReader, the summary field by field.

Batches that start at multiples of the assessment block (500 epochs; the default batch is
1,000) give the same bits; other cuts regroup the vectorised assessment kernels, which
changes the last bits only (within 1e-9 relative; the other predictor's Pc of the model
comparison, integrated for the epochs compared together, within 1e-6: ``output_compare``). Batch size 1 and batches that start at a
manoeuvre, a rejected fix and a change of state check the carried state of every stage.
Bad input, or a failure while the batches are written, leaves no output behind.
"""

from __future__ import annotations

import numpy as np
import pytest

from rvops.errors import MeasurementError
from rvops.replay.analyze import analyze_run, stream_outputs, write_outputs
from rvops.replay.batches import PassBatches
from rvops.replay.column_store import ColumnStore
from rvops.replay.config import AnalysisConfig
from rvops.replay.options import AnalysisOptions
from rvops.replay.output_set import output_paths
from tests._support import passes
from tests._support.output_compare import assert_same_outputs
from tests.replay.test_analyze_errors import outputs_in

REGROUPED_RTOL = 1e-9


@pytest.fixture(scope="module")
def sample():
    from pathlib import Path

    return Path(__file__).resolve().parents[2] / "recordings" / "sample_pass.mcap"


@pytest.fixture(scope="module")
def in_memory(sample, tmp_path_factory):
    """The sample pass analysed in memory and written as one batch: (result, OUT.rrd)."""
    out = tmp_path_factory.mktemp("whole") / "s.rrd"
    result = analyze_run(sample, AnalysisOptions())
    write_outputs(result, out)
    return result, out


def boundary(result, kind: str) -> int:
    """The epoch index of the first manoeuvre, rejected fix or change of state after start."""
    e = result.epochs
    if kind == "maneuver":
        idx = np.flatnonzero(e.maneuver)
    elif kind == "rejected":
        idx = np.flatnonzero(~e.accepted)
    else:
        idx = np.flatnonzero(e.state[1:] != e.state[:-1]) + 1
    assert idx.size, kind
    return int(idx[idx > 1][0])


@pytest.mark.parametrize("batch", [500])
def test_batches_at_block_multiples_give_the_same_bits(sample, in_memory, tmp_path, batch):
    out = tmp_path / "s.rrd"
    stream_outputs(sample, out, AnalysisOptions(), batch)
    assert_same_outputs(in_memory[1], out)


def test_onboard_estimates_streamed_equal_the_in_memory_analysis(sample, tmp_path):
    options = AnalysisOptions(estimates="onboard")
    whole = tmp_path / "whole" / "s.rrd"
    whole.parent.mkdir()
    write_outputs(analyze_run(sample, options), whole)
    streamed = tmp_path / "streamed" / "s.rrd"
    streamed.parent.mkdir()
    stream_outputs(sample, streamed, options, 500)
    assert_same_outputs(whole, streamed)


@pytest.mark.parametrize("kind", ["maneuver", "state"])
def test_a_batch_starting_at_a_manoeuvre_a_rejection_or_a_state_change(
    sample, in_memory, tmp_path, kind
):
    batch = boundary(in_memory[0], kind)  # the second batch starts at that epoch
    out = tmp_path / "s.rrd"
    stream_outputs(sample, out, AnalysisOptions(), batch)
    assert_same_outputs(in_memory[1], out, REGROUPED_RTOL)


def _hold_with_outliers(folder, n: int = 1200, outliers=(700, 701, 950)):
    """A 1 Hz V-bar hold with 0.1 m noise and a few 5 m outliers the gate rejects."""
    rng = np.random.default_rng(5)
    msgs = []
    for i in range(n):
        pos = np.array([0.0, 50.0, 0.0]) + rng.normal(0.0, 0.1, 3) + (5.0 if i in outliers else 0.0)
        msgs.append(
            ("/rvops/relative_position", i * 10**9, passes.measurement_json(float(i), tuple(pos)))
        )
    return passes.raw_mcap(folder / "outliers.mcap", passes.metadata().to_mcap(), msgs)


def test_a_batch_starting_at_a_rejected_fix(tmp_path):
    src = _hold_with_outliers(tmp_path)
    whole = tmp_path / "whole" / "o.rrd"
    whole.parent.mkdir()
    result = analyze_run(src, AnalysisOptions())
    write_outputs(result, whole)
    assert boundary(result, "rejected") == 700
    streamed = tmp_path / "streamed" / "o.rrd"
    streamed.parent.mkdir()
    stream_outputs(src, streamed, AnalysisOptions(), 700)
    assert_same_outputs(whole, streamed, REGROUPED_RTOL)


@pytest.mark.slow
def test_batches_of_one_epoch(tmp_path):
    src = _hold_with_outliers(tmp_path, n=160, outliers=(100, 101, 130))
    whole = tmp_path / "whole" / "o.rrd"
    whole.parent.mkdir()
    result = analyze_run(src, AnalysisOptions())
    write_outputs(result, whole)
    assert (~result.epochs.accepted).sum() == 3
    streamed = tmp_path / "streamed" / "o.rrd"
    streamed.parent.mkdir()
    stream_outputs(src, streamed, AnalysisOptions(), 1)
    assert_same_outputs(whole, streamed, REGROUPED_RTOL)


@pytest.mark.slow
def test_a_pass_of_several_batches_equals_the_in_memory_analysis(tmp_path):
    from benchmarks.analyze import write_long_pass

    src = write_long_pass(tmp_path / "long.mcap", 6000)
    # The horizon Nc of this pass's approach costs minutes; the sample-pass tests above stream
    # that stage through batches of every kind.
    options = AnalysisOptions(config=AnalysisConfig(horizon_nc=False))
    whole = tmp_path / "whole" / "l.rrd"
    whole.parent.mkdir()
    result = analyze_run(src, options)
    write_outputs(result, whole)
    assert {"CAPTURED", "NOMINAL"} <= set(result.epochs.state)
    assert result.epochs.maneuver.any()
    streamed = tmp_path / "streamed" / "l.rrd"
    streamed.parent.mkdir()
    stream_outputs(src, streamed, options, 1000)  # 6 batches
    assert_same_outputs(whole, streamed)


def _bad_late_pass(folder, n: int = 1200, bad: int = 1100):
    msgs = [
        ("/rvops/relative_position", i * 10**9, passes.measurement_json(float(i))) for i in range(n)
    ]
    msgs[bad] = (
        "/rvops/relative_position",
        bad * 10**9,
        passes.measurement_json(float(bad), position=(0.0, float("nan"), 0.0)),
    )
    return passes.raw_mcap(folder / "late.mcap", passes.metadata().to_mcap(), msgs)


def test_bad_input_after_batches_were_filtered_gives_the_same_error_and_no_output(tmp_path):
    src = _bad_late_pass(tmp_path)
    with pytest.raises(MeasurementError, match=r"#1100") as whole:
        analyze_run(src, AnalysisOptions())
    with pytest.raises(MeasurementError, match=r"#1100") as streamed:
        stream_outputs(src, tmp_path / "late.rrd", AnalysisOptions(), 100)  # 11 batches before
    assert str(streamed.value) == str(whole.value)
    assert outputs_in(tmp_path) == []


def test_a_failure_while_batches_are_written_leaves_no_output(sample, tmp_path, monkeypatch):
    calls = {"n": 0}
    batch = PassBatches.batch

    def failing(self, start, stop):
        calls["n"] += 1
        if calls["n"] == 3:
            raise RuntimeError("killed mid-stream")
        return batch(self, start, stop)

    monkeypatch.setattr(PassBatches, "batch", failing)
    out = tmp_path / "s.rrd"
    with pytest.raises(RuntimeError, match="killed mid-stream"):
        stream_outputs(sample, out, AnalysisOptions(), 500)
    assert calls["n"] == 3
    assert [p.name for p in tmp_path.iterdir()] == []
    assert not any(p.exists() for p in output_paths(out))


@pytest.mark.parametrize("spill", [False, True])
def test_a_column_store_gives_back_what_it_was_given(spill):
    rng = np.random.default_rng(1)
    store = ColumnStore({"t": ("f8", ()), "P": ("f8", (2, 3)), "ok": ("?", ())}, spill)
    parts = [(rng.random(k), rng.random((k, 2, 3)), rng.random(k) > 0.5) for k in (3, 0, 7)]
    for t, P, ok in parts:
        store.append(t=t, P=P, ok=ok)
    t, P, ok = (np.concatenate(c) for c in zip(*parts, strict=True))
    assert store.rows == 10
    for lo, hi in [(0, 10), (2, 9), (9, 12), (5, 5)]:
        got = store.read(lo, hi)
        np.testing.assert_array_equal(got["t"], t[lo:hi])
        np.testing.assert_array_equal(got["P"], P[lo:hi])
        np.testing.assert_array_equal(got["ok"], ok[lo:hi])
    assert list(store.read(2, 9, ("P",))) == ["P"]
    np.testing.assert_array_equal(store.read(2, 9, ("P",))["P"], P[2:9])
    store.close()


def test_whole_pass_ellipsoids_sent_in_slices_equal_one_slice(in_memory, tmp_path, monkeypatch):
    from rvops.replay import rerun_log
    from rvops.replay.rerun_review import E_COV_DISPLAY
    from tests._support.output_compare import recording_content

    result, whole = in_memory
    n = len(result.epochs)
    assert n > 2 * 7
    monkeypatch.setattr(rerun_log, "WHOLE_PASS_SLICE_ROWS", 7)
    sliced = tmp_path / "s.rrd"
    write_outputs(result, sliced)
    assert_same_outputs(whole, sliced)
    assert recording_content(sliced)[("/" + E_COV_DISPLAY, False)].height == n


def test_a_streamed_result_keeps_one_string_per_state(sample, in_memory, tmp_path):
    result, _ = stream_outputs(sample, tmp_path / "s.rrd", AnalysisOptions(), 500)
    state = result.epochs.state
    assert state.dtype == object
    assert list(state) == list(in_memory[0].epochs.state)
    assert len({id(s) for s in state}) == len(set(state)) >= 3


def test_the_summary_is_computed_once_for_the_recording_and_the_file(sample, tmp_path, monkeypatch):
    import json

    from rvops.replay import rerun_log, tables

    calls = []
    computed = tables.summary

    def counted(result):
        calls.append(result)
        return computed(result)

    monkeypatch.setattr(tables, "summary", counted)
    monkeypatch.setattr(rerun_log, "summary", counted)
    result, (_, _, summary_path) = stream_outputs(sample, tmp_path / "s.rrd", AnalysisOptions())
    assert calls == [result]
    written = json.loads(summary_path.read_text())
    assert written.pop("outputs").keys() == {"recording", "epoch_table"}
    assert written == json.loads(json.dumps(computed(result)))


def _batch_results(sample, batch_epochs: int):
    """The sample pass's batch results (in order) and the ``PassBatches`` that ran them."""
    from rvops.replay.batches import Collector
    from rvops.replay.stream import stream_filtered_pass

    options = AnalysisOptions()
    fp = stream_filtered_pass(sample, options, batch_epochs)
    batches = PassBatches(fp, options)
    results = Collector()
    try:
        batches.run([results], batch_epochs)
    finally:
        fp.epochs.close()
        fp.measurements.close()
    return results, batches


def test_the_scalars_kept_are_the_whole_pass_columns_and_give_its_summary(sample):
    from rvops.replay.batches import OPTIONAL_SUMMARY_FIELDS, SUMMARY_EPOCH_FIELDS, PassScalars
    from rvops.replay.tables import summary

    results, batches = _batch_results(sample, 500)
    assert len(results.parts) > 2
    scalars = PassScalars(batches.n)
    for part in results.parts:
        scalars.add(part)
    kept, whole = scalars.result(batches), results.result(batches)
    for name in SUMMARY_EPOCH_FIELDS + OPTIONAL_SUMMARY_FIELDS:
        a, b = getattr(kept.epochs, name), getattr(whole.epochs, name)
        assert (a is None) == (b is None), name
        if a is not None:
            assert a.dtype == b.dtype, name
            assert np.array_equal(a, b, equal_nan=a.dtype != object), name
    for name in ("reasons", "nis_window_mean", "covariance_growth", "time_since_accepted_s"):
        a, b = getattr(kept.epochs.navigation, name), getattr(whole.epochs.navigation, name)
        assert np.array_equal(a, b, equal_nan=True), name
    assert np.array_equal(kept.measurements.accepted, whole.measurements.accepted)
    assert summary(kept) == summary(whole)


def test_scalars_of_fewer_epochs_than_the_pass_are_refused(sample):
    from rvops.replay.batches import PassScalars

    results, batches = _batch_results(sample, 500)
    scalars = PassScalars(batches.n)
    for part in results.parts[:-1]:
        scalars.add(part)
    with pytest.raises(ValueError, match=r"PassScalars: \d+ epochs added of the pass's \d+"):
        scalars.result(batches)


def test_scalars_with_a_column_missing_from_a_batch_are_refused(sample):
    from dataclasses import replace

    from rvops.replay.batches import PassScalars

    results, batches = _batch_results(sample, 500)
    first, *rest = results.parts
    assert first.epochs.pc_horizon_nc is not None
    scalars = PassScalars(batches.n)
    scalars.add(first)
    for part in rest:
        scalars.add(replace(part, epochs=replace(part.epochs, pc_horizon_nc=None)))
    with pytest.raises(ValueError, match=r"columns \['pc_horizon_nc'\] missing"):
        scalars.result(batches)


def test_the_epochs_after_the_capture_are_not_integrated_across_batches(
    sample, in_memory, tmp_path
):
    from rvops.replay.tables import summary

    result = in_memory[0]
    e = result.epochs
    captured = np.flatnonzero(e.state == "CAPTURED")
    assert captured.size >= 2
    assert captured[-1] == len(e) - 1
    first, later = captured[0], captured[1:]
    # the capture epoch keeps its horizon figures; the pass's question has ended after it
    assert np.isfinite(e.nc_entries[first])
    assert np.isfinite(e.pc_horizon_nc[first])
    for column in (e.nc_entries, e.nc_entries_err, e.pc_inside_now, e.pc_horizon_nc):
        assert np.isnan(column[later]).all()
        assert np.isfinite(column[: first + 1]).all()
    assert np.isnan(e.pc_other_model[later]).all()
    assert np.isfinite(e.pc_other_model[first])
    assert np.isfinite(e.pc_max[later]).all()  # the instantaneous assessment still runs
    horizon = summary(result)["horizon_probability"]
    assert horizon["peak_pc"] == np.nanmax(e.pc_horizon_nc)
    assert horizon["peak_nc"] == np.nanmax(e.nc_entries)
    assert horizon["epochs_not_integrated"] == later.size
    # a batch that starts after the capture learns it from the carry
    out = tmp_path / "s.rrd"
    stream_outputs(sample, out, AnalysisOptions(), int(later[0]))
    assert_same_outputs(in_memory[1], out, REGROUPED_RTOL)
