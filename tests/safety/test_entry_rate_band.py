"""The band rule of Hall's collision rate (thin position covariances) against an independent
brute-force quadrature, on real cases of the hold-then-hop long pass and on random thin ones."""

import numpy as np
import pytest

import rvops.safety.entry_rate as entry_rate_module
from benchmarks.analyze import write_long_pass
from rvops.bodies import MARS, ChiefOrbit
from rvops.dynamics.cw import cw_stm
from rvops.safety.entry_rate import entry_rate, principal_blocks, screened_rate
from rvops.safety.sphere_bounds import surface_dual
from tests._support.oracles import inward_speed_reference

# the brute-force reference: 400 Gauss-Legendre nodes over +-14 thin-axis sigmas (within 3e-8
# relative of 800 on every case below) x a 16,384-node trapezoid in psi (nu's kink costs it
# O(h^2): ~1e-8 relative, and up to ~3e-7 on the cases whose psi pieces are halved, where
# 8,192 nodes differ from it by up to 9e-7)
REF_REL = 1e-6
TIGHT = 1e-3  # the band rule's error estimate, relative, where it is accepted


def _brute_force_band(mean, cov, radius, n_z=400, n_psi=16384):
    """Gauss-Legendre in z along the thinnest axis (over +-14 sigmas, clipped to the sphere) x
    trapezoid in psi about it, area element R dz dpsi: no Hermite rule, no split points, no
    kink handling, no skipping, just many nodes."""
    A, B, C = cov[:3, :3], cov[3:, :3], cov[3:, 3:]
    a_inv = np.linalg.inv(A)
    q1, q2 = B @ a_inv, C - B @ a_inv @ B.T
    log_z = 0.5 * np.log((2 * np.pi) ** 3 * np.linalg.det(A))
    lam, V = np.linalg.eigh(A)
    axis, e1, e2 = V[:, 0], V[:, 1], V[:, 2]
    m0, s0 = axis @ mean[:3], np.sqrt(lam[0])
    lo, hi = max(-radius, m0 - 14 * s0), min(radius, m0 + 14 * s0)
    x, w = np.polynomial.legendre.leggauss(n_z)
    z, wz = lo + (x + 1) / 2 * (hi - lo), w * (hi - lo) / 2
    psi = np.arange(n_psi) * 2 * np.pi / n_psi
    total = 0.0
    for i in range(0, n_z, 50):
        zz = z[i : i + 50, None, None]
        rho = np.sqrt(radius**2 - zz**2)
        X = zz * axis + rho * (np.cos(psi)[:, None] * e1 + np.sin(psi)[:, None] * e2)
        d = X - mean[:3]
        q = np.einsum("...i,ij,...j->...", d, a_inv, d)
        u = X / radius
        m = np.einsum("...i,...i->...", u, mean[3:] + d @ q1.T)
        var = np.einsum("...i,ij,...j->...", u, q2, u)
        f = radius * np.exp(-0.5 * q - log_z) * inward_speed_reference(m, var)
        total += np.sum(f.sum(1) * (2 * np.pi / n_psi) * wz[i : i + 50])
    return total


@pytest.fixture(scope="module")
def long_pass_predictions(tmp_path_factory):
    """Predicted states (mean (G, 6), cov (G, 6, 6)) over one revolution from the long pass's
    epochs after the hop onto the 1 m sphere, where the covariance at the encounter is thin."""
    from rvops.replay.analyze import analyze_run
    from rvops.replay.config import AnalysisConfig
    from rvops.replay.options import AnalysisOptions

    path = write_long_pass(tmp_path_factory.mktemp("long") / "long.mcap", 1200)
    result = analyze_run(path, AnalysisOptions(config=AnalysisConfig(horizon_nc=False)))
    e = result.epochs
    chief = ChiefOrbit.circular(MARS, 479e3, 0.0)
    tau = np.linspace(0.0, chief.period_s, 257)
    phi = cw_stm(chief.mean_motion_rad_s, tau)
    return [
        (np.einsum("gij,j->gi", phi, e.x[k]), phi @ e.P[k] @ np.swapaxes(phi, -1, -2))
        for k in np.searchsorted(e.t_s, [450.0, 480.0, 520.0, 700.0])
    ]


@pytest.fixture(scope="module")
def long_pass_cases(long_pass_predictions):
    """At the horizon nodes where the rate is largest and the covariance is thin."""
    cases = []
    for mean, cov in long_pass_predictions:
        rate = screened_rate(mean, cov, 1.0, 1e-15)["rate"]
        thin = np.linalg.eigvalsh(cov[:, :3, :3])[:, 0] < (0.05 * 1.0) ** 2
        best = np.argsort(np.where(thin, rate, 0.0))[::-1][:2]
        cases += [(mean[g], cov[g]) for g in best if rate[g] > 0]
    assert len(cases) >= 6
    return cases


@pytest.mark.slow
def test_band_rule_matches_brute_force_on_the_long_pass(long_pass_cases):
    for mean, cov in long_pass_cases:
        rate, err = entry_rate(mean, cov, 1.0)
        reference = _brute_force_band(mean, cov, 1.0)
        assert rate == pytest.approx(reference, rel=REF_REL)
        assert err <= TIGHT * rate  # a tight estimate: no false alarm downstream
        assert err + REF_REL * reference >= abs(rate - reference)


def _band_tight(mean, cov, monkeypatch) -> tuple[np.ndarray, np.ndarray]:
    """(G,) bool each: the band rule is tight without halving psi pieces, and with them."""
    r = np.ones(len(mean))
    (lam, m, mv, Q1, Q2), _ = principal_blocks(mean, cov, r)
    gap2, _ = surface_dual(m, lam, r)
    tight = []
    for limit in (-1.0, entry_rate_module.BAND_REFINE_GAP2):  # -1: no circle is halved
        with monkeypatch.context() as mp:
            mp.setattr(entry_rate_module, "BAND_REFINE_GAP2", limit)
            rate, err = entry_rate_module._band_rule(lam, m, mv, Q1, Q2, r, gap2)
        tight.append(err <= entry_rate_module.BAND_AGREEMENT * rate)
    return tight[0], tight[1]


@pytest.mark.slow
def test_halved_psi_pieces_make_the_band_rule_tight_where_its_first_pass_is_not(
    long_pass_predictions, monkeypatch
):
    # after the hop ~1/3 of the thin nodes' first passes are not tight (the split rule would
    # answer at ~3x the cost); halving the psi pieces makes them tight, and the estimate still
    # covers the error against the brute-force quadrature
    rescued = []
    for mean, cov in long_pass_predictions:
        live = screened_rate(mean, cov, 1.0, 1e-15)["rate"] > 0
        thin = np.linalg.eigvalsh(cov[:, :3, :3])[:, 0] < (0.05 * 1.0) ** 2
        idx = np.flatnonzero(live & thin)
        first, halved = _band_tight(mean[idx], cov[idx], monkeypatch)
        rescued += [(mean[g], cov[g]) for g in idx[~first & halved]]
    assert len(rescued) >= 8
    for mean, cov in rescued[:: max(1, len(rescued) // 4)][:4]:
        rate, err = entry_rate(mean, cov, 1.0)
        reference = _brute_force_band(mean, cov, 1.0)
        assert err + REF_REL * reference >= abs(rate - reference)
        assert err <= 1e-4 * rate


def _thin_case(rng, radius, speed_sigma):
    rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    sig = np.array([rng.uniform(0.2, 3.0), rng.uniform(0.05, 0.5), rng.uniform(0.002, 0.04)])
    A = rot @ np.diag((sig * radius) ** 2) @ rot.T
    K = rng.normal(size=(3, 3)) * 2e-3
    cov = np.zeros((6, 6))
    cov[:3, :3], cov[3:, :3] = A, K @ A
    cov[:3, 3:] = cov[3:, :3].T
    cov[3:, 3:] = K @ A @ K.T + speed_sigma**2 * np.eye(3)
    # the mean near the sphere, in the thin axis' plane through the centre (the band crosses it)
    direction = rot[:, 0] * np.cos(rng.uniform(0, 2 * np.pi)) + rot[:, 1] * np.sin(
        rng.uniform(0, 2 * np.pi)
    )
    direction /= np.linalg.norm(direction)
    mean = np.r_[radius * rng.uniform(0.3, 1.5) * direction, rng.normal(size=3) * 0.02]
    return mean, cov


@pytest.mark.slow
@pytest.mark.parametrize("speed_sigma", [0.0, 1e-3], ids=["deterministic-velocity", "noisy"])
def test_band_rule_matches_brute_force_on_random_thin_cases(speed_sigma):
    # where the band rule's estimate is not tight it declines and the split rule answers,
    # with its own (larger) estimate: the estimate covers the error either way
    rng = np.random.default_rng(15)
    tight = 0
    for _ in range(3):
        mean, cov = _thin_case(rng, 1.0, speed_sigma)
        rate, err = entry_rate(mean, cov, 1.0)
        reference = _brute_force_band(mean, cov, 1.0)
        assert err + REF_REL * reference >= abs(rate - reference)
        if err <= 1e-4 * rate:
            tight += 1
            assert rate == pytest.approx(reference, rel=REF_REL)
    assert tight >= 2
