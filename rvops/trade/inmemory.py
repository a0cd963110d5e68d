"""Simulate → analyse one case in memory (docs/architecture.md, "In-memory path for trade studies").

A thin adapter over the public functions of ``rvops.sim.simulate`` and
``rvops.replay.analyze``: it uses ``analyze_records(metadata, records, options)`` when the
replay module provides it; until then it writes the simulated pass to a temporary MCAP
(in RAM under /dev/shm when available) and calls ``analyze_run`` on it, then deletes it.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from rvops.replay import analyze as _analyze
from rvops.replay.analyze import AnalysisOptions
from rvops.replay.config import AnalysisConfig
from rvops.sim.scenario import Scenario
from rvops.sim.simulate import SimulatedRun, simulate, write_run

_RAM_DIR = Path("/dev/shm")


def analysis_options(model: str, analysis: dict[str, Any]) -> AnalysisOptions:
    """AnalysisOptions for a trade: quiet, from the [analysis] table of the trade file."""
    return AnalysisOptions(model=model, config=AnalysisConfig(**analysis), quiet=True)


def analyze_simulated(sim: SimulatedRun, options: AnalysisOptions):
    """AnalysisResult of a simulated pass, without leaving any file behind."""
    analyze_records = getattr(_analyze, "analyze_records", None)
    if analyze_records is not None:
        return analyze_records(sim.metadata, sim.records, options)
    folder = _RAM_DIR if _RAM_DIR.is_dir() else None
    with tempfile.TemporaryDirectory(prefix="rvops-trade-", dir=folder) as tmp:
        path = Path(tmp) / f"{sim.scenario.run.name}-seed{sim.seed}.mcap"
        write_run(sim, path)
        return _analyze.analyze_run(path, options)


def summary_of(result) -> dict[str, Any]:
    """The run.summary.json dict of an AnalysisResult (``result.summary`` once it exists)."""
    summary = getattr(result, "summary", None)
    if isinstance(summary, dict):
        return summary
    from rvops.replay.tables import summary as make_summary

    return make_summary(result)


def simulate_and_analyze(scn: Scenario, seed: int, options: AnalysisOptions):
    """(SimulatedRun, AnalysisResult) of one seed of one scenario, in memory."""
    sim = simulate(scn, seed=seed)
    return sim, analyze_simulated(sim, options)
