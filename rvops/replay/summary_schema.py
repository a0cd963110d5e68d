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
    errors = sorted(_validator().iter_errors(doc), key=lambda e: list(e.absolute_path))
    return [f"{'/'.join(map(str, e.absolute_path)) or '(top)'}: {e.message}" for e in errors]


def validate_summary(doc: dict[str, Any], where: str) -> None:
    """Raise SummarySchemaError naming ``where`` and the first problems, unless ``doc`` fits."""
    errors = summary_errors(doc)
    if errors:
        raise SummarySchemaError(
            f"{where}: the summary does not match its schema ({'; '.join(errors[:3])})"
        )
