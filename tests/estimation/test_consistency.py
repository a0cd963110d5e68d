"""NEES / chi2 bound helpers against direct sampling of chi-square variables."""

import numpy as np
import pytest
from scipy.stats import chi2

from rvops.estimation.consistency import chi2_bounds, nees
from tests._support.consistency import summarize

SAMPLES = 200_000
COVERAGE_TOL = 0.005  # binomial std. err. of a 95 % coverage over 2e5 draws: 0.05 %


def test_nees_of_a_known_error():
    P = np.array([[4.0, 0.0], [0.0, 9.0]])
    assert nees([2.0, 3.0], P) == pytest.approx(2.0)
    np.testing.assert_allclose(
        nees(np.ones((5, 4, 2)), np.broadcast_to(P, (5, 4, 2, 2))), 1 / 4 + 1 / 9
    )


@pytest.mark.parametrize(("dof", "runs"), [(3, 1), (6, 1), (6, 50)])
def test_bounds_cover_95_percent_of_run_averages(dof, runs):
    rng = np.random.default_rng(dof * 100 + runs)
    avg = rng.chisquare(dof, (SAMPLES, runs)).mean(axis=1)
    lo, hi = chi2_bounds(dof, runs)
    assert np.mean((avg >= lo) & (avg <= hi)) == pytest.approx(0.95, abs=COVERAGE_TOL)


def test_summary_of_consistent_gaussian_errors():
    rng = np.random.default_rng(1)
    e = rng.standard_normal((50, 400, 6))
    s = summarize(nees(e, np.eye(6)), dof=6)
    assert s.lower == pytest.approx(chi2.ppf(0.025, 300) / 50)
    assert 0.92 <= s.fraction_inside <= 0.98
    s_bad = summarize(nees(e * 1.2, np.eye(6)), dof=6)
    assert s_bad.fraction_inside < 0.2
