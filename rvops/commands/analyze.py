"""``rvops analyze``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from rvops.replay.analyze import ESTIMATES, MODELS, AnalysisOptions, analyze_run, write_outputs
from rvops.replay.config import load_config


def main(
    input: Annotated[
        Path, typer.Argument(help="The pass to analyse (MCAP: rvops layout or ROS 2).")
    ],
    output: Annotated[
        Path | None,
        typer.Option("-o", "--output", help="OUT.rrd (default: INPUT.rrd next to the input)."),
    ] = None,
    model: Annotated[
        str,
        typer.Option(
            "--model", help=f"{' | '.join(MODELS)}: CW + KF, or J2 + UKF + ROE prediction."
        ),
    ] = "simplified",
    estimates: Annotated[
        str,
        typer.Option(
            "--estimates",
            help=f"{' | '.join(ESTIMATES)}: re-run the filter on the measurements, or assess "
            "/rvops/onboard_estimate.",
        ),
    ] = "reprocess",
    config: Annotated[
        Path | None,
        typer.Option("--config", help="Analysis config TOML (docs/analysis-config.md)."),
    ] = None,
    topic: Annotated[
        str | None,
        typer.Option(
            "--topic", help="ROS 2 measurement topic (PoseWithCovarianceStamped or PointStamped)."
        ),
    ] = None,
    frame: Annotated[
        str | None,
        typer.Option("--frame", help="ROS 2 frame override: RIC or LVLH (else header.frame_id)."),
    ] = None,
    recover: Annotated[
        bool,
        typer.Option("--recover", help="Analyse the readable part of a truncated or corrupt file."),
    ] = False,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="No progress bar, no summary line.")
    ] = False,
):
    """Replay a pass: filter, one-rev-ahead collision prediction, safety states, total risk.

    Writes OUT.rrd (Rerun recording), OUT.epochs.parquet and OUT.summary.json together
    (docs/recording-layout.md). Exit codes: 0 ok, 1 bad input (the message names the file
    and record), 2 usage or configuration error.
    """
    options = AnalysisOptions(
        model=model,
        estimates=estimates,
        config=load_config(config),
        topic=topic,
        frame=frame,
        recover=recover,
        quiet=quiet,
    )
    result = analyze_run(input, options)
    rrd, parquet, summary = write_outputs(result, output or input.with_suffix(".rrd"))
    if result.recovered:
        print(f"rvops: warning: {input}: {result.recovered}", file=sys.stderr)
    if not quiet:
        e = result.epochs
        final = e.state[-1] if len(e) else "-"
        peak = float(e.pc_max.max()) if len(e) else 0.0
        typer.echo(
            f"{input}: {len(e)} epochs, final state {final}, peak Pc {peak:.3g}, total collision "
            f"probability {result.totals['goggin_eq12']:.3g} (P_F {result.p_fault_per_observation:g} "
            f"per observation); wrote {rrd}, {parquet.name}, {summary.name}"
        )
