"""Progress bars on stderr (tqdm), silent with ``quiet``."""

from __future__ import annotations

import sys

from tqdm import tqdm


def progress_bar(total: int | None, desc: str, quiet: bool = False, unit: str = "it") -> tqdm:
    """A tqdm bar on stderr; disabled (no output at all) when ``quiet``."""
    return tqdm(
        total=total,
        desc=desc,
        unit=unit,
        file=sys.stderr,
        disable=quiet,
        leave=False,
        dynamic_ncols=True,
        mininterval=0.25,
    )
