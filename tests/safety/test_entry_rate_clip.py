"""The eigenvalue clip of the entry rate (``entry_rate.CLIP_FRACTION``) against a brute-force
quadrature with the true, unclipped covariance (``thin_axis_entry_rate``): the clip can change
a thin blob's rate by O(1), and the error estimate then covers the difference."""

import numpy as np
import pytest

from rvops.safety.entry_rate import CLIP_FRACTION, entry_rate, screened_rate
from tests._support.oracles import thin_axis_entry_rate

RADIUS_M = 2.0


def _thin_blob(sigma_thin_m, offset_m):
    """Thin along x, the surface normal at (R, 0, 0), the mean offset_m outside, drifting in."""
    cov = np.diag(
        [sigma_thin_m**2, (0.01 * RADIUS_M) ** 2, (0.02 * RADIUS_M) ** 2, 1e-6, 1e-6, 1e-6]
    )
    return np.array([RADIUS_M + offset_m, 0.0, 0.0, -0.01, 0.001, 0.0]), cov


def _random_thin_blob(rng, crossing, align):
    """sigma_min in [1e-7, CLIP_FRACTION] R, the others 3e-3-0.1 R, the mean a few (crossing)
    or 5-12 sigmas along the normal from the surface, the thin axis along it if ``align``."""
    rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    if align:
        rot[:, 0] = direction
        rot, _ = np.linalg.qr(rot)
    sig = RADIUS_M * np.exp(np.r_[rng.uniform(np.log(1e-7), np.log(CLIP_FRACTION)),
                                  rng.uniform(np.log(3e-3), np.log(0.1), 2)])  # fmt: skip
    A = rot @ np.diag(sig**2) @ rot.T
    # v = K r + noise: cov = T blockdiag(A, noise) T^T, T = [[I, 0], [K, I]]
    T = np.eye(6)
    T[3:, :3] = rng.normal(size=(3, 3)) * 2e-3
    inner = np.zeros((6, 6))
    inner[:3, :3] = A
    inner[3:, 3:] = (rng.uniform(0.0, 0.003) ** 2 + 1e-12) * np.eye(3)
    cov = T @ inner @ T.T
    c = rng.uniform(-4.0, 4.0) if crossing else rng.choice([-1.0, 1.0]) * rng.uniform(5.0, 12.0)
    sigma_n = np.sqrt(direction @ A @ direction)
    return np.r_[direction * (RADIUS_M + c * sigma_n), rng.normal(size=3) * 0.01], cov


def test_reference_converges_on_a_thin_blob():
    mean, cov = _thin_blob(3e-5 * RADIUS_M, 6e-5 * RADIUS_M)
    coarse = thin_axis_entry_rate(mean, cov, RADIUS_M)
    fine = thin_axis_entry_rate(mean, cov, RADIUS_M, n_panels=160, n_psi=16384)
    assert coarse == pytest.approx(fine, rel=1e-10)


def test_the_clip_changes_a_thin_crossing_rate_by_order_one_and_the_error_covers_it():
    mean, cov = _thin_blob(3e-5 * RADIUS_M, 6e-5 * RADIUS_M)  # two thin sigmas outside
    reference = thin_axis_entry_rate(mean, cov, RADIUS_M)
    rate, err = entry_rate(mean, cov, RADIUS_M)
    assert rate > 5.0 * reference  # measured: 4.95 against 0.532
    assert err >= abs(rate - reference)
    sr = screened_rate(mean[None], cov[None], RADIUS_M, 1e-12)
    assert sr["err"][0] >= abs(sr["rate"][0] - reference)
    assert not sr["pruned"][0]


def test_no_clip_no_extra_error():
    mean, cov = _thin_blob(2e-4 * RADIUS_M, 4e-4 * RADIUS_M)  # above the clip
    reference = thin_axis_entry_rate(mean, cov, RADIUS_M)
    rate, err = entry_rate(mean, cov, RADIUS_M)
    assert rate == pytest.approx(reference, rel=1e-4)
    assert err < 0.05 * rate


@pytest.mark.slow
@pytest.mark.parametrize("crossing", [True, False], ids=["crossing", "off-surface"])
def test_error_covers_the_clip_on_random_thin_blobs(crossing):
    # a quarter of the reference's default nodes: the clip moves these rates by O(1), the
    # estimate covers the error with a margin of >= 3x the rate, and the coarser reference is
    # within 1e-11 of that margin of the default one on every case (measured)
    rng = np.random.default_rng(11 if crossing else 12)
    for i in range(8):
        mean, cov = _random_thin_blob(rng, crossing, align=i % 2 == 0)
        reference = thin_axis_entry_rate(mean, cov, RADIUS_M, n_panels=40, n_psi=4096)
        rate, err = entry_rate(mean, cov, RADIUS_M)
        assert abs(rate - reference) <= err + 1e-300, (i, rate, reference, err)
