"""A mistake in a user's model file is a user error: exit 2 and the problem in one line (issue 25,
items 8-11).  ``freeze`` reports every problem of a declaration at once -- the drawing's, numbers
that are no numbers, SymPy functions the code generator cannot print -- and an exception of the
user's own code names its type, its message and the line of their file."""

import json
import textwrap

import pytest
import sympy as sp

import stepmap
from stepmap.errors import InputError
from stepmap.symbolic import ModelBuilder, ModelError
from stepmap.symbolic.printer import SUPPORTED, unsupported
from stepmap.tools.cli import main

#: a correct pendulum declaration; the tests break one line of it at a time
GOOD = """
import sympy as sp
from stepmap.symbolic import ModelBuilder


def build():
    b = ModelBuilder("{name}", doc="a pendulum", thesis="test")
    g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
    slope = b.parameter("slope", 0.05, "rad", {bounds}, "slope")
    w_k = b.section_state("omega", "rad/s", (None, 0), "rate after impact", guess=-1.0)
    th, w, q = sp.symbols("theta omega_s q", real=True)      # q: a symbol that is in no scope
    b.enter({{th: 0.2 - slope, w: w_k}})
    st = b.numeric_phase("stance", (th, w), "single stance")
    st.set_flow({{th: w, w: {flow}}})
    st.event("impact", th + 0.2 + slope, terminal=True)
    st.fails_if_negative("{code}", -w, "rolls back", at="path")
    {grid}
    st.then({{w_k: sp.cos(0.4) * w}})
    {extra}
    return b.freeze()
"""


def model_file(tmp_path, name="pend", bounds="(-0.5, 0.5)", flow="g * sp.sin(th)", code="FELL_BACKWARDS",
               grid="st.grid(sp.sqrt(1 / g), max_duration=10.0, steps_per_scale=10)", extra=""):
    path = tmp_path / f"{name}.py"
    path.write_text(GOOD.format(name=name, bounds=bounds, flow=flow, code=code, grid=grid, extra=extra))
    return path


def error_of(capsys, *argv) -> str:
    code = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and "internal error" not in err
    return err


def test_the_template_is_a_valid_model(tmp_path, capsys):
    assert main(["step", str(model_file(tmp_path)), "--state", "omega=-1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["failure"] is None


# -- item 8: ModelError and the user's own exceptions ------------------------------------------------
@pytest.mark.parametrize("command", [["step", "--state", "omega=-1"], ["codegen", "--out", "OUT"]])
def test_every_problem_of_a_declaration_is_one_line_and_exit_2(tmp_path, capsys, command):
    """A phase without .grid, a symbol out of scope and an unknown failure code, from ``step`` and
    ``codegen``: exit 2 with the ModelError's lines (one per problem), no traceback."""
    path = model_file(tmp_path, flow="g * sp.sin(th) * q", code="NO_SUCH_CODE", grid="")
    argv = [command[0], path] + [str(tmp_path / "out") if a == "OUT" else a for a in command[1:]]
    err = error_of(capsys, *argv).splitlines()
    assert err[0] == f"stepmap {command[0]}: error: pend: 3 problems in the declaration:"
    assert any("flow of stance uses ['q'], not in scope" in line for line in err[1:])
    assert any("needs .grid(time_scale, max_duration, steps_per_scale)" in line for line in err[1:])
    assert any("unknown failure codes ['NO_SUCH_CODE']" in line for line in err[1:])
    assert len(err) == 4 and not (tmp_path / "out").exists()


def test_the_users_own_exception_names_its_type_message_and_line(tmp_path, capsys):
    path = model_file(tmp_path, extra='raise KeyError("no_such_leg")')
    err = error_of(capsys, "step", path, "--state", "omega=-1")
    assert err.count("\n") == 1
    assert "raised KeyError: 'no_such_leg'" in err
    line = path.read_text().splitlines().index('    raise KeyError("no_such_leg")') + 1
    assert f"({path}, line {line}: raise KeyError(\"no_such_leg\"))" in err
    with pytest.raises(InputError, match="raised KeyError"):             # the same from Python
        stepmap.load_model(str(path))


def test_an_error_on_importing_the_users_file_is_theirs(tmp_path, capsys):
    broken = tmp_path / "broken.py"
    broken.write_text("import sympy as sp\nx = sp.Symbol('x')\ny = x +* 2\n")
    err = error_of(capsys, "codegen", broken, "--out", tmp_path / "out")
    assert "importing" in err and "SyntaxError" in err and "line 3: y = x +* 2" in err
    failing = tmp_path / "failing.py"
    failing.write_text("import math\n\nLEG = math.sqrt(-1)\n")
    err = error_of(capsys, "step", failing, "--state", "omega=-1")
    assert "raised ValueError: math domain error" in err and "line 3: LEG = math.sqrt(-1)" in err


def test_model_error_is_an_input_error():
    assert issubclass(ModelError, InputError) and ModelError.keep_lines


# -- item 9: declared numbers are evaluated at freeze -------------------------------------------------
def test_sympy_numbers_in_bounds_are_numbers_in_the_generated_module(tmp_path, capsys):
    """(-sp.pi, sp.pi) and sp.oo in bounds: freeze evaluates them, so the generated module imports
    (it once printed ``pi`` and failed with NameError) and the bound is pi."""
    path = model_file(tmp_path, bounds="(-sp.pi, sp.pi)")
    assert main(["step", str(path), "--state", "omega=-1", "--param", "slope=0.1"]) == 0
    m = stepmap.load_model(str(path))
    slope = next(q for q in m.parameters if q.name == "slope")
    assert (slope.lower, slope.upper) == (-float(sp.pi), float(sp.pi))
    err = error_of(capsys, "step", path, "--state", "omega=-1", "--param", "slope=3.2")
    assert "slope = 3.2 outside its range" in err
    b = ModelBuilder("open", doc="", thesis="")
    b.parameter("k", sp.Rational(1, 2), "", (0, sp.oo))
    assert b._parameters[0].bounds == (0, None) and b._parameters[0].default == 0.5


def test_numbers_that_are_no_numbers_are_problems_of_the_declaration(tmp_path, capsys):
    k = sp.Symbol("k")
    b = ModelBuilder("nonumbers", doc="", thesis="")
    b.parameter("a", k, "", (0, 1))
    b.control("u", 0.0, "", (1, 0))
    b.section_state("x", "", (None, float("nan")), guess=0.0)
    b.defaults(control_ranges={"u": (0, k)})
    with pytest.raises(ModelError) as err:
        b.freeze()
    text = str(err.value)
    for line in ("parameter a: default must be a number, got k", "control u: bounds (1, 0) are empty",
                 "section state x: upper bound must be a finite number, got nan",
                 "defaults control_ranges u high must be a number, got k"):
        assert line in text
    grid = model_file(tmp_path, grid="st.grid(sp.sqrt(1 / g), max_duration=10.0, steps_per_scale=2.5)")
    assert "steps_per_scale must be a whole number, got 2.5" in error_of(capsys, "step", grid, "--state", "omega=-1")


# -- item 10: unsupported SymPy functions at freeze ----------------------------------------------------
def test_an_unsupported_function_is_named_at_freeze_with_the_supported_list(tmp_path, capsys):
    path = model_file(tmp_path, flow="g * sp.Mod(th, 1)")
    err = error_of(capsys, "codegen", path, "--out", tmp_path / "out")
    assert "flow of stance uses Mod, which stepmap cannot print as CasADi; supported: " in err
    assert ", ".join(SUPPORTED) in err and not (tmp_path / "out").exists()


def test_unsupported_lists_what_the_printer_cannot_print():
    x = sp.Symbol("x", real=True)
    f = sp.Function("f")
    assert unsupported(sp.Max(x, 1) + sp.pi * sp.sqrt(x) ** 3 + sp.Piecewise((x, (x > 0) & (x < 1)), (1, True))) == set()
    assert unsupported(sp.atan2(x, 1) * sp.erf(x) + sp.Abs(x) / sp.oo) == set()
    assert unsupported(sp.Mod(x, 2) + sp.sec(x)) == {"Mod", "sec"}
    assert unsupported(sp.Derivative(f(x), x)) == {"Derivative"}
    assert unsupported(sp.I * x) == {"ImaginaryUnit"} and unsupported(f(x)) == {"f"}


def test_the_docs_list_the_supported_functions():
    from pathlib import Path

    page = (Path(__file__).resolve().parent.parent / "docs" / "own-model.md").read_text()
    assert all(f"`{name}`" in page for name in SUPPORTED)


# -- item 11: the drawing's problems with the rest -----------------------------------------------------
def test_drawing_problems_come_with_the_others_in_one_model_error(tmp_path, capsys):
    """A link to no point, a point outside its phase's scope (a section state) and a flow out of
    scope: one ModelError, three lines."""
    path = model_file(tmp_path, flow="g * sp.sin(th) * q",
                      extra='b.draw({"foot": (0, 0), "hip": (-sp.sin(th), w_k)}, links=[("foot", "nowhere")])')
    err = error_of(capsys, "step", path, "--state", "omega=-1")
    assert "3 problems in the declaration" in err
    assert "draw: links names 'nowhere', not a point" in err
    assert "drawing point 'hip' in stance uses ['omega_k'], not in scope" in err
    assert "flow of stance uses ['q'], not in scope" in err


def test_the_drawing_scope_rule_is_documented():
    from pathlib import Path

    page = (Path(__file__).resolve().parent.parent / "docs" / "own-model.md").read_text()
    assert "not the section states" in textwrap.dedent(page)
