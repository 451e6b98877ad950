"""Guards at zero where a phase starts (issue 25 items 1 and 5; optim/core/integrate.py).

Two models the package has never seen, declared here:

* a vertical pogo hopper, entering stance at touchdown with its leg at rest length (the take-off
  guard l0 - y at zero) and a constant thrust F along the leg: the larger F, the shorter the
  stance, down to less than one RK step (F >= 700 here: 0.0105 s against h = 0.0125 s), where the
  take-off used to be missed (EVENT_NOT_FOUND) or taken at t = 0.  The judge is scipy's solve_ivp
  (DOP853, events, dense output, steps far below the stance time);
* a ball leaving a table at v <= 0.1 m/s on a fixed grid of 0.025 s: its flight 2 v / g is
  shorter than one step; the judge is the closed form.

And the rule of item 1: a guard fires where it goes from positive to zero.  A pogo whose
touchdown velocity has the wrong sign starts its stance with the take-off guard at zero and
falling; before, the stance ended at once and every apex was a "solved" fixed point with
multiplier 1; now the step fails with ZERO_DURATION, unless the phase is declared ``instant``.
"""

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

import stepmap
import stepmap.optim as so
from stepmap.failures import Failure
from stepmap.symbolic import ModelBuilder

M, K, L0, G = 10.0, 4000.0, 1.0, 10.0
H = np.sqrt(M / K) / 4                 # the pogo's RK step: its time scale sqrt(m / k), 4 steps each
APEX = 1.005                           # touchdown at sqrt(2 g 0.005) = 0.32 m/s


def pogo(sign: float = -1.0, instant: bool = False):
    """The pogo from its apex y (section) to the next apex, thrust F (control); ``sign`` of the
    touchdown velocity (-1: falling, as it should be)."""
    b = ModelBuilder("pogo", doc="A vertical spring leg with a constant thrust.", thesis="test model")
    m = b.parameter("m", M, "kg", (0, None))
    k = b.parameter("k", K, "N/m", (0, None))
    l0 = b.parameter("l0", L0, "m", (0, None))
    g = b.parameter("g", G, "m/s^2", (0, None))
    F = b.control("F", 0.0, "N", (0, None), "thrust along the leg in stance")
    y_k = b.section_state("y", "m", (0, None), "apex height", guess=APEX)
    y, ydot = sp.symbols("y ydot", real=True)
    b.fails_if_negative("NO_TOUCHDOWN", y_k - l0, at="entry")
    b.enter({y: l0, ydot: sign * sp.sqrt(2 * g * (y_k - l0))})
    st = b.numeric_phase("stance", (y, ydot), "touchdown to take-off", instant=instant)
    st.set_flow({y: ydot, ydot: (k * (l0 - y) + F) / m - g})
    st.event("takeoff", l0 - y, terminal=True, doc="leg back at its rest length")
    st.grid(sp.sqrt(m / k), max_duration=12.0, steps_per_scale=4)
    st.then({y_k: l0 + ydot**2 / (2 * g)})
    b.output("t_stance", sp.Symbol("T_stance", real=True))
    b.defaults(control_ranges={"F": (0.0, 1000.0)})
    return stepmap.load_model(b.freeze())


def pogo_reference(y: float, F: float):
    """(stance time, next apex) by solve_ivp with the take-off as a terminal event."""
    v = np.sqrt(2 * G * (y - L0))

    def takeoff(t, z):
        return L0 - z[0]
    takeoff.terminal, takeoff.direction = True, -1
    sol = solve_ivp(lambda t, z: [z[1], (K * (L0 - z[0]) + F) / M - G], (0, 1.0), [L0, -v], method="DOP853",
                    rtol=1e-12, atol=1e-14, events=takeoff, dense_output=True, first_step=1e-7, max_step=H / 50)
    (t,), (z,) = sol.t_events[0], sol.y_events[0]
    return t, L0 + z[1] ** 2 / (2 * G)


@pytest.fixture(scope="module")
def P():
    return so.step_map(pogo())


@pytest.mark.parametrize("F", [0.0, 300.0, 500.0, 700.0, 1000.0])
def test_a_stance_shorter_than_one_step_is_located(P, F):
    """From a stance of 8 RK steps (F = 0) to one of 0.0074 s, less than one (F = 1000)."""
    t_ref, y_ref = pogo_reference(APEX, F)
    r = P([APEX], [F])
    assert r.ok, r.failure
    assert r.outputs["t_stance"] == pytest.approx(t_ref, abs=1e-9)
    assert r.next_state["y"] == pytest.approx(y_ref, abs=1e-9)
    if F >= 700:
        assert t_ref < H                  # the case of the issue: the whole stance inside the first step


def test_the_short_stance_has_a_fixed_point_with_the_reference_multiplier(P):
    """A constant thrust does no net work: every apex is a fixed point (multiplier 1).  Newton
    from a perturbed apex converges where the step used to fail."""
    lc = so.fixed_point(P, [APEX + 1e-4], {"F": 800.0}, settle=0)
    assert lc.ok, lc.message
    assert abs(lc.residual) < 1e-12


E_BALL, H_BALL = 0.5, 0.025


def table_ball():
    """A ball thrown up from a table at v, on a grid of 0.025 s, bouncing back at e v.  A
    counter n counts the firings of a guard -z that starts at zero and falls (the ball above the
    table's top) and comes back to zero from below at the landing: it never goes from positive
    to zero, so it must never fire."""
    b = ModelBuilder("table_ball", doc="A ball thrown up from a table.", thesis="test model")
    g = b.parameter("g", 9.81, "m/s^2", (0, None))
    v_k = b.section_state("v", "m/s", (0, 10), "speed leaving the table", guess=1.0)
    z, zdot, n = sp.symbols("z zdot n", real=True)
    b.enter({z: 0, zdot: v_k, n: 0})
    fly = b.numeric_phase("flight", (z, zdot, n))
    fly.set_flow({z: zdot, zdot: -g})
    fly.event("below", -z, once=False, reset={n: n + 1}, doc="never: -z is never above zero")
    fly.event("impact", z, terminal=True, enabled=-zdot, doc="lands (falling)")
    fly.grid(4 * H_BALL, max_duration=20.0, steps_per_scale=4)
    fly.then({v_k: -E_BALL * zdot})
    b.output("flight_time", sp.Symbol("T_flight", real=True))
    b.output("below_count", n)
    return stepmap.load_model(b.freeze())


@pytest.mark.parametrize("v", [1.0, 0.1, 0.03, 1e-3, 1e-5])
def test_a_flight_shorter_than_one_step_is_located(v):
    """Flight time 2 v / g and the bounce e v, from 8 steps (v = 1) to 8e-5 of a step (v = 1e-5);
    the guard that starts at zero and falls never fires (before: at t = 0)."""
    B = so.step_map(table_ball())
    r = B([v], [])
    assert r.ok, r.failure
    assert r.outputs["flight_time"] == pytest.approx(2 * v / 9.81, rel=1e-12)
    assert r.next_state["v"] == pytest.approx(E_BALL * v, rel=1e-12)
    assert r.grazes == {"flight": 0}
    assert r.outputs["below_count"] == 0


def test_a_guard_at_zero_and_falling_does_not_fire_and_the_phase_fails():
    """The pogo with the wrong sign of touchdown velocity: its leg lengthens from touchdown on."""
    W = so.step_map(pogo(sign=+1.0))
    r = W([APEX], [300.0])
    assert r.failure == Failure.ZERO_DURATION
    assert np.isnan(r.next_vector).all()
    lc = so.fixed_point(W, [APEX], {"F": 300.0}, settle=0)
    assert not lc.ok and lc.failure == Failure.ZERO_DURATION


def test_a_phase_declared_instant_may_end_where_it_starts():
    """Declared ``instant``, the same stance ends at once: duration 0, the apex unchanged."""
    W = so.step_map(pogo(sign=+1.0, instant=True))
    r = W([APEX], [300.0])
    assert r.ok
    assert r.durations["stance"] == 0.0
    assert r.next_state["y"] == pytest.approx(APEX, abs=1e-15)
