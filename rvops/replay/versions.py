"""The layout version of each output of ``rvops analyze`` (docs/recording-layout.md,
"Versions"): a renamed, removed or re-defined entity path, column or field bumps it, an added
one does not. Kept apart so that the summary can name all three without importing rerun."""

from __future__ import annotations

RECORDING_LAYOUT_VERSION = 3
EPOCH_TABLE_LAYOUT_VERSION = 2
SUMMARY_SCHEMA_VERSION = 3


def layout_versions() -> dict[str, int]:
    """{output: version} as the summary's ``layout_versions`` carries it."""
    return {
        "recording": RECORDING_LAYOUT_VERSION,
        "epoch_table": EPOCH_TABLE_LAYOUT_VERSION,
        "summary": SUMMARY_SCHEMA_VERSION,
    }
