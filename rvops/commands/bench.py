"""``rvops bench``."""

from __future__ import annotations

import typer

from rvops.benchmarks import SUITES, format_seconds, run_suites


def main(
    only: list[str] = typer.Option(None, "--only", help=f"Suites to run: {', '.join(SUITES)}."),
    quick: bool = typer.Option(False, "--quick", help="Smaller sizes, fewer repeats."),
):
    """Run the performance benchmarks and print medians, targets and speed-up ratios."""
    rows = run_suites(only=only, quick=quick)
    w = max((len(f"{r.suite}/{r.name}") for r in rows), default=10)
    typer.echo(f"{'benchmark':<{w}}  {'median':>10}  {'n':>4}  {'target':<14}  note")
    for r in rows:
        typer.echo(
            f"{r.suite + '/' + r.name:<{w}}  {format_seconds(r.median_s):>10}  {r.repeats:>4}  "
            f"{r.target:<14}  {r.note}"
        )
