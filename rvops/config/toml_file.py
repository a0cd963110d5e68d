"""TOML files in and out: a strict reader whose every failure is one ConfigError naming the
file, and the small writer of the documents rvops exports (scenarios from ``rvops plan``)."""

from __future__ import annotations

import codecs
import json
import math
import stat
import tomllib
from pathlib import Path
from typing import Any

from rvops.errors import ConfigError

MAX_FILE_BYTES = 16 * 2**20  # a configuration, not a data file: refuse anything larger


def read_toml(path: str | Path, kind: str) -> dict[str, Any]:
    """The parsed TOML document at ``path``; ``kind`` ("scenario", "trade", ...) names the file
    in messages. Refused with one line: missing, a directory or other non-regular file (a FIFO
    would block), unreadable, too large, not UTF-8, not TOML."""
    path = Path(path)
    data = _read_bytes(path, kind)
    # editors on Windows start a text file with a byte-order mark, which tomllib refuses
    bom = len(codecs.BOM_UTF8) if data.startswith(codecs.BOM_UTF8) else 0
    try:
        text = data[bom:].decode("utf-8")
    except UnicodeDecodeError as exc:
        at = bom + exc.start
        raise ConfigError(
            f"{path}: {kind} file is not UTF-8 text (byte 0x{data[at]:02x} at offset {at})"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None


def _read_bytes(path: Path, kind: str) -> bytes:
    try:
        info = path.stat()
    except FileNotFoundError:
        raise ConfigError(f"{path}: {kind} file not found") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {kind} file: {exc.strerror}") from None
    if stat.S_ISDIR(info.st_mode):
        raise ConfigError(f"{path}: is a directory; the {kind} file must be a regular file")
    if not stat.S_ISREG(info.st_mode):
        raise ConfigError(f"{path}: not a regular file; the {kind} file must be one")
    if info.st_size > MAX_FILE_BYTES:
        raise ConfigError(
            f"{path}: {info.st_size} bytes is too large for a {kind} file "
            f"(limit {MAX_FILE_BYTES // 2**20} MiB)"
        )
    try:
        return path.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read {kind} file: {exc.strerror}") from None


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        if isinstance(v, float) and not math.isfinite(v):
            raise ValueError(f"cannot write non-finite {v} to TOML")
        return repr(v)
    if isinstance(v, str):  # JSON string escapes are TOML basic-string escapes; DEL is not
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def to_toml(doc: dict) -> str:
    """Format a two-level dict (tables of scalars/arrays, lists of tables) as TOML."""
    lines = []
    for name, table in doc.items():
        items = table if isinstance(table, list) else [table]
        for item in items:
            lines.append(f"[[{name}]]" if isinstance(table, list) else f"[{name}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in item.items()]
            lines.append("")
    return "\n".join(lines)
