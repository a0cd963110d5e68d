"""Filter consistency: NEES of the CW KF (simplified) and J2 UKF (hifi) against the simulated
truth on every shipped scenario, over 20 seeds (``--quick`` skips it: its verdicts with fewer seeds
disagree with the 20-seed ones both ways, and 20 seeds cost ~250 CPU-s), re-estimated as ``rvops
analyze`` does with the default analysis config (rvops.trade.nees_study, docs/filters.md).

One row per scenario and filter: its value is the smallest fraction of epochs inside the
band over the whole pass and its phases, with the verdict PASS when that is at least 90 % of
the counted epochs (the run-averaged NEES inside its 95 % chi2 band), else OVER; the note
gives the mean NEES (ideal 6) and the fraction per phase; the times are the CPU and wall
seconds of the study (simulation and both filters, shared by the scenario's two rows).

``python -m benchmarks.consistency --plot docs/img/nees_msr_four_hops_straight_line.png``
(from the checkout root) writes the figure of docs/filters.md; ``--rows SCENARIO gauss_markov``
prints one scenario's rows with Gauss-Markov model compensation (docs/filters.md).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from benchmarks import BenchRow, full_run_only, progress, verdict
from rvops.replay.config import AnalysisConfig
from rvops.replay.options import ANALYSIS_MODELS
from rvops.sim.scenario import load_scenario
from rvops.trade.nees_study import TARGET_FRACTION, NeesStudy, nees_study

SCENARIOS = Path(__file__).resolve().parents[1] / "pipelines" / "scenarios"
SEEDS = tuple(range(20))
PLOT_SCENARIO = "msr_four_hops_straight_line"


def _note(s: NeesStudy) -> str:
    o = s.overall
    phases = ", ".join(
        f"{p.name} {p.mean_nees:.2f}±{p.mean_nees_se:.2f}/{100 * p.fraction_inside:.0f} %"
        for p in s.phases
        if p.epochs
    )
    left_out = s.t_s.size - o.epochs
    tail = f"; {left_out} epochs with < half the runs left out" if left_out else ""
    return (
        f"mean NEES {o.mean_nees:.2f}, {100 * o.fraction_inside:.0f} % in band over {o.epochs} "
        f"epochs (phase mean ± its standard error over the runs / in band: {phases}); {s.rejected} of {s.fixes} fixes rejected{tail}"
    )


def studies(name: str, seeds, config: AnalysisConfig | None = None) -> dict[str, NeesStudy]:
    return nees_study(load_scenario(SCENARIOS / f"{name}.toml"), seeds, config=config)


def run(quick: bool) -> list[BenchRow]:
    seeds = SEEDS
    target = f">= {100 * TARGET_FRACTION:.0f} % in band"
    if quick:
        return [
            full_run_only("consistency", f"{path.stem}/{model}", target)
            for path in sorted(SCENARIOS.glob("*.toml"))
            for model in ANALYSIS_MODELS
        ]
    rows = []
    for path in sorted(SCENARIOS.glob("*.toml")):
        progress(f"consistency {path.stem}, {len(seeds)} seeds")
        c0, w0 = time.process_time(), time.perf_counter()
        result = studies(path.stem, seeds)
        cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        for model, s in result.items():
            worst = s.worst_fraction
            rows.append(
                BenchRow(
                    "consistency",
                    f"{path.stem}/{model}",
                    cpu,
                    wall,
                    len(seeds),
                    target,
                    verdict(worst, TARGET_FRACTION, at_least=True),
                    _note(s),
                    value=100.0 * worst,
                    unit=" %",
                )
            )
    return rows


USAGE = (
    "usage: python -m benchmarks.consistency --plot OUT.png\n"
    "       python -m benchmarks.consistency --rows SCENARIO [white|gauss_markov] [FIRST LAST]"
)


def rows_arguments(args: list[str]) -> tuple[str, str, tuple[int, ...]] | None:
    """SCENARIO [COMPENSATION] [FIRST LAST] -> (scenario, compensation, seeds), else None."""
    if not args:
        return None
    name, rest = args[0], args[1:]
    compensation = rest.pop(0) if rest and not rest[0].isdigit() else "white"
    if not rest:
        return name, compensation, SEEDS
    if len(rest) == 2 and all(a.isdigit() for a in rest) and int(rest[0]) < int(rest[1]):
        return name, compensation, tuple(range(int(rest[0]), int(rest[1])))
    return None


def main(argv: list[str]) -> None:
    """``--plot OUT.png``: the figure of docs/filters.md; ``--rows SCENARIO [COMPENSATION]
    [FIRST LAST]``: one scenario's two rows over seeds FIRST..LAST-1 (0-19) with the given
    ``[filter] model_compensation`` (white)."""
    if len(argv) == 2 and argv[0] == "--plot":
        from rvops.report.nees_plot import write_nees_figure

        result = studies(PLOT_SCENARIO, SEEDS)
        write_nees_figure(list(result.values()), argv[1])
    elif argv[:1] == ["--rows"] and (rows := rows_arguments(argv[1:])) is not None:
        name, compensation, seeds = rows
        result = studies(name, seeds, AnalysisConfig(model_compensation=compensation))
    else:
        raise SystemExit(USAGE)
    for s in result.values():
        print(f"{s.model}: {verdict(s.worst_fraction, TARGET_FRACTION, at_least=True)}, {_note(s)}")


if __name__ == "__main__":
    main(sys.argv[1:])
