"""``analyze_records``: the in-memory entry gives what ``analyze_run`` gives on the same pass
written to MCAP, and in-memory input gets the reader's validation (docs/mcap-schema.md §2-3).

The oracle of the equality tests is the file path (RunWriter → open_run → analyze_run), an
independent route through the MCAP writer, JSON encoding and reader; both analyses run in one
process, so any change elsewhere in the pipeline affects both alike.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import polars as pl
import pytest
from polars.testing import assert_frame_equal

from rvops.errors import (
    CovarianceError,
    MeasurementError,
    MissingTopicError,
    SchemaError,
    TimeOrderError,
)
from rvops.replay.analyze import analyze_records, analyze_run
from rvops.replay.config import AnalysisConfig
from rvops.replay.options import AnalysisOptions
from rvops.replay.tables import epoch_table, summary
from rvops.sim.scenario import load_scenario
from rvops.sim.simulate import simulate, write_run
from rvops.telemetry.mcap_io import RunWriter, open_run
from rvops.telemetry.memory import RecordStream
from rvops.telemetry.records import (
    EventRecord,
    MeasurementRecord,
    OnboardEstimateRecord,
    TruthRecord,
)
from tests._support import passes

SCENARIOS = Path(__file__).parents[2] / "pipelines" / "scenarios"
# Goggin case 1 (Exhibits 4-6) shortened for speed: a 0.1-rev hold instead of half a rev and
# fixes every 20 s; the radial hop, its manoeuvre epoch and the risk window remain.
BALLISTIC_OVERRIDES = {"phase.hold.duration_revs": 0.1, "sensor.rate_hz": 0.05}
FAST = AnalysisConfig(grid_points=150)  # coarse grid: equality does not need resolution
SIGMA_M = 0.1
N_SMALL = 8  # fixes in the hand-made passes of the validation tests
DT_S = 10.0


@pytest.fixture(scope="module")
def ballistic(tmp_path_factory):
    """(SimulatedRun, its MCAP file) of the shortened Goggin ballistic pass."""
    scn = load_scenario(SCENARIOS / "msr_ballistic.toml", overrides=BALLISTIC_OVERRIDES)
    sim = simulate(scn, seed=3)
    path = tmp_path_factory.mktemp("ballistic") / "msr_ballistic.mcap"
    write_run(sim, path)
    return sim, path


@pytest.mark.parametrize("estimates", ["reprocess", "onboard"])
def test_in_memory_analysis_equals_the_file_analysis(ballistic, estimates):
    sim, path = ballistic
    options = AnalysisOptions(estimates=estimates, config=FAST)
    from_file = analyze_run(path, options)
    in_memory = analyze_records(sim.metadata, sim.records, options, source=str(path))
    table = epoch_table(from_file)
    assert table.height > 50
    assert table["maneuver"].sum() == 1
    assert table["pc_max"].max() > 0.1  # and it is on a collision course at some point
    assert_frame_equal(epoch_table(in_memory), table, check_exact=True)
    s_file, s_memory = summary(from_file), summary(in_memory)
    assert s_memory.pop("input_sha256") != s_file.pop("input_sha256")  # records vs file bytes
    assert s_memory == s_file
    assert [(e.t_s, e.level, e.text) for e in in_memory.events] == [
        (e.t_s, e.level, e.text) for e in from_file.events
    ]


def test_in_memory_input_is_named_memory_and_hashed_by_content(ballistic):
    sim, _ = ballistic
    records = sim.records
    stream = RecordStream(sim.metadata, records)
    first = list(stream)
    again = RecordStream(sim.metadata, records)
    list(again)
    assert len(stream.sha256()) == 64
    assert stream.sha256() == again.sha256()
    # One measurement moved by 1 mm: another hash.
    k = next(i for i, r in enumerate(records) if isinstance(r, MeasurementRecord))
    moved = list(records)
    moved[k] = dataclasses.replace(records[k], position_m=records[k].position_m + 1e-3)
    changed = RecordStream(sim.metadata, moved)
    list(changed)
    assert changed.sha256() != stream.sha256()
    assert first[0].record.startswith("<memory> ")


def test_validated_records_equal_what_the_reader_yields(ballistic):
    sim, path = ballistic
    with open_run(path) as reader:
        from_file = list(reader.iter_records())
    in_memory = list(RecordStream(sim.metadata, sim.records, source=str(path)))
    assert in_memory == from_file
    assert [(r.index, r.record) for r in in_memory] == [(r.index, r.record) for r in from_file]


def test_summary_of_in_memory_input(tmp_path):
    records = _small_pass()
    result = analyze_records(passes.metadata(), records, AnalysisOptions(config=FAST))
    s = summary(result)
    assert s["input"] == "<memory>"
    assert s["run_id"] == "test-pass-seed1"  # scenario + seed: there is no file name
    assert s["epochs"] == N_SMALL
    assert s["skipped_records"] == {}


# ---------------------------------------------------------------- bad in-memory input


def _small_pass(n: int = N_SMALL) -> list:
    """A V-bar hold at +50 m: fixes and truth every DT_S s, in time order."""
    t = np.arange(n) * DT_S
    truth = passes.cw_truth((0.0, 50.0, 0.0, 0.0, 0.0, 0.0), t)
    cov = np.eye(3) * SIGMA_M**2
    out = []
    for i in range(n):
        out.append(MeasurementRecord(float(t[i]), truth[i, :3], cov, "RIC", "lidar"))
        out.append(TruthRecord(float(t[i]), truth[i]))
    return out


def _replace_fix(records: list, k: int, **changes) -> list:
    """Copy of ``records`` with the k-th measurement changed."""
    idx = [i for i, r in enumerate(records) if isinstance(r, MeasurementRecord)][k]
    out = list(records)
    out[idx] = dataclasses.replace(records[idx], **changes)
    return out


def _analyze(records, **kw):
    return analyze_records(passes.metadata(), records, AnalysisOptions(config=FAST), **kw)


def _one_line(exc_info) -> str:
    text = str(exc_info.value)
    assert "\n" not in text
    return text


def test_nan_measurement_is_a_measurement_error():
    bad = _replace_fix(_small_pass(), 3, position_m=np.array([0.0, np.nan, 0.0]))
    with pytest.raises(
        MeasurementError,
        match=r"^<memory> /rvops/relative_position #3: non-finite value in position_m$",
    ) as exc:
        _analyze(bad)
    _one_line(exc)


def test_nan_truth_names_the_source_and_the_field():
    records = _small_pass()
    records[1] = TruthRecord(records[1].t_s, [0.0, np.inf, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(MeasurementError, match=r"^pass\.bin /rvops/truth #0: .* in state$"):
        _analyze(records, source="pass.bin")


def test_non_positive_definite_covariance_is_a_covariance_error():
    bad = _replace_fix(_small_pass(), 2, covariance_m2=np.diag([0.01, -0.01, 0.01]))
    with pytest.raises(
        CovarianceError, match=r"^<memory> /rvops/relative_position #2: .*not positive definite"
    ) as exc:
        _analyze(bad)
    _one_line(exc)


def test_non_positive_definite_onboard_covariance_is_a_covariance_error():
    P = np.eye(6)
    P[0, 1] = P[1, 0] = 2.0  # symmetric, indefinite
    records = [*_small_pass(), OnboardEstimateRecord(1e3, np.zeros(6), P)]
    with pytest.raises(CovarianceError, match=r"/rvops/onboard_estimate #0: P is not positive"):
        _analyze(records)


def test_out_of_order_records_are_a_time_order_error():
    records = _small_pass()
    records[4:8] = records[6:8] + records[4:6]  # fix and truth at 30 s before those at 20 s
    with pytest.raises(
        TimeOrderError,
        match=r"^<memory> /rvops/relative_position #3: t_s = 20\.0 s goes back before "
        r"<memory> /rvops/truth #2 at 30\.0 s",
    ) as exc:
        _analyze(records)
    _one_line(exc)


def test_exact_duplicates_are_dropped_and_counted():
    records = _small_pass()
    records.insert(5, records[4])  # fix #2 twice
    result = _analyze(records)
    assert len(result.epochs) == N_SMALL
    assert result.skipped == {"duplicate": 1}


def test_conflicting_duplicates_are_a_time_order_error():
    records = _small_pass()
    moved = dataclasses.replace(records[4], position_m=records[4].position_m + 0.5)
    records.insert(5, moved)
    with pytest.raises(TimeOrderError, match=r"#3: a different record .* as <memory> .* #2$"):
        _analyze(records)


def test_schema_violation_is_a_schema_error():
    records = [*_small_pass(), EventRecord(100.0, "Not A Kind", "x")]
    with pytest.raises(SchemaError, match=r"^<memory> /rvops/event #0: .*\$\.kind"):
        _analyze(records)


def test_not_a_record_and_bad_metadata_are_schema_errors():
    with pytest.raises(SchemaError, match=r"^<memory> record #2: a dict is not an rvops record$"):
        _analyze([*_small_pass()[:2], {"t_s": 1.0}])
    meta = dataclasses.replace(passes.metadata(), hardbody_radius_m=-1.0)
    with pytest.raises(SchemaError, match=r"hardbody_radius_m = -1\.0 must be in \(0, 1e\+08\]"):
        analyze_records(meta, _small_pass())
    with pytest.raises(SchemaError, match=r"metadata is a dict, expected a RunMetadata"):
        analyze_records({}, _small_pass())


def _write(path, records) -> None:
    with RunWriter(path, passes.metadata()) as w:
        for r in records:
            w.write(r)


def test_records_without_measurements_are_a_missing_topic_error():
    truth_only = [r for r in _small_pass() if isinstance(r, TruthRecord)]
    with pytest.raises(
        MissingTopicError, match=r"^<memory>: no measurements on /rvops/relative_position$"
    ):
        _analyze(truth_only)
    with pytest.raises(MissingTopicError, match=r"no messages on /rvops/onboard_estimate"):
        analyze_records(passes.metadata(), _small_pass(), AnalysisOptions(estimates="onboard"))


def test_file_and_memory_reject_the_same_bad_record(tmp_path):
    """The policy is the reader's: the same NaN record fails the writer/reader too."""
    bad = _replace_fix(_small_pass(), 1, covariance_m2=np.full((3, 3), np.nan))
    with pytest.raises(MeasurementError, match="non-finite"):
        _write(tmp_path / "bad.mcap", bad)
    with pytest.raises(MeasurementError, match=r"#1: non-finite value in covariance_m2"):
        _analyze(bad)
    assert not list(tmp_path.iterdir())  # the writer left nothing behind either


def test_epoch_table_of_in_memory_pass_is_a_polars_frame():
    table = epoch_table(_analyze(_small_pass()))
    assert isinstance(table, pl.DataFrame)
    assert table.height == N_SMALL
    np.testing.assert_array_equal(table["t_s"].to_numpy(), np.arange(N_SMALL) * DT_S)
