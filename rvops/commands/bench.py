"""``rvops bench``: the performance benchmarks of the source checkout (``benchmarks/``)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Annotated

import typer

import rvops
from rvops.errors import ConfigError

# An editable install (pip install -e .) imports rvops from the checkout: benchmarks/ is beside it.
CHECKOUT = Path(rvops.__file__).resolve().parents[1]


def load_benchmarks(checkout: Path = CHECKOUT) -> ModuleType:
    """The checkout's ``benchmarks`` package (it is not installed with rvops)."""
    folder = checkout / "benchmarks"
    init = folder / "__init__.py"
    if not (init.is_file() and (checkout / "pyproject.toml").is_file()):
        raise ConfigError(
            f"rvops bench needs the benchmarks/ folder of a source checkout (none beside "
            f"{checkout / 'rvops'}): run it in a clone installed with pip install -e ."
        )
    loaded = sys.modules.get("benchmarks")
    if loaded is not None and Path(getattr(loaded, "__file__", "")).resolve() == init.resolve():
        return loaded
    spec = importlib.util.spec_from_file_location(
        "benchmarks", init, submodule_search_locations=[str(folder)]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["benchmarks"] = module  # the suites import the harness as ``benchmarks``
    spec.loader.exec_module(module)
    return module


def main(
    only: Annotated[
        list[str] | None,
        typer.Option("--only", help="Suite to run (repeatable): a module of benchmarks/."),
    ] = None,
    quick: Annotated[bool, typer.Option("--quick", help="Smaller sizes, fewer repeats.")] = False,
):
    """Run the performance benchmarks (source checkout): CPU and wall medians, targets, PASS/OVER."""
    bench = load_benchmarks()
    unknown = sorted(set(only or ()) - set(bench.SUITES))
    if unknown:
        raise ConfigError(
            f"unknown benchmark suite {', '.join(unknown)} (suites: {', '.join(bench.SUITES)})"
        )
    rows = bench.run_suites(only=only, quick=quick)
    w = max((len(f"{r.suite}/{r.name}") for r in rows), default=10)
    typer.echo(
        f"{'benchmark':<{w}}  {'CPU / value':>11}  {'wall':>10}  {'n':>3}  {'target':<18}  "
        f"{'verdict':<7}  note"
    )
    for r in rows:
        typer.echo(
            f"{r.suite + '/' + r.name:<{w}}  {bench.format_value(r):>11}  "
            f"{bench.format_seconds(r.wall_s):>10}  {r.repeats:>3}  {r.target:<18}  "
            f"{r.verdict:<7}  {r.note}"
        )
    over = [r for r in rows if r.verdict == "OVER"]
    judged = [r for r in rows if r.verdict]
    typer.echo(f"{len(judged) - len(over)} of {len(judged)} targets PASS" + (
        f"; OVER: {', '.join(f'{r.suite}/{r.name}' for r in over)}" if over else ""
    ))  # fmt: skip
