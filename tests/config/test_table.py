"""The typed table reader: one message shape naming file, table and key; limits; typos."""

import numpy as np
import pytest

from rvops.config.table import Problem, TableReader, expect_integer, expect_number, show
from rvops.errors import ConfigError


def reader(data, path="monitor"):
    return TableReader(data, "pipelines/x.toml", path)


def test_the_message_names_file_table_and_key():
    with pytest.raises(
        ConfigError,
        match=r'^pipelines/x\.toml: \[monitor\] grid_points: expected an integer from 2 to 100, got "abc"$',
    ):
        reader({"grid_points": "abc"}).integer("grid_points", min_value=2, max_value=100)


def test_top_level_keys_and_arrays_of_tables_are_labelled():
    top = TableReader({"phase": [{"name": "a"}, {"name": "hop", "to_m": "x"}], "k": 1}, "s.toml")
    with pytest.raises(ConfigError, match=r"^s\.toml: k: expected true or false, got 1$"):
        top.boolean("k")
    second = top.elements("phase")[1]
    with pytest.raises(
        ConfigError, match=r"^s\.toml: \[\[phase\]\] #2 \(hop\) to_m: expected a number"
    ):
        second.number("to_m")


def test_integral_floats_count_as_integers_and_limits_hold():
    r = reader({"n": 1e3, "big": 1e8, "half": 1.5, "yes": True})
    assert r.integer("n") == 1000
    with pytest.raises(
        ConfigError, match=r"big: expected an integer from 2 to 100000, got 100000000\.0"
    ):
        r.integer("big", min_value=2, max_value=100_000)
    with pytest.raises(ConfigError, match=r"half: expected an integer, got 1\.5"):
        r.integer("half")
    with pytest.raises(ConfigError, match=r"yes: expected an integer, got true"):
        r.integer("yes")


def test_numbers_must_be_finite_and_inside_the_bounds():
    assert expect_number(0.5, low=0.0, high=1.0) == 0.5
    with pytest.raises(Problem, match=r"expected a finite number > 0, got nan"):
        expect_number(float("nan"), low=0.0, low_open=True)
    with pytest.raises(Problem, match=r"expected a number in \(0, 1\], got 0\.0"):
        expect_number(0.0, low=0.0, high=1.0, low_open=True)
    with pytest.raises(Problem, match=r"expected an integer >= 0, got -1"):
        expect_integer(-1, low=0)


def test_unknown_keys_and_tables_suggest_the_close_one():
    r = reader({"grid_pionts": 3, "sub": {}})
    r.integer("grid_points", 10)
    with pytest.raises(
        ConfigError,
        match=r"\[monitor\] grid_pionts: unknown key; did you mean 'grid_points'\? \(known here: grid_points\)",
    ):
        r.finish()
    top = TableReader({"nightli": {}}, "n.toml")
    top.child("nightly", {})
    with pytest.raises(
        ConfigError, match=r"^n\.toml: \[nightli\]: unknown table; did you mean 'nightly'\?"
    ):
        top.finish()


def test_required_tables_and_wrong_shapes():
    top = TableReader({"run": 3}, "s.toml")
    with pytest.raises(ConfigError, match=r"^s\.toml: \[chief\]: required table is missing$"):
        top.child("chief")
    with pytest.raises(ConfigError, match=r"^s\.toml: \[run\]: expected a table, got 3$"):
        top.child("run")
    with pytest.raises(ConfigError, match=r"phase: expected an array of tables \[\[phase\]\]"):
        TableReader({"phase": 1}, "s.toml").elements("phase")


def test_choices_are_case_insensitive_and_returned_as_spelled():
    r = reader({"frame": "lvlh", "model": "cww"})
    assert r.string("frame", choices=("RIC", "LVLH")) == "LVLH"
    with pytest.raises(
        ConfigError, match=r'model: expected one of "hifi", "cw", got "cww"; did you mean \'cw\'\?'
    ):
        r.string("model", choices=("hifi", "cw"))


def test_vectors():
    r = reader({"s": 0.5, "v": [1, 2], "neg": [1, -1, 1]})
    np.testing.assert_array_equal(r.vector("s", 3, scalar_ok=True), [0.5] * 3)
    with pytest.raises(ConfigError, match=r"v: expected a list of 3 numbers, got \[1, 2\]"):
        r.vector("v", 3)
    with pytest.raises(ConfigError, match=r"neg: expected a list of 3 numbers > 0"):
        r.vector("neg", 3, positive=True)


def test_show_writes_values_as_toml_and_short():
    assert show("a") == '"a"'
    assert show(True) == "true"
    assert show([1, 2.5]) == "[1, 2.5]"
    assert show(10**400).startswith("an integer of")
    assert len(show("x" * 500)) == 60
