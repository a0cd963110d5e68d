"""Human formatting of probabilities, fractions and times (expected strings written by hand)."""

from __future__ import annotations

import math

import pytest

from rvops.report.format import fmt_duration, fmt_fraction, fmt_int, fmt_met, fmt_probability


@pytest.mark.parametrize(
    ("p", "text"),
    [
        (None, "—"),
        (math.nan, "—"),
        (0.0, "0"),
        (1.0, "100 %"),
        (0.1234, "12.3 %"),
        (0.001, "0.1 %"),
        (0.00099, "9.9×10⁻⁴"),
        (4.5e-05, "4.5×10⁻⁵"),
        (1.23e-12, "1.2×10⁻¹²"),
    ],
)
def test_probability_percent_then_scientific(p, text):
    assert fmt_probability(p) == text


@pytest.mark.parametrize(
    ("t", "text"),
    [
        (None, "—"),
        (0.0, "T+0:00"),
        (59.6, "T+1:00"),
        (754.0, "T+12:34"),
        (3723.0, "T+1:02:03"),
        (-5.0, "T-0:05"),
    ],
)
def test_mission_elapsed_time(t, text):
    assert fmt_met(t) == text


@pytest.mark.parametrize(
    ("s", "text"),
    [(None, "—"), (0.0, "0 s"), (42.04, "42.0 s"), (725.0, "12 min 05 s"), (7380.0, "2 h 03 min")],
)
def test_duration(s, text):
    assert fmt_duration(s) == text


def test_fraction_and_int():
    assert fmt_fraction(0.94737) == "94.7 %"
    assert fmt_fraction(None) == "—"
    assert fmt_int(1234567) == "1 234 567"
    assert fmt_int(None) == "—"
