"""Hall's collision rate (the inward probability flux through the hard-body sphere) against
closed forms, an independent brute-force surface quadrature, and the flux identity
entries - exits = d/dt P(|r| <= R) checked with ``pc_sphere`` along an HCW propagation."""

import numpy as np
import pytest
from scipy.special import erf

from rvops.dynamics.cw import cw_stm
from rvops.errors import InputError
from rvops.safety.entry_rate import entry_rate, rate_upper_bound, screened_rate
from rvops.safety.probability import pc_sphere
from tests._support.oracles import inward_speed_reference

CLOSED_FORM_REL = 1e-6
BRUTE_REL = 2e-4  # the brute-force rule agrees with its own 2x refinement to ~1e-13 here
# five-point derivative of pc_sphere (1e-6 relative) with steps of 0.25 s: O(h^4) + 1e-6 P / h
FLUX_IDENTITY_REL = 1e-4
N_RAD_S = 1.1e-3


def _isotropic_density(sigma, r):
    return (2 * np.pi * sigma**2) ** -1.5 * np.exp(-0.5 * r**2 / sigma**2)


def test_centred_isotropic_with_a_known_velocity():
    # density constant on the sphere; int (-u.v)^+ dOmega = pi |v| (projected area)
    sigma, radius = 1.3, 2.0
    v = np.array([0.3, -0.1, 0.05])
    cov = np.zeros((6, 6))
    cov[:3, :3] = sigma**2 * np.eye(3)
    rate, err = entry_rate(np.r_[0, 0, 0, v], cov, radius)
    expected = np.pi * radius**2 * np.linalg.norm(v) * _isotropic_density(sigma, radius)
    assert rate == pytest.approx(expected, rel=CLOSED_FORM_REL)
    assert err < 0.05 * expected  # pessimistic (nested 4-node rule) but not useless


def test_centred_isotropic_with_velocity_uncertainty():
    # v ~ N(mu, s^2 I) independent of r: rate = R^2 N3(R) pi E|v|, E|v| the mean of a
    # non-central chi with 3 degrees of freedom (closed form)
    sigma, radius, s = 0.8, 1.5, 0.7
    mu = np.array([0.5, -0.9, 0.3])
    lam = np.linalg.norm(mu) / s
    mean_speed = s * (
        np.sqrt(2 / np.pi) * np.exp(-(lam**2) / 2) + (lam + 1 / lam) * erf(lam / np.sqrt(2))
    )
    cov = np.diag([sigma**2] * 3 + [s**2] * 3)
    rate, _ = entry_rate(np.r_[0, 0, 0, mu], cov, radius)
    expected = np.pi * radius**2 * mean_speed * _isotropic_density(sigma, radius)
    assert rate == pytest.approx(expected, rel=CLOSED_FORM_REL)


def _brute_force(mean, cov, radius, n_theta=1500, n_psi=3000):
    """Gauss-Legendre x trapezoid over the whole sphere in the INPUT frame (pole on z): no
    principal frame, no split points, no Hermite rule, no kink handling, just many nodes."""
    A, B, C = cov[:3, :3], cov[3:, :3], cov[3:, 3:]
    a_inv = np.linalg.inv(A)
    q1, q2 = B @ a_inv, C - B @ a_inv @ B.T
    log_z = 0.5 * np.log((2 * np.pi) ** 3 * np.linalg.det(A))
    x, w = np.polynomial.legendre.leggauss(n_theta)
    theta, w_theta = (x + 1) * np.pi / 2, w * np.pi / 2
    psi = np.arange(n_psi) * 2 * np.pi / n_psi
    total = 0.0
    for i in range(0, n_theta, 200):
        t = theta[i : i + 200, None]
        u = np.stack([np.sin(t) * np.cos(psi), np.sin(t) * np.sin(psi), np.cos(t) + 0 * psi], -1)
        d = radius * u - mean[:3]
        q = np.einsum("...i,ij,...j->...", d, a_inv, d)
        m = np.einsum("...i,...i->...", u, mean[3:] + d @ q1.T)
        var = np.einsum("...i,ij,...j->...", u, q2, u)
        f = radius**2 * np.sin(t) * np.exp(-0.5 * q - log_z) * inward_speed_reference(m, var)
        total += np.sum(f.sum(1) * (2 * np.pi / n_psi) * w_theta[i : i + 200])
    return total


def _random_case(rng, sig_lo, sig_hi, offset, speed_sigma=0.01):
    """A joint Gaussian built as v = mu_v + K (r - mu_r) + noise: the conditional velocity
    covariance (noise, speed_sigma per axis) is what a filter's 6x6 leaves after conditioning
    on the position; speed_sigma = 0 gives the degenerate, deterministic-velocity limit."""
    rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    sig = np.exp(rng.uniform(np.log(sig_lo), np.log(sig_hi), 3))
    A = rot @ np.diag(sig**2) @ rot.T
    K = rng.normal(size=(3, 3)) * 2e-3  # 1/s: the position-velocity correlation
    cov = np.zeros((6, 6))
    cov[:3, :3], cov[3:, :3] = A, K @ A
    cov[:3, 3:] = cov[3:, :3].T
    cov[3:, 3:] = K @ A @ K.T + speed_sigma**2 * np.eye(3)
    mean = np.r_[rng.normal(size=3) * offset, rng.normal(size=3) * 0.05]
    return mean, cov


@pytest.mark.slow
@pytest.mark.parametrize(
    "sig_lo, sig_hi, offset",
    [(0.05, 80.0, 1.5), (0.2, 3.0, 2.0), (0.02, 0.3, 1.2), (5.0, 300.0, 20.0), (0.1, 500.0, 4.0)],
    ids=["needles", "blobs", "small-near-surface", "large", "mixed"],
)
def test_matches_brute_force_surface_quadrature(sig_lo, sig_hi, offset):
    rng = np.random.default_rng(int(sig_hi * 10))
    radius = 2.0
    for _ in range(2):
        mean, cov = _random_case(rng, sig_lo, sig_hi, offset)
        rate, err = entry_rate(mean, cov, radius)
        reference = _brute_force(mean, cov, radius)
        if reference < 1e-12:
            assert rate < 1e-12 + 10 * err
            continue
        assert rate == pytest.approx(reference, rel=BRUTE_REL)
        assert err >= abs(rate - reference)  # the estimate is pessimistic


def test_deterministic_velocity_limit():
    # nu = max(0, -m(u)) is a kink across the density patch: resolved per psi node, but the
    # psi rule then sees a C^1 function, so the accuracy drops to ~1e-3 (still far inside the
    # 3 % the horizon estimate needs)
    rng = np.random.default_rng(11)
    for _ in range(2):
        mean, cov = _random_case(rng, 0.1, 0.8, 1.2, speed_sigma=0.0)
        rate, err = entry_rate(mean, cov, 2.0)
        reference = _brute_force(mean, cov, 2.0)
        # the scale of the flux through the surface, in and out (a sliver of entries at the
        # edge of an outgoing patch, 1e-13 of it, is not resolved and need not be)
        scale = reference + entry_rate(mean, cov, 2.0, exits=True)[0]
        assert rate == pytest.approx(reference, rel=3e-3, abs=1e-9 * scale)


def test_entries_minus_exits_is_the_rate_of_change_of_the_instantaneous_pc():
    # linear Gaussian dynamics: d/dt P(inside) = inward flux - outward flux (divergence theorem)
    x0 = np.array([1.5, 25.0, 0.4, 0.02, -0.06, 0.001])
    P0 = np.diag([0.3, 1.0, 0.2, 2e-4, 1e-4, 1e-4]) ** 2
    tau = np.array([250.0, 300.0, 350.0, 420.0])
    h = 0.25
    for t in tau:
        phi = cw_stm(N_RAD_S, t + h * np.arange(-2.0, 3.0))
        means, covs = phi @ x0, phi @ P0 @ np.swapaxes(phi, -1, -2)
        pc = pc_sphere(means[:, :3], covs[:, :3, :3], 2.0)
        dpdt = (pc[0] - 8 * pc[1] + 8 * pc[3] - pc[4]) / (12 * h)
        inward, _ = entry_rate(means[2], covs[2], 2.0)
        outward, _ = entry_rate(means[2], covs[2], 2.0, exits=True)
        assert inward - outward == pytest.approx(dpdt, rel=FLUX_IDENTITY_REL, abs=1e-12)


def test_bound_is_above_the_rate_and_screening_prunes_only_below_the_floor():
    rng = np.random.default_rng(5)
    cases = [_random_case(rng, 0.05, 50.0, 3.0) for _ in range(40)]
    mean = np.stack([c[0] for c in cases])
    cov = np.stack([c[1] for c in cases])
    rate, _ = entry_rate(mean, cov, 2.0)
    bound = rate_upper_bound(mean, cov, 2.0)
    assert np.all(bound >= rate)
    floor = np.quantile(bound, 0.5)
    sr = screened_rate(mean, cov, 2.0, floor)
    integrated = bound >= floor
    assert not np.any(sr["pruned"] & integrated)  # pruned: the closed-form bound, >= ours
    np.testing.assert_array_equal(sr["rate"][integrated], rate[integrated])
    assert np.all(sr["rate"][~integrated] == 0.0)
    assert np.all(rate[~integrated] < floor)


# The localised bound against the brute-force quadrature: the reference is good to ~1e-13
# relative on these cases (see BRUTE_REL), so the bound must not fall below it by more than
# 1e-6. Cases: receding and approaching drifts, flat and needle covariances, means inside.
BOUND_CASES = [
    # (sig_lo, sig_hi, offset, speed_sigma)
    (0.005, 0.3, 2.5, 0.01),
    (0.01, 2.0, 3.0, 0.001),
    (0.05, 50.0, 3.0, 0.01),
    (0.2, 3.0, 1.0, 0.02),
]


@pytest.mark.slow
@pytest.mark.parametrize(("sig_lo", "sig_hi", "offset", "speed_sigma"), BOUND_CASES)
def test_localised_bound_is_above_the_brute_force_rate(sig_lo, sig_hi, offset, speed_sigma):
    rng = np.random.default_rng(int(1e3 * sig_lo) + 7)
    for _ in range(3):
        mean, cov = _random_case(rng, sig_lo, sig_hi, offset, speed_sigma)
        reference = _brute_force(mean, cov, 2.0, n_theta=1000, n_psi=2000)
        bound = rate_upper_bound(mean, cov, 2.0)
        assert bound >= reference * (1 - 1e-6)


def test_localised_bound_sees_a_receding_drift():
    # 8 sigma outside the 2 m sphere, moving radially at 0.05 m/s outward or inward with 1 mm/s
    # of velocity spread: the approaching state's rate is a real one, the receding state's is
    # ~exp(-k^2 / 2) of it (k = 50). The closed-form bound (area x peak density x max speed)
    # is the same for both; the localised one must separate them by many decades and still
    # bound both rates.
    cov = np.diag([0.25**2, 0.5**2, 0.5**2, 1e-3**2, 1e-3**2, 1e-3**2])
    out = np.array([4.0, 0.0, 0.0, 0.05, 0.0, 0.0])
    towards = out * np.array([1, 1, 1, -1, -1, -1])
    rate_in = _brute_force(towards, cov, 2.0, n_theta=1000, n_psi=2000)
    rate_out = _brute_force(out, cov, 2.0, n_theta=1000, n_psi=2000)
    b_in, b_out = rate_upper_bound(np.stack([towards, out]), cov, 2.0)
    assert b_in >= rate_in > 0
    assert b_out >= rate_out
    assert b_out < 1e-10 * rate_in


def _outflow_case(rng, radius, k0):
    """Mean within 40 % of the surface, moving radially out at k0 conditional speed sigmas
    (1 mm/s), with a random position-velocity correlation (``_random_case``'s model)."""
    rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    A = rot @ np.diag(np.exp(rng.uniform(np.log(0.1), np.log(0.8), 3)) ** 2) @ rot.T
    K = rng.normal(size=(3, 3)) * 2e-3
    cov = np.zeros((6, 6))
    cov[:3, :3], cov[3:, :3] = A, K @ A
    cov[:3, 3:] = cov[3:, :3].T
    cov[3:, 3:] = K @ A @ K.T + 1e-3**2 * np.eye(3)
    u = rng.normal(size=3)
    u /= np.linalg.norm(u)
    return np.r_[radius * u * rng.uniform(0.6, 1.4), u * k0 * 1e-3], cov


def _blocks(mean, cov, radius):
    from rvops.safety.entry_rate import principal_blocks

    r = np.full(len(mean), radius)
    return principal_blocks(np.asarray(mean), np.asarray(cov), r)[0], r


def test_the_speed_inequalities_behind_the_outflow_bound():
    # nu(mu, s) <= (-mu)^+ + S phi(mu / S) for s <= S, and phi(k) <= phi(0) exp(b^2/2 - b k)
    mu = np.linspace(-0.05, 0.05, 2001)[:, None]
    s, S = np.array([1e-4, 1e-3, 5e-3])[None, :], 5e-3
    phi = lambda k: np.exp(-0.5 * k * k) / np.sqrt(2 * np.pi)  # noqa: E731
    bound = np.maximum(-mu, 0) + S * phi(mu / S)
    assert np.all(inward_speed_reference(mu, s**2) <= bound * (1 + 1e-12))
    k = np.linspace(0.0, 40.0, 4001)
    for b in (0.1, 1.0, 7.0, 30.0):
        assert np.all(phi(k) <= phi(0.0) * np.exp(0.5 * b * b - b * k) * (1 + 1e-12))


@pytest.mark.slow
def test_outflow_bound_is_above_the_brute_force_rate_and_below_the_localised_one():
    from rvops.safety.entry_rate import _bound, _local_bound
    from rvops.safety.flow_bound import flow_bound
    from rvops.safety.sphere_bounds import surface_dual

    rng = np.random.default_rng(11)
    cases = [_outflow_case(rng, 2.0, k0) for k0 in (3.0, 10.0, 30.0, 3.0, 10.0, 30.0)]
    mean, cov = np.stack([c[0] for c in cases]), np.stack([c[1] for c in cases])
    blocks, r = _blocks(mean, cov, 2.0)
    flow = flow_bound(*blocks, r)
    gap2, t = surface_dual(blocks.m, blocks.lam, r)
    local = _local_bound(*blocks, r, gap2, t, _bound(*blocks, r, gap2)[0])
    for i, (m, c) in enumerate(cases):
        assert flow[i] >= _brute_force(m, c, 2.0, n_theta=600, n_psi=1200) * (1 - 1e-6)
    # where the flow leaves at >= 10 sigmas the bound is decades below the localised one
    # (measured: 2e-13 against 2e-4, 1e-24 against 4e-9, 6e-21 against 3e-8)
    assert np.sum(flow < 1e-3 * local) >= 3
    # the screen's bound: these covariances are not thin (sigma_3 > 0.05 R), so the localised one
    np.testing.assert_array_equal(rate_upper_bound(mean, cov, 2.0), local)


def test_outflow_bound_is_above_the_rules_rate_on_random_flows():
    # 400 random states (sigma 1e-3..2 R, means 0..2 R from the centre, radial flows -3..+30
    # conditional sigmas, correlations 1e-5..1e-1 /s): the rules' rate less its error estimate
    # never exceeds the bound (the brute-force checks above are the independent ones; this one
    # covers the geometries, measured smallest ratio bound / rate ~6 on 3,000 such cases)
    from rvops.safety.flow_bound import flow_bound

    rng = np.random.default_rng(3)
    means, covs = [], []
    for _ in range(400):
        rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        A = rot @ np.diag(np.exp(rng.uniform(np.log(1e-3), np.log(2.0), 3)) ** 2) @ rot.T
        K = rng.normal(size=(3, 3)) * 10 ** rng.uniform(-5, -1)
        s = 10 ** rng.uniform(-6, -1)
        cov = np.zeros((6, 6))
        cov[:3, :3], cov[3:, :3] = A, K @ A
        cov[:3, 3:] = cov[3:, :3].T
        cov[3:, 3:] = K @ A @ K.T + s**2 * np.eye(3)
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        v = u * rng.uniform(-3, 30) * s + rng.normal(size=3) * s * rng.uniform(0, 3)
        means.append(np.r_[u * rng.uniform(0.0, 2.0), v])
        covs.append(cov)
    rate, err = entry_rate(np.array(means), np.array(covs), 1.0)
    blocks, r = _blocks(np.array(means), np.array(covs), 1.0)
    bound = flow_bound(*blocks, r)
    assert np.all(bound >= (rate - err) * (1 - 1e-9))
    # the bound is the binding one on a share of them (receding and outward-tail states)
    from rvops.safety.entry_rate import _bound, _local_bound
    from rvops.safety.sphere_bounds import surface_dual

    gap2, t = surface_dual(blocks.m, blocks.lam, r)
    local = _local_bound(*blocks, r, gap2, t, _bound(*blocks, r, gap2)[0])
    assert np.mean(bound < 1e-3 * local) > 0.1  # measured: 17 % of them


# A predicted state of the long pass's approach (``benchmarks.analyze.write_long_pass``,
# 10,000 epochs, ~4,500 s in, 1 m sphere): the chaser's long along-track tail crosses the
# sphere where its flow is outward by ~1,200 conditional sigmas.
APPROACH_MEAN = [-7.1948183924999221e-01, -1.1664280230340296e-01, 2.2997546581307766e-04,
                 -1.0691047749397282e-02, 1.2537651350641495e-03, 2.2900872706881452e-05]  # fmt: skip
APPROACH_COV = [
    [2.2305489402565885e-03, -4.6161015962768743e-03, -1.6311014365992108e-12,
     1.7590768515728228e-07, -3.3380987153964546e-06, 1.8673891798267026e-15],
    [-4.6161015962768743e-03, 1.1193757741416309e-02, 2.4304375268701831e-12,
     1.3716448587920803e-08, 6.9160528121423982e-06, 1.4021745025683107e-14],
    [-1.6311014365992108e-12, 2.4304375268701831e-12, 3.9630567421515226e-06,
     -3.9755489591289205e-16, 2.4202882286443564e-15, -2.6502550362013006e-09],
    [1.7590768515728228e-07, 1.3716448587920803e-08, -3.9755489591289205e-16,
     1.0267439462717753e-10, -2.6082854530883982e-10, 5.3075643818682071e-18],
    [-3.3380987153964546e-06, 6.9160528121423982e-06, 2.4202882286443564e-15,
     -2.6082854530883982e-10, 4.9958596489791090e-09, -2.1272647514301803e-18],
    [1.8673891798267026e-15, 1.4021745025683107e-14, -2.6502550362013006e-09,
     5.3075643818682071e-18, -2.1272647514301803e-18, 7.5019721561937424e-11],
]  # fmt: skip


def test_screening_drops_an_outward_tail_that_only_the_outflow_bound_sees():
    from rvops.safety.flow_bound import flow_bound
    from tests._support.oracles import thin_axis_entry_rate

    mean, cov = np.array(APPROACH_MEAN), np.array(APPROACH_COV)
    floor = 1e-12 / 5700.0  # the horizon's: nc_floor over one revolution
    reference = thin_axis_entry_rate(mean, cov, 1.0)
    blocks, r = _blocks(mean[None], cov[None], 1.0)
    flow = flow_bound(*blocks, r)[0]
    assert reference <= flow < 1e-60
    sr = screened_rate(mean[None], cov[None], 1.0, floor)
    # the closed-form bound is above the floor (not pruned), the rules are not run: rate 0
    assert not sr["pruned"][0]
    assert sr["rate"][0] == 0.0
    assert sr["err"][0] == 0.0
    assert entry_rate(mean, cov, 1.0)[0] < floor


def test_outflow_bound_is_infinite_for_a_deterministic_velocity():
    from rvops.safety.flow_bound import flow_bound

    cov = np.diag([0.3, 0.3, 0.3, 0.0, 0.0, 0.0]) ** 2
    blocks, r = _blocks(np.array([[2.5, 0, 0, 0.1, 0, 0]]), cov[None], 2.0)
    assert flow_bound(*blocks, r)[0] == np.inf


def test_zero_radius_and_bad_input():
    cov = np.eye(6)
    assert entry_rate(np.zeros(6), cov, 0.0)[0] == 0.0
    with pytest.raises(InputError, match="radius_m"):
        entry_rate(np.zeros(6), cov, -1.0)
    with pytest.raises(InputError, match=r"mean \(\.\.\., 6\)"):
        entry_rate(np.zeros(3), cov, 1.0)
    with pytest.raises(InputError, match="finite"):
        entry_rate(np.full(6, np.nan), cov, 1.0)
