"""The JSON Schema of ``OUT.summary.json`` (package data ``rvops/replay/schemas``).

``write_summary`` checks every summary against it before writing, so a summary on disk always
matches the published schema. Tools that read summaries can load the same file:
``summary_schema()`` or ``importlib.resources.files("rvops.replay") / SCHEMA_FILE``.
"""

from __future__ import annotations

import functools
import importlib.resources
import json
from typing import Any

import jsonschema

from rvops.errors import RvopsError

SCHEMA_FILE = "schemas/summary.schema.json"
_JSON_TYPES = {bool: "boolean", int: "integer", float: "number", str: "string"}


class SummarySchemaError(RvopsError):
    """A summary that does not match its published schema (a defect of rvops)."""


@functools.cache
def summary_schema() -> dict[str, Any]:
    text = (importlib.resources.files("rvops.replay") / SCHEMA_FILE).read_text(encoding="utf-8")
    return json.loads(text)


@functools.cache
def _validator() -> jsonschema.protocols.Validator:
    schema = summary_schema()
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


def summary_errors(doc: dict[str, Any]) -> list[str]:
    """Every way ``doc`` departs from the schema, as 'path: message' lines ([] if none)."""
    return _messages(_validator(), doc)


def summary_field_errors(doc: Any) -> list[str]:
    """The fields of ``doc`` whose values depart from the schema: a reader's check, for which
    a missing or an unknown field is no error (the summary of an older or newer rvops)."""
    return _messages(_reader_validator(), doc)


def _messages(validator: jsonschema.protocols.Validator, doc: Any) -> list[str]:
    errors = sorted(validator.iter_errors(doc), key=lambda e: list(e.absolute_path))
    return [f"{'/'.join(map(str, e.absolute_path)) or '(top)'}: {e.message}" for e in errors]


@functools.cache
def _reader_validator() -> jsonschema.protocols.Validator:
    schema = _open(summary_schema())
    return jsonschema.validators.validator_for(schema)(schema)


def _open(node: Any) -> Any:
    """``node`` without its lists of required keys and closed objects, and a constant (the
    layout version) relaxed to its type."""
    if isinstance(node, dict):
        out = {
            k: _open(v)
            for k, v in node.items()
            if not (k == "required" and isinstance(v, list))
            and not (k == "additionalProperties" and v is False)
            and k != "const"
        }
        if "const" in node:
            out.setdefault("type", _JSON_TYPES[type(node["const"])])
        return out
    if isinstance(node, list):
        return [_open(v) for v in node]
    return node


def validate_summary(doc: dict[str, Any], where: str) -> None:
    """Raise SummarySchemaError naming ``where`` and the first problems, unless ``doc`` fits."""
    errors = summary_errors(doc)
    if errors:
        raise SummarySchemaError(
            f"{where}: the summary does not match its schema ({'; '.join(errors[:3])})"
        )
