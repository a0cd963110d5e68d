"""``rvops trade``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from rvops.atomic import check_outputs
from rvops.extras import require_extra


def main(
    trade: Annotated[Path, typer.Argument(help="Trade TOML (docs/trade.md).")],
    output: Annotated[
        Path, typer.Option("-o", "--output", help="OUT.parquet (OUT.points.parquet beside it).")
    ],
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="Existing Dask scheduler tcp://host:port (default: a "
            "LocalCluster with one single-threaded worker process per core).",
        ),
    ] = None,
    workers: Annotated[
        int | None, typer.Option("--workers", help="LocalCluster worker processes.", min=1)
    ] = None,
    batch_size: Annotated[
        int | None, typer.Option("--batch-size", help="Tasks per Dask task (default: auto).", min=1)
    ] = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Keep the finished tasks of an interrupted sweep.")
    ] = False,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Discard the parts of an unfinished sweep.")
    ] = False,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Folder for PNG plots of the swept metrics.")
    ] = None,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="No progress bar, no summary.")
    ] = False,
):
    """Parameter sweep / fault Monte Carlo on Dask: simulate + analyse every (point, seed).

    Writes OUT.parquet (one row per task; failed tasks are rows with status = failed and the
    error text), OUT.points.parquet (mean/median/std/min/max over seeds per point) and, for
    trade.mode = "fault_validation", OUT.validation.parquet. Finished batches stream to
    OUT.parts/ so --resume continues an interrupted sweep. Exit codes: 0 ok (also when some
    tasks failed: a warning line counts them, their rows hold the errors), 1 every task
    failed, 2 configuration error.
    """
    require_extra("trade", "rvops trade")
    from rvops.trade.runner import run_trade_study, trade_outputs
    from rvops.trade.spec import load_trade

    spec = load_trade(trade)
    check_outputs(trade_outputs(output), [trade, spec.base_path])
    study = run_trade_study(
        spec,
        output,
        plot,
        source=trade,
        scheduler=scheduler,
        n_workers=workers,
        resume=resume,
        overwrite=overwrite,
        batch_size=batch_size,
        quiet=quiet,
    )
    if study.failure_warning:
        print(f"rvops: warning: {study.failure_warning}", file=sys.stderr)
    if not quiet:
        if study.validation_report is not None:
            typer.echo(study.validation_report, err=True)
        typer.echo(study.report_line(), err=True)
