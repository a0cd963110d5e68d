"""Filter consistency study: NEES of the analysis filters against the simulated truth, over seeds.

For each seed the scenario is simulated in memory and its pass re-estimated as ``rvops
analyze`` does (``replay.read.read_records`` -> ``replay.stages.estimate``, with the model's
filter and its acceleration-budget process noise); the estimation error against the truth
at every fix gives the NEES e^T P^-1 e (6 dof). Averaged over the seeds present at an epoch,
a consistent filter's NEES lies inside the 95 % chi2 band of that average on ~95 % of the
epochs (Bar-Shalom, Li & Kirubarajan 2001, sec. 5.4.2; ``estimation.consistency.epoch_band``).
A run's errors are correlated over many fixes (a filter with little process noise has a long
memory), so the epochs of a phase are far from independent samples; the phase's mean NEES
gets its standard error from the runs alone: the spread of each run's own mean over the phase
divided by sqrt(runs). A consistent filter's phase mean is 6 within a few of those errors.
Epochs where fewer than ``min_run_fraction`` of the seeds are still running (after the
captures of a capture-ending scenario) are left out of the fractions and counted.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rvops.estimation.consistency import EpochBand, epoch_band, nees
from rvops.replay.config import AnalysisConfig
from rvops.replay.options import ANALYSIS_MODELS, AnalysisOptions
from rvops.replay.read import read_records, truth_at
from rvops.replay.stages import estimate
from rvops.sim.scenario import Scenario
from rvops.sim.simulate import SimulatedRun, simulate

NEES_DOF = 6
TARGET_FRACTION = 0.90  # of the epochs inside the band (docs/filters.md, "Consistency")
MIN_RUN_FRACTION = 0.5


@dataclass(frozen=True)
class PassNees:
    """One pass re-estimated by one model: NEES at each fix, rejected and total fixes."""

    t_s: np.ndarray
    nees: np.ndarray
    rejected: int


@dataclass(frozen=True)
class PhaseStat:
    name: str
    t_start_s: float
    epochs: int  # counted epochs (enough runs present)
    mean_nees: float  # time average of the run-averaged NEES over those epochs
    fraction_inside: float  # of those epochs with the average inside its band
    # standard error of mean_nees from the spread of the runs' own means over the phase: the
    # runs are independent, a run's epochs are not (module doc)
    mean_nees_se: float = float("nan")


@dataclass
class NeesStudy:
    """The consistency of one model's filter on one scenario over ``seeds``."""

    scenario: str
    model: str
    seeds: tuple[int, ...]
    t_s: np.ndarray  # (N,) union of the fix epochs
    band: EpochBand
    counted: np.ndarray  # (N,) bool: at least min_run_fraction of the seeds present
    overall: PhaseStat
    phases: list[PhaseStat] = field(default_factory=list)
    rejected: int = 0
    fixes: int = 0

    @property
    def worst_fraction(self) -> float:
        """The smallest fraction of counted epochs inside the band: whole pass and phases."""
        return min(p.fraction_inside for p in (self.overall, *self.phases) if p.epochs)

    @property
    def passed(self) -> bool:
        """Every phase and the whole pass reach the target fraction inside the band."""
        return self.worst_fraction >= TARGET_FRACTION


def pass_nees(sim: SimulatedRun, model: str, config: AnalysisConfig) -> PassNees:
    """The NEES of ``model``'s re-estimate of a simulated pass at each of its fixes."""
    options = AnalysisOptions(model=model, config=config, quiet=True)
    pass_input = read_records(sim.metadata, sim.records, options)
    est = estimate(pass_input, options)
    error = est.x - truth_at(pass_input.telemetry, est.t_s)
    return PassNees(est.t_s, nees(error, est.P), int(np.count_nonzero(~est.accepted)))


def phase_starts(sim: SimulatedRun) -> list[tuple[str, float]]:
    """(name, start time) of the scenario's phases, from its phase events."""
    starts = [(e.data.get("name", e.text), e.t_s) for e in sim.events if e.kind == "phase"]
    return starts or [("pass", 0.0)]


def nees_study(
    scenario: Scenario,
    seeds,
    models=ANALYSIS_MODELS,
    config: AnalysisConfig | None = None,
    probability: float = 0.95,
    min_run_fraction: float = MIN_RUN_FRACTION,
) -> dict[str, NeesStudy]:
    """NeesStudy per analysis model (``simplified``: CW KF, ``hifi``: J2 UKF) over ``seeds``."""
    config = config or AnalysisConfig()
    seeds = tuple(int(s) for s in seeds)
    runs: dict[str, list[PassNees]] = {m: [] for m in models}
    phases: list[tuple[str, float]] = []
    for seed in seeds:
        sim = simulate(scenario, seed=seed)
        phases = phase_starts(sim)
        for m in models:
            runs[m].append(pass_nees(sim, m, config))
    return {
        m: summarize_runs(
            scenario.run.name, m, seeds, runs[m], phases, probability, min_run_fraction
        )
        for m in models
    }


def summarize_runs(name, model, seeds, runs, phases, probability, min_run_fraction) -> NeesStudy:
    """Align the runs' fix epochs, average, band and split by phase."""
    t = np.unique(np.concatenate([r.t_s for r in runs]))
    series = np.full((len(runs), t.size), np.nan)
    for i, r in enumerate(runs):
        series[i, np.searchsorted(t, r.t_s)] = r.nees
    band = epoch_band(series, NEES_DOF, probability)
    counted = band.runs >= min_run_fraction * len(runs)
    inside = band.inside
    starts = [s for _, s in phases] + [np.inf]
    stats = [
        _stat(phase, start, band.average, inside, series, counted & (t >= start) & (t < end))
        for (phase, start), end in zip(phases, starts[1:], strict=True)
    ]
    overall = _stat("all", float(t[0]), band.average, inside, series, counted)
    return NeesStudy(
        name,
        model,
        tuple(seeds),
        t,
        band,
        counted,
        overall,
        stats,
        rejected=sum(r.rejected for r in runs),
        fixes=sum(r.t_s.size for r in runs),
    )


def _stat(name, start, average, inside, series, mask) -> PhaseStat:
    n = int(np.count_nonzero(mask))
    if n == 0:
        return PhaseStat(name, float(start), 0, float("nan"), float("nan"))
    mean, fraction = float(np.mean(average[mask])), float(np.mean(inside[mask]))
    return PhaseStat(name, float(start), n, mean, fraction, run_mean_se(series[:, mask]))


def run_mean_se(series: np.ndarray) -> float:
    """Standard error of the mean NEES of ``series`` (runs, epochs; NaN where a run is absent)
    from the runs' own means: independent across runs, whatever the correlation in time."""
    present = ~np.isnan(series)
    has = present.any(axis=1)
    if np.count_nonzero(has) < 2:
        return float("nan")
    per_run = np.where(present, series, 0.0)[has].sum(axis=1) / present[has].sum(axis=1)
    return float(np.std(per_run, ddof=1) / np.sqrt(per_run.size))
