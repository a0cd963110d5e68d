"""The patch rule of the entry rate (Gauss-Hermite in the tangent plane at the density's peak)
against an independent brute-force quadrature over the cap of the sphere around the mean's
direction, on random small blobs crossing the surface (the rendezvous encounter)."""

import numpy as np
import pytest

from rvops.safety.entry_rate import HERMITE_AGREEMENT, entry_rate, principal_blocks
from rvops.safety.entry_rate_patch import Q_PATCH, patch_gate, patch_rate
from rvops.safety.sphere_bounds import surface_dual
from tests._support.oracles import inward_speed_reference

PATCH_REL = 1e-6  # accepted patch rates against the reference (its own refinement: ~1e-9)
RADIUS_M = 2.0
RATE_SEEN = 1e-15  # 1/s: nc_floor 1e-12 over a window of ~1,000 s or more is below it
_GH = tuple((z, w / w.sum()) for z, w in (np.polynomial.hermite_e.hermegauss(n) for n in (8, 12)))


def _cap_brute_force(mean, cov, radius, n_theta=500, n_psi=1000):
    """Gauss-Legendre in theta x trapezoid in psi over the cap about the mean's direction (input
    frame, spherical coordinates: no principal frame, no tangent plane, no Gaussian weight),
    out to where the chord from the mean's direction exceeds the mean's distance to the
    surface by 14 of the largest position sigmas (density < exp(-98) of the peak beyond)."""
    A, B, C = cov[:3, :3], cov[3:, :3], cov[3:, 3:]
    a_inv = np.linalg.inv(A)
    q1, q2 = B @ a_inv, C - B @ a_inv @ B.T
    log_z = 0.5 * np.log((2 * np.pi) ** 3 * np.linalg.det(A))
    pole = mean[:3] / np.linalg.norm(mean[:3])
    e1 = np.cross(pole, [1.0, 0, 0] if abs(pole[0]) < 0.9 else [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(pole, e1)
    reach = abs(np.linalg.norm(mean[:3]) - radius) + 14.0 * np.sqrt(np.linalg.eigvalsh(A)[-1])
    theta_max = 2.0 * np.arcsin(min(1.0, reach / (2.0 * radius)))
    x, w = np.polynomial.legendre.leggauss(n_theta)
    theta, w_theta = (x + 1) * theta_max / 2, w * theta_max / 2
    psi = np.arange(n_psi) * 2 * np.pi / n_psi
    t, p = theta[:, None, None], psi[None, :, None]
    u = np.cos(t) * pole + np.sin(t) * (np.cos(p) * e1 + np.sin(p) * e2)
    d = radius * u - mean[:3]
    q = np.einsum("...i,ij,...j->...", d, a_inv, d)
    m = np.einsum("...i,...i->...", u, mean[3:] + d @ q1.T)
    var = np.einsum("...i,ij,...j->...", u, q2, u)
    f = radius**2 * np.sin(t[..., 0]) * np.exp(-0.5 * q - log_z) * inward_speed_reference(m, var)
    return float(np.sum(f.sum(1) * (2 * np.pi / n_psi) * w_theta))


def _crossing_case(rng, sig_lo, sig_hi):
    """A small blob whose mean is a few sigmas from the surface, moving in any direction, with
    a position-velocity correlation and a conditional velocity spread. Sigmas stay above the
    rate's eigenvalue clip (``entry_rate.CLIP_FRACTION`` R): the reference does not clip."""
    rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    sig = np.exp(rng.uniform(np.log(sig_lo), np.log(sig_hi), 3))
    A = rot @ np.diag(sig**2) @ rot.T
    K = rng.normal(size=(3, 3)) * 2e-3
    cov = np.zeros((6, 6))
    cov[:3, :3], cov[3:, :3] = A, K @ A
    cov[:3, 3:] = cov[3:, :3].T
    cov[3:, 3:] = K @ A @ K.T + (rng.uniform(0.0, 0.003) ** 2 + 1e-12) * np.eye(3)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    distance = RADIUS_M + rng.normal() * 3.0 * sig.max()
    return np.r_[direction * distance, rng.normal(size=3) * 0.01], cov


def _patch_rates(mean, cov):
    """(accepted, rate, err) of the patch rule alone, by ``entry_rate``'s acceptance."""
    r = np.array([RADIUS_M])
    blocks, _ = principal_blocks(mean[None], cov[None], r)
    gap2, t = surface_dual(blocks.m, blocks.lam, r)
    if not patch_gate(blocks.lam, t, r)[0]:
        return False, np.nan, np.nan
    coarse, fine = patch_rate(*blocks, r, t, _GH)[0]
    return abs(fine - coarse) <= HERMITE_AGREEMENT * fine, fine, abs(fine - coarse)


@pytest.mark.slow
@pytest.mark.parametrize(
    "sig_lo, sig_hi, seed",
    [(1e-3, 0.02, 1), (5e-3, 0.08, 2), (5e-4, 5e-3, 3)],
    ids=["thin", "near-the-gate", "tiny"],
)
def test_accepted_patch_rates_match_the_cap_quadrature(sig_lo, sig_hi, seed):
    rng = np.random.default_rng(seed)
    accepted = live = 0
    for _ in range(12):
        mean, cov = _crossing_case(rng, sig_lo, sig_hi)
        ok, rate, err = _patch_rates(mean, cov)
        if not ok:
            continue
        accepted += 1
        reference = _cap_brute_force(mean, cov, RADIUS_M)
        # at rates a floor can see (far below, both sides' E[(-X)^+] lose digits in the tail)
        assert rate == pytest.approx(reference, rel=PATCH_REL, abs=RATE_SEEN)
        full, _ = entry_rate(mean, cov, RADIUS_M)  # the transverse rule answers first if it can
        assert full == pytest.approx(reference, rel=PATCH_REL, abs=RATE_SEEN)
        live += reference > RATE_SEEN
    assert accepted >= 6  # the rule answers most small-blob crossings
    assert live >= 3


def test_cap_reference_converges():
    rng = np.random.default_rng(7)
    mean, cov = _crossing_case(rng, 1e-3, 0.02)
    coarse = _cap_brute_force(mean, cov, RADIUS_M)
    fine = _cap_brute_force(mean, cov, RADIUS_M, n_theta=1000, n_psi=2000)
    assert coarse == pytest.approx(fine, rel=1e-9)


def test_gate_declines_patches_not_small_against_the_sphere():
    lam = np.array([[0.5, 0.01, 0.01], [1e-4, 1e-4, 1e-4]])  # sigma 0.7 m vs sigma 1 cm, R = 2 m
    m = np.array([[2.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    r = np.full(2, RADIUS_M)
    _, t = surface_dual(m, lam, r)
    assert patch_gate(lam, t, r).tolist() == [False, True]
    # at the gate's limit the patch at Q_PATCH reaches half the radius
    assert np.sqrt(Q_PATCH * 1e-4) < 0.5 * RADIUS_M


def test_declines_a_grazing_drift():
    """A blob at the surface moving tangentially: nu has a kink across the patch, the two
    orders disagree and the rule declines (another rule answers)."""
    cov = np.diag([1e-4, 1e-4, 1e-4, 1e-10, 1e-10, 1e-10])
    mean = np.array([RADIUS_M, 0.0, 0.0, 0.0, 0.01, 0.0])
    ok, _, _ = _patch_rates(mean, cov)
    assert not ok
    rate, _ = entry_rate(mean, cov, RADIUS_M)
    assert rate == pytest.approx(_cap_brute_force(mean, cov, RADIUS_M), rel=2e-4)
