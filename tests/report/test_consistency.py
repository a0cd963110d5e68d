"""NIS consistency fraction against chi-square table values and a Monte Carlo run."""

from __future__ import annotations

import numpy as np
import pytest

from rvops.report.consistency import nis_consistency

# chi2(3) 2.5 % and 97.5 % quantiles from a standard table (e.g. NIST/SEMATECH e-Handbook
# 1.3.6.7.4): 0.216 and 9.348, printed to 3 decimals.
CHI2_3_LOW, CHI2_3_HIGH = 0.216, 9.348
TABLE_TOL = 5e-4  # the table's rounding
MC_SAMPLES = 20_000
MC_SIGMAS = 4.0  # binomial error bar width for the Monte Carlo fraction


def test_bounds_are_the_chi2_3_95_percent_interval():
    c = nis_consistency([1.0])
    assert c.lower == pytest.approx(CHI2_3_LOW, abs=TABLE_TOL)
    assert c.upper == pytest.approx(CHI2_3_HIGH, abs=TABLE_TOL)


def test_fraction_counts_finite_values_inside_the_bounds():
    c = nis_consistency([0.1, 1.0, 5.0, 9.0, 20.0, np.nan])
    assert c.samples == 5
    assert c.fraction_inside == pytest.approx(3 / 5)


def test_no_nis_gives_none():
    c = nis_consistency([np.nan, np.nan])
    assert c.fraction_inside is None
    assert c.samples == 0


def test_consistent_filter_monte_carlo_is_95_percent():
    rng = np.random.default_rng(11)
    nis = np.sum(rng.standard_normal((MC_SAMPLES, 3)) ** 2, axis=1)  # chi2(3) by construction
    sigma = np.sqrt(0.95 * 0.05 / MC_SAMPLES)
    assert abs(nis_consistency(nis).fraction_inside - 0.95) < MC_SIGMAS * sigma
