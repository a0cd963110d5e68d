"""Colour and label of each safety state, for every output that draws states (the recording's
state lane, the report's badges and plots).

The states themselves come from ``rvops.safety.states.STATE_NAMES``: a state added there gets
a colour from ``FALLBACK_COLORS`` and a label from its name until it is given its own here.
"""

from __future__ import annotations

import numpy as np

from rvops.safety.states import STATE_NAMES

# name -> (colour #RRGGBB, label)
STYLES: dict[str, tuple[str, str]] = {
    "NOMINAL": ("#4CAF50", "Nominal"),
    "CAUTION": ("#FBC02D", "Caution (ellipsoid hit)"),
    "WARNING": ("#FF9800", "Warning (Pc > threshold)"),
    "ABORT": ("#F44336", "Abort"),
    "CAPTURED": ("#2196F3", "Captured"),
    "NAV_DEGRADED": ("#9C27B0", "Navigation degraded"),
    "FINAL_APPROACH": ("#00ACC1", "Final approach (capture expected)"),
}
# For states not in STYLES, in order of appearance in STATE_NAMES.
FALLBACK_COLORS = ("#795548", "#607D8B", "#E91E63", "#3F51B5", "#827717", "#004D40")


def state_color(name: str) -> str:
    """#RRGGBB of the state ``name``."""
    if name in STYLES:
        return STYLES[name][0]
    unknown = [s for s in STATE_NAMES if s not in STYLES]
    i = unknown.index(name) if name in unknown else len(unknown)
    return FALLBACK_COLORS[i % len(FALLBACK_COLORS)]


def state_label(name: str) -> str:
    return STYLES[name][1] if name in STYLES else name.replace("_", " ").capitalize()


def state_colors_rgba(names=STATE_NAMES) -> np.ndarray:
    """0xRRGGBBAA (uint32) per state, for Rerun's StateConfiguration."""
    return np.array([int(state_color(n)[1:], 16) << 8 | 0xFF for n in names], dtype=np.uint32)
