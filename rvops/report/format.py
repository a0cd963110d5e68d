"""Numbers for people: probabilities as percent (scientific below 0.1 %), times as T+h:mm:ss.

Every function returns HTML-safe text ("—" for a value that does not apply).
"""

from __future__ import annotations

import math

NONE = "—"
PERCENT_FROM = 1e-3  # probabilities at or above this are shown as percent, below in 10^k form
_SUPERSCRIPT = str.maketrans("-0123456789", "⁻⁰¹²³⁴⁵⁶⁷⁸⁹")


def fmt_probability(p: float | None) -> str:
    """12.3 %, 0.412 %, 4.5×10⁻⁵, 0; '—' for None/NaN."""
    if p is None or not math.isfinite(p):
        return NONE
    if p == 0:
        return "0"
    if p >= PERCENT_FROM:
        return f"{p * 100:.3g} %"
    mantissa, exponent = f"{p:.1e}".split("e")
    return f"{mantissa}×10{str(int(exponent)).translate(_SUPERSCRIPT)}"


def fmt_fraction(f: float | None) -> str:
    """A plain fraction as percent with one decimal: 94.7 %."""
    if f is None or not math.isfinite(f):
        return NONE
    return f"{f * 100:.1f} %"


def fmt_met(t_s: float | None) -> str:
    """Mission elapsed time T+h:mm:ss (or T+m:ss under an hour)."""
    if t_s is None or not math.isfinite(t_s):
        return NONE
    sign = "-" if t_s < 0 else "+"
    total = int(round(abs(t_s)))
    h, rem = divmod(total, 3600)
    m, s = divmod(rem, 60)
    return f"T{sign}{h}:{m:02d}:{s:02d}" if h else f"T{sign}{m}:{s:02d}"


def fmt_duration(s: float | None) -> str:
    """42.0 s, 12 min 05 s, 2 h 03 min."""
    if s is None or not math.isfinite(s):
        return NONE
    if s < 60:
        return f"{s:.1f} s" if s else "0 s"
    total = int(round(s))
    if total < 3600:
        return f"{total // 60} min {total % 60:02d} s"
    return f"{total // 3600} h {total % 3600 // 60:02d} min"


def fmt_int(n: int | None) -> str:
    return NONE if n is None else f"{n:,}".replace(",", " ")
