"""The planning declaration (ModelBuilder.planning, symbolic/planning.py), its META section and the
outputs known at the section (codegen's section_outputs), read by optim/planning/interface.py."""

import math

import numpy as np
import pytest
import sympy as sp
from stepmap.errors import InputError
from stepmap.optim.core.step_map import step_map
from stepmap.optim.core.trajectory import step_motion
from stepmap.optim.planning.interface import PlanningInterface
from stepmap.symbolic import ModelBuilder, ModelError
from stepmap.symbolic.codegen import section_outputs
from stepmap.symbolic.models import hopper_nondim


def test_the_hoppers_foothold_is_known_at_the_apex_and_is_where_the_step_puts_the_foot():
    """hopper_nondim's foothold, a closed form of the apex state and theta (the flight is
    ballistic: xdot sqrt(2 (y - cos theta)) + sin theta), equals the integrated step's output and
    the stance foot of its drawing, relative to the body at the apex, to round-off."""
    F = step_map("hopper_nondim")
    m = F.model
    assert set(m.meta.section_outputs) == {"foothold", "t_fall"}
    early = m.functions["section_outputs"]
    rng = np.random.default_rng(1)
    for _ in range(20):
        z = np.array([rng.uniform(0.5, 2.0), rng.uniform(1.05, 1.5)])
        u = np.array([rng.uniform(0.035, 0.78), rng.uniform(0, 7), rng.uniform(0, 7)])
        y = np.asarray(early(z, u, m.parameter_vector()), float).ravel()
        closed = z[0] * math.sqrt(2 * (z[1] - math.cos(u[0]))) + math.sin(u[0])
        r = F(z, u)
        assert y[m.meta.section_outputs.index("foothold")] == pytest.approx(closed, abs=1e-14)
        if r.ok:
            assert r.outputs["foothold"] == pytest.approx(closed, abs=1e-12)
            assert r.outputs["step_time"] == pytest.approx(r.outputs["t_fall"] + r.outputs["t_stance"]
                                                           + r.outputs["t_rise"], abs=1e-12)
    motion = step_motion("hopper_nondim", [1.2, 1.2], [0.3, 1.0, 1.0], dt=0.05)
    stance = next(ph for ph in motion.phases if ph.phase == "stance")
    fall = motion.phases[0]
    foot = m.meta.drawing.points.index("foot")
    body = m.meta.drawing.points.index("body")
    r = F([1.2, 1.2], [0.3, 1.0, 1.0])
    assert stance.points[0, foot, 0] - fall.points[0, body, 0] == pytest.approx(r.outputs["foothold"], abs=1e-12)


def test_the_walkers_foothold_is_its_step_length_ahead_of_the_hip_at_mid_stance():
    """kuo_walker (actuated swing): the swing foot at foot-strike lands, relative to the hip at
    mid-stance (above the stance foot), where the declared foothold output says, and that is the
    step length 2 sin(-phi_minus / 2) that the actuated swing realises; progress is the same."""
    F = step_map("kuo_walker")
    m = F.model
    interface = PlanningInterface.of(m)
    assert interface.foothold == interface.progress == "step_length"
    p = m.parameter_vector(interface.parameters)
    x = m.state_vector(interface.start)
    points = m.meta.drawing.points
    for phi_minus in (-0.69, -0.78, -0.87):
        u = m.control_vector({"phi_minus": phi_minus, "P": 0.22})
        r = F(x, u, p)
        assert r.ok
        motion = step_motion(m, x, u, p, dt=0.05)
        strike = motion.phases[0]
        hip0 = strike.points[0, points.index("hip")]
        foot = strike.points[-1, points.index("swing_foot")]
        assert abs(hip0[0] - strike.points[0, points.index("stance_foot"), 0]) < 1e-12     # theta = 0
        assert foot[0] - hip0[0] == pytest.approx(r.outputs["step_length"], abs=1e-9)
        assert abs(foot[1]) < 1e-9                                                        # on the ground
        assert r.outputs["step_length"] == pytest.approx(2 * math.sin(-phi_minus / 2), abs=1e-6)


def test_the_hoppers_declare_their_interface_in_meta():
    """The values of 7.4.2.1 / 7.4.1 that the planner used to hold as its own constants."""
    i = PlanningInterface.of("hopper_nondim")
    assert i.controls == {"theta": (0.035, 0.7854), "Pb": (0.0, 7.0), "Pt": (0.0, 7.0)}
    assert i.states == {"xdot": (0.5, 2.0), "y": (1.01, 1.5)}
    assert i.constraints == {"t_rise": (0.15, math.inf)}
    assert (i.progress, i.foothold, i.cost, i.placement, i.duration) == ("step_length", "foothold", "energy",
                                                                         "theta", "step_time")
    assert i.progress_range == (0.5, 2.0) and i.cost_scale == 1.0 and i.smoothing == {"eps": 1e-3}
    assert i.time_unit == pytest.approx(1 / math.sqrt(9.81), rel=1e-15)
    assert i.start == {"xdot": 1.0, "y": 1.1}
    dim = PlanningInterface.of("hopper")
    assert dim.cost_scale == 800.0 and dim.time_unit == 1.0 and dim.start == {"xdot": 5.0, "y": 1.3}


def test_a_model_without_a_planning_interface_is_refused_naming_what_is_missing():
    with pytest.raises(InputError, match="'compass_gait' declares no planning interface.*progress.*foothold.*"
                                         "placement.*ModelBuilder.planning"):
        PlanningInterface.of("compass_gait")


def _builder(**planning):
    b = ModelBuilder("slider", "a block that slides a step", "test")
    v = b.section_state("v", "", (0, None), "speed", guess=1.0)
    a = b.control("a", 0.5, "", (0, 1), "step length control")
    k = b.parameter("k", 1.0, "", (0, None), "gain")
    x = sp.Symbol("x", real=True)
    v0 = b.constant("v0", v)
    ph = b.closed_form_phase("slide", (x,), "one unit of time")
    b.enter({x: 0})
    ph.solution(sp.Integer(1), {x: x + k * a * v0})
    ph.then({v: v0})
    b.output("length", x, "distance")
    b.output("time", sp.Symbol("T_slide", real=True), "duration")
    b.output("work", a**2, "cost")
    if planning:
        b.planning(**planning)
    return b


GOOD = dict(progress="length", progress_range=(0.2, 1.0), foothold="length", placement="a", cost="work",
            controls={"a": (0.1, 0.9)}, states={"v": (0.5, 2.0)}, duration="time", time_unit=0.5)


def test_a_good_declaration_freezes_into_meta_and_changes_the_formulation_hash():
    from stepmap.symbolic.codegen import metadata

    plain = _builder().freeze()
    model = _builder(**GOOD).freeze()
    assert plain.planning is None and metadata(plain).planning is None and "planning" not in metadata(plain).to_dict()
    assert model.formulation_hash() != plain.formulation_hash()
    meta = metadata(model).planning
    assert meta.controls == {"a": (0.1, 0.9)} and meta.time_unit == 0.5 and meta.constraints == {}
    assert _builder(**{**GOOD, "time_unit": 0.25}).freeze().formulation_hash() != model.formulation_hash()
    # every output of this closed-form model is known at the section
    assert set(section_outputs(model)) == {"length", "time", "work"}
    assert sp.simplify(section_outputs(model)["length"] - sp.Symbol("k", real=True) * sp.Symbol("a", real=True)
                       * sp.Symbol("v_k", real=True)) == 0


@pytest.mark.parametrize("change, message", [
    ({"progress": "nope"}, "planning progress 'nope' is not an output"),
    ({"foothold": "a"}, "planning foothold 'a' is not an output"),
    ({"progress_range": (1.0, 0.5)}, "progress_range must be"),
    ({"controls": {"b": (0, 1)}}, "planning controls names 'b'"),
    ({"controls": {"a": (0.0, 2.0)}}, "lies outside its bounds"),
    ({"placement": "k"}, "placement 'k' must be one of the planned controls"),
    ({"states": {}}, "every section state"),
    ({"states": {"v": (-1.0, 2.0)}}, "planning states v = (-1.0, 2.0) lies outside its bounds"),
    ({"constraints": {"work": (None, None)}}, "planning constraints work"),
    ({"constraints": {"speed": (0.0, None)}}, "names 'speed', not an output"),
    ({"time_unit": 0.0}, "time_unit must be > 0"),
    ({"cost_scale": -1.0}, "cost_scale must be > 0"),
    ({"parameters": {"g": 1.0}}, "planning parameters names 'g'"),
    ({"smoothing": {"k": -1.0}}, "planning smoothing k = -1.0 lies outside"),
    ({"start": {"v": 5.0}}, "planning start"),
    ({"guesses": [{"a": 0.5}]}, "planning guesses name 'a'"),
])
def test_a_bad_declaration_is_a_model_error_naming_the_entry(change, message):
    with pytest.raises(ModelError, match=message.replace("(", r"\(").replace(")", r"\)")):
        _builder(**{**GOOD, **change}).freeze()


def test_every_mistake_is_reported_at_once():
    with pytest.raises(ModelError, match="3 problems"):
        _builder(**{**GOOD, "progress": "nope", "time_unit": -1.0, "placement": "k"}).freeze()


def test_the_declared_hopper_model_keeps_its_steps():
    """Adding the planning interface and the foothold and step_time outputs leaves the hopper's
    other outputs where they were (named look-ups) and its declaration valid."""
    model = hopper_nondim.build()
    names = model.output_names
    assert names[-2:] == ("foothold", "step_time")
    assert model.planning is not None and model.planning.placement == "theta"
