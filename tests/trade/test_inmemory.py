"""A trade task analyses its simulated pass in memory (``analyze_records``, no MCAP written)
and its row is what ``rvops analyze`` gives on the same pass written to a file.

Case: Goggin case 1 (msr_ballistic, Exhibits 4-6) shrunk to a tiny pass, analysed with the
high-fidelity model (J2 unscented filter + ROE prediction + unscented re-evaluation).
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from rvops.replay.analyze import analyze_run
from rvops.replay.tables import summary
from rvops.sim.simulate import simulate, write_run
from rvops.telemetry.mcap_io import RunWriter
from rvops.trade.inmemory import analysis_options
from rvops.trade.spec import build_scenario, trade_from_dict
from rvops.trade.task import STATUS_OK, make_tasks, run_task

SCENARIOS = Path(__file__).parents[2] / "pipelines" / "scenarios"
SEED = 3
# Same process, same arithmetic on the same records: equal to rounding (in fact bit-equal).
SAME_RTOL = 1e-12
METRICS = ["total_collision_probability", "breger_eq21_exact", "peak_pc", "epochs"]


def _spec(model: str):
    return trade_from_dict(
        {
            "trade": {"name": "inmemory_hifi", "base": str(SCENARIOS / "msr_ballistic.toml"),
                      "seeds": [SEED], "metrics": METRICS},
            # 0.05-rev hold and a fix every 100 s: ~40 epochs, the hop still on the target
            "set": {"phase.hold.duration_revs": 0.05, "sensor.rate_hz": 0.01},
            "analysis": {"model": model, "grid_points": 60, "warning_threshold": 0.99},
        },
        source="inmemory_hifi.toml",
    )  # fmt: skip


@pytest.fixture
def no_mcap_writing(monkeypatch):
    """Any attempt to write an MCAP (the old temporary-file path) fails the test."""

    def refuse(self):
        raise AssertionError(f"a trade task wrote an MCAP: {self.path}")

    monkeypatch.setattr(RunWriter, "__enter__", refuse)


def _file_summary(spec, tmp_path, model: str) -> dict:
    sim = simulate(build_scenario(spec, {}), seed=SEED)
    path = tmp_path / f"run-{model}.mcap"
    write_run(sim, path)
    return summary(analyze_run(path, analysis_options(model, spec.analysis)))


def test_hifi_trade_row_equals_the_file_analysis(tmp_path, monkeypatch, no_mcap_writing):
    spec = _spec("hifi")
    assert spec.analysis_model == "hifi"
    (task,) = make_tasks(spec)
    row = run_task(spec, task)
    assert row["status"] == STATUS_OK, row["error"]
    total = row["total_collision_probability"]
    assert math.isfinite(total)
    assert 0.0 < total < 1.0
    monkeypatch.undo()  # the file oracle needs the writer
    hifi = _file_summary(spec, tmp_path, "hifi")
    assert row["epochs"] == hifi["epochs"]
    for m in ("total_collision_probability", "peak_pc"):
        assert row[m] == pytest.approx(hifi[m], rel=SAME_RTOL, abs=0.0), m
    assert row["breger_eq21_exact"] == pytest.approx(
        hifi["total_collision_probability_formulas"]["breger_eq21_exact"], rel=SAME_RTOL
    )
    # The row really is the high-fidelity analysis: the simplified one differs.
    simplified = _file_summary(spec, tmp_path, "simplified")
    assert simplified["total_collision_probability"] != pytest.approx(total, rel=1e-6)
