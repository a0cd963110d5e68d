"""Deterministic horizon probability (Hall's 3D-Nc over a window) against NASA CARA's published
values for the Alfano (2009) suite and against rvops' own Monte Carlo of entries.

Reference data: ``tests/data/alfano_2009/cases.json`` (README there), from nasa/CARA_Analysis_Tools
(a80d016) ``DataFiles/SampleCDMs/AlfanoTestCase01..11.cdm`` (states, covariances) and
``DistributedMatlab/ProbabilityOfCollision/Pc3D_Hall_Utils/Output_AlfanoTestCases_Pc3D/
A09TestCases_01_12_Distributed.csv`` (CARA_PcMC: 1e8-trial two-body Monte Carlo with its 95 %
interval; CARA_Pc3D: CARA's own 3D-Nc; A09_InstProb: Alfano's instantaneous probability at
the window start). Window TCA +- final_time_s, as ``AlfanoTestCases_Pc3D.m`` sets
Tmin/Tmax_limit.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from rvops.bodies import MARS, ChiefOrbit
from rvops.dynamics.cw import cw_stm, radial_hop_dv
from rvops.dynamics.kepler import kepler_relative_stm
from rvops.errors import ConfigError, InputError
from rvops.safety.horizon import entries_monte_carlo
from rvops.safety.horizon_nc import expected_entries, shared_stm

CASES = Path(__file__).resolve().parents[1] / "data/alfano_2009/cases.json"
# the target: within 3 % of CARA's Monte Carlo on every case (achieved: <= 1.1 %,
# case 7's gap being CARA's own Pc3D vs MC difference; see the benchmark row)
VS_CARA_MC = 0.03
VS_CARA_PC3D = 0.005  # the same method as CARA's: agreement to its quadrature
N_SE = 4.0  # Monte Carlo comparisons: |a - b| <= 4 standard errors


def _alfano():
    data = json.loads(CASES.read_text())
    return data["gm"], {c["case"]: c for c in data["cases"]}


def _run(gm, case, grid_points=17):
    x, P = np.array(case["rel_ric_tca"]), np.array(case["P_ric_tca"])
    T = case["final_time_s"]
    chief = np.array(case["x1_eci"])
    stm = shared_stm(lambda tau: kepler_relative_stm(gm, chief, tau))
    return expected_entries(x, P, stm, np.linspace(-T, T, grid_points), case["hbr_m"])


@pytest.mark.parametrize("number", range(1, 12))
def test_alfano_case_matches_cara(number):
    gm, cases = _alfano()
    case = cases[number]
    result = _run(gm, case)
    ref = case["ref"]
    assert result.nc[0] == pytest.approx(ref["CARA_Pc3D"], rel=VS_CARA_PC3D)
    assert result.pc_entries[0] == pytest.approx(ref["CARA_PcMC"], rel=VS_CARA_MC)
    # within CARA's own 95 % Monte Carlo interval, widened by our quadrature's 0.3 %
    assert ref["CARA_PcMC_lo95"] * 0.997 <= result.nc[0] <= ref["CARA_PcMC_hi95"] * 1.003


@pytest.mark.parametrize("number, inst", [(9, 0.08419863), (11, 0.001921132)])
def test_inside_at_start_is_alfanos_instantaneous_probability(number, inst):
    # A09_InstProb (the only non-zero ones): the mass inside the sphere at the window start,
    # which CARA's entry count leaves out and rvops reports separately
    gm, cases = _alfano()
    result = _run(gm, cases[number])
    assert result.p_inside_start[0] == pytest.approx(inst, rel=0.01)


def test_result_does_not_depend_on_the_initial_grid():
    gm, cases = _alfano()
    coarse, fine = _run(gm, cases[1], 9), _run(gm, cases[1], 65)
    assert coarse.nc[0] == pytest.approx(fine.nc[0], rel=2e-3)


@pytest.mark.slow
def test_matches_monte_carlo_of_entries_on_alfano_11():
    # case 11 is where "entries" and "inside at some time" differ most (p0 ~ 0.8 Nc)
    gm, cases = _alfano()
    case = cases[11]
    result = _run(gm, case)
    T = case["final_time_s"]
    tau = np.linspace(-T, T, 1000)
    phi = kepler_relative_stm(gm, np.array(case["x1_eci"]), tau)[:, :3]
    x, P = np.array(case["rel_ric_tca"]), np.array(case["P_ric_tca"])
    mc = entries_monte_carlo(x, P, phi, case["hbr_m"], 40_000, 7)
    assert abs(result.nc[0] - mc.mean_entries[0]) <= N_SE * mc.mean_entries_se[0]
    assert abs(result.pc_horizon[0] - mc.p_any[0]) <= N_SE * mc.p_any_se[0]


CHIEF = ChiefOrbit.circular(MARS, 480e3)
N_RAD_S = CHIEF.mean_motion_rad_s


@pytest.mark.slow
def test_rendezvous_drift_matches_monte_carlo_and_counts_each_epoch():
    # Goggin-like: a radial hop from 15 m that nearly reaches the target, converged and loose
    # covariances; two epochs in one call
    x = np.array([[0.0, 15.0, 0.0, radial_hop_dv(-13.0, N_RAD_S), 0.0, 0.0]] * 2)
    P = np.stack([np.diag([0.05] * 3 + [2e-5] * 3) ** 2, np.diag([0.3] * 3 + [1e-4] * 3) ** 2])
    tau = np.linspace(0.0, CHIEF.period_s, 200)
    result = expected_entries(x, P, shared_stm(lambda t: cw_stm(N_RAD_S, t)), tau, 2.0)
    phi = cw_stm(N_RAD_S, np.linspace(0.0, CHIEF.period_s, 1500))[:, :3]
    mc = entries_monte_carlo(x, P, phi, 2.0, 15_000, 3)
    for b in range(2):
        assert 0.01 < mc.mean_entries[b] < 0.99  # informative
        assert abs(result.nc[b] - mc.mean_entries[b]) <= N_SE * mc.mean_entries_se[b]


def test_bad_input():
    stm = shared_stm(lambda t: cw_stm(N_RAD_S, t))
    x, P = np.zeros(6), np.eye(6)
    with pytest.raises(ConfigError, match="increasing"):
        expected_entries(x, P, stm, [0.0, 0.0, 1.0], 2.0)
    with pytest.raises(ConfigError, match="radius_m"):
        expected_entries(x, P, stm, [0.0, 1.0], 0.0)
    with pytest.raises(InputError, match=r"x0 \(B, 6\)"):
        expected_entries(np.zeros(5), P, stm, [0.0, 1.0], 2.0)


def test_the_pass_stage_reports_its_progress_epoch_by_epoch():
    from rvops.safety.horizon_pass import EPOCHS_PER_CALL, horizon_over_epochs

    n = 2 * EPOCHS_PER_CALL + 40
    x = np.tile([0.0, 500.0, 0.0, 0.0, 0.0, 0.0], (n, 1))  # a far hold: every node screened
    P = np.tile(np.eye(6) * 1e-2, (n, 1, 1))
    done: list[int] = []
    r = horizon_over_epochs(np.arange(n) * 10.0, x, P, CHIEF, 0.5, 2.0, progress=done.append)
    assert done == [EPOCHS_PER_CALL, EPOCHS_PER_CALL, 40]
    assert r.nc.shape == (n,)


def test_an_epochs_nc_does_not_depend_on_the_epochs_integrated_with_it():
    # the pass stage integrates EPOCHS_PER_CALL epochs together (a memory bound): each epoch's
    # refinement must be its own, so the grouping cannot change a bit of the outputs
    hop = radial_hop_dv(-13.0, N_RAD_S)
    x = np.array([[0.0, 15.0, 0.0, hop, 0.0, 0.0], [0.0, 500.0, 0.0, 0.0, 0.0, 0.0],
                  [0.0, 15.0, 0.0, 0.9 * hop, 0.0, 0.0]])  # fmt: skip
    P = np.stack([np.diag([0.3] * 3 + [1e-4] * 3) ** 2, np.diag([0.1] * 3 + [1e-5] * 3) ** 2,
                  np.diag([0.05] * 3 + [2e-5] * 3) ** 2])  # fmt: skip
    stm = shared_stm(lambda t: cw_stm(N_RAD_S, t))
    tau = np.linspace(0.0, CHIEF.period_s, 17)
    together = expected_entries(x, P, stm, tau, 2.0)
    alone = [expected_entries(x[i : i + 1], P[i : i + 1], stm, tau, 2.0) for i in range(3)]
    assert together.nc[0] > 1e-3  # a crossing...
    assert together.nc[1] < 1e-6  # ...next to a far hold
    for name in ("nc", "nc_err", "p_inside_start", "peak_rate_per_s"):
        assert np.array_equal(
            getattr(together, name), np.concatenate([getattr(a, name) for a in alone])
        )


def test_the_flag_reads_the_error_relative_to_the_horizon_pc_above_the_floor():
    from rvops.safety.horizon_pass import NC_ERR_LIMIT, nc_err_relative, nc_err_too_large

    pc = np.array([0.5, 0.5, 1e-9, 1e-8, 1e-8, 0.0, np.nan])
    err = np.array([0.06, 0.04, 1e-9, 2e-9, 1e-9, 1e-12, np.nan])
    rel = nc_err_relative(err, pc, 1e-8)
    np.testing.assert_allclose(rel[[0, 1, 3, 4]], [0.12, 0.08, 0.2, 0.1], rtol=1e-12)
    assert np.isnan(rel[[2, 5, 6]]).all()  # below the floor, 0 or not computed: not read
    assert NC_ERR_LIMIT == 0.1
    # above the limit only (0.1 itself is not), at or above the floor only
    assert nc_err_too_large(err, pc, 1e-8).tolist() == [True, False, False, True] + [False] * 3


def _dense_simpson_nc(x, P, n_rad_s, window_s, step_s, radius_m=1.0, period_s=None):
    """The oracle: composite Simpson of the rate on a uniform grid over window_s (lo, hi)."""
    from rvops.safety.entry_rate import screened_rate

    lo, hi = window_s
    t = np.linspace(lo, hi, 2 * int(np.ceil((hi - lo) / step_s / 2)) + 1)
    phi = cw_stm(n_rad_s, t)
    cov = phi @ P @ np.swapaxes(phi, -1, -2)
    floor = 1e-12 / (period_s or hi - lo)
    rate = screened_rate(phi @ x, 0.5 * (cov + np.swapaxes(cov, -1, -2)), radius_m, floor)["rate"]
    w = np.ones(t.size)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    return (t[1] - t[0]) / 3.0 * w @ rate, rate[[0, -1]]


def _slow_grazing_entry():
    # 0.05 position sigmas per second entering the 1 m sphere at a grazing angle, as the
    # estimates ~100 s after a hop onto the target: one smooth peak of the rate ~200 s wide
    x = np.array([1.04725, 49.8987, 0.00379901, 0.0107166, -0.0018215, 2.93326e-05])
    P = np.diag([0.0118**2] * 3 + [1.24e-4**2] * 3)
    P[[0, 1, 2], [3, 4, 5]] = P[[3, 4, 5], [0, 1, 2]] = 1.32e-6
    return x, P, None, 0.5  # the oracle over the whole revolution


def _fast_narrow_entry():
    # millimetre sigmas crossing the surface at ~5 sigmas per second, as the estimates hours
    # after the hop: a peak ~0.4 s wide; the drift meets the sphere once a revolution, so
    # the oracle covers the 30 s around that crossing
    x = np.array([11.74381, 33.48825, -0.001281156, 0.003620864, -0.02027971, 1.037887e-06])
    sigma = np.array([2.774e-3, 4.451e-3, 3.850e-3, 1.879e-6, 4.526e-6, 4.368e-6])
    corr = np.eye(6)
    for (i, j), c in {(0, 1): -0.4618, (0, 3): 0.2655, (0, 4): -0.9975, (1, 3): 0.2662,
                      (1, 4): 0.445, (2, 5): 0.2788, (3, 4): -0.2363}.items():  # fmt: skip
        corr[i, j] = corr[j, i] = c
    return x, corr * np.outer(sigma, sigma), (2100.0, 2130.0), 0.002


def _slowly_converging_entry():
    # centimetre sigmas entering at ~0.3 position sigmas per second, as the estimates ~30
    # minutes after the hop: on the 14 s interval that holds a fifth of the entries,
    # Simpson's differences shrink 3.5x per halving rather than 16x (Lyness's estimate there
    # is 3.6x short of the error); the rate is 0 outside the 300 s around the entry
    x = np.array([4.483610725, 48.34891349, 0.005186413153, 0.01008947495, -0.007675702749,
                  6.024610004e-06])  # fmt: skip
    sigma = np.array([0.008773708708, 0.008579232047, 0.008562983069, 2.861191948e-05,
                      2.663628044e-05, 2.513578248e-05])  # fmt: skip
    corr = np.eye(6)
    for (i, j), c in {(0, 1): -0.009050426258, (0, 3): 0.8870247859, (0, 4): -0.3031365955,
                      (1, 3): 0.239062092, (1, 4): 0.8509207682, (2, 5): 0.891665851,
                      (3, 4): -0.06459527828}.items():  # fmt: skip
        corr[i, j] = corr[j, i] = c
    return x, corr * np.outer(sigma, sigma), (3050.0, 3350.0), 0.05


@pytest.mark.parametrize(
    "case", [_slow_grazing_entry, _fast_narrow_entry, _slowly_converging_entry]
)
def test_the_estimate_covers_the_error_of_an_entry_peak_against_a_dense_rule(case):
    # peaks that five samples a few of the rate's widths apart see as smooth (Simpson's two
    # rules agree by chance): the log-curvature test refines them; where the differences
    # shrink slower than h^4, the estimate takes the observed ratio
    from rvops.safety.horizon_pass import GRID_PER_REV

    x, P, window, step = case()
    chief = ChiefOrbit.circular(MARS, 479e3)
    n, period = chief.mean_motion_rad_s, chief.period_s
    window = window or (0.0, period)
    fine, edges = _dense_simpson_nc(x, P, n, window, step, period_s=period)
    coarse, _ = _dense_simpson_nc(x, P, n, window, 2 * step, period_s=period)
    assert fine == pytest.approx(coarse, rel=1e-6)  # the oracle has converged
    assert np.all(edges == 0.0)  # the whole peak
    assert 0.1 < fine < 1.01  # informative
    tau = np.linspace(0.0, period, GRID_PER_REV + 1)
    result = expected_entries(x, P, shared_stm(lambda t: cw_stm(n, t)), tau, 1.0)
    assert abs(result.nc[0] - fine) <= result.nc_err[0]
    assert result.nc_err[0] <= 1.1e-3 * fine  # and meets the target accuracy


def _crossing_case(rng, h_s, miss_m, speed_mps, sigma_m, u, sigma_mps=None):
    """A CW drift passing miss_m from the target at tc with speed_mps across it, the
    interval [tc - u h, tc + (1 - u) h] inside one revolution, a random correlated
    covariance with position sigmas ~sigma_m (velocity sigmas sigma_mps, or random)."""
    tc = rng.uniform(h_s, CHIEF.period_s - h_s)
    d = rng.normal(size=3)
    d /= np.linalg.norm(d)
    v = rng.normal(size=3)
    v -= v @ d * d
    xc = np.r_[miss_m * d, v * speed_mps / np.linalg.norm(v)]
    x0 = cw_stm(N_RAD_S, np.array([-tc]))[0] @ xc
    L = rng.normal(size=(6, 6)) * 0.3 + np.eye(6)
    S = L @ L.T
    corr = S / np.sqrt(np.outer(np.diag(S), np.diag(S)))
    sig_v = 10 ** rng.uniform(-6, -3, 3) if sigma_mps is None else np.full(3, sigma_mps)
    sig = np.r_[sigma_m * 10 ** rng.uniform(-0.5, 0.5, 3), sig_v]
    return x0, corr * np.outer(sig, sig), tc - u * h_s, tc + (1 - u) * h_s, tc


def _dense_closed_form_bound(x0, P0, lo, hi, tc, radius_m) -> float:
    """The closed-form rate bound exp(log_c - gap^2 / 2) (entry_rate.screened_rate; the
    rate's bound, tested in test_entry_rate.py) integrated by the trapezoid rule on 20,001
    points over the interval plus 20,001 within 1 s of the closest approach (a crossing
    shorter than any grid step)."""
    from rvops.safety.entry_rate import screened_rate

    t = np.unique(np.r_[np.linspace(lo, hi, 20_001), np.linspace(tc - 1.0, tc + 1.0, 20_001)])
    t = t[(t >= lo) & (t <= hi)]
    phi = cw_stm(N_RAD_S, t)
    mean, cov = phi @ x0, phi @ P0 @ np.swapaxes(phi, -1, -2)
    cov = 0.5 * (cov + np.swapaxes(cov, -1, -2))
    sr = screened_rate(mean, cov, radius_m, np.inf)  # nothing integrated: gap and factor only
    return np.trapezoid(np.exp(np.minimum(sr["log_c"] - 0.5 * sr["gap2"], 700.0)), t)


@pytest.mark.slow
def test_the_bound_on_entries_hidden_between_screened_nodes_holds_against_dense_sampling():
    # with an nc_floor no rate reaches, the nodes a, m, b of the one interval are screened
    # out and the interval is accepted at once with the hidden-mass bound as its error: it
    # must exceed the dense integral of the closed-form bound it extrapolates on random
    # drifts, crossings much shorter than the interval and grazing passes
    rng = np.random.default_rng(11)
    stm = shared_stm(lambda t: cw_stm(N_RAD_S, t))
    cases = [(10 ** rng.uniform(0, 2.66), rng.uniform(0, 3), 10 ** rng.uniform(-3, 0.5),
              10 ** rng.uniform(-3, -0.5), rng.uniform()) for _ in range(60)]  # fmt: skip
    cases += [(400.0, 0.0, 3.0, 0.01, u) for u in (0.01, 0.3, 0.5, 0.77)]  # fast crossings
    cases += [(300.0, 1.0, s, 0.02, u) for s in (0.01, 0.3) for u in (0.2, 0.5)]  # grazing
    cases = [c + (None,) for c in cases]
    # slow drifts over long intervals: the covariance grows across them many times over
    cases += [(h, 2.0, 0.002, 0.005, 0.5, 1e-3) for h in (200.0, 300.0, 450.0)]
    informative = 0
    for h, miss, speed, sigma, u, sigma_mps in cases:
        x0, P0, lo, hi, tc = _crossing_case(rng, h, miss, speed, sigma, u, sigma_mps)
        result = expected_entries(x0, P0, stm, [lo, hi], 1.0, nc_floor=1e300)
        assert result.n_rate_evals == 3  # accepted from a, m, b
        assert result.nc[0] == 0.0
        bound = _dense_closed_form_bound(x0, P0, lo, hi, tc, 1.0)
        assert bound <= result.nc_err[0] * (1 + 1e-9)
        informative += bound > 1e-3 * result.nc_err[0] > 0
    assert informative >= 10  # cases where the bound is close to what it bounds


@pytest.mark.parametrize("speed_mps", [300.0, 3000.0])
@pytest.mark.parametrize("miss_m", [0.0, 0.8])
def test_a_fast_crossing_integrates_to_the_encounter_planes_pc(speed_mps, miss_m):
    # An entry at km/s lasts a fraction of a millisecond: the refinement stopped 0.014 s
    # short of it and accepted Nc 0.24 +- 0.03 (300 m/s) and 0 (3 km/s) for a Pc of 0.97.
    # Reference: for an isolated rectilinear encounter Nc = the 2D Pc in the encounter plane
    # (Hall 2021), here by scipy's adaptive quadrature of that plane's Gaussian.
    from scipy import integrate
    from scipy.stats import multivariate_normal

    from rvops.bodies import EARTH
    from rvops.safety.horizon_pass import horizon_over_epochs

    leo = ChiefOrbit.circular(EARTH, 500e3, 0.9)
    n, at_s = leo.mean_motion_rad_s, 100.3
    P = np.diag([0.01, 0.01, 0.01, 1e-8, 1e-8, 1e-8])
    x = cw_stm(n, -at_s) @ np.array([miss_m, 0.0, 0.0, 0.0, speed_mps, 0.0])
    got = horizon_over_epochs([0.0], x[None], P[None], leo, 1.0, 1.0)
    phi = cw_stm(n, at_s)
    mean, cov = (phi @ x)[[0, 2]], (phi @ P @ phi.T)[np.ix_([0, 2], [0, 2])]
    density = multivariate_normal(mean, cov).pdf
    pc_2d = integrate.dblquad(
        lambda r, th: r * density([r * np.cos(th), r * np.sin(th)]), 0, 2 * np.pi, 0, 1.0,
        epsabs=1e-10,
    )[0]  # fmt: skip
    assert got.nc[0] == pytest.approx(pc_2d, rel=3e-3)
    assert got.nc_err[0] < 3e-3 * pc_2d


def test_an_interval_still_unresolved_at_the_last_level_carries_its_value_as_error(monkeypatch):
    # with too few levels for a 3 km/s crossing the value is wrong, and the error says so
    from rvops.bodies import EARTH
    from rvops.safety import horizon_nc
    from rvops.safety.horizon_pass import horizon_over_epochs

    leo = ChiefOrbit.circular(EARTH, 500e3, 0.9)
    P = np.diag([0.01, 0.01, 0.01, 1e-8, 1e-8, 1e-8])
    x = cw_stm(leo.mean_motion_rad_s, -100.3) @ np.array([0.0, 0.0, 0.0, 0.0, 3000.0, 0.0])
    monkeypatch.setattr(horizon_nc, "MAX_LEVELS", 15)
    got = horizon_over_epochs([0.0], x[None], P[None], leo, 1.0, 1.0)
    assert abs(got.nc[0] - 1.0) > 0.1  # the crossing is not resolved
    assert got.nc_err[0] >= abs(got.nc[0] - 1.0)
