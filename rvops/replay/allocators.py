"""The output libraries' allocators set to give the memory a batch frees back to the system.

Every batch of a streamed pass builds its Rerun chunks, its polars frame and its arrow table
and frees them before the next batch; Rerun (mimalloc), polars (jemalloc) and pyarrow (its
memory pool) would otherwise keep those pages cached for reuse, so that a long pass's
resident set carries them on top of its working set. The allocators read these settings
from the environment once, when their library loads: ``release_freed_memory`` sets them as
defaults (a value the user set wins) and has no effect once the libraries are loaded.
"""

from __future__ import annotations

import os

RELEASE_FREED_MEMORY = {
    "MIMALLOC_PURGE_DELAY": "0",  # Rerun: freed pages go back to the system at once
    "_RJEM_MALLOC_CONF": "dirty_decay_ms:0,muzzy_decay_ms:0",  # polars' (prefixed) jemalloc
    "ARROW_DEFAULT_MEMORY_POOL": "system",  # pyarrow: the C library's malloc, no cache of its own
}


def release_freed_memory() -> None:
    """Set the allocators' settings (``RELEASE_FREED_MEMORY``) where the user set none."""
    for name, value in RELEASE_FREED_MEMORY.items():
        os.environ.setdefault(name, value)
