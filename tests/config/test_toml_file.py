"""Reading TOML files strictly (one ConfigError naming the file) and writing them back."""

import os
import tomllib

import pytest

from rvops.config.toml_file import MAX_FILE_BYTES, read_toml, to_toml
from rvops.errors import ConfigError


def test_reads_a_document(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('[run]\nname = "x"\n')
    assert read_toml(path, "scenario") == {"run": {"name": "x"}}


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match=r"none\.toml: scenario file not found"):
        read_toml(tmp_path / "none.toml", "scenario")


def test_directory(tmp_path):
    (tmp_path / "d.toml").mkdir()
    with pytest.raises(
        ConfigError, match=r"d\.toml: is a directory; the trade file must be a regular file"
    ):
        read_toml(tmp_path / "d.toml", "trade")


def test_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "p.toml"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match=r"p\.toml: not a regular file"):
        read_toml(fifo, "plan")


def test_invalid_utf8_names_the_byte(tmp_path):
    path = tmp_path / "b.toml"
    path.write_bytes(b'name = "ok"\n\xff\n')
    with pytest.raises(
        ConfigError, match=r"b\.toml: plan file is not UTF-8 text \(byte 0xff at offset 12\)"
    ):
        read_toml(path, "plan")


def test_a_byte_order_mark_is_read_past(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b'\xef\xbb\xbf[run]\nname = "x"\n')
    assert read_toml(path, "scenario") == {"run": {"name": "x"}}
    path.write_bytes(b'\xef\xbb\xbfname = "ok"\n\xff\n')
    with pytest.raises(ConfigError, match=r"byte 0xff at offset 15\)"):
        read_toml(path, "plan")


def test_syntax_error_names_line_and_column(tmp_path):
    path = tmp_path / "t.toml"
    path.write_text("[run\n")
    with pytest.raises(ConfigError, match=r"t\.toml: not valid TOML: .*line 1, column 5"):
        read_toml(path, "scenario")


def test_oversized_file(tmp_path):
    path = tmp_path / "big.toml"
    with path.open("wb") as f:
        f.truncate(MAX_FILE_BYTES + 1)
    with pytest.raises(
        ConfigError, match=r"big\.toml: \d+ bytes is too large for a nightly config"
    ):
        read_toml(path, "nightly config")


def test_writer_round_trips_through_tomllib():
    doc = {
        "run": {"name": 'a "quoted"\\ name\nline2\x7f', "seed": 3, "ok": True, "x": 1e-300},
        "sensor": {"sigma_m": [0.1, 0.2, 0.3]},
        "maneuver": [
            {"t_s": 1.0, "dv_ric_mps": [0.0, 1.5, -2.0]},
            {"t_s": 2.5, "dv_ric_mps": [1, 2, 3]},
        ],
    }
    assert tomllib.loads(to_toml(doc)) == doc


def test_writer_refuses_non_finite_numbers():
    with pytest.raises(ValueError, match="non-finite"):
        to_toml({"run": {"x": float("nan")}})
