"""The summary's JSON Schema: shipped as package data, met by every summary rvops writes, and
able to reject a summary that departs from it."""

from __future__ import annotations

import copy
import importlib.resources
import json

import jsonschema
import pytest

from rvops.replay import tables
from rvops.replay.analyze import write_outputs
from rvops.replay.summary_schema import (
    SCHEMA_FILE,
    SummarySchemaError,
    summary_errors,
    summary_field_errors,
    summary_schema,
    validate_summary,
)
from rvops.replay.versions import layout_versions


def test_the_schema_is_package_data_and_a_valid_schema():
    path = importlib.resources.files("rvops.replay") / SCHEMA_FILE
    schema = json.loads(path.read_text(encoding="utf-8"))
    jsonschema.validators.validator_for(schema).check_schema(schema)
    assert schema["properties"]["schema_version"]["const"] == tables.SUMMARY_SCHEMA_VERSION


def test_the_schema_names_every_field_the_summary_has(synth, tmp_path):
    doc = tables.summary(synth)
    assert summary_errors(doc) == []
    # the written summary also carries its output set's manifest (``outputs``)
    written = json.loads(write_outputs(synth, tmp_path / "run.rrd")[2].read_text())
    assert set(summary_schema()["properties"]) == set(written) == set(doc) | {"outputs"}
    assert summary_errors(written) == []


def test_the_summary_describes_the_run(synth):
    doc = tables.summary(synth)
    assert doc["epoch_utc"] == "2026-01-01T00:00:00.000Z"
    assert doc["central_body"] == "EARTH"
    assert doc["chief_orbit"]["a_m"] == 6_778_137.0
    assert doc["input_sha256"] == synth.input_sha256
    assert doc["layout_versions"] == layout_versions()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda d: d.pop("epoch_utc"), "'epoch_utc' is a required property"),
        (lambda d: d.update(peak_pc=1.5), "1.5 is greater than the maximum of 1"),
        (lambda d: d.update(final_state="nominal"), "does not match"),
        (lambda d: d.update(epoch_utc="2026-01-01 00:00"), "does not match"),
        (lambda d: d["chief_orbit"].pop("e"), "'e' is a required property"),
        (lambda d: d.update(undocumented_field=1), "Additional properties are not allowed"),
    ],
)
def test_a_summary_that_departs_from_the_schema_is_refused(synth, tmp_path, change, message):
    doc = copy.deepcopy(tables.summary(synth))
    change(doc)
    with pytest.raises(SummarySchemaError, match=message):
        validate_summary(doc, "x.summary.json")


def test_a_reader_checks_the_fields_a_summary_has_not_the_ones_it_lacks(synth):
    doc = copy.deepcopy(tables.summary(synth))
    assert summary_field_errors(doc) == []
    # an older or newer rvops: fields missing or unknown, another layout version
    for key in ("worst_state", "abort_recommendation_count", "time_in_state_s"):
        doc.pop(key)
    doc["chief_orbit"].pop("e")
    doc.update(schema_version=2, a_later_field=1)
    assert summary_field_errors(doc) == []
    doc.update(peak_pc={}, final_state="nominal")
    assert summary_field_errors(doc) == [
        "final_state: 'nominal' does not match '^[A-Z][A-Z_]*$'",
        "peak_pc: {} is not of type 'number', 'null'",
    ]


def test_write_summary_checks_the_schema_before_writing(synth, tmp_path, monkeypatch):
    monkeypatch.setattr(tables, "summary", lambda result: {"schema_version": 2})
    path = tmp_path / "s.summary.json"
    with pytest.raises(SummarySchemaError, match=r"s.summary.json: the summary does not match"):
        tables.write_summary(synth, path)
    assert not path.exists()
