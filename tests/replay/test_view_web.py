"""rvops view --web: Rerun's web viewer served on localhost, rendered in headless Chromium.

Chromium (Debian package ``chromium``) is driven over the DevTools pipe (tests/_support/cdp.py):
its ``--screenshot`` flag would capture the page before the wasm viewer has drawn.
"""

from __future__ import annotations

import io
import signal
import subprocess
import sys
import time
import urllib.parse
import urllib.request

import numpy as np
import pytest
from PIL import Image

from rvops.replay import rerun_log, viewer
from tests._support.cdp import Chromium
from tests._support.system import chromium_or_skip

VIEWER_DRAW_S = 90.0  # the 43 MB wasm compiles and draws in ~20 s on a loaded 2-core machine
MIN_COLOURS = 200  # the viewer's panels, plots and 3D view; a loading screen has a handful
MIN_PIXEL_STD = 20.0  # grey levels


def colours_and_std(png: bytes) -> tuple[int, float]:
    img = Image.open(io.BytesIO(png)).convert("RGB")
    rgb = np.asarray(img).reshape(-1, 3)
    grey = np.asarray(img.convert("L"), dtype=float)
    return len(np.unique(rgb, axis=0)), float(grey.std())


@pytest.mark.slow
def test_web_viewer_renders_the_recording_in_headless_chromium(tmp_path, synth):
    exe = chromium_or_skip()
    rrd = tmp_path / "synth.rrd"
    rerun_log.write_recording(synth, rrd)
    web = viewer.serve_web(rrd)
    browser = Chromium(exe, tmp_path / "profile")
    try:
        assert web.url.startswith("http://127.0.0.1:")
        browser.goto(web.url)
        deadline = time.monotonic() + VIEWER_DRAW_S
        colours, std = 0, 0.0
        # the viewer's chrome alone has hundreds of colours: wait for the data to be drawn too
        while time.monotonic() < deadline and (colours < MIN_COLOURS or std <= MIN_PIXEL_STD):
            time.sleep(3)
            width = browser.evaluate("(document.querySelector('canvas') || {}).width || 0")
            if width >= 1000:  # the viewer's canvas has taken the window: it is drawing
                png = browser.screenshot()
                colours, std = colours_and_std(png)
        (tmp_path / "web.png").write_bytes(png)
        assert colours >= MIN_COLOURS, f"{colours} colours: the viewer did not draw"
        assert std > MIN_PIXEL_STD
    finally:
        browser.close()
        web.stop()
    assert web.process.poll() is not None


def _view_web_process(tmp_path, synth) -> tuple:
    """(the recording, ``rvops view REC --web`` running in a subprocess)."""
    rrd = tmp_path / "synth.rrd"
    rerun_log.write_recording(synth, rrd)
    proc = subprocess.Popen(
        [sys.executable, "-m", "rvops.cli", "view", str(rrd), "--web"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    return rrd, proc


@pytest.mark.slow
def test_view_web_prints_the_url_and_stops_on_ctrl_c(tmp_path, synth):
    rrd, proc = _view_web_process(tmp_path, synth)
    try:
        line = proc.stdout.readline()
        assert line.startswith(f"serving {rrd} in Rerun's web viewer: open http://127.0.0.1:")
        url = line.split("open ", 1)[1].split()[0]
        with urllib.request.urlopen(url, timeout=10) as page:
            assert b"Rerun" in page.read()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert out.strip() == "web viewer stopped"
    assert err == ""


@pytest.mark.slow
def test_the_web_server_ends_when_rvops_is_killed(tmp_path, synth):
    _, proc = _view_web_process(tmp_path, synth)
    try:
        url = proc.stdout.readline().split("open ", 1)[1].split()[0]
        port = urllib.parse.urlsplit(url).port
        proc.kill()  # SIGKILL: no handler of rvops runs
        proc.wait(timeout=10)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            try:
                urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=1).close()
            except OSError:
                break  # the server is gone
            time.sleep(0.2)
        else:
            pytest.fail(f"the web server on port {port} outlived the killed rvops")
    finally:
        if proc.poll() is None:
            proc.kill()
