"""The written rules of docs/architecture.md that a reader trips over when broken: ``parameters=`` at
every entry point (the old ``p=`` / ``P=`` still accepted for one release, with a warning), controls
by name (``periodic_orbit``'s ``free_controls``), and no public name defined twice in the package."""

import ast
import warnings
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from stepmap.errors import InputError
from stepmap.optim.core.shooting import periodic_orbit, trace_step
from stepmap.optim.core.step_map import step_map

ROOT = Path(__file__).resolve().parent.parent
#: the package's own sources (generated code, tests and examples left out)
SOURCES = [p for p in ROOT.rglob("*.py") if p.relative_to(ROOT).parts[0] not in
           {"generated", "tests", "examples", "docs", ".venv", "build"}]
#: names every module of a kind defines by convention (a model file's ``build``, an experiment's
#: ``compute``/``render`` and ``THESIS`` table, a model's ``draw``), a module's logger and TypeVar
CONVENTIONS = {"build", "compute", "render", "draw", "THESIS", "log", "T"}


def _public_definitions(path: Path):
    """(name, line) of the public top-level functions, classes and assignments of a source file."""
    for node in ast.parse(path.read_text(), filename=str(path)).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names = [node.name]
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names = [t.id for t in targets if isinstance(t, ast.Name)]
        else:
            continue
        for name in names:
            if not name.startswith("_"):
                yield name, node.lineno


def test_no_public_name_is_defined_twice():
    where = defaultdict(list)
    for path in SOURCES:
        for name, line in _public_definitions(path):
            where[name].append(f"{path.relative_to(ROOT)}:{line}")
    twice = {n: w for n, w in where.items() if len(w) > 1 and n not in CONVENTIONS}
    assert not twice, f"public names defined in more than one module: {twice}"


def test_the_finder_sees_a_duplicate(tmp_path):
    """The check above can fail: two files defining one name are found."""
    for stem in ("a", "b"):
        (tmp_path / f"{stem}.py").write_text("ENABLE = 1\n\n\ndef step():\n    pass\n")
    names = [n for p in sorted(tmp_path.glob("*.py")) for n, _ in _public_definitions(p)]
    assert names == ["ENABLE", "step", "ENABLE", "step"]


def _parameter_names(node: ast.FunctionDef) -> list[str]:
    a = node.args
    return [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]


#: public functions and methods whose ``p`` is not the model's parameters by name: a
#: transcription's numeric vectors and the CasADi symbols a step is built from (internal to an NLP
#: or a kernel), a physics variable (push-off P) of the hand-written reference steps, a parameter
#: matrix being checked, the parsed planning declaration
NOT_ENTRY_POINTS = {"symbolic", "integrate", "seconds", "guess", "initial_guess", "walker_step",
                    "controlled_walker_step", "check_parameters", "planning_meta", "planning_declaration_problems"}


def test_entry_points_take_parameters_not_p():
    bad = []
    for path in SOURCES:
        rel = path.relative_to(ROOT)
        if rel.parts[:2] == ("optim", "planning"):   # owned by the planning branch (being split)
            continue
        body = ast.parse(path.read_text(), filename=str(path)).body
        methods = [m for c in body if isinstance(c, ast.ClassDef) and not c.name.startswith("_") for m in c.body]
        for node in body + methods:
            if isinstance(node, ast.FunctionDef) and not node.name.startswith("_") \
                    and node.name not in NOT_ENTRY_POINTS and {"p", "P"} & set(_parameter_names(node)):
                bad.append(f"{rel}:{node.lineno} {node.name}")
    assert not bad, f"public functions taking p/P instead of parameters=: {bad}"


def test_step_map_takes_parameters_and_the_old_spelling_warns():
    F = step_map("hopper")
    x, u = np.array([5.0, 1.3]), np.array([0.3, 100.0, 200.0])
    p = F.model.parameter_vector()
    p[0] *= 1.01
    new = F(x, u, parameters=p)
    with pytest.warns(DeprecationWarning, match="p= is deprecated"):
        old = F(x, u, p=p)
    np.testing.assert_array_equal(old.next_vector, new.next_vector)
    assert new.next_vector.tolist() != F(x, u).next_vector.tolist()          # the parameters were used
    with pytest.warns(DeprecationWarning, match="P= is deprecated"):
        b = F.batch(x[None], u[None], P=p)
    np.testing.assert_array_equal(b.next_state[0], new.next_vector)
    with pytest.raises(TypeError, match="parameters= only"):
        F(x, u, p=p, parameters=p)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        F.jacobian(x, u, parameters=p)
        F.phase_ends(x, u, parameters=p)
        trace_step(F.model, x, u, parameters=p)


def test_periodic_orbit_frees_controls_by_name():
    F = step_map("hopper")
    m = F.model
    x, u, p = [5.0, 1.3], [0.35, 0.0, 0.0], m.parameter_vector()
    by_name = periodic_orbit(m, x, u, p, ("theta", "Pb"))
    assert by_name.ok, by_name.message
    r = F(x, by_name.u, p)                                  # periodic on the exact map too
    assert r.ok and np.abs(r.next_vector - x).max() < 1e-7
    with pytest.warns(DeprecationWarning, match="by index"):
        by_index = periodic_orbit(m, x, u, p, (0, 1))
    np.testing.assert_allclose(by_index.u, by_name.u, rtol=0, atol=1e-12)
    with pytest.raises(InputError, match="names of controls"):
        periodic_orbit(m, x, u, p, ("thetta", "Pb"))
    with pytest.raises(InputError, match="names of controls"):
        periodic_orbit(m, x, u, p, "theta")
