"""The transverse Gauss-Hermite rule's acceptance (orders 8 and 12 agreeing to
``HERMITE_AGREEMENT``) against a brute-force quadrature (``thin_axis_entry_rate``).

Known limit: where nu has a kink across the blob (an almost deterministic velocity, the
radial mean velocity changing sign inside the blob), both orders converge slowly and can agree
by chance: the case below is accepted with an estimate of 6e-8 relative while its error is
5.6e-6 (order 16 is 1e-6 off, order 64 1e-7). The error stays far below the horizon Nc's
target (1e-3, ``horizon_nc``), the estimate does not cover it."""

import numpy as np
import pytest

from rvops.safety.entry_rate import HERMITE_AGREEMENT, entry_rate
from tests._support.oracles import thin_axis_entry_rate

RADIUS_M = 2.0


def _kinked_needle():
    """The 21st draw (seed 5) of a random search over needles and small blobs near the
    sphere: sigmas 0.09-0.5 m, the mean 0.2 m from the centre, moving at 0.13 m/s with a
    conditional speed sigma of 4e-4 m/s."""
    rng = np.random.default_rng(5)
    for _ in range(21):
        rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        sig = np.exp(rng.uniform(np.log(0.02), np.log(0.3), 3)) * RADIUS_M
        sig[0] *= np.exp(rng.uniform(0, np.log(50)))
        A = rot @ np.diag(sig**2) @ rot.T
        T = np.eye(6)
        T[3:, :3] = rng.normal(size=(3, 3)) * 2e-3
        inner = np.zeros((6, 6))
        inner[:3, :3] = A
        inner[3:, 3:] = np.exp(rng.uniform(np.log(1e-4), np.log(0.5))) ** 2 * np.eye(3)
        cov = T @ inner @ T.T
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        dist = RADIUS_M * np.exp(rng.uniform(np.log(0.05), np.log(20)))
        mean = np.r_[d * dist, rng.normal(size=3) * np.exp(rng.uniform(np.log(1e-3), np.log(5)))]
    return mean, cov


def _rate(mean, cov):
    """entry_rate's (rate, err): the transverse rule answers this case (err: its orders'
    difference, within HERMITE_AGREEMENT of the rate)."""
    rate, err = entry_rate(mean, cov, RADIUS_M)
    assert err <= HERMITE_AGREEMENT * rate
    return float(rate), float(err)


@pytest.mark.slow
def test_a_kink_across_the_blob_is_accepted_within_1e_4():
    mean, cov = _kinked_needle()
    rate, _ = _rate(mean, cov)
    reference = thin_axis_entry_rate(mean, cov, RADIUS_M, n_panels=160, n_psi=8192)
    assert rate == pytest.approx(reference, rel=1e-4)


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="known limit: both orders agree by chance across nu's kink")
def test_the_estimate_covers_the_error_across_a_kink():
    mean, cov = _kinked_needle()
    rate, err = _rate(mean, cov)
    reference = thin_axis_entry_rate(mean, cov, RADIUS_M, n_panels=160, n_psi=8192)
    assert err >= abs(rate - reference)
