"""``rvops report``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from rvops.extras import require_extra


def main(
    directory: Annotated[
        Path, typer.Argument(help="Folder of analysed runs (NAME.summary.json …).")
    ],
    output: Annotated[Path, typer.Option("-o", "--output", help="REPORT.html to write.")],
    history: Annotated[
        Path | None,
        typer.Option(
            "--history", help="History parquet (default: history.parquet in DIR or its parent)."
        ),
    ] = None,
    date: Annotated[
        str | None, typer.Option("--date", help="Date in the header (default: DIR's name).")
    ] = None,
    screenshots: Annotated[
        bool,
        typer.Option(
            "--screenshots", help="Render missing Rerun viewer screenshots (seconds each)."
        ),
    ] = False,
):
    """One self-contained HTML report over every analysed run in DIR (riskiest first), plus a
    JSON sidecar REPORT.json with the numbers it shows."""
    require_extra("report", "rvops report")
    from rvops.report.build import build_report

    data = build_report(directory, output, history=history, date=date, screenshots=screenshots)
    from rvops.report.format import fmt_probability

    h = data["header"]
    worst = h["worst_total_collision_probability"]
    worst_text = (
        "n/a (no pass)" if worst is None else f"{fmt_probability(worst)} ({h['worst_run']})"
    )
    typer.echo(
        f"{output}: {h['passes']} pass(es), {h['failures']} failure(s), "
        f"worst total collision probability {worst_text}",
        err=True,
    )
