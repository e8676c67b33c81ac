"""The package layout is a picture of the architecture: layers, no upward import, no cycle.

Layers, bottom up: model → core (shared types) → solvers → loops → analysis → data →
calibration → experiment → cli (the scripts' layer) → the package's ``__init__``. These tests parse the sources (nothing is imported),
so they hold for every module, used or not.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest
from conftest import ROOT

PACKAGE = ROOT / "cdpr_fk"
LAYERS = (
    "model",
    "core",
    "solvers",
    "loops",
    "analysis",
    "data",
    "calibration",
    "experiment",
    "cli",
)
MAX_FUNCTION_LINES = 80
MAX_SCRIPT_LINES = {"track.py": 60, "calibrate.py": 60}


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


def _layer(module: str) -> int:
    parts = module.split(".")
    if len(parts) == 1:
        return len(LAYERS)  # the package's __init__: the top
    return LAYERS.index(parts[1])


def test_every_module_belongs_to_a_layer():
    for module in _modules():
        parts = module.split(".")
        assert len(parts) == 1 or parts[1] in LAYERS, f"{module} is in no layer"


def test_no_upward_import_and_none_inside_a_function():
    problems = []
    for module, path in _modules().items():
        for name, line, top in _imports(module, path):
            where = f"{path.relative_to(ROOT)}:{line} imports {name}"
            if not top:
                problems.append(f"{where} inside a function")
            elif _layer(name) > _layer(module):
                problems.append(f"{where} from a layer above ({LAYERS[_layer(module)]})")
    assert problems == []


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


def test_the_layer_test_sees_an_upward_import(tmp_path):
    src = tmp_path / "lm.py"
    src.write_text(
        "from ..analysis.validity import flag_result\n\ndef f():\n    from ..loops import x\n"
    )
    found = _imports("cdpr_fk.solvers.lm", src)
    assert found == [("cdpr_fk.analysis.validity", 1, True), ("cdpr_fk.loops", 4, False)]
    assert _layer(found[0][0]) > _layer("cdpr_fk.solvers.lm")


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
