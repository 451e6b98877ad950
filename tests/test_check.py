"""``stepmap check``: the generated step map against an independent simulation of its declaration.

The reference (stepmap.symbolic.simulate) is judged first against closed forms; then the check
must pass on every built-in model variant, the examples' models and the kneed walker, and fail on
a generated module whose step is deliberately miswritten.  The tests of items 1, 5 and 6 of issue
25 run the check on a model that exhibits each (the reference applies the same rules: a guard
fires once it has been positive, a phase that would end where it starts fails with ZERO_DURATION
unless declared instant); the integration horizon's test is a strict xfail until the integrator
stops at a phase's declared max_duration.
"""

from dataclasses import replace

import numpy as np
import pytest
import stepmap
import sympy as sp
from stepmap.check import check_model
from stepmap.errors import InputError
from stepmap.models import declaration
from stepmap.optim.core.integrate import ENABLE_TOL, EVENT_TOL
from stepmap.optim.core.model import builtin_model, import_file
from stepmap.symbolic import ModelBuilder
from stepmap.symbolic.models import VARIANTS
from stepmap.symbolic.simulate import ReferenceSimulator
from stepmap.tools.cli import main
from toy_models import E, G, kicked_ball_declaration

EXAMPLES = ("examples/models/rimless_wheel.py", "examples/models/compass_push_off.py")


def ball(name, *, guard_sign=1, grid=None, enabled=True):
    """A ball thrown up from the floor at v, landing after 2 v / g and bouncing back at 0.6 v + 1:
    the impact guard (the height, or minus it with ``guard_sign=-1``) and the grid as given."""
    b = ModelBuilder(name, doc="a bouncing ball", thesis="test model")
    g = b.parameter("g", G, "m/s^2", (0, None), "gravity")
    v_k = b.section_state("v", "m/s", (0, 10), "upward speed after impact", guess=2.0)
    z, zdot = sp.symbols("z zdot", real=True)
    b.enter({z: 0, zdot: v_k})
    fly = b.numeric_phase("flight", (z, zdot), "flight")
    fly.set_flow({z: zdot, zdot: -g})
    fly.event("impact", guard_sign * z, terminal=True, enabled=-zdot if enabled else None)
    fly.grid(*(grid or (b.constant("t_scale", v_k / g + 0.01), 10.0, 4)))
    fly.then({v_k: -0.6 * zdot + 1})
    b.output("flight_time", sp.Symbol("T_flight", real=True))
    return b.freeze()


# -- the reference itself ------------------------------------------------------------------------
def test_the_reference_steps_the_ball_and_the_rimless_wheel_as_their_closed_forms():
    """The kicked ball: v' = e v + P after 2 v / g; the rimless wheel (no push): energy is conserved
    in stance, omega_-^2 = omega^2 + 2 (g / l) (cos(gamma - alpha) - cos(gamma + alpha)), and the
    impact gives cos(2 alpha) omega_-."""
    decl = kicked_ball_declaration("closed_form_ball").builder.freeze()
    sim = ReferenceSimulator(decl, event_tol=EVENT_TOL, enable_tol=ENABLE_TOL)
    r = sim.step([2.0], [0.5], sim.default_parameters)
    assert r.ok and r.failure_name == "NONE"
    np.testing.assert_allclose(r.next_state, [E * 2.0 + 0.5], rtol=1e-12)
    np.testing.assert_allclose(r.outputs[0], 2 * 2.0 / G, rtol=1e-12)
    low = sim.step([0.05], [0.5], sim.default_parameters)
    assert low.failure_name == "NO_LIFT" and low.failure >= 100 and np.isnan(low.next_state).all()

    wheel = declaration(EXAMPLES[0])
    sim = ReferenceSimulator(wheel, event_tol=EVENT_TOL, enable_tol=ENABLE_TOL)
    p = sim.default_parameters
    _, leg, g, alpha, gamma = p
    for omega in (1.0, 1.5, 2.5):
        r = sim.step([omega], [0.0], p)
        minus = np.sqrt(omega**2 + 2 * g / leg * (np.cos(gamma - alpha) - np.cos(gamma + alpha)))
        assert r.ok
        np.testing.assert_allclose(r.next_state, [np.cos(2 * alpha) * minus], rtol=1e-11)
    slow = sim.step([0.5], [0.0], p)                     # cannot vault: rolls back before impact
    assert slow.failure_name == "FELL_BACKWARDS"


# -- the check passes where the map is right -------------------------------------------------------
@pytest.mark.parametrize("module", sorted(VARIANTS))
def test_every_built_in_variant_agrees_with_the_reference(module, built):
    name, options = VARIANTS[module]
    report = check_model(built[module], samples=3, generated=builtin_model(name, **options))
    assert report.ok, report.summary()
    assert report.hash_matches and report.stepped >= 2


@pytest.mark.parametrize("module", ["simplest_walker", "kuo_walker"])
def test_the_walkers_inner_loop_agrees_with_the_reference(module, built):
    """actuated = 1: the swing trajectories, the trajectory-end switch at foot-strike (events at one
    instant, the internal one first) and the |tau phi_dot| kinks.  Near the Kuo walker's nominal
    gait (its guess) the generated hip_work is off by 1.2e-6 of its size (4.9e-6 of 4.078): the
    grid's error, not a mistake (7.7e-8 with steps_per_scale 20, 1.4e-9 with 40: order ~6, while
    the reference moves by 4e-10 between rtol 1e-10 and 1e-13), hence 1e-5 there."""
    tol = 1e-5 if module == "kuo_walker" else 1e-6
    report = check_model(built[module], samples=2, parameters={"actuated": 1.0}, generated=builtin_model(module),
                         tol=tol)
    assert report.ok, report.summary()


@pytest.mark.parametrize("path", EXAMPLES)
def test_the_examples_models_agree_with_the_reference(path):
    report = check_model(path, samples=3)
    assert report.ok, report.summary()


def test_the_kneed_walker_agrees_with_the_reference():
    report = check_model("examples/models/kneed_walker.py", samples=2)
    assert report.ok, report.summary()


@pytest.mark.slow
@pytest.mark.parametrize("module", sorted(VARIANTS))
def test_every_built_in_variant_agrees_at_many_samples(module, built):
    name, options = VARIANTS[module]
    report = check_model(built[module], samples=30, seed=1, generated=builtin_model(name, **options))
    assert report.ok, report.summary()


#: the kneed walker's sample 19 times out in the reference (NO_FOOT_STRIKE at max_duration) where
#: the generated map, which integrates past a phase's max_duration (the strict xfail
#: test_a_phase_times_out_after_its_declared_max_duration below), finds the fall (FELL_BACKWARDS)
PAST_MAX_DURATION = pytest.mark.xfail(strict=False, reason="the integrator runs past a phase's max_duration")


@pytest.mark.slow
@pytest.mark.parametrize("path", EXAMPLES + (pytest.param("examples/models/kneed_walker.py", marks=PAST_MAX_DURATION),))
def test_the_examples_models_agree_at_many_samples(path):
    report = check_model(path, samples=20, seed=1)
    assert report.ok, report.summary()


# -- the check fails where the map is wrong ----------------------------------------------------------
def test_a_miswritten_generated_module_fails_the_check(tmp_path, monkeypatch):
    """The ball's module printed with its transition off by 1e-4 (the formulation hash unchanged):
    the check names the next state's v and a difference of that size."""
    from stepmap.symbolic import codegen

    decl = kicked_ball_declaration("miswritten_ball").builder.freeze()
    specs = codegen.function_specs

    def miswritten(model):
        out = []
        for spec in specs(model):
            if spec.name == "flight_transition":
                (name, exprs), rest = spec.outputs[0], spec.outputs[1:]
                spec = replace(spec, outputs=((name, tuple(e * (1 + 1e-4) for e in exprs)),) + rest)
            out.append(spec)
        return out

    monkeypatch.setattr(codegen, "function_specs", miswritten)
    codegen.generate_model(decl, tmp_path, "a deliberately miswritten module")
    monkeypatch.undo()
    report = check_model(decl, samples=4, generated=import_file(tmp_path / "miswritten_ball.py"))
    assert not report.ok and report.hash_matches and not report.mismatches
    assert report.state.quantity == "v" and 2e-5 < report.state.error < 2e-4
    assert "next state v differs" in report.message


def test_a_module_of_another_formulation_fails_and_another_model_is_refused():
    decl = kicked_ball_declaration("ball_a", e=0.5).builder.freeze()
    other = stepmap.load_model(kicked_ball_declaration("ball_a", e=0.5, kick=2.0).builder.freeze())
    report = check_model(decl, samples=2, generated=other)
    assert not report.ok and not report.hash_matches and "regenerate" in report.message
    with pytest.raises(InputError, match="is not of the declaration"):
        check_model(decl, samples=2, generated=builtin_model("hopper"))


def test_a_grid_too_coarse_for_the_flow_fails_the_check_on_the_command_line(tmp_path, capsys):
    """A pendulum integrated with one RK8 step per time scale: the map is off by more than 1e-6 of
    the state, and ``stepmap check`` says so and exits 1; with --tol 1e-2 it passes."""
    path = tmp_path / "coarse_pendulum.py"
    path.write_text(
        "import sympy as sp\nfrom stepmap.symbolic import ModelBuilder\n\n"
        "def build():\n"
        "    b = ModelBuilder('coarse_pendulum', doc='a pendulum swinging up to rest', thesis='test')\n"
        "    w_k = b.section_state('w', 'rad/s', (0.5, 3), 'rate at the bottom', guess=1.5)\n"
        "    th, w = sp.symbols('th w_s', real=True)\n"
        "    b.enter({th: 0, w: w_k})\n"
        "    ph = b.numeric_phase('swing', (th, w), 'up to the turning point')\n"
        "    ph.set_flow({th: w, w: -sp.sin(th)})\n"
        "    ph.event('turn', w, terminal=True)\n"
        "    ph.grid(1, max_duration=20.0, steps_per_scale=1)\n"
        "    ph.then({w_k: 1 + th})\n"
        "    return b.freeze()\n")
    assert main(["check", str(path), "--samples", "3"]) == 1
    out = capsys.readouterr().out
    assert "DISAGREES" in out and "refine the phase's grid" in out
    assert main(["check", str(path), "--samples", "3", "--tol", "1e-2", "--json"]) == 0
    assert '"ok": true' in capsys.readouterr().out


def test_check_refuses_bad_arguments_with_one_line(capsys):
    assert main(["check", "hopper", "--samples", "0"]) == 2
    assert "samples must be a whole number" in capsys.readouterr().err
    assert main(["check", "hopper", "--tol", "nan"]) == 2
    assert "tol must be a finite number > 0" in capsys.readouterr().err
    with pytest.raises(InputError, match="not only its generated module"):
        check_model(builtin_model("hopper"))


# -- guards at zero and events inside the first step (issue 25 items 1 and 5) -------------------
def test_item_1_a_guard_that_starts_at_zero_and_moves_away_never_fires():
    """The impact guard written with the wrong sign (-z, zero at the throw and negative after it):
    the event goes from positive to zero nowhere, so the step cannot end in a zero-length flight."""
    report = check_model(ball("ball_wrong_sign", guard_sign=-1, enabled=False), states=[[2.0], [3.0]])
    assert not report.mismatches, report.summary()


def test_item_1_a_leg_that_lengthens_at_touchdown_does_not_take_off_at_once():
    """hopper_nondim touching down with the leg behind (theta < 0) and lengthening: the take-off
    guard 1 - l starts at zero and goes negative."""
    report = check_model("hopper_nondim", states=[[1.126341421648613, 0.8812049400748653]],
                         controls=[[-0.569274373323133, 0.09716707176635782, 0.17789756686980007]])
    assert not report.mismatches, report.summary()


def test_item_5_an_event_inside_the_first_step_is_found():
    """One RK step per second and a flight of 0.1 s: the ball lands inside the first step."""
    report = check_model(ball("ball_coarse", grid=(1.0, 10.0, 1)), states=[[0.5], [0.3]])
    assert report.ok, report.summary()


@pytest.mark.parametrize("rule", ["fail", "strike", "ignore"])
def test_item_6_a_swing_foot_under_the_slope_ahead_is_no_normal_step(rule):
    """The compass gait near its unstable cycle (M 12, m 4, l 1.1, a 0.7, slope 0.06): the swing foot
    runs under the slope once ahead of the stance foot.  By default that step fails (its own code);
    Drake's rule strikes at the legs' crossing; the declared variant that ignores the dip strikes
    later.  The check agrees with each."""
    from stepmap.optim.core.step_map import step_map

    params = {"M": 12.0, "m": 4.0, "l": 1.1, "a": 0.7, "gamma": 0.06}
    x = [0.2672559732647897, -1.2447274030839808, -0.8434134220341252]
    if rule == "strike":
        x = [x[0], 2 * x[0], *x[1:]]
    F = step_map("compass_gait", under_slope=rule)
    r = F(x, [0.0], F.model.parameter_vector(params))
    assert r.failure.name == {"fail": "FOOT_UNDER_SLOPE", "strike": "NONE", "ignore": "NONE"}[rule]
    if rule == "strike":
        assert abs(r.next_vector[1]) < 1e-9 and r.outputs["step_time"] < 0.3     # at the crossing
    report = check_model("compass_gait", states=[x], parameters=params, under_slope=rule)
    assert report.ok or report.stepped == 0, report.summary()
    assert not report.mismatches, report.summary()


@pytest.mark.xfail(strict=True, reason="integrate.py runs 4 n_events + 8 grid steps past a phase's max_duration")
def test_a_phase_times_out_after_its_declared_max_duration():
    """A flight of 0.41 s in a phase declared to time out after 4 steps of 0.1 s."""
    report = check_model(ball("ball_short", grid=(0.1, 4.0, 1)), states=[[2.0]])
    assert not report.mismatches, report.summary()
