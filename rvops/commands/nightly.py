"""``rvops nightly``."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from rvops.extras import require_extra


def main(
    config: Annotated[Path, typer.Argument(help="Nightly batch TOML (docs/nightly.md).")],
    date: Annotated[
        str | None,
        typer.Option(
            "--date", help="Batch date YYYY-MM-DD (default: the config's date, else today UTC)."
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option("--force", help="Re-analyse every file, even those already done.")
    ] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress bar.")] = False,
):
    """Idempotent batch: analyse the new passes (in parallel), append them to the history
    table, build the night's report (docs/nightly.md).

    A pass is analysed once per (file content, analysis settings): re-running is a no-op,
    changing an analysis setting re-analyses.

    Exit codes: 0 every file analysed, 1 a file failed or another batch holds the lock,
    2 configuration error. Collision risk is in the report, not in the exit code.
    """
    require_extra("report", "rvops nightly")
    from rvops.nightly.batch import run_nightly
    from rvops.nightly.config import load_nightly_config

    cfg = load_nightly_config(config, date)
    result = run_nightly(cfg, quiet=quiet, force=force)
    for f in result.failures:
        print(f"rvops: failed: {f['error']}", file=sys.stderr)
    typer.echo(
        f"nightly {result.date}: {result.found} file(s), {len(result.analysed)} analysed, "
        f"{len(result.already_done)} already done, {len(result.failures)} failed; "
        f"report {result.report}",
        err=True,
    )
    raise typer.Exit(result.exit_code)
