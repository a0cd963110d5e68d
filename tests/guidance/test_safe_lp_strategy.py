"""How eq. 14 is solved (rvops.guidance.safe_lp.plan strategy): the time-limited MILP keeps the
exact answer when it has the time, falls back to the conservative fixed-faces LP when a solve
finds no incumbent, and PLAN.json says which was used."""

import tomllib
from pathlib import Path

import pytest

from rvops.errors import ConfigError
from rvops.guidance.safe_lp import plan
from rvops.plan.documents import plan_document
from rvops.plan.plan_file import load_problem, problem_from_dict

PLAN = Path(__file__).parents[2] / "pipelines" / "plans" / "breger_table1.toml"
MIP_GAP_MMPS = 1e-3  # mip_rel_gap 1e-6 of ~14 mm/s is 1.4e-5 mm/s; costs compared to 1e-3
LP_REPEAT_MMPS = 1e-9  # the same LP solved twice by HiGHS: identical up to round-off
NO_TIME_S = 1e-3  # no MILP with Big-M rows finds an incumbent in a millisecond


@pytest.fixture(scope="module")
def problem():
    return load_problem(PLAN)


@pytest.mark.slow
def test_time_limited_milp_with_time_is_the_exact_milp(problem):
    exact = plan(problem, "passive", strategy="milp")
    limited = plan(problem.with_(iteration_time_limit_s=60.0), "passive", strategy="milp_incumbent")
    assert limited.status == "optimal"
    assert limited.strategy == "milp_incumbent"
    assert limited.nominal_cost_mmps == pytest.approx(exact.nominal_cost_mmps, abs=MIP_GAP_MMPS)
    assert plan_document(limited)["solver"]["strategy"] == "milp_incumbent"


def test_robust_milp_without_time_falls_back_to_the_lp_and_says_so(problem):
    lp = plan(problem, "active_optimized_robust", strategy="fixed_faces")
    r = plan(
        problem.with_(iteration_time_limit_s=NO_TIME_S),
        "active_optimized_robust",
        strategy="milp_incumbent",
    )
    assert r.strategy.startswith("fixed_faces (fallback")
    assert "not proven optimal" in r.status
    assert r.p_col == 0.0
    assert r.nominal_cost_mmps == pytest.approx(lp.nominal_cost_mmps, abs=LP_REPEAT_MMPS)
    doc = plan_document(r)
    assert doc["solver"]["strategy"].startswith("fixed_faces (fallback")
    assert doc["solver"]["mip_gap"] is None


def test_unknown_strategy_is_a_config_error(problem):
    doc = tomllib.loads(PLAN.read_text())
    doc["solver"]["strategy"] = "simplex"
    with pytest.raises(
        ConfigError, match=r'bad\.toml: \[solver\] strategy: expected one of "auto"'
    ):
        problem_from_dict(doc, source="bad.toml")
    with pytest.raises(ConfigError, match="unknown plan strategy 'simplex'"):
        plan(problem, "none", strategy="simplex")
