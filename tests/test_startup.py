"""A command that answers at once (issue 27.3): a warm step needs no graph and no heavy import.

No wall-clock limit here (the machine's load decides those; `stepmap bench` reports the start-up
figures): what is tested is what makes a warm start short.  A compiled step is found again by its
recipe (the hashes of its sources) without building its CasADi graph; a process that steps the
hopper imports neither SymPy nor scipy.integrate, cvxpy, dask or matplotlib; the library a recipe
names is checked like any other, and a stale or damaged index entry only costs a rebuild."""

import dataclasses
import json
import os
import subprocess
import sys

import numpy as np
import pytest

import stepmap
from stepmap.meta import ModelMeta
from stepmap.optim.core import compile as compile_mod
from stepmap.optim.core import integrate
from stepmap.optim.core.limit_cycle import fixed_point
from stepmap.optim.core.step_map import StepMap
from toy_models import kicked_ball_declaration

HEAVY = ("sympy", "scipy.integrate", "cvxpy", "dask", "matplotlib")


def _fresh_process(code: str, **env: str) -> dict:
    import os

    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, **env})
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_a_warm_hopper_step_imports_nothing_heavy_and_builds_no_graph():
    code = ("import json, sys\n"
            "import stepmap.optim as so\n"
            "F = so.step_map('hopper')\n"
            "r = F({'xdot': 5.0, 'y': 1.3}, {'theta': 0.3465, 'Pb': 0.0, 'Pt': 0.0})\n"
            "J = F.jacobian([5.0, 1.3], [0.3465, 0.0, 0.0])\n"
            f"heavy = [m for m in {HEAVY!r} if m in sys.modules]\n"
            "print(json.dumps({'ok': r.ok, 'heavy': heavy, 'graph': 'function' in F.__dict__,\n"
            "                  'model_functions': F.model.functions._functions is not None}))\n")
    _fresh_process(code, STEPMAP_COMPILE="foreground")     # the first process may compile and build
    warm = _fresh_process(code)
    assert warm == {"ok": True, "heavy": [], "graph": False, "model_functions": False}


@pytest.fixture
def ball(tmp_path, monkeypatch):
    """A small user model compiled into an empty cache (a few seconds), before the first call
    returns unless a test asks for the background."""
    monkeypatch.setenv("STEPMAP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("STEPMAP_COMPILE", "foreground")
    return stepmap.load_model(kicked_ball_declaration("startup_ball").builder.freeze())


def test_a_library_is_found_by_its_recipe_without_the_graph(ball, monkeypatch):
    first = StepMap(ball)
    a = first([2.0], [1.0])
    assert "function" in first.__dict__                    # built and compiled once
    again = StepMap(ball)
    b = again([2.0], [1.0])
    assert "function" not in again.__dict__ and again._fast["native"]
    assert a.next_vector.tolist() == b.next_vector.tolist() and a.outputs == b.outputs
    assert again._fast["single"].library == first._fast["single"].library
    # its Jacobian too, and by the same numbers
    J1, J2 = first.jacobian([2.0], [1.0]), StepMap(ball).jacobian([2.0], [1.0])
    np.testing.assert_array_equal(J1.dx_dx, J2.dx_dx)
    # and a fixed point's Newton iteration (that Jacobian): no graph, and the META written once
    # for the recipe's hash, not once per compiled function looked up
    written = []
    to_dict = ModelMeta.to_dict
    monkeypatch.setattr(ModelMeta, "to_dict", lambda self: written.append(1) or to_dict(self))
    G = StepMap(ball)
    lc = fixed_point(G, [2.0], [1.0], free=("state",))
    assert lc.ok and lc.state["v"] == pytest.approx(1.0 / (1 - 0.6), rel=1e-12)     # v* = P / (1 - e)
    assert "function" not in G.__dict__ and G._fast["native"] and G.jacobian_compiled
    assert len(written) == 1


def test_the_recipe_follows_the_engine_and_the_model(ball, monkeypatch):
    F = StepMap(ball)
    base = F.recipe("")
    monkeypatch.setattr(integrate, "EVENT_TOL", 2e-12)          # another graph
    assert F.recipe("") != base
    monkeypatch.undo()
    assert F.recipe("") == base
    other = type(ball)(name=ball.name, module=ball.module, meta=dataclasses.replace(ball.meta, doc="changed"),
                       functions=ball.functions, path=ball.path)
    assert StepMap(other).recipe("") != base                    # a variant's META is part of it


def test_a_bad_index_entry_costs_a_rebuild_not_a_wrong_library(ball):
    F = StepMap(ball)
    good = F([2.0], [1.0]).next_vector
    indexes = list(compile_mod.cache_dir().glob("*.index"))
    assert indexes
    for index in indexes:
        index.write_text("../../elsewhere.so\n")              # not a library name of this cache
    G = StepMap(ball)
    assert G([2.0], [1.0]).next_vector.tolist() == good.tolist()
    assert "function" in G.__dict__                             # it built the graph again
    assert all(i.read_text().strip().endswith(".so") and "/" not in i.read_text() for i in indexes)


# -- first use: compiled in the background (issue 27.4) ---------------------------------------------
def test_loading_a_model_writes_its_formulation_text_once(tmp_path, monkeypatch):
    """A frozen model's formulation hash (the SHA-256 of SymPy's srepr of every expression:
    seconds for a walker) is computed once, though loading the model asks for it three times."""
    import hashlib

    from stepmap.symbolic import model as symbolic_model

    monkeypatch.setenv("STEPMAP_CACHE", str(tmp_path / "cache"))
    written = []
    canonical_text = symbolic_model.canonical_text
    monkeypatch.setattr(symbolic_model, "canonical_text", lambda m: written.append(m.name) or canonical_text(m))
    frozen = kicked_ball_declaration("hash_ball").builder.freeze()
    loaded = stepmap.load_model(frozen)
    assert written == ["hash_ball"]
    assert loaded.meta.formulation_hash == frozen.formulation_hash() == \
        hashlib.sha256(canonical_text(frozen).encode()).hexdigest()


def test_a_first_step_runs_interpreted_while_its_library_compiles(ball, monkeypatch):
    """Into an empty cache a first step does not wait for gcc: it runs in CasADi's virtual machine
    while a process of its own compiles the library (a second step map of the model meanwhile
    waits for that library: no second gcc), and the step map switches to the compiled step once
    it is there, with the same numbers; a batch waits for it."""
    from stepmap.optim.core.compile import BackgroundBuild, OtherBuild, building_marker

    monkeypatch.setenv("STEPMAP_COMPILE", "background")
    F = StepMap(ball)
    first = F([2.0], [1.0])
    assert not F._fast["native"]                     # gcc has not finished within the first call
    J = F.jacobian([2.0], [1.0])
    assert not F.jacobian_compiled
    # meanwhile a second step map of the model waits for that library, no second gcc
    build = F._fast["single"]._build
    waiting = StepMap(ball)
    waiting([2.0], [1.0])
    assert isinstance(build, BackgroundBuild) and building_marker(build.lib).exists()
    assert isinstance(waiting._fast["single"]._build, OtherBuild) and waiting._fast["single"]._build.lib == build.lib
    assert F.wait_for_compilation()
    assert waiting.wait_for_compilation() and not building_marker(build.lib).exists()
    np.testing.assert_array_equal(waiting([2.0], [1.0]).next_vector, first.next_vector)
    assert F._fast["native"] and F.jacobian_compiled
    again = F([2.0], [1.0])
    np.testing.assert_allclose(again.next_vector, first.next_vector, rtol=1e-14, atol=0)
    np.testing.assert_allclose(F.jacobian([2.0], [1.0]).dx_dx, J.dx_dx, rtol=1e-14, atol=0)
    # a second step map of the model finds the library the background process wrote (by recipe)
    G = StepMap(ball)
    G([2.0], [1.0])
    assert G._fast["native"] and "function" not in G.__dict__


def test_a_build_marker_is_waited_for_while_its_process_lives(tmp_path, monkeypatch):
    """The marker of a library being compiled names the process compiling it: a stale marker
    (its process gone, killed mid-build) is taken over; a live one is waited for, and when its
    process ends without the library, the functions stay interpreted."""
    from stepmap.optim.core.compile import OtherBuild, building_marker, cache_folder, claim_build

    monkeypatch.setenv("STEPMAP_CACHE", str(tmp_path / "cache"))
    lib = cache_folder() / "never_built_0123456789abcdef0123.so"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    building_marker(lib).write_text(dead.stdout)
    assert claim_build(lib, print) is True and building_marker(lib).read_text().strip() == str(os.getpid())
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        building_marker(lib).write_text(f"{other.pid}\n")
        waiting = claim_build(lib, print)
        assert isinstance(waiting, OtherBuild) and waiting.result() is None and not waiting.failed
    finally:
        other.kill()
        other.wait()
    assert waiting.result(wait=True) is None and waiting.failed and not building_marker(lib).exists()
    for text in ("0\n", "-1\n", "not a process\n"):     # never a process group or every process
        building_marker(lib).write_text(text)
        assert claim_build(lib, print) is True
    building_marker(lib).write_text("")                 # claimed this instant, its id not written yet
    assert isinstance(claim_build(lib, print), OtherBuild)


def test_a_batch_waits_for_the_compiled_step(ball, monkeypatch):
    monkeypatch.setenv("STEPMAP_COMPILE", "background")
    F = StepMap(ball)
    X = np.linspace(1.0, 3.0, 40)[:, None]
    b = F.batch(X, np.ones((40, 1)))
    assert F._fast["native"] and b.ok.all()
    np.testing.assert_allclose(b.next_state[:, 0], 0.6 * X[:, 0] + 1.0, rtol=1e-12)   # v' = e v + P


def test_a_command_that_ends_first_still_leaves_the_library(ball, tmp_path, monkeypatch):
    """The background process writes the library, its hash and its recipe's index itself: a
    process that steps once and exits leaves the next one a compiled step."""
    monkeypatch.setenv("STEPMAP_COMPILE", "background")
    source = ball.path
    code = ("import json, sys, stepmap\n"
            "from stepmap.optim.core.step_map import StepMap\n"
            f"F = StepMap(stepmap.load_model({source!r}))\n"
            "F([2.0], [1.0])\n"
            "print(json.dumps({'native': bool(F._fast['native']), 'pid': F._fast['single']._build.process.pid}))\n")
    out = _fresh_process(code)
    assert not out["native"]
    import os
    import time

    while True:                                     # the build process outlives the command
        try:
            os.kill(out["pid"], 0)
        except ProcessLookupError:
            break
        time.sleep(0.2)
    F = StepMap(stepmap.load_model(source))
    F([2.0], [1.0])
    assert F._fast["native"] and "function" not in F.__dict__


def test_the_compile_mode_is_checked(ball, monkeypatch):
    from stepmap.errors import InputError

    monkeypatch.setenv("STEPMAP_COMPILE", "foreground")
    F = StepMap(ball)
    F([2.0], [1.0])
    assert F._fast["native"]                         # compiled before the first call returned
    monkeypatch.setenv("STEPMAP_COMPILE", "later")
    with pytest.raises(InputError, match="STEPMAP_COMPILE"):
        StepMap(ball).jacobian([2.0], [1.0])


def test_a_first_oclf_solve_runs_interpreted_then_compiled(ball, monkeypatch):
    """The OCLF's NLP compiles in the background too: the first solve is interpreted, the solves
    after the compile run compiled C, with the same answer."""
    from stepmap.optim.control.oclf import OCLF

    monkeypatch.setenv("STEPMAP_COMPILE", "background")
    F = StepMap(ball)
    oc = OCLF([2.5], model=F, alpha=0.5)
    first = oc.solve([2.0], warm=[1.0])
    nlp = oc.transcription.built(F, oc.cost, oc.ipopt)[0]
    assert first.ok and not nlp.solver.compiled
    oc.wait_for_compilation()
    assert nlp.solver.compiled
    second = oc.solve([2.0], warm=[1.0])
    assert second.ok and second.controls["P"] == pytest.approx(first.controls["P"], abs=1e-9)
