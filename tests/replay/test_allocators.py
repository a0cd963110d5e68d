"""``release_freed_memory``: the allocators' settings are defaults, a user's value wins, and
``rvops analyze`` sets them before the output libraries load (a fresh process)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from rvops.replay.allocators import RELEASE_FREED_MEMORY, release_freed_memory

SAMPLE = Path(__file__).resolve().parents[2] / "recordings" / "sample_pass.mcap"


def test_the_settings_are_defaults_and_a_users_value_wins(monkeypatch):
    for name in RELEASE_FREED_MEMORY:
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("MIMALLOC_PURGE_DELAY", "25")
    release_freed_memory()
    import os

    assert os.environ["MIMALLOC_PURGE_DELAY"] == "25"
    for name, value in RELEASE_FREED_MEMORY.items():
        if name != "MIMALLOC_PURGE_DELAY":
            assert os.environ[name] == value


_CHILD = r"""
import json, os, sys
import rvops.replay.allocators as allocators
seen = {}
original = allocators.release_freed_memory
def watched():
    seen["loaded"] = [m for m in ("rerun_bindings", "polars", "pyarrow") if m in sys.modules]
    original()
import rvops.replay.analyze as analyze
analyze.release_freed_memory = watched
from rvops.replay.options import AnalysisOptions
analyze.analyze_file(sys.argv[1], sys.argv[2], AnalysisOptions(quiet=True))
print(json.dumps({"loaded": seen["loaded"],
                  "env": {k: os.environ.get(k) for k in allocators.RELEASE_FREED_MEMORY},
                  "after": [m for m in ("rerun_bindings", "polars", "pyarrow") if m in sys.modules]}))
"""


def test_analyze_sets_them_before_the_output_libraries_load(tmp_path, monkeypatch):
    for name in RELEASE_FREED_MEMORY:
        monkeypatch.delenv(name, raising=False)
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(SAMPLE), str(tmp_path / "s.rrd")],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    seen = json.loads(proc.stdout.strip().splitlines()[-1])
    assert seen["loaded"] == []
    # polars puts its own jemalloc defaults first on import; jemalloc takes an option's last value
    for name, value in RELEASE_FREED_MEMORY.items():
        assert seen["env"][name].endswith(value), name
    assert set(seen["after"]) == {"rerun_bindings", "polars", "pyarrow"}
