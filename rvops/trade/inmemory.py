"""Simulate → analyse one case in memory (docs/architecture.md, "In-memory path for trade studies").

A thin adapter over the public functions of ``rvops.sim.simulate`` and
``rvops.replay.analyze``: the simulated records go straight to ``analyze_records`` (validated
there as the MCAP reader would validate them); nothing is written to disk.
"""

from __future__ import annotations

from typing import Any

from rvops.replay.analyze import analyze_records
from rvops.replay.config import AnalysisConfig
from rvops.replay.options import AnalysisOptions
from rvops.sim.scenario import Scenario
from rvops.sim.simulate import SimulatedRun, simulate

# Per-epoch extras of ``rvops analyze`` that no trade metric reads (each about as costly as the
# rest of the analysis): off in a trade unless its [analysis] table turns them on.
TRADE_ANALYSIS_DEFAULTS = {"horizon_nc": False, "model_disagreement": False}


def analysis_options(model: str, analysis: dict[str, Any]) -> AnalysisOptions:
    """AnalysisOptions for a trade: quiet, from the [analysis] table of the trade file over
    TRADE_ANALYSIS_DEFAULTS."""
    config = AnalysisConfig(**{**TRADE_ANALYSIS_DEFAULTS, **analysis})
    return AnalysisOptions(model=model, config=config, quiet=True)


def analyze_simulated(sim: SimulatedRun, options: AnalysisOptions):
    """AnalysisResult of a simulated pass (input name "<memory>", run id scenario-seedN)."""
    return analyze_records(sim.metadata, sim.records, options)


def simulate_and_analyze(scenario: Scenario, seed: int, options: AnalysisOptions):
    """(SimulatedRun, AnalysisResult) of one seed of one scenario, in memory."""
    sim = simulate(scenario, seed=seed)
    return sim, analyze_simulated(sim, options)
