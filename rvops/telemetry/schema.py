"""The rvops MCAP layout: version, topics, JSON Schemas and message validation.

The contract is docs/mcap-schema.md; the JSON Schemas live in ``schemas/*.json`` beside
this module. Validation has a fast path (a fastjsonschema-compiled function, ~4 us per
message) and a slow path used only to describe a failure (jsonschema's error with its JSON path).
"""

from __future__ import annotations

import json
from functools import cache
from importlib import resources

import fastjsonschema
import jsonschema

from rvops.errors import SchemaError

SCHEMA_VERSION = "1.0"
SUPPORTED_VERSIONS = frozenset({"1.0"})

SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
METADATA_NAME = "rvops.run"

TOPIC_RELATIVE_POSITION = "/rvops/relative_position"
TOPIC_MANEUVER = "/rvops/maneuver"
TOPIC_TRUTH = "/rvops/truth"
TOPIC_ONBOARD_ESTIMATE = "/rvops/onboard_estimate"
TOPIC_EVENT = "/rvops/event"

# topic -> (schema file stem, MCAP schema name)
TOPICS: dict[str, tuple[str, str]] = {
    TOPIC_RELATIVE_POSITION: ("relative_position", "rvops.RelativePosition"),
    TOPIC_MANEUVER: ("maneuver", "rvops.Maneuver"),
    TOPIC_TRUTH: ("truth", "rvops.Truth"),
    TOPIC_ONBOARD_ESTIMATE: ("onboard_estimate", "rvops.OnboardEstimate"),
    TOPIC_EVENT: ("event", "rvops.Event"),
}

FRAMES = ("RIC", "LVLH")


def schema_name(topic: str) -> str:
    """The MCAP schema name registered for ``topic`` (e.g. 'rvops.RelativePosition')."""
    return TOPICS[topic][1]


@cache
def schema_text(topic: str) -> str:
    """The JSON Schema of ``topic``'s messages, as shipped (UTF-8 text)."""
    stem = TOPICS[topic][0]
    return resources.files("rvops.telemetry").joinpath(f"schemas/{stem}.json").read_text("utf-8")


@cache
def schema_dict(topic: str) -> dict:
    return json.loads(schema_text(topic))


@cache
def _fast_validator(topic: str):
    """The compiled validator of ``topic``. A top-level ``oneOf`` of ``{"required": [...]}``
    alternatives is checked here as "exactly one alternative's keys all present" instead of
    by fastjsonschema, which evaluates a ``oneOf`` by raising and catching an exception per
    failing alternative (a measurement then validates in ~4.1 us instead of ~5.6 us). Same
    accepted set."""
    schema = dict(schema_dict(topic))
    options = schema.get("oneOf", [])
    alternatives = [o["required"] for o in options if set(o) == {"required"}]
    if not options or len(alternatives) != len(options):
        return fastjsonschema.compile(schema)
    del schema["oneOf"]
    validate = fastjsonschema.compile(schema)

    def validate_with_alternatives(message: object) -> None:
        validate(message)
        present = isinstance(message, dict) and sum(
            all(key in message for key in keys) for keys in alternatives
        )
        if present != 1:
            raise fastjsonschema.JsonSchemaValueException(
                "data must be valid exactly by one definition"
            )

    return validate_with_alternatives


@cache
def _slow_validator(topic: str) -> jsonschema.protocols.Validator:
    return jsonschema.Draft7Validator(schema_dict(topic))


def describe_violation(topic: str, message: dict) -> str:
    """One line naming the failing JSON path and the reason (``$.position_m: ...``)."""
    error = jsonschema.exceptions.best_match(_slow_validator(topic).iter_errors(message))
    if error is None:  # the fast and slow validators disagree; report the fast one's view
        return "$: rejected by the schema"
    forms = _required_alternatives(error)
    if forms:
        present = [k for k in forms if isinstance(error.instance, dict) and k in error.instance]
        return (
            f"{error.json_path}: exactly one of {', '.join(forms)} is required, got "
            f"{' and '.join(present) or 'none'}"
        )
    reason = error.message if len(error.message) <= 160 else error.message[:157] + "..."
    return f"{error.json_path}: {reason}"


def _required_alternatives(error) -> list[str]:
    """The keys of a ``oneOf`` of ``{"required": [key]}`` alternatives, else []."""
    if error.validator != "oneOf":
        return []
    options = error.validator_value
    if all(set(o) == {"required"} and len(o["required"]) == 1 for o in options):
        return [o["required"][0] for o in options]
    return []


def validate_message(topic: str, message: object, record: str) -> None:
    """Raise SchemaError naming ``record`` and the failing JSON path unless ``message`` is valid.

    ``message`` is a decoded JSON value; the schema_version must already be checked.
    """
    try:
        _fast_validator(topic)(message)
    except fastjsonschema.JsonSchemaValueException:
        raise SchemaError(
            f"{record}: message violates the {schema_name(topic)} schema at "
            f"{describe_violation(topic, message)}"
        ) from None


def check_version(version: object, record: str) -> None:
    """Raise SchemaError unless ``version`` is a schema version this rvops reads."""
    if not isinstance(version, str) or version not in SUPPORTED_VERSIONS:  # a list is unhashable
        raise SchemaError(
            f"{record}: unknown schema_version {version!r}; this rvops reads "
            f"{', '.join(sorted(SUPPORTED_VERSIONS))}"
        )
