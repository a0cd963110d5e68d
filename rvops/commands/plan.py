"""``rvops plan``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from rvops.atomic import atomic_path, check_outputs
from rvops.config.toml_file import to_toml
from rvops.extras import require_extra
from rvops.guidance.safe_lp import plan, plan_table
from rvops.guidance.safe_modes import DEFAULT_MODE, LONG_HORIZON_REVS, MODES, TABLE1_MODES, get_mode
from rvops.plan.documents import plan_document, scenario_document
from rvops.plan.plan_file import load_plan


def main(
    plan_file: Annotated[Path, typer.Argument(help="PLAN.toml (docs/planning.md).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="PLAN.json to write.")],
    mode: Annotated[
        str,
        typer.Option(
            "--mode",
            help=f"One of: {', '.join(MODES)}. The default ends every abort on a closed "
            "relative orbit: passively safe for as long as HCW holds (docs/planning.md).",
        ),
    ] = DEFAULT_MODE,
    table: Annotated[
        bool, typer.Option("--table", help="Also solve every Table 1 mode and print it.")
    ] = False,
    plot: Annotated[
        Path | None, typer.Option("--plot", help="Write a Fig. 5/6-like PNG of the plan.")
    ] = None,
    scenario_out: Annotated[
        Path | None, typer.Option("--scenario-out", help="Write a scenario TOML.")
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="Print nothing but errors.")] = False,
):
    """Breger-How safe trajectory optimisation (MILP, HiGHS): write PLAN.json."""
    if plot is not None:
        require_extra("report", "rvops plan --plot")
    check_outputs([p for p in (output, scenario_out, plot) if p is not None], [plan_file])
    plan_input = load_plan(plan_file)
    problem = plan_input.problem
    result = plan(problem, get_mode(mode))
    with atomic_path(output) as tmp:
        tmp.write_text(json.dumps(plan_document(result), indent=2) + "\n")
    if scenario_out is not None:
        with atomic_path(scenario_out) as tmp:
            tmp.write_text(to_toml(scenario_document(result, plan_input.export)))
    if plot is not None:
        from rvops.report.plan_plot import plot_plan

        plot_plan(result, plot)
    if table:
        typer.echo(plan_table(problem, TABLE1_MODES))
    if not quiet:
        typer.echo(
            f"{output}: mode {result.mode}, nominal {result.nominal_cost_mmps:.2f} mm/s, safety "
            f"{sum(result.safety_cost_mmps.values()):.2f} mm/s, P_col {result.p_col:.4f} "
            f"(>= {LONG_HORIZON_REVS} orbits: {result.p_col_long:.4f}), "
            f"solved in {result.solve_time_s:.2f} s ({result.strategy}: {result.status})",
            err=True,
        )
