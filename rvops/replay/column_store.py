"""Per-epoch columns between the filter and the assessment of a pass: in memory, or spilled to
anonymous temporary files so that a pass of any length keeps a bounded resident set.

``ColumnStore(columns, spill)`` takes batches of rows (``append``) and gives back any range of
them (``read``), bit for bit. Spilled columns are written sequentially and read with explicit
reads at an offset (no memory map: mapped pages would count in the resident set); the files
have no name and vanish with the process.
"""

from __future__ import annotations

import tempfile
from typing import IO

import numpy as np


class ColumnStore:
    """Rows of fixed-shape columns: ``columns`` maps name -> (dtype, row shape)."""

    def __init__(self, columns: dict[str, tuple[str, tuple[int, ...]]], spill: bool) -> None:
        self.columns = {name: (np.dtype(dt), tuple(shape)) for name, (dt, shape) in columns.items()}
        self.rows = 0
        self._files: dict[str, IO[bytes]] | None = None
        self._parts: dict[str, list[np.ndarray]] = {name: [] for name in self.columns}
        if spill:  # open for the store's life; ``close`` (or the process's end) removes them
            self._files = {
                name: tempfile.TemporaryFile(prefix="rvops-")  # noqa: SIM115
                for name in self.columns
            }

    def append(self, **values: np.ndarray) -> None:
        """Add rows: one array per column, all with the same number of rows."""
        n = None
        for name, (dtype, shape) in self.columns.items():
            a = np.ascontiguousarray(values[name], dtype=dtype).reshape((-1, *shape))
            n = a.shape[0] if n is None else n
            if a.shape[0] != n:
                raise ValueError(
                    f"ColumnStore.append: column {name} has {a.shape[0]} rows, not {n}"
                )
            if self._files is None:
                self._parts[name].append(a)
            else:
                self._files[name].write(a.tobytes())
        self.rows += n or 0

    def read(
        self, start: int, stop: int, names: tuple[str, ...] | None = None
    ) -> dict[str, np.ndarray]:
        """Rows start..stop-1 of every column (or of the columns ``names``)."""
        stop = min(stop, self.rows)
        count = max(stop - start, 0)
        out = {}
        for name in names or tuple(self.columns):
            dtype, shape = self.columns[name]
            if self._files is None:
                whole = self._joined(name)
                out[name] = whole[start:stop]
                continue
            f = self._files[name]
            row = dtype.itemsize * int(np.prod(shape, dtype=np.int64))
            f.seek(start * row)
            buf = f.read(count * row)
            out[name] = np.frombuffer(buf, dtype=dtype).reshape((count, *shape)).copy()
        return out

    def _joined(self, name: str) -> np.ndarray:
        parts = self._parts[name]
        if len(parts) != 1:
            dtype, shape = self.columns[name]
            self._parts[name] = [np.concatenate(parts) if parts else np.zeros((0, *shape), dtype)]
        return self._parts[name][0]

    def close(self) -> None:
        for f in (self._files or {}).values():
            f.close()
        self._files = None if self._files is None else {}
