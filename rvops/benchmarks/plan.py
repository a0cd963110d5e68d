"""``rvops bench --only plan``: solve time of every Table 1 mode of the Breger-How planner."""

from __future__ import annotations

from pathlib import Path

from rvops.benchmarks import BenchRow, median_seconds
from rvops.guidance.safe_lp import plan
from rvops.guidance.safe_modes import MODES
from rvops.guidance.safe_problem import load_problem

PLAN = Path(__file__).parents[2] / "pipelines" / "plans" / "breger_table1.toml"


def run(quick: bool) -> list[BenchRow]:
    problem = load_problem(PLAN)
    rows = []
    for name in MODES:
        repeat = 1 if quick else 3
        if name == "none":
            repeat = 3 if quick else 15
        box = {}

        def solve(name=name, box=box):
            box["r"] = plan(problem, name)

        t = median_seconds(solve, repeat=repeat)
        r = box["r"]
        rows.append(
            BenchRow(
                suite="plan",
                name=name,
                median_s=t,
                repeats=repeat,
                target="< 1 s (LP)" if name == "none" else "",
                note=f"{r.iterations} it, {r.n_binaries} binaries, "
                f"{r.nominal_cost_mmps:.2f}+{sum(r.safety_cost_mmps.values()):.2f} mm/s",
            )
        )
    return rows
