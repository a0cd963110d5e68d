"""``rvops bench --only plan``: solve time of every mode of the Breger-How planner on the Table 1
scenario, and of the optimised active modes on the active-safety scenario (breger_active.toml)."""

from __future__ import annotations

from pathlib import Path

from benchmarks import QUICK_REPEAT, BenchRow, measure, verdict
from rvops.guidance.safe_lp import plan
from rvops.guidance.safe_modes import MODES
from rvops.plan.plan_file import load_problem

PLANS = Path(__file__).parents[1] / "pipelines" / "plans"
PLAN = PLANS / "breger_table1.toml"
ACTIVE_PLAN = PLANS / "breger_active.toml"
ACTIVE_MODES = ("passive", "active_optimized", "thruster_failure")


def run(quick: bool) -> list[BenchRow]:
    rows = _suite(load_problem(PLAN), MODES, quick, prefix="")
    return rows + _suite(load_problem(ACTIVE_PLAN), ACTIVE_MODES, quick, prefix="active/")


def _suite(problem, modes, quick: bool, prefix: str) -> list[BenchRow]:
    rows = []
    for name in modes:
        if quick and name != "none":
            continue  # --quick: the targeted row (the LP) only
        repeat = 3
        if name == "none":
            repeat = QUICK_REPEAT if quick else 15
        box = {}

        def solve(name=name, box=box):
            box["r"] = plan(problem, name)

        t = measure(solve, repeat=repeat)
        r = box["r"]
        rows.append(
            BenchRow(
                suite="plan",
                name=prefix + name,
                cpu_s=t.cpu_s,
                wall_s=t.wall_s,
                repeats=repeat,
                target="< 1 s CPU (LP)" if name == "none" else "",
                verdict=verdict(t.cpu_s, 1.0) if name == "none" else "",
                note=f"{r.iterations} it, {r.n_binaries} binaries, "
                f"{r.nominal_cost_mmps:.2f}+{sum(r.safety_cost_mmps.values()):.2f} mm/s, {r.strategy}",
            )
        )
    return rows
