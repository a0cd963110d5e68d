"""numba's disk cache for rvops's kernels, invalidated by a change to any source they compile.

numba stamps a cached kernel with its own file's content only, but a kernel also compiles
the helpers it calls from other modules (``entry_rate_band`` calls ``entry_rate_kernel``'s)
and freezes the constants it reads from them (``jit.EXP_ZERO_BELOW``, the iteration counts
of ``ellipsoid``). After such a module changes, a checkout whose kernel file did not would
load the kernel compiled against the old helper: old numbers, silently. rvops's kernels are
stamped with their own file's hash and ``sources_stamp`` of the ``kernel_sources``: every
rvops module that compiles (imports numba or ``rvops.safety.jit``) and the rvops modules
those import. A change to any of them makes every rvops kernel compile again, once; numba's
locators otherwise stay as they are (beside the source, ``NUMBA_CACHE_DIR`` when set, or the
user-wide directory).
"""

from __future__ import annotations

import functools
import hashlib
import re
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from numba.core import caching

PACKAGE_DIR = Path(__file__).resolve().parents[1]  # rvops/
_COMPILES = ("import numba", "rvops.safety.jit import")
_RVOPS_IMPORT = re.compile(r"^\s*(?:from|import)\s+(rvops(?:\.\w+)*)", re.MULTILINE)


def _module_file(name: str) -> Path | None:
    """The source of an rvops module ``rvops.a.b`` (a.b.py or a/b/__init__.py), if any."""
    base = PACKAGE_DIR.parent.joinpath(*name.split("."))
    for path in (base.with_suffix(".py"), base / "__init__.py"):
        if path.is_file():
            return path
    return None


def kernel_sources() -> list[Path]:
    """The modules a kernel may compile code or constants from: every rvops module that
    compiles, and the rvops modules it imports (sorted)."""
    found: set[Path] = set()
    for path in PACKAGE_DIR.rglob("*.py"):
        text = path.read_text(encoding="utf-8")
        if any(marker in text for marker in _COMPILES):
            found.add(path)
            found.update(f for m in _RVOPS_IMPORT.findall(text) if (f := _module_file(m)))
    return sorted(found)


def sources_stamp(paths: Iterable[Path], root: Path = PACKAGE_DIR) -> str:
    """SHA-256 of the files' names (relative to ``root``) and contents."""
    digest = hashlib.sha256()
    for path in paths:
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


@functools.cache
def kernel_sources_stamp() -> str:
    """``sources_stamp`` of the ``kernel_sources``, once per process (~10 ms)."""
    return sources_stamp(kernel_sources())


class _StampedWithKernelSources:
    """A numba locator for rvops's own files whose stamp adds ``kernel_sources_stamp``."""

    def get_source_stamp(self) -> Any:
        return super().get_source_stamp(), kernel_sources_stamp()  # type: ignore[misc]

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> Any:
        if not Path(py_file).resolve().is_relative_to(PACKAGE_DIR):
            return None
        return super().from_function(py_func, py_file)  # type: ignore[misc]


def _numba_class(name: str) -> Any:
    """A class of numba.core.caching by its public or (numba < 0.61) underscored name."""
    return getattr(caching, name, None) or getattr(caching, "_" + name)


LOCATORS = tuple(
    type(
        f"Stamped{name}", (_StampedWithKernelSources, _numba_class(name)), {"__module__": __name__}
    )
    for name in ("UserProvidedCacheLocator", "InTreeCacheLocator", "UserWideCacheLocator")
)


def install() -> None:
    """Put the stamped locators first in numba's list (once): numba tries them in order and
    takes the first that accepts a function; they accept only rvops's."""
    classes = _numba_class("CacheImpl")._locator_classes
    if not any(c in classes for c in LOCATORS):
        classes[:0] = LOCATORS
