"""Run keys: a pass is analysed once per (file content, analysis configuration).

key = sha256(file)[:16] + "-" + sha256(canonical analysis options)[:12]. Re-running the batch on
the same files and settings finds every key done (a no-op); editing any analysis setting
(model, estimates or a value of the analysis config) changes every key, so everything is
re-analysed. Settings that do not change the numbers (workers, screenshots, paths) are not in it.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict
from pathlib import Path

from rvops.replay.options import AnalysisOptions
from rvops.replay.read import sha256_file

# Bump when an analysis or the layout of its outputs changes without a config change (a
# recording, epoch table or summary version in docs/recording-layout.md), so that the next
# batch re-analyses every pass into the current layout.
KEY_VERSION = 3
CONTENT_DIGITS = 16
CONFIG_DIGITS = 12


def options_fingerprint(options: AnalysisOptions) -> dict:
    """The analysis settings that determine the outputs, as plain JSON values."""
    return {
        "key_version": KEY_VERSION,
        "model": options.model,
        "estimates": options.estimates,
        "topic": options.topic,
        "frame": options.frame,
        "recover": options.recover,
        "config": asdict(options.config),
    }


def config_hash(options: AnalysisOptions) -> str:
    """sha256 hex of the canonical JSON of ``options_fingerprint`` (sorted keys)."""
    text = json.dumps(options_fingerprint(options), sort_keys=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def run_key(content_sha256: str, options_sha256: str) -> str:
    return f"{content_sha256[:CONTENT_DIGITS]}-{options_sha256[:CONFIG_DIGITS]}"


def content_hash(path: Path) -> str:
    """sha256 hex of the file's bytes (raises OSError if unreadable)."""
    return sha256_file(path)
