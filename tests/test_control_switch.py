"""A control switch a user's model declares (``ModelBuilder.control_switch``; the hopper's energy
switch of thesis Fig. 19 is one): written to META and the generated ``switch_measure``, read by
the generic OCLF, and refused when the declaration is wrong.

The toy is the ball on a kicking and braking floor of toy_models: v' = e v + P - B, the cycle
through v* is kicked by P* = (1 - e) v* with B = 0.  Its switch: the measure v, the kick off above
the cycle's speed, the brake off below.  Closed forms of the OCLF (cost (P^2 + B^2) / 2, alpha):
below v* the cheapest kick puts v' on the edge v* - sqrt(1 - alpha)(v* - v); above it, where the
natural decay e v overshoots v* + sqrt(1 - alpha)(v - v*), the brake takes off the difference."""

import numpy as np
import pytest
import stepmap
import stepmap.optim as so
import sympy as sp
from stepmap.optim.control.switch import ABOVE, BELOW, TIE, ControlSwitch
from stepmap.symbolic import ModelError
from toy_models import E, kicked_ball_declaration

V_STAR = 2.0


def _ball(**switch):
    ball = kicked_ball_declaration("switched_ball", kick=(1 - E) * V_STAR, brake=True)
    v = sp.Symbol("v_k", real=True)
    ball.builder.control_switch(switch.pop("measure", 3 * v + 1), **{"off_above": ("P",), "off_below": ("B",),
                                                                     "doc": "speed: kick below, brake above",
                                                                     **switch})
    return ball.builder.freeze()


@pytest.fixture(scope="module")
def model():
    return stepmap.load_model(_ball())


def test_the_switch_is_in_meta_and_its_measure_is_generated(model):
    d = model.control_switch
    assert d.off_above == ("P",) and d.off_below == ("B",) and d.doc == "speed: kick below, brake above"
    sw = ControlSwitch.for_model(model, [V_STAR], model.parameter_vector())
    X = np.array([[0.5], [2.0], [3.7]])
    np.testing.assert_allclose(sw.measure(X), 3 * X[:, 0] + 1, rtol=1e-15)
    assert sw.level == 3 * V_STAR + 1
    np.testing.assert_array_equal(sw.side(X), [BELOW, TIE, ABOVE])
    np.testing.assert_array_equal(sw.allowed(X), [[True, False], [False, False], [False, True]])
    lo, hi = sw.bounds_at([3.7], [0.0, 0.0], [3.0, 3.0])
    assert list(lo) == [0.0, 0.0] and list(hi) == [0.0, 3.0]
    np.testing.assert_array_equal(sw.apply(X, np.ones((3, 2))), sw.allowed(X).astype(float))
    assert not ControlSwitch.supports(so.step_map("kuo_walker").model)


@pytest.mark.parametrize("v, kick, brake", [
    (1.5, V_STAR - np.sqrt(0.1) * (V_STAR - 1.5) - E * 1.5, 0.0),        # below: kick to the edge
    (5.0, 0.0, E * 5.0 - V_STAR - np.sqrt(0.1) * (5.0 - V_STAR)),        # above: brake off the excess
])
def test_the_oclf_on_the_switched_user_model_meets_the_closed_forms(model, v, kick, brake):
    oc = so.OCLF([V_STAR], model=model, alpha=0.9, control_switch=True)
    np.testing.assert_allclose(oc.u_star, [(1 - E) * V_STAR, 0.0], rtol=1e-10)    # the declared free control
    sol = oc.solve([v])
    assert sol.ok, sol.message
    np.testing.assert_allclose([sol.controls["P"], sol.controls["B"]], [kick, brake], atol=1e-6)
    assert (sol.controls["P"] == 0.0) == (v > V_STAR) and (sol.controls["B"] == 0.0) == (v < V_STAR)


@pytest.mark.parametrize("switch, match", [
    ({"measure": sp.Symbol("P", real=True)}, "uses \\['P'\\]"),                 # a control in the measure
    ({"measure": sp.Symbol("g", real=True)}, "depend on the section state"),
    ({"off_above": ("Q",)}, "names \\['Q'\\]"),
    ({"off_below": ("P",)}, "both above and below"),
    ({"off_above": (), "off_below": ()}, "holds no control"),
])
def test_a_wrong_switch_declaration_is_refused(switch, match):
    with pytest.raises(ModelError, match=match):
        _ball(**switch)


def test_a_switch_declared_twice_or_outside_a_control_s_bounds_is_refused():
    ball = kicked_ball_declaration("twice", brake=True)
    v = sp.Symbol("v_k", real=True)
    ball.builder.control_switch(v, off_above=("P",))
    ball.builder.control_switch(v, off_below=("B",))
    with pytest.raises(ModelError, match="declared twice"):
        ball.builder.freeze()
    ball = kicked_ball_declaration("positive", brake=True)
    ball.builder.control("K", 1.0, "m/s", (0.5, 2.0))
    ball.builder.control_switch(v, off_above=("K",))
    with pytest.raises(ModelError, match="outside its bounds"):
        ball.builder.freeze()


def test_a_model_without_a_switch_refuses_the_switched_problem():
    with pytest.raises(ValueError, match="control_switch: model 'kuo_walker' declares no control switch"):
        so.OCLFProblem(model="kuo_walker", S=(1.0, 1.0, 1.0), cost="push_off_work", control_switch=True)
