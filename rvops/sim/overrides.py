"""Dotted-key overrides of a scenario document (trade studies, docs/scenario-format.md)."""

from __future__ import annotations

import copy
from collections.abc import Mapping
from typing import Any

from rvops.errors import ConfigError

OPTIONAL_TABLES = ("run", "onboard", "execution", "drag", "fault")


def apply_overrides(doc: Mapping[str, Any], overrides: Mapping[str, Any], source: str) -> dict:
    """A deep copy of ``doc`` with each dotted key of ``overrides`` set (docs/scenario-format.md).

    Inside an array of tables (``phase``, ``maneuver``) a component is the element's ``name``
    or its 0-based index. The parent of the leaf must exist, except that the optional tables
    run, onboard, execution, drag and fault are created when missing.
    """
    out = copy.deepcopy(dict(doc))
    for dotted, value in overrides.items():
        parts = str(dotted).split(".")
        if not all(parts):
            raise ConfigError(f"{source}: override {dotted!r}: empty component in dotted key")
        node: Any = out
        if len(parts) > 1 and parts[0] in OPTIONAL_TABLES and parts[0] not in out:
            out[parts[0]] = {}  # e.g. "fault.t_s" on a scenario without [fault]
        for depth, part in enumerate(parts[:-1]):
            node = _child(node, part, source, dotted, ".".join(parts[: depth + 1]))
        if not isinstance(node, dict):
            raise ConfigError(
                f"{source}: override {dotted!r}: {'.'.join(parts[:-1])} is not a table"
            )
        node[parts[-1]] = value
    return out


def _child(node, part: str, source: str, dotted: str, prefix: str):
    if isinstance(node, dict):
        if part not in node:
            raise ConfigError(f"{source}: override {dotted!r}: no table {prefix!r} in the scenario")
        return node[part]
    if isinstance(node, list):
        for element in node:
            if isinstance(element, dict) and element.get("name") == part:
                return element
        if part.isdigit() and int(part) < len(node):
            return node[int(part)]
        names = [e.get("name") for e in node if isinstance(e, dict) and "name" in e]
        raise ConfigError(
            f"{source}: override {dotted!r}: no element {part!r} in "
            f"{prefix.rsplit('.', 1)[0]!r} (names: {', '.join(names) or 'none'})"
        )
    raise ConfigError(f"{source}: override {dotted!r}: {prefix!r} is not a table")
