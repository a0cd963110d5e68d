"""Every topic's messages validate against their JSON Schema (checked with jsonschema, an
implementation independent of the fastjsonschema fast path), and invalid ones are rejected
by both with the failing JSON path."""

from __future__ import annotations

import copy

import jsonschema
import pytest

from rvops.errors import SchemaError
from rvops.telemetry import schema as sch
from rvops.telemetry.messages import record_to_message, record_topic


def full_message(record) -> dict:
    return {"schema_version": sch.SCHEMA_VERSION, "t_s": record.t_s, **record_to_message(record)}


@pytest.mark.parametrize("topic", list(sch.TOPICS))
def test_shipped_schemas_are_valid_draft7(topic):
    jsonschema.Draft7Validator.check_schema(sch.schema_dict(topic))


def test_every_topic_message_validates(records):
    seen = set()
    for record in records:
        topic = record_topic(record)
        msg = full_message(record)
        jsonschema.Draft7Validator(sch.schema_dict(topic)).validate(msg)
        sch.validate_message(topic, msg, "test")
        seen.add(topic)
    assert seen == set(sch.TOPICS)


def test_sigma_form_validates_and_both_forms_together_do_not():
    msg = {
        "schema_version": "1.0",
        "t_s": 0.0,
        "position_m": [1, 2, 3],
        "sigma_m": [0.1, 0.1, 0.1],
        "frame": "RIC",
        "sensor_id": "",
    }
    sch.validate_message(sch.TOPIC_RELATIVE_POSITION, msg, "test")
    both = {**msg, "covariance_m2": [1, 0, 0, 0, 1, 0, 0, 0, 1]}
    with pytest.raises(
        SchemaError,
        match="exactly one of covariance_m2, sigma_m is required, got covariance_m2 and",
    ):
        sch.validate_message(sch.TOPIC_RELATIVE_POSITION, both, "test")


@pytest.mark.parametrize(
    "forms",
    [{"covariance_m2"}, {"sigma_m"}, set(), {"covariance_m2", "sigma_m"}],
    ids=["covariance", "sigma", "neither", "both"],
)
@pytest.mark.parametrize("sensor_id", ["", 3])
def test_fast_validator_accepts_exactly_what_jsonschema_accepts(forms, sensor_id):
    """The fast path checks the covariance-form ``oneOf`` itself: same verdict as jsonschema
    on the full schema for every combination of forms, valid or not otherwise."""
    values = {"covariance_m2": [1, 0, 0, 0, 1, 0, 0, 0, 1], "sigma_m": [0.1, 0.1, 0.1]}
    msg = {
        "schema_version": "1.0", "t_s": 0.0, "position_m": [1, 2, 3], "frame": "RIC",
        "sensor_id": sensor_id, **{k: values[k] for k in forms},
    }  # fmt: skip
    topic = sch.TOPIC_RELATIVE_POSITION
    valid = jsonschema.Draft7Validator(sch.schema_dict(topic)).is_valid(msg)
    assert valid == (len(forms) == 1 and sensor_id == "")
    if valid:
        sch.validate_message(topic, msg, "test")
    else:
        with pytest.raises(SchemaError, match="test: message violates the rvops.RelativePosition"):
            sch.validate_message(topic, msg, "test")


BAD = [  # (topic, mutation, expected JSON path fragment)
    (sch.TOPIC_RELATIVE_POSITION, lambda m: m.update(position_m=[1, 2]), r"\$\.position_m"),
    (sch.TOPIC_RELATIVE_POSITION, lambda m: m.update(frame="ECI"), r"\$\.frame"),
    (sch.TOPIC_RELATIVE_POSITION, lambda m: m.update(sensor_id=3), r"\$\.sensor_id"),
    (
        sch.TOPIC_RELATIVE_POSITION,
        lambda m: m.pop("sensor_id"),
        r"\$: 'sensor_id' is a required property",
    ),
    (
        sch.TOPIC_RELATIVE_POSITION,
        lambda m: m.pop("covariance_m2"),
        r"\$: exactly one of covariance_m2, sigma_m is required, got none",
    ),
    (sch.TOPIC_RELATIVE_POSITION, lambda m: m.update(extra_field=1), r"\$: Additional properties"),
    (sch.TOPIC_TRUTH, lambda m: m["state"].append(0.0), r"\$\.state"),
    (sch.TOPIC_ONBOARD_ESTIMATE, lambda m: m.update(P=[0.0] * 35), r"\$\.P"),
    (
        sch.TOPIC_MANEUVER,
        lambda m: m.update(magnitude_sigma_frac=-0.1),
        r"\$\.magnitude_sigma_frac",
    ),
    (sch.TOPIC_MANEUVER, lambda m: m.pop("executed"), r"\$: 'executed' is a required property"),
    (sch.TOPIC_EVENT, lambda m: m.update(kind="Bad Kind"), r"\$\.kind"),
    (sch.TOPIC_TRUTH, lambda m: m.update(t_s="0"), r"\$\.t_s"),
]


@pytest.mark.parametrize("topic, mutate, path", BAD)
def test_invalid_messages_are_rejected_with_their_path(records, topic, mutate, path):
    record = next(r for r in records if record_topic(r) == topic)
    msg = copy.deepcopy(full_message(record))
    mutate(msg)
    assert not jsonschema.Draft7Validator(sch.schema_dict(topic)).is_valid(msg)
    with pytest.raises(SchemaError, match=f"rec #4: message violates the .* schema at {path}"):
        sch.validate_message(topic, msg, "rec #4")


def test_unknown_version_is_named():
    with pytest.raises(
        SchemaError, match=r"rec: unknown schema_version '2\.0'; this rvops reads 1\.0"
    ):
        sch.check_version("2.0", "rec")


@pytest.mark.parametrize("version", [["1.0"], {"v": "1.0"}, 1.0, None, True])
def test_a_version_of_another_json_type_is_named_not_a_crash(version):
    with pytest.raises(SchemaError, match=r"rec: unknown schema_version .*; this rvops reads 1\.0"):
        sch.check_version(version, "rec")
