"""``rvops analyze``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from rvops.replay.analyze import analyze_file
from rvops.replay.config import load_config
from rvops.replay.options import ANALYSIS_MODELS, ESTIMATE_SOURCES, AnalysisOptions

# The command line, one alias per argument (typer reads them from the signature).
InputArg = Annotated[
    Path, typer.Argument(help="The pass to analyse (MCAP: rvops layout or ROS 2).")
]
OutputArg = Annotated[
    Path | None,
    typer.Option("-o", "--output", help="OUT.rrd (default: INPUT.rrd next to the input)."),
]
ModelArg = Annotated[
    str,
    typer.Option(
        "--model", help=f"{' | '.join(ANALYSIS_MODELS)}: CW + KF, or J2 + UKF + ROE prediction."
    ),
]
EstimatesArg = Annotated[
    str,
    typer.Option(
        "--estimates",
        help=f"{' | '.join(ESTIMATE_SOURCES)}: re-run the filter on the measurements, or assess "
        "/rvops/onboard_estimate.",
    ),
]
ConfigArg = Annotated[
    Path | None,
    typer.Option("--config", help="Analysis config TOML (docs/analysis-config.md)."),
]
TopicArg = Annotated[
    str | None,
    typer.Option(
        "--topic", help="ROS 2 measurement topic (PoseWithCovarianceStamped or PointStamped)."
    ),
]
FrameArg = Annotated[
    str | None,
    typer.Option(
        "--frame", help="ROS 2: the frame (RIC or LVLH) of frame ids rvops does not know."
    ),
]
ManeuverTopicArg = Annotated[
    str | None,
    typer.Option(
        "--maneuver-topic",
        help="ROS 2 topic of geometry_msgs/msg/Vector3Stamped delta-v (the bag's burns).",
    ),
]
ManeuversArg = Annotated[
    Path | None,
    typer.Option(
        "--maneuvers",
        help="TOML file of the burns of an input without them (docs/mcap-schema.md §7).",
    ),
]
ChiefOemArg = Annotated[
    Path | None,
    typer.Option(
        "--chief-oem",
        help="INPUT is the deputy's CCSDS OEM and this the chief's (inertial, with "
        "covariance): analyse their relative motion (docs/ccsds.md).",
    ),
]
RecoverArg = Annotated[
    bool,
    typer.Option("--recover", help="Analyse the readable part of a truncated or corrupt file."),
]
QuietArg = Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar, no summary line.")]


def main(
    input: InputArg,
    output: OutputArg = None,
    model: ModelArg = "simplified",
    estimates: EstimatesArg = "reprocess",
    config: ConfigArg = None,
    topic: TopicArg = None,
    frame: FrameArg = None,
    maneuver_topic: ManeuverTopicArg = None,
    maneuvers: ManeuversArg = None,
    chief_oem: ChiefOemArg = None,
    recover: RecoverArg = False,
    quiet: QuietArg = False,
):
    """Replay a pass: filter, one-rev-ahead collision prediction, safety states, total risk.

    Writes OUT.rrd (Rerun recording), OUT.epochs.parquet and OUT.summary.json together
    (docs/recording-layout.md). Exit codes: 0 ok (also for a risky pass), 1 bad input (the
    message names the file and record), 2 usage or configuration error. A pass whose
    navigation never became healthy is reported in one line on stderr.
    """
    options = AnalysisOptions(
        model=model,
        estimates=estimates,
        config=load_config(config),
        topic=topic,
        frame=frame,
        maneuver_topic=maneuver_topic,
        maneuvers=maneuvers,
        recover=recover,
        quiet=quiet,
    )
    analyzed = analyze_file(
        input, output, options, chief_oem=chief_oem, other_inputs=[config, chief_oem]
    )
    for line in analyzed.warning_lines():
        print(f"rvops: warning: {input}: {line}", file=sys.stderr)
    if not quiet:
        typer.echo(analyzed.report_line())
