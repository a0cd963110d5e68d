"""Where the outputs say that the horizon Pc's error estimate is too large: the stretches of
flagged epochs that become events (``replay.horizon_outputs``). The summary and the events on
analysed passes: tests/replay/test_analyze_horizon.py."""

from __future__ import annotations

import json
import re

import numpy as np
import polars as pl
import pytest

from rvops.replay.analyze import analyze_run, stream_outputs, write_outputs
from rvops.replay.config import AnalysisConfig
from rvops.replay.horizon_outputs import EVENT_GAP_S, flagged_stretches
from rvops.replay.options import AnalysisOptions
from rvops.replay.output_set import output_paths
from rvops.replay.read import read_file
from rvops.replay.tables import summary as summary_of
from tests._support.output_compare import assert_same_outputs

REGROUPED_RTOL = 1e-9  # batches that do not start at the assessment's blocks (test_streaming)


def test_flagged_runs_closer_than_the_gap_are_one_stretch():
    t = np.arange(12) * 10.0
    flags = np.zeros(12, bool)
    flags[[1, 2, 4, 11]] = True  # 2 -> 4: 20 s apart; 4 -> 11: 70 s
    assert EVENT_GAP_S == 60.0
    assert flagged_stretches(t, flags, EVENT_GAP_S) == [(1, 4), (11, 11)]
    assert flagged_stretches(t, flags, 0.0) == [(1, 2), (4, 4), (11, 11)]
    assert flagged_stretches(t, np.zeros(12, bool), EVENT_GAP_S) == []


FLOOR = 1e-8  # the check floor: 1e-3 x the default warning threshold
# the limit for these tests: the pass's estimates are below the default 10 %, so the mechanism
# is exercised at a limit the band rule's tight estimates still reach after the hop (they
# peak at ~7.5e-4 of the Pc on the armed epochs)
LIMIT = 3e-4
EVENT = "horizon Pc (Hall Nc) uncertain"


@pytest.fixture(scope="module")
def hop_onto_one_metre(tmp_path_factory):
    """The 1 Hz hold-then-hop onto a 1 m sphere (``benchmarks.analyze.write_long_pass``, 1,200
    epochs, the hop at 444 s): near the encounter the predicted position covariance is very
    flat (docs/safety.md §4). Analysed in memory and streamed in batches of 450, with the
    flag's limit at LIMIT."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("rvops.safety.horizon_pass.NC_ERR_LIMIT", LIMIT)
        yield _analysed(tmp_path_factory)


def _analysed(tmp_path_factory):
    from benchmarks.analyze import write_long_pass

    folder = tmp_path_factory.mktemp("hop1m")
    src = write_long_pass(folder / "hop.mcap", 1200)
    options = AnalysisOptions(config=AnalysisConfig(horizon_revs=1.0, grid_points=200))
    result = analyze_run(src, options)
    whole = folder / "whole" / "h.rrd"
    whole.parent.mkdir()
    write_outputs(result, whole)
    streamed = folder / "streamed" / "h.rrd"
    streamed.parent.mkdir()
    stream_outputs(src, streamed, options, 450)
    return src, result, whole, streamed


@pytest.mark.slow
def test_large_nc_errors_are_counted_in_the_summary_and_said_in_the_recording(hop_onto_one_metre):
    from tests._support.rrd_read import texts

    _, result, whole, _ = hop_onto_one_metre
    df = pl.read_parquet(output_paths(whole)[1])
    summary = json.loads(output_paths(whole)[2].read_text())
    h = summary["horizon_probability"]
    pc, err, t = (df[c].to_numpy() for c in ("pc_horizon_nc", "nc_entries_err", "t_s"))
    read = pc >= FLOOR
    flagged = np.flatnonzero(read & (err > LIMIT * pc))
    assert flagged.size > 5
    assert h["nc_err_pc_floor"] == FLOOR
    assert h["epochs_nc_err_over_limit"] == flagged.size
    assert h["fraction_nc_err_over_limit"] == pytest.approx(flagged.size / len(df), rel=1e-12)
    armed = read & df["armed"].to_numpy()
    rel = np.where(armed, err / np.where(read, pc, 1.0), -1.0)
    assert h["max_nc_err_relative"] == pytest.approx(rel.max(), rel=1e-12)
    assert h["max_nc_err_relative"] > LIMIT
    assert h["nc_err_limit"] == LIMIT
    assert h["max_nc_err_relative_time_s"] == t[int(np.argmax(rel))]
    # one WARN line per stretch: flagged epochs 60 s or more apart start a new one
    starts = [flagged[0]] + [j for i, j in zip(flagged, flagged[1:]) if t[j] - t[i] >= 60.0]
    logged = [s for s in texts(whole) if EVENT in s]
    assert len(logged) == len(starts)
    events = [ev for ev in result.events if EVENT in ev.text]
    assert [ev.level for ev in events] == ["WARN"] * len(starts)
    assert [ev.t_s for ev in events] == t[starts].tolist()
    counted = [int(re.search(r"\((\d+) of \d+ epochs", ev.text).group(1)) for ev in events]
    assert sum(counted) == flagged.size


@pytest.mark.slow
def test_the_column_is_the_integrations_error_estimate_where_it_is_large(hop_onto_one_metre):
    from rvops.dynamics.cw import cw_stm
    from rvops.safety.horizon_nc import expected_entries, shared_stm

    src, result, whole, _ = hop_onto_one_metre
    df = pl.read_parquet(output_paths(whole)[1])
    pc, err = df["pc_horizon_nc"].to_numpy(), df["nc_entries_err"].to_numpy()
    rows = np.flatnonzero((pc >= FLOOR) & (err > LIMIT * pc))
    e = result.epochs
    chief = read_file(src, AnalysisOptions()).metadata.chief_orbit()
    n_rad_s = chief.mean_motion_rad_s
    from rvops.safety.horizon_pass import GRID_PER_REV

    tau = np.linspace(0.0, chief.period_s, GRID_PER_REV + 1)  # 1 rev, the stage's grid
    h = expected_entries(e.x[rows], e.P[rows], shared_stm(lambda s: cw_stm(n_rad_s, s)), tau, 1.0)
    np.testing.assert_allclose(err[rows], h.nc_err, rtol=1e-9)
    np.testing.assert_allclose(df["nc_entries"].to_numpy()[rows], h.nc, rtol=1e-9)


@pytest.mark.slow
def test_streamed_batches_equal_the_pass_and_the_states_ignore_the_flag(hop_onto_one_metre):
    src, result, whole, streamed = hop_onto_one_metre
    assert_same_outputs(whole, streamed, REGROUPED_RTOL)
    off = analyze_run(src, AnalysisOptions(config=AnalysisConfig(horizon_revs=1.0,
                                                                 grid_points=200, horizon_nc=False)))  # fmt: skip
    assert off.epochs.state.tolist() == result.epochs.state.tolist()
    assert summary_of(off)["worst_state"] == summary_of(result)["worst_state"]
