"""The package layout is a picture of the architecture: a DAG of packages, no cycle.

Each package of ``cdpr_fk`` (and its ``__init__``) imports only the packages :data:`IMPORTS`
names for it: the real module graph, which the package docstring and docs/architecture.md draw
too. These tests parse the sources (nothing is imported), so they hold for every module, used or
not.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest
from conftest import ROOT

PACKAGE = ROOT / "cdpr_fk"
TOP = "cdpr_fk"  # the package's own __init__: its public names
IMPORTS: dict[str, set[str]] = {
    "model": set(),
    "core": set(),
    "solvers": {"model", "core"},
    "loops": {"model", "core", "solvers"},
    "analysis": {"model", "core", "solvers"},
    "data": {"model"},
    "calibration": {"model", "core", "solvers", "data"},
    "experiment": {"model", "core", "loops", "analysis", "data"},
    "cli": {"model", "solvers", "data"},
    TOP: {"model", "core", "solvers", "loops", "analysis"},
}
"""Package → the other packages its modules may import (within a package anything goes)."""
MAX_FUNCTION_LINES = 80
MAX_SCRIPT_LINES = {"track.py": 60, "calibrate.py": 60, "workspace.py": 60, "sag_effect.py": 60}


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _resolve(module: str, path: Path, node: ast.ImportFrom) -> str:
    if node.level == 0:
        return node.module or ""
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    base = package[: len(package) - node.level + 1]
    return ".".join(base + ([node.module] if node.module else []))


def _imports(module: str, path: Path) -> list[tuple[str, int, bool]]:
    """``(imported cdpr_fk module, line, at module level)`` for every import in ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    top = {id(n) for n in tree.body}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            names = [_resolve(module, path, node)]
        else:
            continue
        for name in names:
            if name == "cdpr_fk" or name.startswith("cdpr_fk."):
                out.append((name, node.lineno, id(node) in top))
    return out


def _package(module: str) -> str:
    """The package of :data:`IMPORTS` a module is in (``cdpr_fk.data.hardware`` → ``data``)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else TOP


def _problems(module: str, path: Path) -> list[str]:
    """Every import of ``path`` that :data:`IMPORTS` forbids or that is inside a function."""
    out = []
    for name, line, top in _imports(module, path):
        where = f"{module}:{line} imports {name}"
        if not top:
            out.append(f"{where} inside a function")
        package, imported = _package(module), _package(name)
        if imported != package and imported not in IMPORTS.get(package, set()):
            out.append(f"{where}, which {package} may not import")
    return out


def test_every_module_belongs_to_a_package_of_the_map():
    for module in _modules():
        assert _package(module) in IMPORTS, f"{module} is in no package of IMPORTS"


def test_no_forbidden_import_and_none_inside_a_function():
    problems = [p for module, path in _modules().items() for p in _problems(module, path)]
    assert problems == []


def test_the_map_is_the_real_graph():
    """Every edge of :data:`IMPORTS` is an import of some module: the map (and what the README
    and the package docstring draw of it) shows the graph, not a permission nobody uses."""
    used = {package: set() for package in IMPORTS}
    for module, path in _modules().items():
        for name, _, _ in _imports(module, path):
            used[_package(module)].add(_package(name))
    assert {p: used[p] - {p} for p in IMPORTS} == IMPORTS


def _bottom_up(graph: dict[str, set[str]]) -> list[str]:
    """The packages of ``graph`` in an order where each imports only those before it; a
    ``ValueError`` naming the packages left when the graph has a cycle."""
    order: list[str] = []
    while len(order) < len(graph):
        ready = sorted(p for p in graph if p not in order and graph[p] <= set(order))
        if not ready:
            raise ValueError(f"a cycle among {sorted(set(graph) - set(order))}")
        order.extend(ready)
    return order


def test_the_map_is_a_dag():
    assert _bottom_up(IMPORTS)[:2] == ["core", "model"]
    cycle = {"model": set(), "data": {"model", "analysis"}, "analysis": {"model", "data"}}
    with pytest.raises(ValueError, match=r"a cycle among \['analysis', 'data'\]"):
        _bottom_up(cycle)


def _drawn(text: str, pattern: str) -> dict[str, list[str]]:
    """``{package: [what it imports]}`` of every line of ``text`` that ``pattern`` matches (its
    groups: the package, then ``nothing`` or the comma-separated packages), in their order."""
    out = {}
    for m in re.finditer(pattern, text, flags=re.M):
        out[m[1]] = [] if m[2] == "nothing" else m[2].split(", ")
    return out


def test_the_docs_and_the_package_docstring_draw_the_map():
    readme = (ROOT / "docs" / "architecture.md").read_text()
    picture = readme.split("The packages and what each imports", 1)[1].split("```text\n", 1)[1]
    top_down = _drawn(picture.split("```", 1)[0], r"^(\w+) +→ ([\w, ]+?)(?: {2,}|$)")
    docstring = ast.get_docstring(ast.parse((PACKAGE / "__init__.py").read_text()))
    bottom_up = _drawn(docstring, r"^- ``(\w+)``.*: (nothing|[\w, ]+)$")
    for drawn in (top_down, bottom_up):
        assert {p: set(i) for p, i in drawn.items()} == IMPORTS
    # each line names only packages drawn below it (docs) or above it (docstring)
    for drawn, order in ((top_down, list(reversed(top_down))), (bottom_up, list(bottom_up))):
        for package in order:
            assert set(drawn[package]) <= set(order[: order.index(package)]), package


def _owner(name: str, modules: dict[str, Path]) -> str:
    """The module an import refers to (``cdpr_fk.model.robot.X`` → ``cdpr_fk.model.robot``)."""
    while name not in modules and "." in name:
        name = name.rsplit(".", 1)[0]
    return name


def test_the_module_graph_has_no_cycle():
    modules = _modules()
    graph = {
        m: {_owner(n, modules) for n, _, _ in _imports(m, p)} - {m} for m, p in modules.items()
    }
    # a package's __init__ re-exports its children: importing a child from a sibling is not an
    # edge to the package itself
    state: dict[str, int] = {}
    cycle: list[str] = []

    def visit(m: str, stack: list[str]) -> bool:
        state[m] = 1
        for n in graph.get(m, ()):
            if n.startswith(m + "."):
                continue  # a package importing its own children
            if state.get(n) == 1:
                cycle.extend(stack[stack.index(n) :] + [n] if n in stack else [m, n])
                return True
            if state.get(n) is None and visit(n, [*stack, n]):
                return True
        state[m] = 2
        return False

    for m in graph:
        if state.get(m) is None and visit(m, [m]):
            break
    assert cycle == []


def test_the_import_test_sees_a_forbidden_import(tmp_path):
    """``data`` may import ``model`` but not ``analysis`` (a chain of layers would allow it) nor
    anything inside a function."""
    src = tmp_path / "cdpr_fk" / "data" / "hardware.py"
    src.parent.mkdir(parents=True)
    src.write_text(
        "from ..model import CableRobot\nfrom ..analysis.tables import summary_table\n\n"
        "def f():\n    from . import paths\n"
    )
    found = _imports("cdpr_fk.data.hardware", src)
    assert found == [
        ("cdpr_fk.model", 1, True),
        ("cdpr_fk.analysis.tables", 2, True),
        ("cdpr_fk.data", 5, False),
    ]
    assert _problems("cdpr_fk.data.hardware", src) == [
        "cdpr_fk.data.hardware:2 imports cdpr_fk.analysis.tables, which data may not import",
        "cdpr_fk.data.hardware:5 imports cdpr_fk.data inside a function",
    ]


def _functions(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            yield node.name, node.lineno, node.end_lineno - node.lineno + 1


def test_no_function_is_longer_than_80_lines():
    long = [
        f"{path.relative_to(ROOT)}:{line} {name} ({n} lines)"
        for path in sorted(PACKAGE.rglob("*.py"))
        for name, line, n in _functions(path)
        if n > MAX_FUNCTION_LINES
    ]
    assert long == []


@pytest.mark.parametrize("script", sorted(MAX_SCRIPT_LINES))
def test_scripts_are_thin(script):
    n = len((ROOT / "scripts" / script).read_text().splitlines())
    assert n <= MAX_SCRIPT_LINES[script]


def _compiling_branches(path: Path) -> list[int]:
    """Lines of ``path`` that branch on ``torch.compiler.is_compiling()``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    return [
        node.lineno
        for node in ast.walk(tree)
        if isinstance(node, ast.Attribute) and node.attr in ("is_compiling", "is_exporting")
    ]


def test_every_compiled_form_lives_in_one_module():
    """The eager and the compiled form of an operation differ in one module only
    (``model/linalg.py``); every other module runs the same code in both."""
    found = {
        str(path.relative_to(ROOT)): lines
        for path in sorted(PACKAGE.rglob("*.py"))
        if (lines := _compiling_branches(path))
    }
    assert set(found) == {"cdpr_fk/model/linalg.py"}
    assert len(found["cdpr_fk/model/linalg.py"]) == 3
