"""Trade tables (aggregates, dedupe, parquet metadata), the Clopper-Pearson interval and the
plots, on synthetic rows (no simulation)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest
from scipy.stats import binom

from rvops.trade.plots import (
    COLORBAR_FROM,
    colour_parameter,
    line_style,
    minimum_point,
    plot_trade,
    spans_decades,
)
from rvops.trade.spec import trade_from_dict
from rvops.trade.table import (
    dedupe_tasks,
    point_aggregates,
    read_fingerprint,
    rows_to_frame,
    write_parquet,
)
from rvops.trade.task import make_tasks
from rvops.trade.validation import clopper_pearson, compare, validation_table

DATA = Path(__file__).parent / "data"
HOLD = Path(__file__).resolve().parents[2] / "pipelines" / "scenarios" / "small" / "vbar_hold.toml"
CP_TAIL_REL = 1e-6  # the CP bounds solve a binomial tail equation; scipy's beta ppf to ~1e-10
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _spec():
    return trade_from_dict(
        {"trade": {"base": str(HOLD), "seeds": 4, "metrics": ["peak_pc", "epochs"]},
         "sweep": {"sensor.sigma_m": [0.1, 0.2], "safety.p_fault_per_maneuver": [1e-4, 1e-3]}},
        source="t.toml",
    )  # fmt: skip


def _rows(spec, rng):
    tasks = make_tasks(spec)
    rows = [
        {"task_id": t.task_id, "point_id": t.point_id, "point_index": t.point_index, "seed": t.seed,
         "status": "ok", "error": None, "elapsed_s": 1.0,
         "peak_pc": float(rng.random()), "epochs": 13}
        for t in tasks
    ]  # fmt: skip
    return rows, [t.point for t in tasks]


def test_point_aggregates_match_numpy():
    spec = _spec()
    rows, points = _rows(spec, np.random.default_rng(0))
    rows[1] |= {"status": "failed", "error": "boom", "peak_pc": None}
    frame = rows_to_frame(spec, rows, points)
    agg = point_aggregates(spec, frame)
    assert agg.height == 4
    for p in agg.iter_rows(named=True):
        v = np.array([r["peak_pc"] for r in rows if r["point_index"] == p["point_index"]
                      and r["status"] == "ok"], dtype=float)  # fmt: skip
        assert p["n_ok"] == v.size
        assert p["peak_pc_mean"] == pytest.approx(v.mean(), rel=1e-12)
        assert p["peak_pc_median"] == pytest.approx(np.median(v), rel=1e-12)
        assert p["peak_pc_std"] == pytest.approx(v.std(ddof=1), rel=1e-12)
        assert p["peak_pc_min"] == v.min()
        assert p["peak_pc_max"] == v.max()
    assert agg.filter(pl.col("point_index") == 0)["n_failed"].item() == 1


def test_dedupe_keeps_one_row_per_task_preferring_success(tmp_path):
    spec = _spec()
    rows, points = _rows(spec, np.random.default_rng(1))
    failed = dict(rows[0], status="failed", error="worker died", peak_pc=None)
    later = dict(rows[2], peak_pc=0.123)  # a re-run of task 2 written later
    frame = rows_to_frame(
        spec, [rows[0], failed, *rows[1:], later], [points[0], *points, points[2]]
    )
    out = dedupe_tasks(frame)
    assert out.height == len(rows)
    assert out["task_id"].n_unique() == len(rows)
    assert out.filter(pl.col("task_id") == rows[0]["task_id"])["status"].item() == "ok"
    assert out.filter(pl.col("task_id") == rows[2]["task_id"])["peak_pc"].item() == 0.123
    path = tmp_path / "t.parquet"
    write_parquet(out, path, "abc123")
    assert read_fingerprint(path) == "abc123"
    assert pl.read_parquet(path).equals(out)


def test_clopper_pearson_closed_forms_and_tail_equations():
    # k = 0: upper bound 1 - (a/2)^(1/n); k = n: lower bound (a/2)^(1/n).
    lo, hi = clopper_pearson(0, 10)
    assert lo == 0.0
    assert hi == pytest.approx(1 - 0.025 ** (1 / 10), rel=1e-12)
    lo, hi = clopper_pearson(10, 10)
    assert lo == pytest.approx(0.025 ** (1 / 10), rel=1e-12)
    assert hi == 1.0
    # General k: the bounds solve P(X >= k | lo) = a/2 and P(X <= k | hi) = a/2 (binomial).
    k, n = 7, 23
    lo, hi = clopper_pearson(k, n)
    assert binom.sf(k - 1, n, lo) == pytest.approx(0.025, rel=CP_TAIL_REL)
    assert binom.cdf(k, n, hi) == pytest.approx(0.025, rel=CP_TAIL_REL)


def test_compare_verdicts():
    hit = np.array([True] * 30 + [False] * 70)
    assert compare(hit, np.full(100, 0.3)).verdict == "consistent"
    assert compare(hit, np.full(100, 0.05)).verdict == "understates"
    assert compare(hit, np.full(100, 0.8)).verdict == "overstates"


def test_validation_table_bins_partition_the_runs():
    rng = np.random.default_rng(2)
    pc = rng.random(200)
    frame = pl.DataFrame({"status": ["ok"] * 200, "pc_at_fault": pc,
                          "collided": (rng.random(200) < pc).astype(float),
                          "p_fault_in_window": np.full(200, 0.05)})  # fmt: skip
    table = validation_table(frame)
    bins = table.filter(pl.col("pc_bin") != "all")
    assert bins["runs"].sum() == 200
    overall = table.filter(pl.col("pc_bin") == "all").row(0, named=True)
    assert overall["predicted_total"] == pytest.approx(0.05 * pc.mean(), rel=1e-12)
    assert overall["verdict"] == "consistent"  # collisions drawn with probability pc


def test_plots_one_png_per_metric_and_swept_parameter(tmp_path):
    spec = _spec()
    rows, points = _rows(spec, np.random.default_rng(3))
    agg = point_aggregates(spec, rows_to_frame(spec, rows, points))
    paths = plot_trade(spec, agg, None, tmp_path)
    assert [p.name for p in paths] == [
        f"t_{m}_vs_{k}.png"
        for m in spec.metrics
        for k in ("sensor.sigma_m", "safety.p_fault_per_maneuver")
    ]
    for p in paths:
        assert p.read_bytes()[:8] == PNG_MAGIC
        assert p.stat().st_size > 10_000  # axes, two series, labels
    x, y = minimum_point(agg, "sensor.sigma_m", "peak_pc")
    assert y == agg["peak_pc_mean"].min()


def test_a_decade_or_more_is_a_log_axis_and_lines_never_share_a_style():
    assert spans_decades(np.array([1e-4, 1e-3]))
    assert not spans_decades(np.array([1e-4, 9e-4]))
    assert not spans_decades(np.array([0.0, 1.0, 100.0]))  # a zero cannot go on a log axis
    styles = {tuple(line_style(i).values()) for i in range(30)}
    assert len(styles) == 30


def test_many_lines_of_a_numeric_parameter_get_a_colour_bar_not_a_legend(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    spec = _spec()
    rows, points = _rows(spec, np.random.default_rng(3))
    agg = point_aggregates(spec, rows_to_frame(spec, rows, points))
    key, other = "safety.p_fault_per_maneuver", "sensor.sigma_m"
    n_lines = agg[other].n_unique()
    assert colour_parameter(spec, agg, key, n_lines) is None  # few lines: a legend
    assert colour_parameter(spec, agg, key, COLORBAR_FROM) == other
