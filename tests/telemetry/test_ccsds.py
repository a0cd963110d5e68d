"""CCSDS OEM/CDM I/O (rvops.telemetry.ccsds): round trips through the library, its
validation, and one-line errors for bad messages."""

from __future__ import annotations

import numpy as np
import pytest

from rvops.errors import InputError
from rvops.telemetry import ccsds

EPOCH_NS = 1_893_456_000_000_000_000  # 2030-01-01T00:00:00Z


def spd(rng, n):
    a = rng.normal(size=(n, 6, 6))
    return a @ np.swapaxes(a, -1, -2) + 6 * np.eye(6)


def test_oem_round_trip_keeps_states_covariances_and_frames(tmp_path):
    rng = np.random.default_rng(1)
    n = 7
    t = EPOCH_NS + np.arange(n) * 10_000_000_000 + 123_000  # microsecond part kept
    states = rng.normal(size=(n, 6)) * [7e6, 7e6, 7e6, 7e3, 7e3, 7e3]
    eph = ccsds.Ephemeris("SAT", "2030-001A", "EARTH", "EME2000", t, states, t[::2],
                          spd(rng, 4) * 1e-2, ("RTN", "EME2000", "RTN", "RTN"))  # fmt: skip
    path = tmp_path / "sat.oem"
    ccsds.write_oem(path, eph, "TEST", EPOCH_NS)
    assert path.read_text().startswith("CCSDS_OEM_VERS")
    (back,) = ccsds.read_oem(path)
    np.testing.assert_array_equal(back.epoch_ns, t)
    np.testing.assert_allclose(back.states_m, states, rtol=1e-15, atol=1e-9)
    np.testing.assert_allclose(back.covs_m2, eph.covs_m2, rtol=1e-15)
    assert back.cov_frames == eph.cov_frames
    assert (back.center, back.frame, back.object_name) == ("EARTH", "EME2000", "SAT")


def test_a_byte_order_mark_and_crlf_lines_are_read_past(tmp_path):
    rng = np.random.default_rng(5)
    t = EPOCH_NS + np.arange(4) * 10_000_000_000
    states = rng.normal(size=(4, 6)) * [7e6, 7e6, 7e6, 7e3, 7e3, 7e3]
    eph = ccsds.Ephemeris("SAT", "2030-001A", "EARTH", "EME2000", t, states, t[:0],
                          np.zeros((0, 6, 6)), ())  # fmt: skip
    path = tmp_path / "sat.oem"
    ccsds.write_oem(path, eph, "TEST", EPOCH_NS)
    text = path.read_text()
    path.write_bytes(b"\xef\xbb\xbf" + text.replace("\n", "\r\n").encode())
    (back,) = ccsds.read_oem(path)
    np.testing.assert_allclose(back.states_m, states, rtol=1e-15, atol=1e-9)
    cdm = tmp_path / "c.cdm"
    ccsds.write_cdm(cdm, conjunction(rng), "TEST", EPOCH_NS)
    cdm.write_bytes(b"\xef\xbb\xbf" + cdm.read_bytes())
    assert ccsds.read_cdm(cdm).hardbody_radius_m == 2.0


def test_text_that_is_not_utf8_is_one_input_error(tmp_path):
    bad = tmp_path / "bad.oem"
    bad.write_bytes(b"CCSDS_OEM_VERS = 2.0\n\xff\n")
    with pytest.raises(InputError, match=r"bad.oem: not a valid CCSDS message \(.*0xff"):
        ccsds.read_oem(bad)


def test_a_message_the_library_rejects_is_one_input_error(tmp_path):
    bad = tmp_path / "bad.oem"
    bad.write_text("CCSDS_OEM_VERS = 2.0\nCREATION_DATE = 2030-01-01T00:00:00\nMETA_START\n")
    with pytest.raises(InputError, match=r"bad.oem: not a valid CCSDS message"):
        ccsds.read_oem(bad)
    with pytest.raises(InputError, match=r"nothing.oem: no such file"):
        ccsds.read_oem(tmp_path / "nothing.oem")


def test_a_cdm_is_not_read_as_an_oem(tmp_path):
    rng = np.random.default_rng(2)
    c = conjunction(rng)
    path = tmp_path / "c.cdm"
    ccsds.write_cdm(path, c, "TEST", EPOCH_NS)
    with pytest.raises(InputError, match=r"c.cdm: a CDM, expected an OEM"):
        ccsds.read_oem(path)


def conjunction(rng):
    target = ccsds.CdmObject(
        "OBJECT1", "TARGET", np.array([7e6, 0, 0, 0, 7.5e3, 0]), np.zeros((6, 6)), "NO"
    )
    chaser = ccsds.CdmObject(
        "OBJECT2", "CHASER", np.array([7e6 + 5, 20, 0, 0, 7.5e3, 0]), spd(rng, 1)[0], "YES"
    )
    return ccsds.Conjunction("M-1", EPOCH_NS + 5_000_000_000, np.array([5.0, 20.0, 0.0, 0.0, -0.01, 0.0]),
                             1.25e-4, "RVOPS-PC-SPHERE", 2.0, "EARTH", target, chaser, ("HBR = 2 m (x)",))  # fmt: skip


def test_cdm_round_trip(tmp_path):
    c = conjunction(np.random.default_rng(3))
    path = tmp_path / "c.cdm"
    ccsds.write_cdm(path, c, "TEST", EPOCH_NS)
    text = path.read_text()
    assert "COLLISION_PROBABILITY_METHOD = RVOPS-PC-SPHERE" in text
    assert "MISS_DISTANCE" in text
    back = ccsds.read_cdm(path)
    assert back.tca_ns == c.tca_ns
    assert back.collision_probability == c.collision_probability
    assert back.hardbody_radius_m == 2.0
    assert back.miss_distance_m == pytest.approx(np.hypot(5.0, 20.0))
    np.testing.assert_allclose(back.relative_state_m, c.relative_state_m)
    np.testing.assert_allclose(back.chaser.cov_rtn, c.chaser.cov_rtn, rtol=1e-15)
    np.testing.assert_allclose(back.chaser.state_m, c.chaser.state_m, rtol=1e-15)
    assert (back.target.maneuverable, back.chaser.maneuverable) == ("NO", "YES")


def test_writing_an_invalid_message_fails_before_any_file_appears(tmp_path):
    c = conjunction(np.random.default_rng(4))
    bad = ccsds.Conjunction(**{**c.__dict__, "collision_probability": 1.5})
    path = tmp_path / "c.cdm"
    with pytest.raises(InputError, match=r"c.cdm: not a valid CCSDS message"):
        ccsds.write_cdm(path, bad, "TEST", EPOCH_NS)
    assert list(tmp_path.iterdir()) == []
