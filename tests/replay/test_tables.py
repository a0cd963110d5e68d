"""Epoch table and summary from a synthetic result: columns, values, DESIGN.md fields."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import polars as pl

from rvops.replay import tables
from rvops.replay.rerun_log import RECORDING_LAYOUT_VERSION

DESIGN_FIELDS = (
    "schema_version", "input", "model", "epochs", "total_collision_probability", "peak_pc",
    "peak_pc_time_s", "time_on_collision_trajectory_s", "first_warning_time_s", "abort_time_s",
    "captured_time_s", "final_state",
)  # fmt: skip


def test_epoch_table_one_row_per_epoch_with_the_arrays(tmp_path, synth):
    path = tmp_path / "e.parquet"
    tables.write_epoch_table(synth, path)
    df = pl.read_parquet(path)
    e = synth.epochs
    assert df.height == len(e)
    np.testing.assert_array_equal(df["pc_max"].to_numpy(), e.pc_max)
    np.testing.assert_array_equal(df["y_hat"].to_numpy(), e.x[:, 1])
    np.testing.assert_array_equal(df["var_y"].to_numpy(), e.P[:, 1, 1])
    assert df["state"].to_list() == list(e.state)
    np.testing.assert_array_equal(df["total_cumulative"].to_numpy(), e.total_cumulative)
    # utc = run epoch + t, at ns resolution
    utc_ns = df["utc"].dt.epoch("ns").to_numpy()
    np.testing.assert_array_equal(
        utc_ns - synth.epoch_utc_ns, np.round(e.t_s * 1e9).astype(np.int64)
    )
    err = df["position_error_m"].to_numpy()
    np.testing.assert_allclose(err, np.linalg.norm(e.x[:, :3] - e.truth_x[:, :3], axis=1))


def test_summary_has_design_fields_and_derived_times(tmp_path, synth):
    path = tmp_path / "s.json"
    tables.write_summary(synth, path)
    s = json.loads(path.read_text())
    for key in DESIGN_FIELDS:
        assert key in s
    e = synth.epochs
    n = len(e)
    assert s["epochs"] == n
    assert s["first_warning_time_s"] == e.t_s[n // 2]
    assert s["abort_time_s"] == e.t_s[n // 2 + 3]
    assert s["captured_time_s"] == e.t_s[n - 5]
    assert s["final_state"] == "CAPTURED"
    assert s["peak_pc"] == 1.0
    assert s["rejected_measurements"] == 2
    assert s["skipped_records"] == {"unknown_topic": 2}
    assert s["total_collision_probability"] == synth.totals["goggin_eq12"]
    assert s["abort_recommendations"][0]["dv_mps"] == 0.05


def test_time_on_collision_trajectory_counts_epoch_durations(synth):
    # Epochs are 10 s apart; Pc = logspace(-12, 0): count those >= 0.5 by hand.
    level = 0.5
    k = int(np.count_nonzero(synth.epochs.pc_max >= level))
    assert tables.time_on_collision_trajectory_s(synth.epochs, level) == 10.0 * k


def test_summary_without_truth_or_horizon_is_json_clean(synth):
    synth.epochs.horizon_pc[:] = np.nan
    s = tables.summary(synth)
    text = json.dumps(s, allow_nan=False)  # raises if a NaN slipped through
    assert "NaN" not in text


def test_outputs_carry_their_layout_versions(tmp_path, synth):
    table = tmp_path / "e.parquet"
    tables.write_epoch_table(synth, table)
    meta = pl.read_parquet_metadata(table)
    assert meta[tables.EPOCH_TABLE_LAYOUT_KEY] == str(tables.EPOCH_TABLE_LAYOUT_VERSION)
    assert tables.summary(synth)["schema_version"] == tables.SUMMARY_SCHEMA_VERSION


def test_the_layout_document_states_the_current_versions():
    # docs/recording-layout.md's versions table: a bump in the code must be documented there.
    text = (Path(__file__).parents[2] / "docs" / "recording-layout.md").read_text()
    current = {
        m.group(1): int(m.group(2))
        for m in re.finditer(
            r"^\| (recording|epoch table|summary) \(`[^`]+`\) \| (\d+) \|", text, re.M
        )
    }
    assert current == {
        "recording": RECORDING_LAYOUT_VERSION,
        "epoch table": tables.EPOCH_TABLE_LAYOUT_VERSION,
        "summary": tables.SUMMARY_SCHEMA_VERSION,
    }


def test_summary_pass_numbers_are_honest(synth):
    e = synth.epochs
    n = len(e)
    e.armed[:20] = False  # the filter's start-up: its Pc is not the pass's peak
    e.pc_max[5] = 0.3
    e.pc_max[20:] = np.minimum(e.pc_max[20:], 0.2)
    e.pc_max[150] = 0.25
    e.navigation.reasons[30:40] = 2
    e.state[30:40] = "NAV_DEGRADED"
    e.state[-5:] = "NOMINAL"  # a pass with aborts that ends NOMINAL
    s = tables.summary(synth)
    assert (s["peak_pc"], s["peak_pc_time_s"]) == (0.25, e.t_s[150])
    assert (s["peak_pc_unarmed"], s["peak_pc_unarmed_time_s"]) == (0.3, e.t_s[5])
    assert s["final_state"] == "NOMINAL"
    assert s["worst_state"] == "ABORT"
    assert s["abort_recommendation_count"] == len(s["abort_recommendations"]) == 1
    assert s["nav_degraded_time_s"] == 10 * 10.0
    assert s["navigation"]["first_degraded_time_s"] == e.t_s[30]
    assert s["rejected_fix_fraction"] == 2 / n
    assert s["time_in_state_s"]["NAV_DEGRADED"] == 100.0
    assert sum(s["time_in_state_s"].values()) == 10.0 * n  # 10 s epochs, the last one too


def test_a_peak_pc_of_zero_has_no_time(synth):
    e = synth.epochs
    e.armed[:20] = False
    e.pc_max[:20] = 0.3
    e.pc_max[20:] = 0.0  # every armed epoch safe: no instant is the peak
    s = tables.summary(synth)
    assert (s["peak_pc"], s["peak_pc_time_s"]) == (0.0, None)
    assert (s["peak_pc_unarmed"], s["peak_pc_unarmed_time_s"]) == (0.3, e.t_s[0])
    e.pc_max[:] = 0.0
    s = tables.summary(synth)
    assert (s["peak_pc_unarmed"], s["peak_pc_unarmed_time_s"]) == (0.0, None)


def test_worst_state_ignores_the_start_up_caution_but_not_nav_degraded(synth):
    e = synth.epochs
    e.state[:] = "NOMINAL"
    e.state[:10] = "CAUTION"
    e.armed[:10] = False
    assert tables.summary(synth)["worst_state"] == "NOMINAL"
    e.state[3] = "NAV_DEGRADED"
    assert tables.summary(synth)["worst_state"] == "NAV_DEGRADED"


def test_epoch_table_has_the_state_reason_and_navigation_columns(synth):
    df = tables.epoch_table(synth)
    for column in ("state_reason", "armed", "in_corridor", "nis_window_mean", "nis_window_limit",
                   "rejected_run", "rejected_fraction", "time_since_accepted_s",
                   "covariance_growth", "nav_reasons", "nav_event"):  # fmt: skip
        assert column in df.columns
    assert df["state_reason"].dtype == pl.Utf8


def test_the_epoch_table_carries_the_full_covariance(tmp_path, synth):
    rng = np.random.default_rng(3)
    a = rng.normal(size=(len(synth.epochs), 6, 6))
    synth.epochs.P = a @ np.swapaxes(a, -1, -2) + np.eye(6)  # SPD, every entry distinct
    path = tmp_path / "e.parquet"
    tables.write_epoch_table(synth, path)
    df = pl.read_parquet(path)
    names = [tables.covariance_column(i, j) for i in range(6) for j in range(i, 6)]
    assert len(names) == len(set(names)) == 21
    P = np.zeros_like(synth.epochs.P)
    for i in range(6):
        for j in range(i, 6):
            P[:, i, j] = P[:, j, i] = df[tables.covariance_column(i, j)].to_numpy()
    np.testing.assert_array_equal(P, synth.epochs.P)
    assert "cov_x_vy" in df.columns
    assert "cov_vy_x" not in df.columns


def test_the_epoch_table_metadata_names_units_layout_and_input(tmp_path, synth):
    path = tmp_path / "e.parquet"
    tables.write_epoch_table(synth, path)
    meta = pl.read_parquet_metadata(path)
    units = json.loads(meta[tables.EPOCH_TABLE_UNITS_KEY])
    assert set(units) >= set(pl.read_parquet_schema(path))  # a unit for every column
    assert units["var_x"] == "m^2"
    assert units["cov_x_vy"] == "m^2/s"
    assert units["var_vz"] == "m^2/s^2"
    assert units["pc_max"] == "1"
    assert meta[tables.EPOCH_TABLE_INPUT_KEY] == synth.input_sha256
    assert meta["rvops.epoch_utc"] == "2026-01-01T00:00:00.000Z"
    assert meta["rvops.central_body"] == "EARTH"


def test_the_documented_columns_are_the_table_columns(synth):
    # docs/recording-layout.md lists every column (covariance columns by their pattern).
    text = (Path(__file__).parents[2] / "docs" / "recording-layout.md").read_text()
    section = text.split("## Epoch table")[1].split("\n## ")[0]
    for column in tables.epoch_table(synth).columns:
        if column.startswith(("var_", "cov_")) or column.endswith("_hat"):
            continue
        assert f"`{column}`" in section, column
    assert "cov_x_y" in section
    assert "cov_vy_vz" in section
