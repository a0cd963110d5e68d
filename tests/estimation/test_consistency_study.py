"""NEES consistency of both analysis filters on Goggin's four hops + straight line (hifi truth:
two-body + J2), over 8 seeds, as ``rvops analyze`` re-estimates the pass (the full study over
20 seeds and every shipped scenario is ``rvops bench --only consistency``).

For a consistent filter the 8-run average of the 6-dof NEES lies inside its 95 % band
chi2(48)/8 = [3.49, 8.77] at ~95 % of the epochs (fewer when the errors are correlated over a
long memory: the fraction is itself a random variable). Measured on seeds 0-7: CW KF 98 %,
J2 UKF 98 % (mean NEES 5.6 / 5.4). A fixed q = 1e-12 m^2/s^3 fails the same test (KF
60 %, NEES 9.2 — 14.2 in the hold; UKF 27 %, NEES 3.4), which shows the test can fail.
"""

from pathlib import Path

import pytest

from rvops.replay.config import AnalysisConfig
from rvops.sim.scenario import load_scenario
from rvops.trade.nees_study import nees_study

SCENARIOS = Path(__file__).resolve().parents[2] / "pipelines" / "scenarios"

SEEDS = range(8)
MIN_FRACTION = 0.90  # of the epochs, whole pass and every phase with epochs
MEAN_NEES = (4.5, 7.5)  # time average of the run-averaged NEES (ideal 6)
FIXED_Q_MAX_FRACTION = 0.75  # a fixed q = 1e-12: KF 60 % measured


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(SCENARIOS / "msr_four_hops_straight_line.toml")


@pytest.mark.slow
def test_both_filters_are_consistent_with_the_budget_process_noise(scenario):
    own = AnalysisConfig(time_update="model")  # each filter's own dynamics: the budget's Q
    for model, s in nees_study(scenario, SEEDS, config=own).items():
        stats = [s.overall, *s.phases]
        assert all(p.fraction_inside >= MIN_FRACTION for p in stats if p.epochs), (model, stats)
        assert MEAN_NEES[0] < s.overall.mean_nees < MEAN_NEES[1], (model, s.overall)


@pytest.mark.slow
def test_a_fixed_q_of_1e_12_is_not_consistent(scenario):
    fixed = AnalysisConfig(q_m2_s3=1e-12, time_update="model")
    s = nees_study(scenario, SEEDS, models=("simplified",), config=fixed)["simplified"]
    assert s.overall.fraction_inside < FIXED_Q_MAX_FRACTION, s.overall
    assert s.phases[0].mean_nees > MEAN_NEES[1], s.phases[0]  # the hold: 14 measured


@pytest.mark.slow
def test_world_time_update_makes_the_ukf_consistent_in_an_hcw_world():
    # safety_circle_hold: an HCW world, so the UKF's own J2 dynamics are the wrong model; seeds
    # 0-7 measured: own model 76 % in band, world time update 98 % (mean NEES 5.5 / 6.1)
    circle = load_scenario(SCENARIOS / "safety_circle_hold.toml")
    world = AnalysisConfig(time_update="world")
    s = nees_study(circle, SEEDS, models=("hifi",), config=world)["hifi"]
    assert s.worst_fraction >= MIN_FRACTION, s.overall
    assert MEAN_NEES[0] < s.overall.mean_nees < MEAN_NEES[1], s.overall
    own_model = AnalysisConfig(time_update="model")
    own = nees_study(circle, SEEDS, models=("hifi",), config=own_model)["hifi"]
    assert own.worst_fraction < MIN_FRACTION, own.overall
