"""``rvops conjunction``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def main(
    cdm: Annotated[Path, typer.Argument(help="A CCSDS Conjunction Data Message (KVN or XML).")],
    hbr_m: Annotated[
        float | None,
        typer.Option(
            "--hbr-m", help="Combined hard-body radius, m (default: the CDM's 'HBR =' comment)."
        ),
    ] = None,
    window_s: Annotated[
        float | None,
        typer.Option(
            "--window-s", help="Assess TCA +- this many seconds (default: half the shorter period)."
        ),
    ] = None,
    mc_samples: Annotated[
        int, typer.Option("--mc-samples", help="Monte Carlo samples of the horizon check (0: off).")
    ] = 10_000,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the Monte Carlo.")] = 0,
    json_out: Annotated[
        bool, typer.Option("--json", help="Print JSON instead of the table.")
    ] = False,
):
    """Collision probability of a conjunction, every way: the 2D short-term Pc (Foster) with
    CARA's usage-violation checks, the instantaneous 3D maximum, and the horizon Pc (Hall's
    expected entries and a Monte Carlo), with which one to trust and why. docs/conjunction.md."""
    from rvops.replay.conjunction import as_json, assess_cdm, table

    result = assess_cdm(cdm, hbr_m, window_s, mc_samples, seed)
    typer.echo(as_json(result) if json_out else table(result))
