"""Strict reading of one TOML table: typed getters that name the file and dotted key on error,
and a check that no unknown key is left over."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rvops.errors import ConfigError

REQUIRED = object()


class TableReader:
    """Typed access to ``data`` (a dict from TOML) at dotted path ``where`` of ``file``."""

    def __init__(self, data: Any, file: str, where: str):
        if not isinstance(data, dict):
            raise ConfigError(f"{file}: {where}: must be a table, got {type(data).__name__}")
        self.data, self.file, self.where = data, file, where
        self.used: set[str] = set()

    def key(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def fail(self, key: str | None, problem: str):
        where = self.key(key) if key else self.where
        raise ConfigError(f"{self.file}: {where}: {problem}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default=REQUIRED):
        self.used.add(key)
        if key in self.data:
            return self.data[key]
        if default is REQUIRED:
            self.fail(key, "required key is missing")
        return default

    def number(self, key: str, default=REQUIRED, *, min_value=None, positive=False, max_value=None):
        value = self.raw(key, default)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.fail(key, f"must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            self.fail(key, f"must be finite, got {value!r}")
        if positive and not value > 0.0:
            self.fail(key, f"must be > 0, got {value!r}")
        if min_value is not None and value < min_value:
            self.fail(key, f"must be >= {min_value}, got {value!r}")
        if max_value is not None and value > max_value:
            self.fail(key, f"must be <= {max_value}, got {value!r}")
        return value

    def integer(self, key: str, default=REQUIRED, *, min_value=None):
        value = self.raw(key, default)
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, f"must be an integer, got {value!r}")
        if min_value is not None and value < min_value:
            self.fail(key, f"must be an integer >= {min_value}, got {value!r}")
        return value

    def boolean(self, key: str, default=REQUIRED) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            self.fail(key, f"must be true or false, got {value!r}")
        return value

    def string(self, key: str, default=REQUIRED, choices=None) -> str:
        value = self.raw(key, default)
        if not isinstance(value, str):
            self.fail(key, f"must be a string, got {value!r}")
        if choices is not None:
            canon = {c.lower(): c for c in choices}
            if value.lower() not in canon:
                self.fail(key, f"must be one of {', '.join(map(repr, choices))}, got {value!r}")
            value = canon[value.lower()]
        return value

    def vector(
        self,
        key: str,
        size: int,
        default=REQUIRED,
        *,
        scalar_ok=False,
        positive=False,
        min_value=None,
    ) -> np.ndarray:
        value = self.raw(key, default)
        if scalar_ok and isinstance(value, int | float) and not isinstance(value, bool):
            value = [value] * size
        if (
            not isinstance(value, list | tuple)
            or len(value) != size
            or any(isinstance(v, bool) or not isinstance(v, int | float) for v in value)
        ):
            what = (
                f"a number or a list of {size} numbers"
                if scalar_ok
                else f"a list of {size} numbers"
            )
            self.fail(key, f"must be {what}, got {value!r}")
        out = np.array(value, dtype=float)
        if not np.all(np.isfinite(out)):
            self.fail(key, f"must be finite, got {value!r}")
        if positive and not np.all(out > 0.0):
            self.fail(key, f"must be > 0, got {value!r}")
        if min_value is not None and not np.all(out >= min_value):
            self.fail(key, f"must be >= {min_value}, got {value!r}")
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
        """ConfigError for every key nobody asked for (typos must not fall back to defaults)."""
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            self.fail(unknown[0], f"unknown key (known here: {', '.join(sorted(self.used))})")
