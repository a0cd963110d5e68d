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
    assert "unknown benchmark suite nope (suites: machine, startup, probability," in err
    assert len(err.strip().splitlines()) == 1


def test_consistency_rows_take_a_compensation_and_a_seed_range():
    load_benchmarks()
    consistency = importlib.import_module("benchmarks.consistency")
    parse = consistency.rows_arguments
    assert parse(["s"]) == ("s", "white", tuple(range(20)))
    assert parse(["s", "gauss_markov", "40", "43"]) == ("s", "gauss_markov", (40, 41, 42))
    assert parse(["s", "5", "7"]) == ("s", "white", (5, 6))
    for bad in ([], ["s", "7", "5"], ["s", "1"], ["s", "white", "1", "x"]):
        assert parse(bad) is None, bad
    with pytest.raises(SystemExit, match="usage: python -m benchmarks.consistency"):
        consistency.main(["--rows", "s", "9", "3"])
