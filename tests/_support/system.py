"""Tests that need a system (Debian) package pip cannot install skip when it is missing.

A test never installs anything: `.ci/run` installs these packages, so CI runs every test; on
a developer's machine the skip message names the package and the command that installs it.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

# Where the Vulkan loader looks for driver manifests (its documented system-wide folders).
VULKAN_ICD_FOLDERS = (
    "/usr/share/vulkan/icd.d",
    "/usr/local/share/vulkan/icd.d",
    "/etc/vulkan/icd.d",
)


def skip_without(package: str) -> None:
    pytest.skip(f"needs Debian package {package} (apt-get install {package})")


def chromium_or_skip() -> str:
    """Path of the ``chromium`` executable (headless report rendering)."""
    exe = shutil.which("chromium")
    if exe is None:
        skip_without("chromium")
    return exe


def vulkan_driver_or_skip() -> None:
    """The headless Rerun viewer renders through Vulkan: on a machine without a GPU, Mesa's
    lavapipe software driver (Debian package ``mesa-vulkan-drivers``)."""
    if os.environ.get("VK_ICD_FILENAMES") or os.environ.get("VK_DRIVER_FILES"):
        return
    if not any(any(Path(d).glob("*.json")) for d in VULKAN_ICD_FOLDERS if Path(d).is_dir()):
        skip_without("mesa-vulkan-drivers")
