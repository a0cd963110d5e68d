"""rvops bench loads the checkout's benchmarks/ (not installed with the package)."""

from __future__ import annotations

import importlib

import pytest

from rvops.cli import main as cli_main
from rvops.commands.bench import load_benchmarks
from rvops.errors import ConfigError


def test_every_suite_of_the_checkout_imports():
    bench = load_benchmarks()
    assert bench.SUITES
    for suite in bench.SUITES:
        assert callable(importlib.import_module(f"benchmarks.{suite}").run), suite


def test_outside_a_checkout_it_says_so(tmp_path):
    with pytest.raises(ConfigError, match=r"needs the benchmarks/ folder of a source checkout"):
        load_benchmarks(tmp_path)


def test_unknown_suite_is_a_usage_error_listing_the_suites(capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(["bench", "--only", "nope"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "unknown benchmark suite nope (suites: startup, probability," in err
    assert len(err.strip().splitlines()) == 1
