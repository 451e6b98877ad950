"""The layer rules of docs/architecture.md, enforced on the sources (absolute and relative imports)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FOLDERS = ("symbolic", "generated", "optim", "tools", "tests")
BARE = {"symbolic", "optim", "generated", "tools"}


def _imports(path: Path):
    """(top-level module name, line) of every import in a file; relative imports are not top-level."""
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name.split(".")[0], node.lineno
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split(".")[0], node.lineno


def _package(path: Path) -> list[str]:
    """The dotted package of a source file inside the stepmap namespace, as a list of names."""
    rel = path.relative_to(ROOT).with_suffix("")
    return ["stepmap", *rel.parts[:-1]]


def _resolved_imports(path: Path):
    """(absolute dotted name, line) of every stepmap import in a file, relative imports resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("stepmap"):
                    yield a.name, node.lineno
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = _package(path)[: len(_package(path)) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            if name.startswith("stepmap"):
                for a in node.names:
                    yield (f"{name}.{a.name}" if not node.module else name), node.lineno


# optim's layers, lowest first: a layer may import itself and the layers before it
OPTIM_LAYERS = ("infra", "core", "learning", "control", "agility", "planning", "studies")
RANK = {layer: i for i, layer in enumerate(OPTIM_LAYERS)} | {"agility": 4, "planning": 4}


def _optim_layer(name: str):
    parts = name.split(".")
    return parts[2] if len(parts) > 2 and parts[:2] == ["stepmap", "optim"] and parts[2] in RANK else None


def test_optim_is_in_layer_folders():
    loose = [p.name for p in (ROOT / "optim").glob("*.py") if p.name != "__init__.py"]
    assert not loose, f"modules outside optim's layer folders: {loose}"
    assert {p.name for p in (ROOT / "optim").iterdir() if (p / "__init__.py").exists()} == set(OPTIM_LAYERS)


@pytest.mark.parametrize("layer", OPTIM_LAYERS)
def test_optim_layers_import_only_lower_layers(layer):
    bad = []
    for p in _files(f"optim/{layer}"):
        for name, line in _resolved_imports(p):
            other = _optim_layer(name)
            if name.startswith(("stepmap.symbolic", "stepmap.tools")) or (
                    other is not None and other != layer and RANK[other] >= RANK[layer]):
                bad.append(f"{p.relative_to(ROOT)}:{line} imports {name}")
    assert not bad, f"{layer} imports a layer at or above its own: {bad}"


def test_relative_imports_are_resolved_by_the_layer_check():
    """The checker must see relative imports (a regression guard on the checker itself)."""
    names = {n for n, _ in _resolved_imports(ROOT / "optim" / "control" / "oclf" / "solve.py")}
    assert any(n.startswith("stepmap.optim.core.") for n in names), names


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


# -- no import cycles ------------------------------------------------------------------------------
PACKAGE_FOLDERS = ("", "symbolic", "generated", "optim", "tools")


def _package_modules() -> dict[str, Path]:
    """Dotted name -> file of every module of the package (a folder's ``__init__`` is the package)."""
    out = {}
    for folder in PACKAGE_FOLDERS:
        files = (ROOT / folder).rglob("*.py") if folder else ROOT.glob("*.py")
        for p in files:
            parts = list(p.relative_to(ROOT).with_suffix("").parts)
            out[".".join(["stepmap", *(parts[:-1] if parts[-1] == "__init__" else parts)])] = p
    return out


def import_graph(modules: dict[str, Path]) -> dict[str, dict[str, int]]:
    """Module -> {module it imports: line}, relative imports resolved, every import counted (at the
    top, in a function or under ``TYPE_CHECKING``); ``from pkg import name`` is an import of the
    submodule ``pkg.name`` where there is one, else of ``pkg``."""
    def owner(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for mod, path in modules.items():
        package = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
        edges: dict[str, int] = {}
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                targets = [owner(a.name) for a in node.names if a.name.startswith("stepmap")]
            elif isinstance(node, ast.ImportFrom):
                base = ".".join(package[:len(package) - node.level + 1] + ([node.module] if node.module else [])) \
                    if node.level else (node.module or "")
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in modules else owner(base)
                           for a in node.names] if base.startswith("stepmap") else []
            else:
                continue
            for t in targets:
                if t is not None and t != mod:
                    edges.setdefault(t, node.lineno)
        graph[mod] = edges
    return graph


def import_cycles(graph: dict[str, dict[str, int]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_no_import_cycles():
    """No two modules import each other, directly or through others (docs/architecture.md)."""
    graph = import_graph(_package_modules())
    cycles = import_cycles(graph)
    detail = ["; ".join(f"{a} -> {b} (line {graph[a][b]})" for a in c for b in graph[a] if b in c) for c in cycles]
    assert not cycles, f"import cycles: {detail}"


def test_the_cycle_check_sees_cycles():
    """The checker finds a cycle through a lazy import, and the package's modules are all in it."""
    graph = {"a": {"b": 1}, "b": {"c": 2}, "c": {"a": 3}, "d": {"a": 4}}
    assert import_cycles(graph) == [["a", "b", "c"]]
    modules = _package_modules()
    assert {"stepmap", "stepmap.optim.control.oclf.solve", "stepmap.tools.cli", "stepmap.symbolic.drawing"} <= set(modules)
    edges = import_graph(modules)
    assert "stepmap.tools.animate" in edges["stepmap.tools.cli"]        # cli imports animate inside a function
