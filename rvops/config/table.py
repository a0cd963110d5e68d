"""Strict reading of TOML tables: typed getters that name the file and the key on error, and
a check that no unknown key is left over.

Every message has one shape, ``FILE: [table] key: expected ..., got VALUE`` (a top-level key
without the table; the n-th element of an array of tables as ``[[phase]] #n (its name)``),
with VALUE written as in TOML. The ``expect_*`` functions are the same checks without a
file, for values built in code (they raise :class:`Problem` with the text after the key).
"""

from __future__ import annotations

import datetime as _dt
import difflib
import json
import math
import numbers
from typing import Any

from rvops.errors import ConfigError

REQUIRED = object()
_SHOW_CHARS = 60


class Problem(ValueError):
    """A value that does not fit its key; the text says what was expected."""


def show(value: Any) -> str:
    """``value`` as TOML would write it, shortened to a readable length."""
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, int):
        text = (
            str(value) if value.bit_length() <= 128 else f"an integer of {value.bit_length()} bits"
        )
    elif isinstance(value, float | str):
        text = repr(value) if isinstance(value, float) else json.dumps(value, ensure_ascii=False)
    elif isinstance(value, list | tuple):
        text = "[" + ", ".join(show(v) for v in value[:8]) + (", ...]" if len(value) > 8 else "]")
    elif isinstance(value, dict):
        text = "{" + ", ".join(f"{k} = {show(v)}" for k, v in list(value.items())[:4]) + "}"
    elif isinstance(value, _dt.date | _dt.time):
        text = value.isoformat()
    else:
        text = type(value).__name__
    return text if len(text) <= _SHOW_CHARS else text[: _SHOW_CHARS - 3] + "..."


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _bounds_text(low, high, low_open: bool, high_open: bool, integer: bool) -> str:
    if low is not None and high is not None:
        if integer:
            return f" from {low} to {high}"
        return f" in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    if low is not None:
        return f" {'>' if low_open else '>='} {low:g}"
    if high is not None:
        return f" {'<' if high_open else '<='} {high:g}"
    return ""


def expect_number(value, *, low=None, high=None, low_open=False, high_open=False) -> float:
    """A finite float within the bounds (``low_open``: strictly above ``low``)."""
    bounds = _bounds_text(low, high, low_open, high_open, integer=False)
    if not _is_number(value):
        raise Problem(f"expected a number{bounds}, got {show(value)}")
    out = float(value)
    if not math.isfinite(out):
        raise Problem(f"expected a finite number{bounds}, got {show(value)}")
    below = low is not None and (out <= low if low_open else out < low)
    above = high is not None and (out >= high if high_open else out > high)
    if below or above:
        raise Problem(f"expected a number{bounds}, got {show(value)}")
    return out


def expect_integer(value, *, low=None, high=None) -> int:
    """An int within the bounds; a float with an integral value counts (TOML ``1e4``)."""
    wanted = "an integer" + _bounds_text(low, high, False, False, integer=True)
    out = value
    if isinstance(value, float) and value.is_integer():
        out = int(value)
    if isinstance(out, bool) or not isinstance(out, numbers.Integral):
        raise Problem(f"expected {wanted}, got {show(value)}")
    if (low is not None and out < low) or (high is not None and out > high):
        raise Problem(f"expected {wanted}, got {show(value)}")
    return int(out)


def expect_bool(value) -> bool:
    if not isinstance(value, bool):
        raise Problem(f"expected true or false, got {show(value)}")
    return value


def expect_string(value, choices=None, *, nonempty=False) -> str:
    """A string; with ``choices`` one of them (case-insensitive, returned as spelled there)."""
    if not isinstance(value, str) or (nonempty and not value):
        raise Problem(f"expected a {'non-empty ' if nonempty else ''}string, got {show(value)}")
    if choices is None:
        return value
    canon = {c.lower(): c for c in choices}
    if value.lower() not in canon:
        raise Problem(
            f"expected one of {', '.join(json.dumps(c) for c in choices)}, got {show(value)}"
            + did_you_mean(value, choices)
        )
    return canon[value.lower()]


def expect_vector(
    value, size: int, *, scalar_ok=False, low=None, low_open=False, high=None
) -> tuple:
    """``size`` finite floats (a single number repeated when ``scalar_ok``), each within bounds."""
    given = value  # shown in a problem as the file has it
    if scalar_ok and _is_number(value):
        value = [value] * size
    bounds = _bounds_text(low, high, low_open, False, integer=False)
    wanted = f"a number{bounds} or a list of {size}" if scalar_ok else f"a list of {size}"
    wanted += f" numbers{bounds}"
    if not isinstance(value, list | tuple) or len(value) != size:
        raise Problem(f"expected {wanted}, got {show(given)}")
    try:
        return tuple(expect_number(v, low=low, low_open=low_open, high=high) for v in value)
    except Problem:
        raise Problem(f"expected {wanted}, got {show(given)}") from None


def did_you_mean(word: str, known) -> str:
    close = difflib.get_close_matches(word, [str(k) for k in known], n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


class TableReader:
    """Typed access to ``data`` (a dict from TOML) at dotted ``path`` of ``file``.

    ``label`` is how messages show the table (default ``[path]``; empty at the top level).
    """

    def __init__(self, data: Any, file: str, path: str = "", label: str | None = None):
        self.file, self.path = str(file), path
        self.label = (f"[{path}]" if path else "") if label is None else label
        if not isinstance(data, dict):
            self.fail(None, f"expected a table, got {show(data)}")
        self.data = data
        self.used: set[str] = set()

    def where(self, key: str | None) -> str:
        if key is None:
            return self.label or "(top level)"
        return f"{self.label} {key}" if self.label else key

    def fail(self, key: str | None, problem: str):
        raise ConfigError(f"{self.file}: {self.where(key)}: {problem}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default=REQUIRED):
        self.used.add(key)
        if key in self.data:
            return self.data[key]
        if default is REQUIRED:
            self.fail(key, "required key is missing" + self._typo_of(key))
        return default

    def _typo_of(self, key: str) -> str:
        """Where a key of the file not read yet is close to the missing ``key``: say so."""
        spare = [k for k in self.data if k not in self.used]
        close = difflib.get_close_matches(key, spare, n=1, cutoff=0.6)
        return f"; the file has {close[0]!r} (a typo?)" if close else ""

    def get(self, key, check, default=REQUIRED, *args, **kwargs):
        """``check(value, *args, **kwargs)`` of the key's value (an ``expect_*`` function or
        one built from them); ``default`` unchecked when the key is absent."""
        value = self.raw(key, default)
        if key not in self.data or value is None:  # defaults are trusted
            return value
        try:
            return check(value, *args, **kwargs)
        except Problem as exc:
            self.fail(key, str(exc))

    def number(self, key, default=REQUIRED, *, min_value=None, positive=False, max_value=None):
        low, low_open = (0.0, True) if positive else (min_value, False)
        return self.get(key, expect_number, default, low=low, high=max_value, low_open=low_open)

    def integer(self, key, default=REQUIRED, *, min_value=None, max_value=None):
        return self.get(key, expect_integer, default, low=min_value, high=max_value)

    def boolean(self, key, default=REQUIRED) -> bool:
        return self.get(key, expect_bool, default)

    def string(self, key, default=REQUIRED, choices=None, *, nonempty=False) -> str:
        return self.get(key, expect_string, default, choices, nonempty=nonempty)

    def vector(
        self, key, size, default=REQUIRED, *, scalar_ok=False, positive=False, min_value=None,
        max_value=None,
    ):  # fmt: skip
        """A float array (size,); numpy is imported here, not with the module (start-up time)."""
        import numpy as np

        low, low_open = (0.0, True) if positive else (min_value, False)
        if key not in self.data:
            return np.array(self.raw(key, default), dtype=float)
        bounds = {"scalar_ok": scalar_ok, "low": low, "low_open": low_open, "high": max_value}
        return np.array(self.get(key, expect_vector, default, size, **bounds), dtype=float)

    def child(self, key: str, default=REQUIRED) -> TableReader:
        """The sub-table ``key`` (``default``, e.g. ``{}``, when absent)."""
        path = f"{self.path}.{key}" if self.path else key
        if key not in self.data and default is REQUIRED:
            self.used.add(key)
            typo = self._typo_of(key)
            raise ConfigError(f"{self.file}: [{path}]: required table is missing{typo}")
        return TableReader(self.raw(key, default), self.file, path)

    def optional_child(self, key: str) -> TableReader | None:
        """The sub-table ``key``, or None when the file has none."""
        return self.child(key) if key in self.data else self.raw(key, None)

    def elements(self, key: str) -> list[TableReader]:
        """The tables of the array of tables ``key`` (``[[key]]``); none when absent."""
        items = self.raw(key, [])
        path = f"{self.path}.{key}" if self.path else key
        if not isinstance(items, list):
            self.fail(key, f"expected an array of tables [[{path}]], got {show(items)}")
        out = []
        for k, item in enumerate(items):
            label = f"[[{path}]] #{k + 1}"
            if isinstance(item, dict) and isinstance(item.get("name"), str):
                label += f" ({item['name']})"
            out.append(TableReader(item, self.file, path, label))
        return out

    def one_of(self, keys: tuple[str, ...], required: bool = True) -> str | None:
        """The single key of ``keys`` present (ConfigError if several, or none when required)."""
        present = [k for k in keys if k in self.data]
        if len(present) > 1 or (required and not present):
            self.fail(
                None,
                f"give exactly one of {', '.join(keys)}"
                + (f" (got {', '.join(present)})" if present else ""),
            )
        return present[0] if present else None

    def finish(self) -> None:
        """ConfigError for the first key nobody asked for (a typo must not fall back to a
        default), with the closest known key when one is close."""
        unknown = sorted(set(self.data) - self.used)
        if not unknown:
            return
        key, value = unknown[0], self.data[unknown[0]]
        is_table = isinstance(value, dict) or (
            isinstance(value, list) and bool(value) and all(isinstance(v, dict) for v in value)
        )
        what = "table" if is_table else "key"
        known = ", ".join(sorted(self.used)) or "none"
        where = self.where(f"[{key}]" if what == "table" and not self.label else key)
        raise ConfigError(
            f"{self.file}: {where}: unknown {what}{did_you_mean(key, self.used)} "
            f"(known here: {known})"
        )
