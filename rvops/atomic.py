"""Atomic output files: write under a temporary name beside the target, rename when complete.

A crash, an exception or a kill never leaves a half-written output under its final name; an
output that cannot be written (a full disk, a file-size limit, a read-only folder) is one
``OutputError`` naming it, with every temporary removed. Temporaries are named
``.NAME.rvops-tmp-PID.SUFFIX``; the next write into a folder removes those of processes that
are no longer alive (a SIGKILL leaves them). ``check_outputs`` refuses, before any work, an
output that is a folder, lies under a file, sits in a folder that cannot be written, or is one
of the command's inputs, and an input or output whose path is not valid UTF-8 (rvops writes
names into recordings, tables, summaries and reports, which hold text: ``undecodable_path``).
"""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Iterable, Iterator
from pathlib import Path

from rvops.errors import InputError, OutputError

TMP_MARK = ".rvops-tmp"
_TMP_PID = re.compile(re.escape(TMP_MARK) + r"-(\d+)")


def sibling_outputs(
    out: str | os.PathLike, suffix: str, suffixes: Iterable[str]
) -> tuple[Path, ...]:
    """The output family of ``-o OUT``: OUT without a trailing ``suffix``, plus each of ``suffixes``
    (the files one command writes beside each other)."""
    out = Path(out)
    stem = out.with_suffix("") if out.suffix == suffix else out
    return tuple(stem.with_name(stem.name + s) for s in suffixes)


def temp_name(final: Path) -> Path:
    """The temporary path used while ``final`` is being written (same folder, same suffix)."""
    return final.with_name(f".{final.stem}{TMP_MARK}-{os.getpid()}{final.suffix}")


@contextlib.contextmanager
def atomic_path(final: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path to write; on success rename it onto ``final``, else delete it."""
    with atomic_group([final]) as (tmp,):
        yield tmp


@contextlib.contextmanager
def atomic_group(finals: list[str | os.PathLike]) -> Iterator[list[Path]]:
    """Like atomic_path for several files that belong together.

    The last of ``finals`` is the set's commit record: its old version is removed before
    the first rename and it is renamed last, so a kill between renames leaves new files
    without a commit record, never an old commit record beside new files. An OSError while
    writing or renaming becomes an OutputError naming the file (temporaries removed).
    """
    finals = [Path(f) for f in finals]
    tmps = [temp_name(f) for f in finals]
    try:
        for f in finals:
            _make_folder(f)
            remove_stale_temporaries(f.parent, recursive=False)
        yield tmps
        finals[-1].unlink(missing_ok=True)
        for t, f in zip(tmps, finals, strict=True):
            os.replace(t, f)
    except OSError as exc:
        where = _failed_final(exc, tmps, finals)
        _remove(tmps)
        raise OutputError(_cannot_write(where, exc)) from None
    except BaseException:
        _remove(tmps)
        raise


def _failed_final(exc: OSError, tmps: list[Path], finals: list[Path]) -> Path:
    """The output being written when ``exc`` happened: the one it names, else the last whose
    temporary exists (the files of a group are written in order)."""
    for t, f in zip(tmps, finals, strict=True):
        if exc.filename in (str(t), str(f)):
            return f
    started = [f for t, f in zip(tmps, finals, strict=True) if t.exists()]
    return started[-1] if started else finals[0]


def _make_folder(final: Path) -> None:
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise OutputError(
            f"{final}: cannot be written: {_file_above(final)} is a file, not a folder"
        ) from None


def _remove(paths: Iterable[Path]) -> None:
    for p in paths:
        with contextlib.suppress(OSError):
            p.unlink(missing_ok=True)


def _cannot_write(final: Path, exc: OSError) -> str:
    return f"{final}: cannot write ({exc.strerror or exc}); nothing was written"


def _file_above(path: Path) -> Path:
    """The nearest existing ancestor of ``path`` (a file when ``path`` lies under a file)."""
    for parent in path.parents:
        if parent.exists():
            return parent
    return Path(path.anchor)


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True  # someone else's process, or a name we did not make: leave it
    return True


def remove_stale_temporaries(folder: str | os.PathLike, recursive: bool = True) -> int:
    """Delete the temporaries in ``folder`` whose writing process is dead; return the count."""
    folder = Path(folder)
    pattern = f"*{TMP_MARK}-*"
    found = folder.rglob(pattern) if recursive else folder.glob(pattern)
    n = 0
    for p in found:
        m = _TMP_PID.search(p.name)
        if m is None or pid_alive(int(m.group(1))):
            continue
        with contextlib.suppress(OSError):
            p.unlink()
            n += 1
    return n


def check_outputs(
    outputs: Iterable[str | os.PathLike], inputs: Iterable[str | os.PathLike | None] = ()
) -> None:
    """OutputError, before any work, for an output that cannot be written where it is asked
    for, or that would overwrite an input (same resolved path or same file: a hard link)."""
    inputs = [Path(p) for p in inputs if p is not None]
    outputs = [Path(p) for p in outputs]
    for inp in inputs:
        if shown := undecodable_path(inp):
            raise InputError(f"{shown}: {NOT_UTF8}")
    for out in outputs:
        if shown := undecodable_path(out):
            raise OutputError(f"{shown}: {NOT_UTF8}")
        if out.is_dir():
            raise OutputError(f"{out}: is a folder; give a file name for the output")
        above = _file_above(out)
        if not above.is_dir():
            raise OutputError(f"{out}: cannot be written: {above} is a file, not a folder")
        if not os.access(above, os.W_OK | os.X_OK):
            raise OutputError(f"{out}: cannot be written: the folder {above} is read-only")
        for inp in inputs:
            if _same_file(out, inp):
                raise OutputError(
                    f"{out}: would overwrite the input {inp}; give another output name"
                )


NOT_UTF8 = (
    "the path is not valid UTF-8 (\\x.. marks the bytes that are not); rvops writes names "
    "into its outputs, which hold text: rename it"
)


def undecodable_path(path: str | os.PathLike) -> str | None:
    """The path as printable text, its bytes that are not UTF-8 as ``\\xNN``, if it has any
    (Python keeps them as lone surrogates, which no UTF-8 output can hold); None if it is
    valid UTF-8."""
    text = os.fspath(path)
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return os.fsencode(text).decode("utf-8", "backslashreplace")
    return None


def _same_file(a: Path, b: Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False  # one of them does not exist
