"""The split rule of Hall's collision rate on diffuse covariances (a filter that lost its
fixes: one axis hundreds of R long, the others a few R, the velocity nearly a function of the
position) against an independent quadrature along the thinnest axis, and against the rule on
the thin-axis pole with many more psi nodes, on both sides of the switch between the two."""

import numpy as np
import pytest

from rvops.safety import entry_rate_split as er
from rvops.safety.entry_rate import entry_rate
from tests._support.oracles import thin_axis_entry_rate

RADIUS_M = 2.0
# the reference: 40 x 16 Gauss-Legendre nodes in z over the whole sphere x a 4096-node
# trapezoid in psi; it agrees with its own 2x refinement to <= 3e-6 relative on these cases
REF_REL = 1e-5
# the split rule's error estimate, relative, on these cases: pessimistic (the 4-node theta
# rule's difference; the true error is < 1e-4), largest near the pole switch
TIGHT = 2e-2


def _lost_nav_case(rng, sigmas_r, far_r=500.0, side_r=10.0):
    """(mean, cov): principal sigmas sigmas_r (in R) with the long axis in the orbit plane at a
    random angle, the mean far along it, the cross-track axis decoupled and the velocity
    v = mu_v + K (r - mu_r) + 0.1 mm/s noise (an HCW-like K): the mean radial speed's gradient
    b = mu_v - K mu_r lies nearly in the plane, so nu's kink passes close to the cross-track
    (thinnest) axis."""
    ang = rng.uniform(0.0, 2.0 * np.pi)
    rot = np.array([[np.cos(ang), -np.sin(ang), 0], [np.sin(ang), np.cos(ang), 0], [0, 0, 1]])
    A = rot @ np.diag((np.asarray(sigmas_r) * RADIUS_M) ** 2) @ rot.T
    K = rot @ np.array([[-2e-5, 2e-3, 0], [-2e-5, -2e-3, 0], [0, 0, -2e-3]]) @ rot.T
    mu_r = rot @ (np.array([far_r, side_r, rng.uniform(-1.0, 1.0)]) * RADIUS_M)
    mu_v = rot @ np.r_[rng.normal(size=2) * 0.03, 0.0]
    mu_v[2] = 2e-4
    cov = np.zeros((6, 6))
    cov[:3, :3], cov[3:, :3] = A, K @ A
    cov[:3, 3:] = cov[3:, :3].T
    cov[3:, 3:] = K @ A @ K.T + 1e-4**2 * np.eye(3)
    return np.r_[mu_r, mu_v], cov


def _reference(mean, cov):
    return thin_axis_entry_rate(mean, cov, RADIUS_M, n_panels=40, n_psi=4096, width=100.0)


def _thin_pole_fine(monkeypatch, mean, cov, n_psi=1024):
    """The rule with the thin axis as the pole for every case, on n_psi trapezoid nodes."""
    with monkeypatch.context() as m:
        m.setattr(er, "BROAD_POLE", np.inf)
        m.setattr(er, "PERIODIC_LADDER", (n_psi,))
        return entry_rate(mean, cov, RADIUS_M)


@pytest.mark.parametrize(
    "sigmas_r", [(150.0, 3.0, 1.5), (80.0, 2.0, 0.6), (100.0, 2.5, 0.15)],
    ids=["diffuse", "pancake", "near-switch"],
)  # fmt: skip
def test_broad_case_matches_the_independent_quadrature(sigmas_r):
    rng = np.random.default_rng(int(10 * sigmas_r[2]))
    for _ in range(2):
        mean, cov = _lost_nav_case(rng, sigmas_r)
        rate, err = entry_rate(mean, cov, RADIUS_M)
        reference = _reference(mean, cov)
        assert reference > 0
        assert abs(rate - reference) <= err + REF_REL * reference  # the estimate is honest
        assert err <= TIGHT * rate


@pytest.mark.xfail(
    strict=True,
    reason="thin-axis pole with nu's kink passing within ~0.01 rad of it: the psi integral "
    "changes on that scale, which 32 and 64 trapezoid nodes both miss alike (true error 9e-4, "
    "estimate 5e-4 relative)",
)
def test_thin_case_matches_the_independent_quadrature():
    # sigma_3 below BROAD_POLE R: the thin axis stays the pole (its density is the sharp factor)
    rng = np.random.default_rng(15)
    for _ in range(2):
        mean, cov = _lost_nav_case(rng, (100.0, 2.5, 0.07))
        rate, err = entry_rate(mean, cov, RADIUS_M)
        reference = _reference(mean, cov)
        assert abs(rate - reference) <= err + REF_REL * reference
        assert err <= TIGHT * rate


@pytest.mark.parametrize("side", [1.0 - 1e-3, 1.0 + 1e-3], ids=["thin-pole", "kink-pole"])
def test_both_sides_of_the_pole_switch_match_the_reference(side):
    rng = np.random.default_rng(4)
    mean, cov = _lost_nav_case(rng, (100.0, 2.5, 1.0))
    # scale the thinnest axis of A so that its sigma sits just off BROAD_POLE R
    lam, V = np.linalg.eigh(cov[:3, :3])
    s3 = np.sqrt(lam[0])
    T = np.eye(6)
    T[:3, :3] = np.eye(3) + (side * er.BROAD_POLE * RADIUS_M / s3 - 1.0) * np.outer(
        V[:, 0], V[:, 0]
    )
    cov = T @ cov @ T.T
    assert np.sqrt(np.linalg.eigvalsh(cov[:3, :3])[0]) == pytest.approx(
        side * er.BROAD_POLE * RADIUS_M, rel=1e-9
    )
    rate, err = entry_rate(mean, cov, RADIUS_M)
    reference = _reference(mean, cov)
    assert abs(rate - reference) <= err + REF_REL * reference
    assert err <= TIGHT * rate


def test_broad_rule_agrees_with_the_fine_thin_pole_rule(monkeypatch):
    # the rule before the pole switch, on 16x the psi nodes, against the broad rule: within
    # the broad rule's estimate (the fine rule converges as ~h^2.5: ~1e-6 here)
    rng = np.random.default_rng(9)
    for sigmas_r in [(150.0, 3.0, 1.5), (60.0, 1.5, 0.8)]:
        mean, cov = _lost_nav_case(rng, sigmas_r)
        rate, err = entry_rate(mean, cov, RADIUS_M)
        fine, fine_err = _thin_pole_fine(monkeypatch, mean, cov)
        assert abs(rate - fine) <= err
        assert abs(fine - _reference(mean, cov)) <= 1e-5 * fine


def test_horizon_nc_on_a_diffuse_state_matches_the_fine_rule(monkeypatch):
    # Hall's Nc over a tenth of a revolution of HCW drift from a lost filter's state, against
    # the same integrand on the thin-axis pole with 1024 psi nodes and rtol 1e-5: within the
    # estimate the pass reports
    from rvops.dynamics.cw import cw_stm
    from rvops.safety.horizon_nc import expected_entries, shared_stm

    mean, cov = _lost_nav_case(np.random.default_rng(21), (150.0, 3.0, 1.5))
    stm = shared_stm(lambda tau: cw_stm(1e-3, tau))
    tau = np.linspace(0.0, 0.2 * np.pi / 1e-3, 5)
    nc = expected_entries(mean[None], cov[None], stm, tau, RADIUS_M)
    with monkeypatch.context() as m:
        m.setattr(er, "BROAD_POLE", np.inf)
        m.setattr(er, "PERIODIC_LADDER", (1024,))
        ref = expected_entries(mean[None], cov[None], stm, tau, RADIUS_M, rtol=1e-5)
    assert nc.nc[0] > 0
    assert abs(nc.nc[0] - ref.nc[0]) <= nc.nc_err[0]
