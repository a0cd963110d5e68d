"""Structure rules of the ``rvops`` package, checked on its source (AST, nothing imported).

1. No module imports another module's private name (``from rvops.x import _name``, or
   ``module._name`` through an imported rvops module), and no module outside a package
   imports that package's private module (``rvops.pkg._mod``).
2. No import cycle between rvops modules. Every import statement counts: module-level,
   function-level ("lazy") and ``if TYPE_CHECKING:`` imports alike. A lazy import only
   postpones the moment a cycle bites; the two modules still depend on each other, and a
   reader still has to understand both to change either. Imports made by name at run time
   (``importlib.import_module``: the CLI's command registry, the benchmark suites) are not
   seen. ``from rvops.a import b`` is an edge to the module ``rvops.a.b`` when that is a
   module, else to the package ``rvops.a``; importing ``rvops.a.b`` is not also counted as
   an edge to the package ``rvops.a`` (whose ``__init__`` Python runs first).

The layer order (commands -> pipelines -> math -> foundation) is import-linter's job
(``[tool.importlinter]`` in pyproject.toml, run by ``lint-imports``).
"""

from __future__ import annotations

import ast
import itertools
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import pytest

PACKAGE_DIR = Path(__file__).parents[1] / "rvops"


@dataclass(frozen=True)
class Import:
    importer: str  # dotted module name
    imported: str  # the rvops module the statement depends on
    name: str | None  # the name taken from it (from-import), None for ``import x``
    line: int


def _module_name(path: Path, package_dir: Path) -> str:
    parts = list(path.relative_to(package_dir.parent).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


@cache
def _modules(package_dir: Path = PACKAGE_DIR) -> dict[str, Path]:
    return {_module_name(p, package_dir): p for p in sorted(package_dir.rglob("*.py"))}


def _is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _owning_module(dotted: str, modules: dict[str, Path]) -> str | None:
    """The longest prefix of ``dotted`` that is an rvops module (``rvops.a.b.c`` -> ``rvops.a.b``
    when c is a name defined in it)."""
    while dotted and dotted not in modules:
        dotted = dotted.rpartition(".")[0]
    return dotted or None


def _absolute(module: str, node: ast.ImportFrom, is_package: bool) -> str:
    if not node.level:
        return node.module or ""
    base = module.split(".") if is_package else module.split(".")[:-1]
    base = base[: len(base) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _imports_of(module: str, path: Path, modules: dict[str, Path]) -> list[Import]:
    out = []
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "rvops":
                    out.append(Import(module, alias.name, None, node.lineno))
        elif isinstance(node, ast.ImportFrom):
            base = _absolute(module, node, path.name == "__init__.py")
            if base.split(".")[0] != "rvops":
                continue
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                if sub in modules:  # from rvops.a import b, b a module
                    out.append(Import(module, sub, None, node.lineno))
                else:
                    out.append(Import(module, base, alias.name, node.lineno))
    return out


def _module_aliases(tree: ast.AST, modules: dict[str, Path]) -> dict[str, str]:
    """Local names bound to rvops modules (``import rvops.x as m``, ``from rvops import x``)."""
    bound = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith("rvops.") and alias.asname:
                    bound[alias.asname] = alias.name
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("rvops"):
            for alias in node.names:
                sub = f"{node.module}.{alias.name}"
                if sub in modules:
                    bound[alias.asname or alias.name] = sub
    return bound


def private_imports(package_dir: Path = PACKAGE_DIR) -> set[tuple[str, str, int]]:
    """(importer, what, line) for every cross-module use of a private rvops name or module."""
    modules = _modules(package_dir)
    found = set()
    for module, path in modules.items():
        for imp in _imports_of(module, path, modules):
            target = imp.imported if imp.name is None else f"{imp.imported}.{imp.name}"
            parts = target.split(".")
            for depth, part in enumerate(parts[1:], start=1):
                if not _is_private(part):
                    continue
                owner = ".".join(parts[:depth])  # the package or module that hides ``part``
                if module != owner and not module.startswith(owner + "."):
                    found.add((module, ".".join(parts[: depth + 1]), imp.line))
                break
        tree = ast.parse(path.read_text(encoding="utf-8"))
        aliases = _module_aliases(tree, modules)
        for node in ast.walk(tree):
            if (
                isinstance(node, ast.Attribute)
                and isinstance(node.value, ast.Name)
                and node.value.id in aliases
                and _is_private(node.attr)
            ):
                found.add((module, f"{aliases[node.value.id]}.{node.attr}", node.lineno))
    return found


def import_graph(package_dir: Path = PACKAGE_DIR) -> dict[str, set[str]]:
    modules = _modules(package_dir)
    graph: dict[str, set[str]] = {m: set() for m in modules}
    for module, path in modules.items():
        for imp in _imports_of(module, path, modules):
            target = _owning_module(imp.imported, modules)
            if target and target != module:
                graph[module].add(target)
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    counter = itertools.count()
    cycles = []
    for root in graph:
        if root in index:
            continue
        work = [(root, iter(sorted(graph[root])))]
        index[root] = low[root] = next(counter)
        stack.append(root)
        on_stack.add(root)
        while work:
            node, successors = work[-1]
            for nxt in successors:
                if nxt not in index:
                    index[nxt] = low[nxt] = next(counter)
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph[nxt]))))
                    break
                if nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
            else:
                work.pop()
                if work:
                    low[work[-1][0]] = min(low[work[-1][0]], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1:
                        cycles.append(sorted(component))
    return cycles


def test_no_module_imports_another_modules_private_names():
    lines = sorted(f"{m}:{line} uses {what}" for m, what, line in private_imports())
    assert not lines, "private names used across modules:\n" + "\n".join(lines)


def test_no_import_cycle_between_rvops_modules():
    cycles = import_cycles(import_graph())
    assert not cycles, "import cycles: " + "; ".join(" <-> ".join(c) for c in cycles)


# The checkers themselves, on small synthetic inputs (they must be able to fail).


def test_import_graph_sees_a_cycle_made_by_a_function_level_import(tmp_path):
    root = tmp_path / "rvops"
    root.mkdir()
    (root / "__init__.py").write_text("")
    (root / "spec.py").write_text("def check():\n    from rvops.task import build\n")
    (root / "task.py").write_text("from rvops.spec import check\n")
    assert import_cycles(import_graph(root)) == [["rvops.spec", "rvops.task"]]


def test_cycle_finder_finds_a_two_module_and_a_three_module_cycle():
    graph = {"a": {"b"}, "b": {"a", "c"}, "c": set(), "d": {"e"}, "e": {"f"}, "f": {"d"}}
    assert sorted(import_cycles(graph)) == [["a", "b"], ["d", "e", "f"]]
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": set()}) == []


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("from rvops.safety.predictor import _psd_sqrt\n", "rvops.safety.predictor._psd_sqrt"),
        ("from rvops.sim._reader import TableReader\n", "rvops.sim._reader"),
        ("from rvops.sim import _reader\n", "rvops.sim._reader"),
        (
            "from rvops.safety import predictor as p\nx = p._psd_sqrt\n",
            "rvops.safety.predictor._psd_sqrt",
        ),
    ],
)
def test_private_import_finder_flags_each_form(source, expected, tmp_path):
    root = tmp_path / "rvops"
    for rel in ("__init__.py", "sim/__init__.py", "sim/_reader.py", "safety/__init__.py",
                "safety/predictor.py", "trade/__init__.py"):  # fmt: skip
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text("")
    (root / "trade" / "spec.py").write_text(source)
    (root / "sim" / "scenario.py").write_text("from rvops.sim._reader import TableReader\n")
    found = {(m, what) for m, what, _ in private_imports(root)}
    assert found == {("rvops.trade.spec", expected)}  # the package's own use is fine
