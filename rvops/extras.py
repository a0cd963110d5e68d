"""Optional parts of the install: which command needs which extra of ``pyproject.toml``.

The base install (``pip install -e .``) is the main job: simulate, analyze, view, export,
plan. The figures of the report, the nightly batch and ``rvops plan --plot`` need the
``report`` extra (matplotlib, Pillow); trade studies need ``trade`` (Dask + the report's
figures). A command that lacks its extra stops with one line saying what to install.
"""

from __future__ import annotations

import importlib.util

from rvops.errors import MissingExtraError

EXTRAS: dict[str, tuple[str, ...]] = {
    "report": ("matplotlib", "PIL"),
    "trade": ("dask", "distributed", "matplotlib", "PIL"),
}


def missing_modules(extra: str) -> list[str]:
    """The modules of ``extra`` that cannot be imported here."""
    return [m for m in EXTRAS[extra] if importlib.util.find_spec(m) is None]


def require_extra(extra: str, feature: str) -> None:
    """Raise MissingExtraError (one line: what to install) unless ``extra`` is installed."""
    missing = missing_modules(extra)
    if missing:
        raise MissingExtraError(
            f"{feature} needs the '{extra}' extra ({', '.join(missing)} not installed): "
            f"pip install 'rvops[{extra}]'"
        )
