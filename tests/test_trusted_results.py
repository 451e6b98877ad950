"""Results that cannot be trusted say so, and a control outside its bounds is the user's mistake
(issue 25, items 3, 4, 7 and 12), on the rimless wheel of examples/models and the built-ins."""

import json

import numpy as np
import pytest

import stepmap
import stepmap.optim as so
from stepmap.errors import InputError
from stepmap.failures import Failure
from stepmap.status import Status
from stepmap.tools.cli import main

WHEEL = "examples/models/rimless_wheel.py"


@pytest.fixture(scope="module")
def wheel():
    return so.step_map(stepmap.load_model(WHEEL))


def run(capsys, *argv):
    code = main([str(a) for a in argv])
    out = capsys.readouterr()
    return code, out.out, out.err


# -- item 3: a failed solve prints its status and reason first, and is neither stable nor unstable ----
def test_a_failed_cycle_says_why_first_and_claims_no_stability(wheel, capsys):
    """omega = 0.5 rolls back before the next spoke lands: the solve fails at its first step."""
    lc = so.fixed_point(wheel, [0.5], settle=0)
    assert lc.status is Status.STEP_FAILED and lc.stable is None and lc.as_json()["stable"] is None
    code, out, _ = run(capsys, "limit-cycle", WHEEL, "--state", "omega=0.5")
    lines = out.splitlines()
    assert code == 1
    assert lines[0].startswith("rimless_wheel: step_failed")
    assert lines[1].split() == ["reason", "step", "failed:", "FELL_BACKWARDS"]
    assert "(no cycle: stability not assessed)" in out and "np.float64" not in out and "stable)" not in out


def test_a_solve_out_of_iterations_has_a_reason_and_no_stability():
    lc = so.fixed_point("compass_gait", max_iter=1, settle=0)
    assert lc.status is Status.MAX_ITERATIONS and lc.stable is None
    assert lc.message == "no convergence in 1 Newton iterations (tolerance 1e-11)"
    solved = so.fixed_point("compass_gait")
    assert solved.ok and solved.stable is True


# -- item 12: limit-cycle --free --------------------------------------------------------------------
def test_limit_cycle_free_solves_a_control_or_the_state(capsys):
    """The wheel on level ground: the push that holds omega = 2 is P = omega (1 - cos 2a) m l / sin 2a
    (stance conserves energy, the impact takes cos 2a, the push adds sin 2a P / (m l))."""
    code, out, _ = run(capsys, "limit-cycle", WHEEL, "--free", "P", "--state", "omega=2", "--param", "gamma=0",
                       "--json")
    data = json.loads(out)
    a = np.pi / 8
    assert code == 0 and data["state"]["omega"] == 2.0
    assert data["controls"]["P"] == pytest.approx(2.0 * (1 - np.cos(2 * a)) / np.sin(2 * a), rel=1e-10)
    # the hopper frees theta by default; --free state solves the apex with theta held instead
    code, out, _ = run(capsys, "limit-cycle", "hopper", "--free", "state", "--state", "xdot=5", "y=1.3",
                       "--control", "theta=0.3465", "--json")
    data = json.loads(out)
    assert code == 0 and data["controls"]["theta"] == 0.3465 and data["residual"] < 1e-9
    assert data["state"]["xdot"] != 5.0
    code, _, err = run(capsys, "limit-cycle", WHEEL, "--free", "nope", "--state", "omega=2")
    assert code == 2 and "free must be 'state' or distinct control names" in err


# -- item 4: control bounds on every route -----------------------------------------------------------
def test_a_control_outside_its_bounds_is_refused_on_every_route(wheel, tmp_path, capsys):
    """P is declared in (0, None): mapping, vector, batch row, Jacobian, CSV line and --control."""
    for call in (lambda: wheel({"omega": 1.5}, {"P": -0.1}), lambda: wheel([1.5], [-0.1]),
                 lambda: wheel.jacobian([1.5], [-0.1])):
        with pytest.raises(InputError, match=r"rimless_wheel: control P = -0.1 outside its range \[0.0, inf\]"):
            call()
    with pytest.raises(InputError, match=r"control P = -0.1 \(row 1\) outside"):
        wheel.batch([[1.5], [1.5]], [[0.1], [-0.1]])
    assert wheel.batch([[1.5], [1.5]], [[0.1], [np.nan]]).failure.tolist() == [0, int(Failure.NON_FINITE_INPUT)]
    code, _, err = run(capsys, "step", WHEEL, "--state", "omega=1.5", "--control", "P=-5")
    assert code == 2 and "control P = -5.0 outside its range [0.0, inf]" in err
    csv = tmp_path / "in.csv"
    csv.write_text("omega,P\n1.5,0.1\n1.5,-5\n")
    code, _, err = run(capsys, "step", WHEEL, "--input", csv, "--output", tmp_path / "out.csv")
    assert code == 2 and "control P = -5.0 (line 3) outside its range" in err and not (tmp_path / "out.csv").exists()


def test_a_range_may_only_narrow_the_declared_bounds(capsys):
    argv = ["oclf", WHEEL, "--fixed", "omega=2", "--state", "omega=1.8", "--param", "gamma=0", "--S", "1"]
    code, _, err = run(capsys, *argv, "--range", "P=-1,1")
    assert code == 2 and "P range [-1.0, 1.0] reaches outside the control's declared bounds [0.0, inf]" in err
    code, out, _ = run(capsys, *argv, "--range", "P=0,1", "--json")
    assert code == 0 and 0 <= json.loads(out)["controls"]["P"] <= 1
    with pytest.raises(InputError, match="a range may only narrow them"):
        so.OCLF([5.0, 1.3], model="hopper", controls={"theta": (-2.0, 0.6)})


def test_a_fixed_point_keeps_free_controls_inside_their_bounds():
    """Gauss-Newton from Pt = 20 heads below Pt = 0: its steps are projected onto the bounds."""
    a = so.fixed_point("hopper", [5.0, 1.3], free=("theta",))
    b = so.fixed_point("hopper", [5.0, 1.3], dict(a.controls, theta=a.controls["theta"] + 0.01, Pt=20.0),
                       free=("Pt", "theta"))
    assert b.ok and b.controls["Pt"] >= 0


# -- item 7: an OCLF problem no control can meet -------------------------------------------------------
def test_oclf_where_every_control_fails_is_infeasible_and_names_the_failure(capsys):
    """omega = 0.5 on level ground: the wheel rolls back before the push (which acts at impact)."""
    argv = ["oclf", WHEEL, "--fixed", "omega=2", "--state", "omega=0.5", "--param", "gamma=0", "--S", "1"]
    code, out, _ = run(capsys, *argv)
    lines = out.splitlines()
    assert code == 1 and lines[0].startswith("rimless_wheel OCLF: infeasible")
    assert lines[1].startswith("  reason     every control tried ends in FELL_BACKWARDS")
    code, out, _ = run(capsys, *argv, "--json")
    data = json.loads(out)
    assert data["status"] == "infeasible" and data["failure"] == "FELL_BACKWARDS"
    assert data["cost_name"] == "push_energy" and data["cost"] is None and "mcot" not in data


# -- item 2: a model declares what a valid cycle is ---------------------------------------------------
def test_the_kuo_walker_finds_its_nominal_gait_by_default_and_calls_standing_still_degenerate(capsys):
    """Its guess and push-off default are the nominal gait of 3.5.1 (speed 0.41); the old guess
    with no push-off settles on the walker standing still (step length 1e-4), which its cycle
    condition (step length >= 0.05) calls degenerate: not solved, no stability claimed."""
    gait = so.fixed_point("kuo_walker")
    assert gait.ok and gait.stable is True
    assert gait.outputs["step_length"] == pytest.approx(0.7613, abs=1e-3)
    assert gait.outputs["speed"] == pytest.approx(0.41, abs=1e-4)
    still = so.fixed_point("kuo_walker", [-0.1, -0.1, -0.4], {"P": 0.0})
    assert still.status is Status.DEGENERATE and not still.ok and still.stable is None
    assert still.residual < 1e-10 and still.outputs["step_length"] < 1e-3
    assert "cycle condition (a gait moves: its step length is at least 0.05" in still.message
    code, out, _ = run(capsys, "limit-cycle", "kuo_walker", "--control", "P=0", "--state", "theta_dot=-0.1",
                       "phi=-0.1", "phi_dot=-0.4")
    lines = out.splitlines()
    assert code == 1 and lines[0].startswith("kuo_walker: degenerate")
    assert lines[1].startswith("  reason    degenerate cycle") and "(no cycle: stability not assessed)" in out


def test_a_users_cycle_condition_is_checked_at_every_fixed_point():
    """The kicked ball's cycle v* = P / (1 - e): with a declared minimum flight time of 0.1 s a weak
    kick's cycle (flight 2 v* / g = 0.05 s) is degenerate, a strong one's (0.51 s) solved."""
    import sympy as sp

    from stepmap.symbolic import ModelError
    from toy_models import E, G, kicked_ball_declaration

    ball = kicked_ball_declaration("ball_with_a_cycle_condition")
    flight_time = sp.Symbol("flight_time", real=True)
    ball.builder.cycle_condition(flight_time - 0.1, "a bounce lasts at least 0.1 s")
    F = so.step_map(stepmap.load_model(ball.builder.freeze()))
    weak = so.fixed_point(F, [2.0], {"P": 0.1})
    assert weak.status is Status.DEGENERATE and "a bounce lasts at least 0.1 s" in weak.message
    assert weak.state["v"] == pytest.approx(0.1 / (1 - E), rel=1e-10)
    strong = so.fixed_point(F, [2.0], {"P": 1.0})
    assert strong.ok and strong.outputs["flight_time"] == pytest.approx(2 / (1 - E) / G, rel=1e-10)
    wrong = kicked_ball_declaration("ball_with_a_wrong_condition")
    wrong.builder.cycle_condition(wrong.zdot + 1, "uses a phase state")
    with pytest.raises(ModelError, match=r"cycle condition 'uses a phase state' uses \['zdot'\], not in scope"):
        wrong.builder.freeze()
