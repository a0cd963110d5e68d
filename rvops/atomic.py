"""Atomic output files: write under a temporary name beside the target, rename when complete.

A crash, an exception or a kill never leaves a half-written output under its final name.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

TMP_MARK = ".rvops-tmp"


def temp_name(final: Path) -> Path:
    """The temporary path used while ``final`` is being written (same folder, same suffix)."""
    return final.with_name(f".{final.stem}{TMP_MARK}-{os.getpid()}{final.suffix}")


@contextlib.contextmanager
def atomic_path(final: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path to write; on success rename it onto ``final``, else delete it."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(final)
    try:
        yield tmp
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, final)


@contextlib.contextmanager
def atomic_group(finals: list[str | os.PathLike]) -> Iterator[list[Path]]:
    """Like atomic_path for several files that belong together: all are renamed or none."""
    finals = [Path(f) for f in finals]
    for f in finals:
        f.parent.mkdir(parents=True, exist_ok=True)
    tmps = [temp_name(f) for f in finals]
    try:
        yield tmps
    except BaseException:
        for t in tmps:
            t.unlink(missing_ok=True)
        raise
    for t, f in zip(tmps, finals, strict=True):
        os.replace(t, f)


def remove_stale_temporaries(folder: str | os.PathLike) -> int:
    """Delete temporaries left by a killed process in ``folder`` (recursively); return the count."""
    n = 0
    for p in Path(folder).rglob(f"*{TMP_MARK}-*"):
        with contextlib.suppress(OSError):
            p.unlink()
            n += 1
    return n
