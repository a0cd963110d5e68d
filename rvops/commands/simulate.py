"""``rvops simulate``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rvops.atomic import check_outputs
from rvops.progress import progress_bar
from rvops.sim.scenario import load_scenario
from rvops.sim.simulate import simulate, write_run

_STEPS = 1000  # progress bar resolution


def main(
    scenario: Annotated[Path, typer.Argument(help="Scenario TOML (docs/scenario-format.md).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="MCAP file to write.")],
    seed: int = typer.Option(None, "--seed", help="Seed (default: run.seed of the scenario)."),
    quiet: bool = typer.Option(False, "--quiet", "-q", help="No progress bar, no summary."),
):
    """Simulate a pass (truth, measurements, onboard filter, guidance, faults); write MCAP."""
    check_outputs([output], [scenario])
    parsed = load_scenario(scenario)
    if seed is not None:
        parsed = parsed.with_seed(seed)  # validated before any output
    with progress_bar(_STEPS, f"simulate {scenario.name}", quiet, unit="‰") as bar:

        def advance(fraction: float) -> None:
            bar.update(max(int(fraction * _STEPS) - bar.n, 0))

        result = simulate(parsed, progress=advance)
    write_run(result, output)
    if not quiet:
        captured = "none" if result.capture_time_s is None else f"{result.capture_time_s:.1f} s"
        fault = "none" if result.fault_time_s is None else f"{result.fault_time_s:.1f} s"
        typer.echo(
            f"{output}: {len(result.measurements)} measurements, {len(result.maneuvers)} burns, "
            f"end {result.end_time_s:.1f} s, capture {captured}, fault {fault}",
            err=True,
        )
