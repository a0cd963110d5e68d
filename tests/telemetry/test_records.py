"""Records and run metadata: immutability, equality, metadata text round trip, epoch parsing,
and the field mapping to the estimation and dynamics types."""

from __future__ import annotations

import numpy as np
import pytest

from rvops.errors import SchemaError
from rvops.telemetry.records import (
    ManeuverRecord,
    MeasurementRecord,
    RunMetadata,
    parse_epoch_utc,
    to_impulsive_maneuver,
    to_position_measurement,
)


# Posch's LVLH (x V-bar, y -H-bar, z -R-bar) written out by hand: RIC = (-z_L, x_L, -y_L).
def lvlh_to_ric_by_hand(v):
    return np.array([-v[2], v[0], -v[1]])


def test_arrays_are_read_only_and_equality_ignores_labels():
    a = MeasurementRecord(1.0, [1, 2, 3], np.eye(3), index=3, record="a #3")
    b = MeasurementRecord(1.0, [1, 2, 3], np.eye(3), index=9, record="b #9")
    assert a == b
    assert a != MeasurementRecord(1.0, [1, 2, 3.5], np.eye(3))
    with pytest.raises(ValueError, match="read-only"):
        a.position_m[0] = 5.0


def test_metadata_text_round_trip_and_chief(run_metadata):
    text = run_metadata.to_mcap()
    assert all(isinstance(v, str) for v in text.values())
    assert text["seed"] == "7"
    assert text["target_box_half_extents_m"] == "[2.0, 3.0, 4.0]"
    back = RunMetadata.from_mcap(text, "f.mcap")
    assert back == run_metadata
    chief = back.chief_orbit()
    assert chief.body.name == "mars"
    assert chief.i_rad == 0.1
    assert chief.a_m == 3396190.0 + 479e3  # MARS radius + altitude


def test_epoch_parsing_is_exact_to_the_nanosecond():
    assert parse_epoch_utc("1970-01-01T00:00:00Z", "x") == 0
    assert parse_epoch_utc("2030-01-01T00:00:00.000000001Z", "x") == 1893456000 * 10**9 + 1
    assert parse_epoch_utc("2262-04-11T23:47:16.854775807Z", "x") == 2**63 - 1


def test_epoch_must_be_utc():
    with pytest.raises(
        SchemaError, match=r"f: epoch_utc '2030-01-01T00:00:00\+02:00': expected ISO-8601 UTC"
    ):
        parse_epoch_utc("2030-01-01T00:00:00+02:00", "f")
    with pytest.raises(SchemaError, match=r"'2030-01-01T00:00:00\+00:00': .* \(ending in Z\)"):
        parse_epoch_utc("2030-01-01T00:00:00+00:00", "f")


@pytest.mark.parametrize(
    "key, value, message",
    [
        ("hardbody_radius_m", "abc", r"hardbody_radius_m='abc' is not a number"),
        ("hardbody_radius_m", "NaN", r"hardbody_radius_m='NaN' is not finite"),
        ("hardbody_radius_m", "-1.0", r"hardbody_radius_m = -1\.0 must be in \(0, 1e\+08\]"),
        ("hardbody_radius_m", "1e300", r"hardbody_radius_m = 1e\+300 must be in \(0, 1e\+08\]"),
        (
            "target_box_half_extents_m",
            "[1.0, 1e300, 1.0]",
            r"target_box_half_extents_m = \(1\.0, 1e\+300, 1\.0\) must be in \(0, 1e\+08\]",
        ),
        (
            "target_box_half_extents_m",
            "[0.5, 0.5, 0]",
            r"target_box_half_extents_m = \(0\.5, 0\.5, 0\.0\) must be in \(0, 1e\+08\]",
        ),
        ("p_fault_per_maneuver", "1.5", r"p_fault_per_maneuver = 1\.5 must be in \[0, 1\]"),
        (
            "chief_orbit",
            '{"a_m": 7e6, "e": 1.2, "i_rad": 0, "raan_rad": 0, "argp_rad": 0, "nu0_rad": 0}',
            r"chief_orbit\.e: expected a number in \[0, 1\) \(a closed orbit\), got 1\.2",
        ),
        (
            "chief_orbit",
            '{"a_m": 1, "e": 0, "i_rad": 0, "raan_rad": 0, "argp_rad": 0, "nu0_rad": 0}',
            r"chief_orbit\.a_m: perigee a \(1 - e\) = 1 m is not above the surface of mars",
        ),
        (
            "chief_orbit",
            '{"a_m": 7e6, "e": 0.6, "i_rad": 0, "raan_rad": 0, "argp_rad": 0, "nu0_rad": 0}',
            r"chief_orbit\.a_m: perigee a \(1 - e\) = 2\.8e\+06 m is not above the surface",
        ),
        (
            "chief_orbit",
            '{"a_m": 1e300, "e": 0, "i_rad": 0, "raan_rad": 0, "argp_rad": 0, "nu0_rad": 0}',
            r"chief_orbit\.a_m: a = 1e\+300 m is beyond 1e\+09 m",
        ),
        ("chief_orbit", '{"a_m": 1}', r"chief_orbit lacks e, i_rad"),
        (
            "chief_orbit",
            '{"a_m": 7e6, "e": 0, "i_rad": 4, "raan_rad": 0, "argp_rad": 0, "nu0_rad": 0}',
            r"chief_orbit\.i_rad: expected a number in \[0, pi\], got 4",
        ),
        (
            "chief_orbit",
            '{"a_m": 7e6, "e": 0, "i_rad": 1, "raan_rad": 1e300, "argp_rad": 0, "nu0_rad": 0}',
            r"chief_orbit\.raan_rad: expected a number in \[-2 pi, 2 pi\]",
        ),
        (
            "target_box_half_extents_m",
            "[1, 2]",
            r"target_box_half_extents_m must be a JSON list of 3",
        ),
        ("seed", "x1", r"seed='x1' is not an integer"),
    ],
)
def test_bad_metadata_values_name_the_key(run_metadata, key, value, message):
    with pytest.raises(SchemaError, match=rf"f\.mcap metadata 'rvops\.run': {message}"):
        RunMetadata.from_mcap(run_metadata.to_mcap() | {key: value}, "f.mcap")


def test_unknown_body_is_bad_input_naming_the_file(run_metadata):
    with pytest.raises(
        SchemaError, match="f.mcap metadata 'rvops.run': central_body: unknown central body 'venus'"
    ):
        RunMetadata.from_mcap(run_metadata.to_mcap() | {"central_body": "venus"}, "f.mcap")


def test_to_position_measurement_maps_fields_and_frame():
    rec = MeasurementRecord(
        4.0,
        [1.0, 2.0, 3.0],
        np.diag([1.0, 2.0, 3.0]),
        "LVLH",
        "cam",
        2,
        "f.mcap /rvops/relative_position #2",
    )
    pm = to_position_measurement(rec)
    assert (pm.t_s, pm.frame, pm.sensor_id, pm.record) == (4.0, "LVLH", "cam", rec.record)
    np.testing.assert_array_equal(pm.position_m, rec.position_m)
    np.testing.assert_allclose(pm.z, lvlh_to_ric_by_hand([1.0, 2.0, 3.0]), rtol=0, atol=1e-15)


def test_to_impulsive_maneuver_converts_dv_to_ric():
    rec = ManeuverRecord(10.0, [0.1, 0.2, 0.3], "LVLH", 0.02, 0.03, "hop")
    m = to_impulsive_maneuver(rec)
    assert (m.t_s, m.magnitude_sigma_frac, m.pointing_sigma_rad) == (10.0, 0.02, 0.03)
    np.testing.assert_allclose(
        m.dv_ric_mps, lvlh_to_ric_by_hand([0.1, 0.2, 0.3]), rtol=0, atol=1e-15
    )
