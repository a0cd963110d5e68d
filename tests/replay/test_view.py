"""rvops view: input checks, and a headless screenshot of a recording (lavapipe Vulkan)."""

from __future__ import annotations

import struct

import pytest

from rvops.cli import main as cli_main
from rvops.errors import InputError
from rvops.replay import rerun_log, viewer
from tests._support.system import vulkan_driver_or_skip

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_missing_recording_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match=r"nothing.rrd: no such recording"):
        viewer.check_recording(tmp_path / "nothing.rrd")


def test_a_file_that_is_not_a_recording_is_rejected(tmp_path):
    f = tmp_path / "fake.rrd"
    f.write_text("not rerun")
    with pytest.raises(InputError, match=r"fake.rrd: not a Rerun .rrd recording"):
        viewer.check_recording(f)


@pytest.mark.slow
def test_screenshot_renders_a_png_headless(tmp_path, synth, capsys):
    vulkan_driver_or_skip()
    rrd = tmp_path / "synth.rrd"
    rerun_log.write_recording(synth, rrd)
    png = tmp_path / "shot.png"
    code = 0
    try:
        cli_main(["view", str(rrd), "--screenshot", str(png), "--at", "1000"])
    except SystemExit as exc:
        code = exc.code or 0
    out, err = capsys.readouterr()
    assert code == 0, err
    assert f"wrote {png}" in out
    data = png.read_bytes()
    assert data[:8] == PNG_MAGIC
    width, height = struct.unpack(">II", data[16:24])  # IHDR
    assert width >= 800
    assert height >= 600
    assert [p.name for p in tmp_path.iterdir() if p.suffix == ".png"] == ["shot.png"]
