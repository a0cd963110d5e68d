"""The ``rvops`` command line: parses arguments, calls library functions, prints.

Each command lives in ``rvops/commands/<name>.py`` as a typer-annotated ``main``; this module
only registers them and turns rvops errors into one line on stderr and an exit code.
"""

from __future__ import annotations

import importlib
import os
import sys

import typer

from rvops import __version__
from rvops.errors import RvopsError

COMMANDS = (
    "simulate", "analyze", "view", "export", "conjunction", "report", "nightly", "trade", "plan",
    "bench",
)  # fmt: skip

app = typer.Typer(
    name="rvops",
    help="Rendezvous collision-risk replay and analysis (exit codes: 0 ok, 1 bad input, 2 usage).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _version(value: bool):
    if value:
        typer.echo(f"rvops {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(False, "--version", callback=_version, is_eager=True),
):
    """Rendezvous collision-risk replay and analysis."""


def _register() -> None:
    for name in COMMANDS:
        module_name = f"rvops.commands.{name}"
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                continue
            raise
        app.command(name, help=module.main.__doc__)(module.main)


_register()


def main(argv: list[str] | None = None) -> None:
    os.environ.setdefault("RERUN_ANALYTICS", "off")
    try:
        app(args=argv, standalone_mode=True)
    except RvopsError as exc:
        message = " ".join(str(exc).split())
        print(f"rvops: error: {message}", file=sys.stderr)
        sys.exit(exc.exit_code)
    except KeyboardInterrupt:
        print("rvops: interrupted", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
