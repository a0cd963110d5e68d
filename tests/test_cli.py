"""The command line loads a command's module only when that command runs."""

from __future__ import annotations

import importlib
import inspect
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from rvops.cli import COMMANDS, app, command_help
from tests._support.cli import assert_one_line_error, run_cli

HEAVY = ("numpy", "scipy", "polars", "rerun", "mcap", "numba", "rvops.commands.analyze")


def _modules_after(argv: list[str]) -> set[str]:
    """The modules of an interpreter that ran ``rvops ARGV`` (in-process main, exit caught)."""
    code = (
        "import sys\nfrom rvops.cli import main\ntry:\n    main(sys.argv[1:])\n"
        "except SystemExit:\n    pass\nprint('MODULES', ' '.join(sorted(sys.modules)))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, *argv], capture_output=True, text=True, check=True
    ).stdout
    line = next(l for l in out.splitlines() if l.startswith("MODULES "))
    return set(line.split()[1:])


def test_version_and_help_import_nothing_heavy():
    for argv in (["--version"], ["--help"]):
        loaded = _modules_after(argv)
        assert not [m for m in HEAVY if m in loaded], argv


def test_help_lists_every_command_with_its_docstring():
    result = CliRunner().invoke(app, ["--help"], terminal_width=200)
    assert result.exit_code == 0
    shown = " ".join(result.output.replace("│", " ").split())
    for name in COMMANDS:
        doc = inspect.cleandoc(importlib.import_module(f"rvops.commands.{name}").main.__doc__)
        assert command_help(name) == doc  # read from the source, the same text
        first_paragraph = " ".join(doc.split("\n\n")[0].split())
        assert f"{name} {first_paragraph}" in shown, name


def test_a_command_still_parses_its_own_options():
    result = CliRunner().invoke(app, ["analyze", "--help"], terminal_width=200)
    assert result.exit_code == 0
    assert "--model" in result.output


def test_an_unknown_command_is_a_usage_error():
    result = CliRunner().invoke(app, ["nope"])
    assert result.exit_code == 2
    assert "No such command" in result.output


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["analyze", "--bogus", "x.mcap"], "No such option: --bogus (see 'rvops analyze --help')"),
        (["analyze"], "Missing argument 'input'. (see 'rvops analyze --help')"),
        (["nosuch"], "No such command 'nosuch'. (see 'rvops --help')"),
        (["simulate", "s.toml", "-o", "x.mcap", "--seed", "abc"], "'--seed': 'abc' is not a valid"),
    ],
)
def test_a_usage_error_is_one_line_and_exit_2(args, match):
    assert_one_line_error(run_cli(args), match, exit_code=2)


def test_no_arguments_prints_the_help_and_exits_2():
    run = run_cli([])
    assert run.code == 2
    assert "analyze" in run.out
    assert not run.err
