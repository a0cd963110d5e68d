"""Output naming, all-or-none writing, events and small pipeline helpers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from rvops.replay import analyze, events, read, stages, tables


def test_output_paths_sit_beside_each_other():
    rrd, pq, js = analyze.output_paths(Path("/data/run-7.rrd"))
    assert (rrd.name, pq.name, js.name) == (
        "run-7.rrd",
        "run-7.epochs.parquet",
        "run-7.summary.json",
    )
    assert analyze.output_paths(Path("out/pass"))[1] == Path("out/pass.epochs.parquet")


def test_all_three_outputs_or_none(tmp_path, synth, monkeypatch):
    def broken(result, path, outputs, doc):
        Path(path).write_text("half")
        raise RuntimeError("disk full")

    monkeypatch.setattr(tables, "write_summary", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        analyze.write_outputs(synth, tmp_path / "run.rrd")
    assert list(tmp_path.iterdir()) == []


def test_write_outputs_writes_the_three_files(tmp_path, synth):
    paths = analyze.write_outputs(synth, tmp_path / "run.rrd")
    assert all(p.exists() and p.stat().st_size > 0 for p in paths)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)


def test_maneuver_epochs_flag_the_first_epoch_at_or_after_each_burn():
    t = np.array([0.0, 10.0, 20.0, 30.0])
    flags = stages.maneuver_epochs(t, np.array([10.0, 15.0, 35.0]))
    assert flags.tolist() == [False, True, True, False]


def test_truth_is_interpolated_and_nan_outside_its_span():
    tel = read.Telemetry(truth_t=[0.0, 10.0], truth_x=[np.zeros(6), np.arange(6.0) * 10])
    out = read.truth_at(tel, np.array([5.0, 10.0, 11.0]))
    np.testing.assert_allclose(out[0], np.arange(6.0) * 5)
    np.testing.assert_allclose(out[1], np.arange(6.0) * 10)
    assert np.all(np.isnan(out[2]))


def test_events_cover_state_changes_rejections_and_aborts(synth):
    evs = events.build_events(synth.epochs, synth.measurements, synth.aborts, [])
    texts = [e.text for e in evs]
    assert sum(t.startswith("state ") for t in texts) == 5
    assert sum(t.startswith("measurement rejected") for t in texts) == 2
    abort = [e for e in evs if e.text.startswith("ABORT recommended")]
    assert len(abort) == 1
    assert abort[0].level == "ERROR"
    assert "|dv| = 0.0500 m/s" in abort[0].text
    assert [e.t_s for e in evs] == sorted(e.t_s for e in evs)
