"""The Python snippets in the README and the docs pages stay true to the API.

Running every snippet would repeat the slow experiments, so each block is checked statically:
it parses, its imports run, and every call of an imported function or class binds to that
callable's signature (argument count and keyword names).  A renamed function, module or keyword
fails here with the file and line of the snippet.  A block that declares a model (``def build``)
is run and its model frozen, and stands for the user's module that later blocks import.
"""

import ast
import importlib
import inspect
import re
import types
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
BLOCK = re.compile(r"^```python\n(.*?)^```", re.M | re.S)


def _blocks():
    for page in PAGES:
        text = page.read_text()
        for m in BLOCK.finditer(text):
            line = text[:m.start()].count("\n") + 2
            yield pytest.param(page, line, m.group(1), id=f"{page.relative_to(ROOT)}:{line}")


@lru_cache(maxsize=None)
def _page_model(page: Path) -> types.ModuleType | None:
    """The page's model declaration (the first block defining ``build``) as a module."""
    for m in BLOCK.finditer(page.read_text()):
        if re.search(r"^def build\(", m.group(1), re.M):
            mod = types.ModuleType(f"{page.stem}_model")
            exec(compile(m.group(1), str(page), "exec"), mod.__dict__)
            return mod
    return None


def _module(name: str, page: Path) -> types.ModuleType:
    """An importable module, or the page's own model declaration for the user's module."""
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError:
        mod = _page_model(page)
        if mod is None:
            raise
        return mod


def _imported(tree: ast.Module, page: Path) -> dict[str, object]:
    """Name -> object for every import statement of the block (run for real)."""
    names = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                mod = importlib.import_module(a.name)
                if a.asname:
                    names[a.asname] = mod
                else:
                    names[a.name.split(".")[0]] = importlib.import_module(a.name.split(".")[0])
        elif isinstance(node, ast.ImportFrom):
            mod = _module(node.module, page)
            for a in node.names:
                assert hasattr(mod, a.name), f"{node.module} has no {a.name}"
                names[a.asname or a.name] = getattr(mod, a.name)
    return names


def _resolve(node: ast.expr, names: dict[str, object]):
    """The object a call's function expression names, if it is an imported name or an attribute
    chain on one (None otherwise: a method of a computed value cannot be checked statically)."""
    if isinstance(node, ast.Name):
        return names.get(node.id)
    if isinstance(node, ast.Attribute):
        base = _resolve(node.value, names)
        if base is not None and inspect.ismodule(base):
            assert hasattr(base, node.attr), f"{base.__name__} has no {node.attr}"
            return getattr(base, node.attr)
    return None


@pytest.mark.parametrize("page, line, code", list(_blocks()))
def test_snippet_matches_the_api(page, line, code):
    tree = ast.parse(code, filename=f"{page.name}:{line}")
    names = _imported(tree, page)
    checked = 0
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        fn = _resolve(node.func, names)
        if fn is None or not callable(fn) or inspect.ismodule(fn):
            continue
        try:
            sig = inspect.signature(fn)
        except (TypeError, ValueError):
            continue
        if any(isinstance(a, ast.Starred) for a in node.args) or any(k.arg is None for k in node.keywords):
            continue
        where = f"{page.relative_to(ROOT)}:{line + node.lineno - 1}: {ast.unparse(node.func)}"
        try:
            sig.bind(*([None] * len(node.args)), **{k.arg: None for k in node.keywords})
        except TypeError as exc:
            raise AssertionError(f"{where}{sig}: {exc}") from None
        checked += 1
    assert checked or not names, f"{page.name}:{line}: imports but calls nothing checkable"


@pytest.mark.parametrize("page", [p for p in PAGES if _page_model(p) is not None],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_page_model_freezes(page):
    from stepmap.symbolic.model import Model

    assert isinstance(_page_model(page).build(), Model)
