"""Open a recording in the Rerun viewer, serve it to a browser, or render it to a PNG.

Three ways to look at a recording, and each says in one line why it cannot work here:

- a native viewer window (needs a display: ``DISPLAY`` or ``WAYLAND_DISPLAY``);
- Rerun's web viewer served on localhost (``serve_web``: the wasm viewer ships in the
  rerun-sdk wheel, nothing is downloaded), opened in any browser on this machine or through
  an SSH tunnel;
- a PNG without a display (``screenshot``): the headless native viewer driven by
  ``rerun.experimental.ViewerClient`` (needs a Vulkan driver; on a machine without a GPU
  Mesa's lavapipe, Debian package ``mesa-vulkan-drivers``), else the native viewer under
  ``xvfb-run`` (Vulkan renderer too: Mesa 22's llvmpipe GL cannot draw R32Float targets).

The viewer's own log and a Rust panic go to a temporary file, not to the terminal: a failure
is reported as one line quoting the viewer's reason.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.parse
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from rvops.errors import InputError, RvopsError

SETTLE_S = 3.0  # wait after opening so the viewer has ingested the file and drawn a frame
SCREENSHOT_TIMEOUT_S = 90.0
WINDOW_CHECK_S = 2.0  # a native viewer that cannot open its window dies within this time
WEB_START_TIMEOUT_S = 30.0
INSTALL_HINT = (
    "install a Vulkan driver (apt-get install mesa-vulkan-drivers) or xvfb "
    "(apt-get install xvfb), or use --web"
)


class ViewerError(RvopsError):
    """The Rerun viewer could not be started or could not render."""


def rerun_executable() -> str:
    """The native ``rerun`` binary of the installed rerun-sdk, else the ``rerun`` on PATH.

    The binary itself rather than the venv's Python wrapper: stopping the wrapper would leave
    the real viewer or web server running.
    """
    with contextlib.suppress(ImportError):
        import rerun_cli

        binary = Path(rerun_cli.__file__).parent / "rerun"
        if binary.exists():
            return str(binary)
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


def has_display() -> bool:
    """True where a native window can open (always on macOS and Windows)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def viewer_reason(log: str) -> str:
    """The one line of a viewer's stderr that says why it failed (a Rust panic's message, an
    ERROR line), without colour codes; '' when there is none."""
    text = re.sub(r"\x1b\[[0-9;]*m", "", log)
    panic = re.search(r"panicked at '([^']+)'|panicked at [^\n]*:\n([^\n]+)", text)
    if panic:
        return (panic.group(1) or panic.group(2)).strip()
    errors = [ln for ln in text.splitlines() if " ERROR " in ln or ln.startswith("Error")]
    return " ".join(errors[-1].split())[:200] if errors else ""


@contextlib.contextmanager
def child_stderr_to_file() -> Iterator[Path]:
    """While inside, this process's stderr (fd 2, inherited by children it spawns) goes to a
    temporary file; yields its path. Children keep writing there after the block."""
    fd, name = tempfile.mkstemp(prefix="rvops-viewer-", suffix=".log")
    saved = os.dup(2)
    sys.stderr.flush()
    os.dup2(fd, 2)
    try:
        yield Path(name)
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)
        os.close(fd)


def _read_log(log: Path) -> str:
    try:
        return log.read_text(errors="replace")
    finally:
        log.unlink(missing_ok=True)


def open_in_viewer(path: Path) -> subprocess.Popen:
    """Spawn a new native viewer window on ``path`` (never reuses a running viewer).

    Without a display, or when the viewer dies at start-up, a ViewerError says so in one
    line and offers the two ways that need no window.
    """
    check_recording(path)
    if not has_display():
        raise ViewerError(
            f"{path}: no display to open a viewer window on (DISPLAY is not set): render a "
            "PNG with --screenshot PNG, or serve the web viewer on localhost with --web"
        )
    log_fd, log_name = tempfile.mkstemp(prefix="rvops-viewer-", suffix=".log")
    # --new: a viewer already listening on 9876 would otherwise swallow the file silently.
    proc = subprocess.Popen(
        [rerun_executable(), "--new", str(path)],
        start_new_session=True,
        stdout=subprocess.DEVNULL,
        stderr=log_fd,
    )
    os.close(log_fd)
    try:
        code = proc.wait(timeout=WINDOW_CHECK_S)
    except subprocess.TimeoutExpired:
        return proc  # still running: the window is up; its log file stays with it
    reason = viewer_reason(_read_log(Path(log_name))) or f"exit {code}"
    raise ViewerError(
        f"{path}: the Rerun viewer could not open a window ({reason}): use --screenshot PNG "
        "or --web"
    )


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class WebViewer:
    """A running web-viewer server: ``url`` opens the recording in a browser."""

    process: subprocess.Popen
    url: str
    log: Path

    def stop(self) -> None:
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.log.unlink(missing_ok=True)


def web_viewer_url(web_port: int, grpc_port: int) -> str:
    """The page of the served web viewer that connects to the server holding the recording."""
    source = urllib.parse.quote(f"rerun+http://127.0.0.1:{grpc_port}/proxy", safe="")
    return f"http://127.0.0.1:{web_port}/?url={source}"


def _end_with_parent() -> None:
    """In the server's child before exec (Linux): SIGTERM when rvops ends, even by SIGKILL,
    so that no server is left serving (prctl PR_SET_PDEATHSIG = 1)."""
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)


def serve_web(path: Path, web_port: int | None = None, grpc_port: int | None = None) -> WebViewer:
    """Serve ``path`` in Rerun's web viewer on 127.0.0.1 (only this machine can connect).

    Returns once the page answers; ``stop()`` ends the server. Ports default to free ones.
    """
    check_recording(path)
    web_port = web_port or free_port()
    grpc_port = grpc_port or free_port()
    log_fd, log_name = tempfile.mkstemp(prefix="rvops-web-", suffix=".log")
    cmd = [
        rerun_executable(), "--serve-web", "--bind", "127.0.0.1",
        "--web-viewer-port", str(web_port), "--port", str(grpc_port), str(path.resolve()),
    ]  # fmt: skip
    env = {**os.environ, "BROWSER": "true", "RERUN_ANALYTICS": "off"}  # never open a browser
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=log_fd, env=env, start_new_session=True,
        preexec_fn=_end_with_parent if sys.platform.startswith("linux") else None,
    )  # fmt: skip
    os.close(log_fd)
    web = WebViewer(proc, web_viewer_url(web_port, grpc_port), Path(log_name))
    deadline = time.monotonic() + WEB_START_TIMEOUT_S
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            reason = viewer_reason(Path(log_name).read_text(errors="replace"))
            web.stop()
            raise ViewerError(
                f"{path}: the Rerun web viewer server stopped at start-up "
                f"({reason or f'exit {proc.returncode}'}); are ports {web_port} and "
                f"{grpc_port} free?"
            )
        with (
            contextlib.suppress(OSError),
            urllib.request.urlopen(f"http://127.0.0.1:{web_port}/", timeout=2),
        ):
            return web
        time.sleep(0.3)
    web.stop()
    raise ViewerError(
        f"{path}: the Rerun web viewer did not answer within {WEB_START_TIMEOUT_S:g} s"
    )


def time_span(path: Path, entity: str = "/metrics/pc/max") -> tuple[int, float] | None:
    """(run epoch as UTC ns, mission elapsed time of the last epoch in s) of the recording,
    or None if it has no epochs."""
    from rerun.chunk import RrdReader

    chunks = RrdReader(str(path)).stream().filter(content=entity, is_static=False).to_chunks()
    epoch_ns, last_ns = None, None
    for c in chunks:
        batch = c.to_record_batch()
        met = batch.column("met").cast("int64").to_numpy(zero_copy_only=False)
        utc = batch.column("utc").cast("int64").to_numpy(zero_copy_only=False)
        if met.size:
            epoch_ns = int(utc[0] - met[0])
            last_ns = max(int(met.max()), last_ns or 0)
    return None if epoch_ns is None else (epoch_ns, last_ns / 1e9)


def screenshot_headless(
    path: Path, png: Path, at_s: float | None = None, settle_s: float = SETTLE_S
) -> None:
    """Render the default blueprint of ``path`` at mission time ``at_s`` (default: last epoch).

    The cursor is set on the ``utc`` timeline, the one the blueprint's time ranges are on.
    """
    import numpy as np
    from rerun.experimental import ViewerClient

    span = time_span(path)
    if at_s is None and span is not None:
        at_s = span[1]
    with child_stderr_to_file() as log:
        try:
            viewer = ViewerClient.spawn(
                headless=True,
                port=free_port(),
                hide_welcome_screen=True,
                executable_path=rerun_executable(),
            )
        except Exception as exc:
            reason = viewer_reason(_read_log(log))  # _read_log removes the log
            raise ViewerError(reason or " ".join(str(exc).split())[:200]) from exc
    try:
        viewer.open(str(path.resolve()))
        time.sleep(settle_s)
        if at_s is not None and span is not None:
            utc = np.datetime64(span[0] + round(float(at_s) * 1e9), "ns")
            viewer.set_time("utc", timestamp=utc, play_state="paused")
            time.sleep(settle_s)
        viewer.save_screenshot(str(png))
    except Exception as exc:
        time.sleep(0.5)  # let a dying viewer finish writing its panic
        reason = viewer_reason(log.read_text(errors="replace"))
        raise ViewerError(reason or " ".join(str(exc).split())[:200]) from exc
    finally:
        with contextlib.suppress(Exception):
            viewer.quit()
        log.unlink(missing_ok=True)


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
        reason = viewer_reason(proc.stderr) or f"exit {proc.returncode}"
        raise ViewerError(f"native viewer under xvfb failed ({reason})")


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
        f"{path}: could not render a screenshot ({'; '.join(failures)}); {INSTALL_HINT}"
    )
