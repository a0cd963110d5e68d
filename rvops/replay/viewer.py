"""Open a recording in the Rerun viewer, or render it to a PNG without a display.

Screenshots: first the headless native viewer driven by ``rerun.experimental.ViewerClient``
(needs a Vulkan driver; on a machine without a GPU Mesa's lavapipe, Debian package
``mesa-vulkan-drivers``), then the native viewer under ``xvfb-run`` (Vulkan renderer too:
Mesa 22's llvmpipe GL cannot draw R32Float targets). If neither works the error says what
to install.
"""

from __future__ import annotations

import contextlib
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

from rvops.errors import InputError, RvopsError

SETTLE_S = 3.0  # wait after opening so the viewer has ingested the file and drawn a frame
SCREENSHOT_TIMEOUT_S = 90.0


class ViewerError(RvopsError):
    """The Rerun viewer could not be started or could not render."""


def rerun_executable() -> str:
    """The ``rerun`` CLI next to this Python (the venv's), else the one on PATH."""
    local = Path(sys.executable).parent / "rerun"
    if local.exists():
        return str(local)
    found = shutil.which("rerun")
    if found is None:
        raise ViewerError("the rerun viewer executable was not found (pip install rerun-sdk)")
    return found


def check_recording(path: Path) -> Path:
    """The path if it is a readable .rrd file, else an InputError naming it."""
    if not path.is_file():
        raise InputError(f"{path}: no such recording")
    if path.stat().st_size == 0:
        raise InputError(f"{path}: empty file, not a Rerun recording")
    with path.open("rb") as f:
        magic = f.read(4)
    if magic not in (b"RRF2", b"RRF1", b"RRIS"):
        raise InputError(f"{path}: not a Rerun .rrd recording (bad magic {magic!r})")
    return path


def open_in_viewer(path: Path) -> subprocess.Popen:
    """Spawn a new native viewer window on ``path`` (never reuses a running viewer)."""
    check_recording(path)
    # --new: a viewer already listening on 9876 would otherwise swallow the file silently.
    return subprocess.Popen([rerun_executable(), "--new", str(path)], start_new_session=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def last_epoch_met_s(path: Path, entity: str = "/metrics/pc/max") -> float | None:
    """Mission elapsed time (s) of the last epoch in the recording, or None if it has none."""
    from rerun.chunk import RrdReader

    chunks = RrdReader(str(path)).stream().filter(content=entity, is_static=False).to_chunks()
    ends = []
    for c in chunks:
        met = c.to_record_batch().column("met")
        if len(met):
            ends.append(max(v.value for v in met if v.is_valid))
    return max(ends) / 1e9 if ends else None


def screenshot_headless(
    path: Path, png: Path, at_s: float | None = None, settle_s: float = SETTLE_S
) -> None:
    """Render the default blueprint of ``path`` at mission time ``at_s`` (default: last epoch)."""
    from rerun.experimental import ViewerClient

    if at_s is None:
        at_s = last_epoch_met_s(path)

    viewer = ViewerClient.spawn(
        headless=True,
        port=_free_port(),
        hide_welcome_screen=True,
        executable_path=rerun_executable(),
    )
    try:
        viewer.open(str(path.resolve()))
        time.sleep(settle_s)
        if at_s is not None:
            viewer.set_time("met", duration=float(at_s), play_state="paused")
            time.sleep(settle_s)
        viewer.save_screenshot(str(png))
    finally:
        with contextlib.suppress(Exception):
            viewer.quit()


def screenshot_xvfb(
    path: Path, png: Path, at_s: float | None = None, size: str = "1600x900"
) -> None:
    """Render with the native viewer under a virtual X server (Vulkan renderer).

    The native ``--screenshot-to`` cannot pick a time: ``at_s`` is ignored (first frame).
    """
    xvfb = shutil.which("xvfb-run")
    if xvfb is None:
        raise ViewerError("xvfb-run not found")
    cmd = [
        xvfb, "-a", "-s", f"-screen 0 {size}x24", rerun_executable(), "--new",
        "--renderer", "vulkan", "--window-size", size, "--screenshot-to", str(png), str(path),
    ]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=SCREENSHOT_TIMEOUT_S)
    if proc.returncode != 0 or not png.exists():
        tail = " ".join(proc.stderr.strip().splitlines()[-2:])
        raise ViewerError(f"native viewer under xvfb failed (exit {proc.returncode}): {tail}")


def screenshot(path: Path, png: Path, at_s: float | None = None) -> str:
    """Write a PNG of the recording; returns the method used. Output appears only when complete."""
    from rvops.atomic import atomic_path

    check_recording(path)
    failures = []
    for name, fn in (
        ("headless viewer", screenshot_headless),
        ("xvfb native viewer", screenshot_xvfb),
    ):
        try:
            with atomic_path(png) as tmp:
                fn(path, tmp, at_s)
                if not tmp.exists() or tmp.stat().st_size == 0:
                    raise ViewerError("no image was written")
            return name
        except Exception as exc:  # any failure of one method: try the next, report both
            failures.append(f"{name}: {' '.join(str(exc).split())[:200]}")
    raise ViewerError(
        f"{path}: could not render a screenshot ({'; '.join(failures)}). Install a Vulkan "
        "driver (apt-get install mesa-vulkan-drivers) or xvfb (apt-get install xvfb)"
    )
