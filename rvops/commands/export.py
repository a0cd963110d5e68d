"""``rvops export``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def main(
    run: Annotated[
        Path,
        typer.Argument(
            help="An analysed pass (OUT.rrd, OUT.summary.json or OUT.epochs.parquet), or an "
            "MCAP to analyse first."
        ),
    ],
    output: Annotated[
        Path | None,
        typer.Option("-o", "--output", help="Folder for the messages (default: beside RUN)."),
    ] = None,
):
    """CCSDS messages of a pass: NAME.oem (the estimated relative trajectory with covariance)
    and NAME.episodeK.cdm (one conjunction data message per WARNING/ABORT episode).
    docs/ccsds.md."""
    from rvops.replay.export import export_run

    typer.echo(export_run(run, output).report_line())
