"""The rvops command line run in-process, as a user runs it, and the checks on its failures.

``run_cli(args)`` calls ``rvops.cli.main`` with stdout and stderr captured and returns the exit
code and both texts; ``run_cli_clean`` also checks what any run must pass (no traceback, no
warning). An exception that escapes the CLI (a traceback for the user) is not
caught: the test fails with it.
"""

from __future__ import annotations

import contextlib
import io
import warnings
from dataclasses import dataclass
from pathlib import Path

from rvops.cli import main as cli_main


@dataclass(frozen=True)
class CliRun:
    code: int
    out: str
    err: str

    @property
    def err_lines(self) -> list[str]:
        """The non-blank lines written to stderr."""
        return [line for line in self.err.splitlines() if line.strip()]


def run_cli(args: list[str]) -> CliRun:
    """``rvops ARGS`` in this process: (exit code, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            cli_main([str(a) for a in args])
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return CliRun(code, out.getvalue(), err.getvalue())


def run_cli_clean(args: list[str], context: str = "") -> CliRun:
    """``run_cli``, and the checks every run must pass whatever its input: an exit code of 0, 1
    or 2, no traceback, and no warning raised (numpy's overflow, an unclosed file...)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        run = run_cli(args)
    where = f"{context}: {run.err}" if context else run.err
    assert run.code in (0, 1, 2), where
    assert "Traceback" not in run.err, where
    assert [str(w.message) for w in caught] == [], where
    return run


def assert_one_line_error(run: CliRun, match: str, exit_code: int = 1) -> str:
    """Exactly one line on stderr, ``rvops: error: ...`` holding ``match``, and ``exit_code``."""
    assert run.code == exit_code, run.err
    assert "Traceback" not in run.err, run.err
    assert len(run.err_lines) == 1, run.err
    line = run.err_lines[0]
    assert line.startswith("rvops: error: "), line
    assert match in line, line
    return line


def files_in(folder: Path) -> list[str]:
    """Every file and folder under ``folder``, relative, sorted (hidden temporaries included)."""
    return sorted(str(p.relative_to(folder)) for p in Path(folder).rglob("*"))
