"""The world a pass was flown in, from its run metadata (docs/mcap-schema.md §4): what
``rvops simulate`` writes reads back as the same dynamics, and a bad key is a SchemaError
naming the file and the key."""

from __future__ import annotations

import dataclasses
import json

import pytest

from rvops.bodies import EARTH, ChiefOrbit
from rvops.dynamics.orbit import DragModel
from rvops.errors import SchemaError
from rvops.estimation.acceleration_budget import CW, Dynamics
from rvops.telemetry.records import RunMetadata
from rvops.telemetry.world import world_metadata, world_of

LEO = ChiefOrbit.circular(EARTH, 400e3, i_rad=0.9)
DRAG = DragModel(3.7e-12, 400e3, 58e3, 0.005, 0.01)  # the shipped LEO scenario's atmosphere


def _metadata(extra: dict[str, str]) -> RunMetadata:
    return RunMetadata.from_chief(
        LEO,
        "2030-01-01T00:00:00Z",
        hardbody_radius_m=2.0,
        target_box_half_extents_m=(2.0, 2.0, 2.0),
        p_fault_per_observation=0.0,
        p_fault_per_maneuver=0.0,
        extra=extra,
    )


@pytest.mark.parametrize(
    ("truth_model", "j2", "drag", "expected"),
    [
        ("cw", False, None, CW),
        ("hifi", True, None, Dynamics("nonlinear", True, None)),
        ("hifi", False, DRAG, Dynamics("nonlinear", False, DRAG)),
    ],
)
def test_what_simulate_writes_reads_back_as_its_world(truth_model, j2, drag, expected):
    assert world_of(_metadata(world_metadata(truth_model, j2, drag)), "run.mcap") == expected


def test_a_file_without_the_keys_is_the_real_environment():
    assert world_of(_metadata({}), "run.mcap") == Dynamics("nonlinear", True, None)


def _drag_text(**changes) -> str:
    return json.dumps({**dataclasses.asdict(DRAG), **changes})


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ({"model": "sgp4"}, r"model='sgp4': expected 'hifi' or 'cw'"),
        ({"j2": "yes"}, r"j2='yes': expected 'true' or 'false'"),
        ({"drag": "{}"}, r"drag='\{\}': expected a JSON object with the numbers rho0_kg_m3"),
        ({"drag": _drag_text(scale_height_m=-1.0)}, r"drag=.*expected a JSON object"),
        (
            {"drag": _drag_text(ballistic_coeff_deputy_m2_kg=1e4)},
            r"drag=.*the drag deceleration at the chief's perigee \(400 km\) is up to 1\.\d+ m/s",
        ),
    ],
)
def test_a_bad_world_key_names_the_file_and_the_key(extra, match):
    with pytest.raises(SchemaError, match=r"^run\.mcap metadata 'rvops\.run': " + match):
        world_of(_metadata(extra), "run.mcap")
