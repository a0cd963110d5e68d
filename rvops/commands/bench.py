"""``rvops bench``."""

from __future__ import annotations

from typing import Annotated

import typer

from rvops.benchmarks import SUITES, format_seconds, run_suites

_SUITES_HELP = f"Suites to run (repeatable): {', '.join(SUITES)}."


def main(
    only: Annotated[list[str] | None, typer.Option("--only", help=_SUITES_HELP)] = None,
    quick: Annotated[bool, typer.Option("--quick", help="Smaller sizes, fewer repeats.")] = False,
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
