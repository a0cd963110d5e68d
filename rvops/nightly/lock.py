"""One nightly batch at a time: an exclusive ``fcntl.flock`` on a lock file.

The kernel drops the lock when the holder exits, however it exits (kill -9 included), so a
crashed batch never leaves a stale lock behind. The holder's pid is written into the file only
to make the second batch's error message useful.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from collections.abc import Iterator
from pathlib import Path

from rvops.errors import LockError


@contextlib.contextmanager
def batch_lock(path: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``path`` for the block; LockError at once if it is held."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode("ascii", "replace").strip() or "unknown"
            raise LockError(
                f"{path}: another rvops nightly is running (pid {holder}); "
                "wait for it to finish or run again later"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the flock
