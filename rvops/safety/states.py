"""The safety states of an epoch, in increasing priority (rules: ``rvops.safety.monitor``).

Kept apart from the monitor so that outputs (the recording's state lane, the epoch table)
can name the states without loading the assessment's numerics.
"""

from __future__ import annotations

from enum import IntEnum


class SafetyState(IntEnum):
    NOMINAL = 0
    CAUTION = 1
    WARNING = 2
    ABORT = 3
    CAPTURED = 4


STATE_NAMES = tuple(s.name for s in SafetyState)
