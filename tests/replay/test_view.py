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


PANIC_LOG = """\x1b[2m2026-12-16T18:44:05Z\x1b[0m \x1b[32m INFO\x1b[0m re_grpc_server: Listening
thread 'main' panicked at 'Failed to get render context'
re_viewer/src/app/mod.rs:1425
stack backtrace:
   6: core::panicking::panic_fmt
"""


def test_viewer_reason_is_the_panic_message_without_colour_codes():
    assert viewer.viewer_reason(PANIC_LOG) == "Failed to get render context"
    assert viewer.viewer_reason("\x1b[32m INFO\x1b[0m all fine\n") == ""


def run_cli(args: list[str]) -> int:
    try:
        cli_main(args)
    except SystemExit as exc:
        return int(exc.code or 0)
    return 0


def test_without_a_display_view_exits_1_offering_screenshot_and_web(
    tmp_path, synth, monkeypatch, capfd
):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(viewer.sys, "platform", "linux")
    rrd = tmp_path / "synth.rrd"
    rerun_log.write_recording(synth, rrd)
    code = run_cli(["view", str(rrd)])
    out, err = capfd.readouterr()
    assert code == 1
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "no display" in lines[0]
    assert "--screenshot" in lines[0]
    assert "--web" in lines[0]


@pytest.mark.slow
def test_a_failed_screenshot_is_one_line_naming_the_viewers_reason(
    tmp_path, synth, monkeypatch, capfd
):
    # No Vulkan driver manifest: the headless viewer panics at start-up (and xvfb, where
    # installed, fails the same way); the panic's 35 lines must not reach the terminal.
    monkeypatch.setenv("VK_ICD_FILENAMES", str(tmp_path / "no-driver.json"))
    rrd = tmp_path / "synth.rrd"
    rerun_log.write_recording(synth, rrd)
    png = tmp_path / "shot.png"
    code = run_cli(["view", str(rrd), "--screenshot", str(png)])
    out, err = capfd.readouterr()
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"rvops: error: {rrd}: could not render a screenshot")
    assert "mesa-vulkan-drivers" in lines[0]
    assert not png.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["synth.rrd"]
