"""The safety states of an epoch (rules: ``rvops.safety.monitor``; docs/safety.md §6).

Kept apart from the monitor so that outputs (the recording's state lane, the epoch table, the
summary, the nightly report) can name and rank the states without loading the numerics.

Two orders matter and they are different things:

- the integer codes of ``SafetyState`` are stable labels (they never change meaning);
- ``SEVERITY`` ranks the states from the best outcome to the worst, for a pass's
  ``worst_state`` (the nightly badge, the report's sort): CAPTURED < NOMINAL <
  FINAL_APPROACH < CAUTION < NAV_DEGRADED < WARNING < ABORT.

CAPTURED is terminal, and the epochs after the capture epoch (``after_capture``) are where the
pass's collision question has ended (docs/safety.md, "After the capture").
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import IntEnum

import numpy as np


class SafetyState(IntEnum):
    NOMINAL = 0
    CAUTION = 1
    WARNING = 2
    ABORT = 3
    CAPTURED = 4
    NAV_DEGRADED = 5  # the navigation filter is not healthy: the collision verdict is not trusted
    FINAL_APPROACH = 6  # inside the planned capture corridor: a collision course is expected


STATE_NAMES = tuple(s.name for s in SafetyState)

SEVERITY = (
    SafetyState.CAPTURED,
    SafetyState.NOMINAL,
    SafetyState.FINAL_APPROACH,
    SafetyState.CAUTION,
    SafetyState.NAV_DEGRADED,
    SafetyState.WARNING,
    SafetyState.ABORT,
)
SEVERITY_RANK = {s.name: rank for rank, s in enumerate(SEVERITY)}


def severity_rank(name: str | None) -> int:
    """Rank of a state name in ``SEVERITY`` (higher is worse); -1 for None or an unknown name."""
    return SEVERITY_RANK.get(name, -1) if name is not None else -1


def worst_state(names: Iterable[str]) -> str | None:
    """The most severe of the state names (None for no epochs)."""
    names = list(dict.fromkeys(str(n) for n in names))
    return max(names, key=severity_rank) if names else None


def after_capture(states: np.ndarray, captured_before: bool = False) -> np.ndarray:
    """(N,) bool: the epochs after the capture (``states`` (N,) codes; ``captured_before``:
    the pass was captured before the first). CAPTURED is terminal: the pass's collision
    question has ended there, so the horizon Nc and the model comparison are not computed.
    The capture epoch itself is not among them."""
    captured = np.asarray(states) == SafetyState.CAPTURED
    if captured.size == 0:
        return captured
    return captured & np.concatenate([[captured_before], captured[:-1]])
