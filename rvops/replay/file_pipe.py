"""A file written by a library's own (non-Python) writer, through Python.

Rerun's file sink writes from a Rust thread: a full disk or a file-size limit there is only a
log line, a later RuntimeError, or a hang. ``piped_to(path)`` yields the path of a FIFO for
such a writer; a Python thread copies whatever arrives into ``path``, so the write errors are
Python's OSError (raised when the block ends), and the bytes are exactly the writer's. After
an error the thread keeps draining the pipe, so the writer never blocks on it.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

_BLOCK = 1 << 20


@contextlib.contextmanager
def piped_to(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a FIFO path; what is written into it (until the writer closes it) lands in
    ``path``. A write error of ``path`` is raised as OSError when the block ends."""
    folder = Path(tempfile.mkdtemp(prefix="rvops-pipe-"))
    fifo = folder / "pipe"
    try:
        os.mkfifo(fifo)
        pump = _Pump(fifo, Path(path))
        pump.start()
        try:
            yield fifo
        finally:
            pump.finish()
        if pump.error is not None:
            raise pump.error
    finally:
        shutil.rmtree(folder, ignore_errors=True)


class _Pump(threading.Thread):
    def __init__(self, fifo: Path, target: Path):
        super().__init__(name="rvops-pipe", daemon=True)
        self.fifo, self.target = fifo, target
        self.opened = threading.Event()
        self.error: OSError | None = None

    def run(self) -> None:
        with open(self.fifo, "rb") as src:
            self.opened.set()
            try:
                with open(self.target, "wb") as dst:
                    while block := src.read(_BLOCK):
                        dst.write(block)
            except OSError as exc:
                self.error = exc
                while src.read(_BLOCK):  # drain: the writer must not block on a full pipe
                    pass

    def finish(self) -> None:
        """Wait for the copy; if the writer never opened the pipe, open it here so the thread
        sees an end of file."""
        if not self.opened.is_set():
            with open(self.fifo, "wb"):
                pass
        self.join()
