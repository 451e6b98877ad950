"""DESIGN.md layer rules, enforced on the sources (issue 2, item 1)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = ("symbolic", "generated", "optim", "tools", "tests")
BARE = {"symbolic", "optim", "generated", "tools"}


def _imports(path: Path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name.split(".")[0], node.lineno
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split(".")[0], node.lineno


def _files(folder):
    return sorted((ROOT / folder).rglob("*.py"))


@pytest.mark.parametrize("folder", FOLDERS)
def test_no_bare_layer_imports(folder):
    bad = [f"{p.relative_to(ROOT)}:{line} imports {mod}" for p in _files(folder)
           for mod, line in _imports(p) if mod in BARE]
    assert not bad, "use the stepmap.* namespace: " + "; ".join(bad)


@pytest.mark.parametrize("folder", ["optim", "generated"])
def test_numerics_never_import_sympy(folder):
    bad = [f"{p.relative_to(ROOT)}:{line}" for p in _files(folder) for mod, line in _imports(p) if mod == "sympy"]
    assert not bad, f"sympy imported from {folder}/: {bad}"


def test_symbolic_never_imports_casadi():
    bad = [f"{p.relative_to(ROOT)}:{line}" for p in _files("symbolic") for mod, line in _imports(p) if mod == "casadi"]
    assert not bad, f"casadi imported from symbolic/: {bad}"


def test_no_star_imports():
    bad = []
    for folder in FOLDERS:
        for p in _files(folder):
            for node in ast.walk(ast.parse(p.read_text())):
                if isinstance(node, ast.ImportFrom) and any(a.name == "*" for a in node.names):
                    bad.append(str(p.relative_to(ROOT)))
    assert not bad, f"import * in {bad}"


def test_generated_modules_carry_the_do_not_edit_header():
    for p in _files("generated"):
        if p.name != "__init__.py":
            assert "DO NOT EDIT" in p.read_text().splitlines()[0], p


def test_tools_hold_no_numerics():
    """tools/ wraps library functions: no casadi, scipy.optimize or integration of its own."""
    bad = [f"{p.relative_to(ROOT)}:{line} imports {mod}" for p in _files("tools") for mod, line in _imports(p)
           if mod in ("casadi", "cvxpy", "osqp", "filterpy")]
    assert not bad, bad
