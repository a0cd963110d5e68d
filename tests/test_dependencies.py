"""Every third-party import of the package is a declared dependency, in the right place.

The base install is the main job: a module imported by the package must come from a
distribution named in ``[project] dependencies`` or, for the modules that only optional
commands use (rvops.extras.EXTRAS), in that extra.
"""

from __future__ import annotations

import ast
import importlib.metadata
import re
import sys
import tomllib
from pathlib import Path

import pytest
import typer.testing

from rvops import extras
from rvops.cli import COMMANDS, app
from rvops.errors import MissingExtraError

ROOT = Path(__file__).resolve().parents[1]


def requirement_names(specs: list[str], optional: dict[str, list[str]]) -> set[str]:
    """Distribution names of ``specs``; ``rvops[x,y]`` stands for the extras x and y."""
    names = set()
    for spec in specs:
        own = re.fullmatch(r"rvops\[([a-z,]+)\]", spec)
        if own:
            for extra in own.group(1).split(","):
                names |= requirement_names(optional[extra], optional)
            continue
        name = re.match(r"[A-Za-z0-9_.-]+", spec).group(0)
        names.add(re.sub(r"[-_.]+", "-", name).lower())
    return names


def declared() -> tuple[set[str], dict[str, set[str]]]:
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    raw = project["optional-dependencies"]
    optional = {k: requirement_names(v, raw) for k, v in raw.items()}
    return requirement_names(project["dependencies"], raw), optional


def third_party_imports(package: Path) -> set[str]:
    found = set()
    for path in package.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                found |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                found.add(node.module.split(".")[0])
    return {m for m in found if m not in sys.stdlib_module_names and m != "rvops"}


def distribution_of(module: str) -> str:
    dists = importlib.metadata.packages_distributions().get(module)
    assert dists, f"{module} is imported but no installed distribution provides it"
    return re.sub(r"[-_.]+", "-", dists[0]).lower()


def test_every_import_of_the_package_is_declared():
    base, optional = declared()
    undeclared = []
    for module in sorted(third_party_imports(ROOT / "rvops")):
        dist = distribution_of(module)
        homes = [optional[e] for e, mods in extras.EXTRAS.items() if module in mods] or [base]
        if not all(dist in home for home in homes):
            undeclared.append(f"{module} ({dist})")
    assert undeclared == []


def test_the_extras_module_names_the_extras_of_pyproject():
    _, optional = declared()
    for extra, modules in extras.EXTRAS.items():
        assert extra in optional
        for module in modules:
            assert distribution_of(module) in optional[extra]


def test_a_missing_extra_is_one_line_naming_the_install_command(monkeypatch):
    monkeypatch.setattr(extras, "missing_modules", lambda extra: ["dask"])
    with pytest.raises(MissingExtraError, match=r"pip install 'rvops\[trade\]'"):
        extras.require_extra("trade", "rvops trade")


@pytest.mark.parametrize("command", COMMANDS)
def test_help_shows_flags_without_a_type(command):
    result = typer.testing.CliRunner().invoke(app, [command, "--help"], env={"COLUMNS": "120"})
    assert result.exit_code == 0
    assert "<bool>" not in result.output
    assert "--help" in result.output
