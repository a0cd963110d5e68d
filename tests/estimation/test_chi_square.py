"""The chi-square quantiles against scipy.stats.chi2, and analysis without scipy.stats."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from scipy.stats import chi2

from rvops.estimation.chi_square import chi2_isf, chi2_ppf


def test_quantiles_equal_scipy_stats_bit_for_bit():
    rng = np.random.default_rng(7)
    p = np.concatenate([10 ** rng.uniform(-12, -1e-3, 3000), [0.0, 1.0, 1e-4, 0.025, 0.975]])
    dof = np.concatenate([rng.integers(1, 20_000, p.size - 3), [1, 2, 3]])
    assert np.array_equal(chi2_ppf(p, dof), chi2.ppf(p, dof), equal_nan=True)
    assert np.array_equal(chi2_isf(p, dof), chi2.isf(p, dof), equal_nan=True)


def test_quantiles_invert_the_distribution():
    p = np.array([1e-9, 1e-4, 0.025, 0.5, 0.975, 0.999])
    for dof in (1, 3, 60, 3000):
        assert np.allclose(chi2.cdf(chi2_ppf(p, dof), dof), p, rtol=1e-10, atol=0)
        assert np.allclose(chi2.sf(chi2_isf(p, dof), dof), p, rtol=1e-10, atol=0)


def test_no_module_outside_the_trade_validation_loads_scipy_stats():
    # scipy.stats costs ~0.5 CPU-s to import; the analysis needs only its chi2 quantiles
    code = (
        "import importlib, pkgutil, sys, rvops\n"
        "for m in pkgutil.walk_packages(rvops.__path__, 'rvops.'):\n"
        "    if m.name != 'rvops.trade.validation':\n"
        "        importlib.import_module(m.name)\n"
        "print([m for m in sys.modules if m.startswith('scipy.stats')])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
