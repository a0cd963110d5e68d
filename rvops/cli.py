"""The ``rvops`` command line: parses arguments, calls library functions, prints.

Each command lives in ``rvops/commands/<name>.py`` as a typer-annotated ``main``; this module
only registers them and turns rvops errors into one line on stderr and an exit code. A
command's module (and what it imports: numpy, scipy, rerun, polars ...) is imported only when
that command runs: ``rvops --help`` lists every command with the first line of its ``main``
docstring read from the source, and ``rvops --version`` imports nothing of the library.
"""

from __future__ import annotations

import ast
import importlib
import importlib.util
import os
import signal
import sys

import typer
from typer.core import TyperCommand, TyperGroup

from rvops import __version__
from rvops.errors import RvopsError

# The click that typer runs on (typer vendors its own copy): its exception classes.
_click = sys.modules[typer.BadParameter.__module__]
_NoArgsIsHelp = getattr(_click, "NoArgsIsHelpError", ())

COMMANDS = (
    "simulate", "analyze", "view", "export", "conjunction", "report", "nightly", "trade", "plan",
    "bench",
)  # fmt: skip


def _module_name(name: str) -> str:
    return f"rvops.commands.{name}"


def command_help(name: str) -> str | None:
    """The docstring of ``rvops/commands/<name>.py:main`` without importing the module (None if
    the module does not exist)."""
    spec = importlib.util.find_spec(_module_name(name))
    if spec is None or spec.origin is None:
        return None
    with open(spec.origin, encoding="utf-8") as f:
        tree = ast.parse(f.read(), spec.origin)
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and node.name == "main":
            return ast.get_docstring(node)
    return None


def load_command(name: str) -> typer.core.click.Command:
    """The click command of ``rvops <name>`` (imports its module)."""
    module = importlib.import_module(_module_name(name))
    single = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    single.command(name, help=module.main.__doc__)(module.main)
    return typer.main.get_command(single)


class LazyCommands(TyperGroup):
    """The command group: help texts from the sources, a command's module imported only when
    it is resolved to run (or to print its own --help)."""

    def list_commands(self, ctx) -> list[str]:
        return [name for name in COMMANDS if importlib.util.find_spec(_module_name(name))]

    def get_command(self, ctx, cmd_name: str):
        # Listing (the root --help): a stand-in carrying the help text; resolve_command loads.
        if cmd_name not in COMMANDS:
            return None
        text = command_help(cmd_name)
        return None if text is None else TyperCommand(cmd_name, help=text)

    def resolve_command(self, ctx, args):
        name, cmd, rest = super().resolve_command(ctx, args)
        return name, (load_command(name) if cmd is not None else cmd), rest


app = typer.Typer(
    name="rvops",
    cls=LazyCommands,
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


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _usage_error(exc: Exception) -> str:
    """A usage error as one line: what is wrong and where the help is."""
    ctx = getattr(exc, "ctx", None)
    command = ctx.command_path if ctx is not None else "rvops"
    return f"{_one_line(exc.format_message())} (see '{command} --help')"


class Terminated(BaseException):
    """SIGTERM, raised in the main thread so that every ``with`` unwinds: the temporaries of
    unfinished outputs are removed and nothing half-written stays. Not an Exception, so that
    no ``except Exception`` swallows it."""


INTERRUPTED = 130  # 128 + SIGINT


def _terminate(signum, frame) -> None:
    raise Terminated


def main(argv: list[str] | None = None) -> None:
    os.environ.setdefault("RERUN_ANALYTICS", "off")
    signal.signal(signal.SIGTERM, _terminate)
    try:
        # standalone_mode=False: click raises instead of printing its boxed usage message, so
        # every failure below ends as one line on stderr.
        code = app(args=argv, prog_name="rvops", standalone_mode=False)
    except RvopsError as exc:
        print(f"rvops: error: {_one_line(exc)}", file=sys.stderr)
        sys.exit(exc.exit_code)
    except _NoArgsIsHelp as exc:
        typer.echo(exc.ctx.get_help())
        sys.exit(2)
    except _click.UsageError as exc:
        print(f"rvops: error: {_usage_error(exc)}", file=sys.stderr)
        sys.exit(2)
    except _click.ClickException as exc:
        print(f"rvops: error: {_one_line(exc.format_message())}", file=sys.stderr)
        sys.exit(exc.exit_code)
    except Terminated:
        print("rvops: terminated (SIGTERM); nothing half-written is left", file=sys.stderr)
        sys.exit(128 + signal.SIGTERM)
    except (KeyboardInterrupt, typer.Abort):
        code = INTERRUPTED
    if code == INTERRUPTED:  # typer turns Ctrl-C into this exit code
        print("rvops: interrupted", file=sys.stderr)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
