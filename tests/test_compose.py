"""Funnel transitions between limit cycles (optim/agility/compose.py; thesis 5.4.5, Algorithm 1, 5.5).

Published anchors: 5.5.1 (V = 1, 0.1, 0.01 from {4.20, 1.48}); 5.5.2 (Table I's text: at step 0
TE > TE*, energy is removed by P^b); 5.5.3 (Table III: 7 steps without actuator bounds, 9 with
12 m g; only the thrust force in the first 4 steps)."""

import numpy as np
import pytest

from stepmap.optim.agility.compose import REACHED, funnel_transition
from stepmap.status import Status
from stepmap.optim.control.switch import ControlSwitch
from stepmap.optim.agility.library import CycleLibrary
from stepmap.tools.experiments.funnels import hopper_library, leg_force_bound
from stepmap.optim.core.model import builtin_model
from stepmap.optim.agility.roa import ROASettings
from stepmap.optim.core.step_map import step_map


def _library(fixed_point):
    lib = hopper_library([fixed_point], settings=ROASettings(levels=2, points=8))
    lib.estimate_roas()
    return lib


def _consistent(plan):
    """Re-simulating each step's controls on the exact map reproduces the next state."""
    F = step_map("hopper")
    X = plan.states
    for k, s in enumerate(plan.steps):
        r = F(s.state, s.controls)
        assert r.ok
        np.testing.assert_allclose(r.next_vector, X[k + 1], atol=1e-10)


def test_example_1_decays_by_one_minus_alpha_per_step():
    """5.5.1: {4.20, 1.48} -> {5, 1.3}, S* = diag(1, 11.1): V = 1, 0.1, 0.01 (printed to 1-2 digits)."""
    plan = funnel_transition(_library((5.0, 1.3)), (4.20, 1.48), (5.0, 1.3))
    assert plan.ok and plan.n_steps >= 2
    V = [s.V for s in plan.steps] + [plan.steps[-1].V_next]
    assert V[0] == pytest.approx(1.0, abs=5e-3)
    assert V[1] == pytest.approx(0.1, abs=5e-3) and V[2] == pytest.approx(0.01, abs=5e-4)
    for a, b in zip(V, V[1:]):
        assert b <= 0.1 * a + 1e-9
    _consistent(plan)


def test_example_2_brakes_on_the_first_step():
    """5.5.2: from {1.957, 1.5085} the TE exceeds TE*, so the first step brakes (P^b > 0, P^t = 0)."""
    plan = funnel_transition(_library((2.0, 1.3)), (1.957, 1.5085), (2.0, 1.3))
    assert plan.ok
    sw = ControlSwitch.for_model(builtin_model("hopper"), (2.0, 1.3), builtin_model("hopper").parameter_vector())
    assert sw.measure((1.957, 1.5085)) > sw.level
    first = plan.steps[0].controls
    assert first["Pb"] > 0 and first["Pt"] == 0
    _consistent(plan)


@pytest.fixture(scope="module")
def example_3(table_ii_library):
    free = funnel_transition(table_ii_library, (2.0, 1.2), (5.0, 2.0))
    bounded = funnel_transition(table_ii_library, (2.0, 1.2), (5.0, 2.0), path_max=leg_force_bound(),
                                relax=(0.75, 0.5, 0.25))
    return free, bounded


def test_example_3_reaches_the_goal_in_a_comparable_number_of_steps(example_3):
    """5.5.3: 7 steps without actuator bounds, 9 with the 12 m g bound (thesis); within 2 steps."""
    free, bounded = example_3
    assert free.reason == REACHED and bounded.reason == REACHED
    assert free.ok and bounded.status is Status.SOLVED
    assert abs(free.n_steps - 7) <= 2 and abs(bounded.n_steps - 9) <= 2
    assert all(s.outputs["F_max"] <= 12 * 80 * 10 * (1 + 1e-9) for s in bounded.steps)
    for plan in example_3:
        _consistent(plan)


def test_example_3_thrusts_in_the_first_four_steps(example_3):
    """5.5.3: "for both cases only the thrust force is applied (P^t > 0) in the first 4 steps"."""
    for plan in example_3:
        for s in plan.steps[:4]:
            assert s.controls["Pt"] > 0 and s.controls["Pb"] == 0


def test_each_switch_happens_inside_the_next_cycles_roa(table_ii_library, example_3):
    """Algorithm 1 steps 5-6: the cycle used at x_k has x_k in its ROA and is, of those, the one
    whose fixed point is closest to the goal."""
    cycles = table_ii_library.cycles
    goal = np.array([5.0, 2.0])
    for plan in example_3:
        prev = None
        for s in plan.steps:
            cyc = cycles[s.cycle - 1]
            assert cyc.V(s.state) <= cyc.c
            inside = [c for c in cycles if c.V(s.state) <= c.c]
            assert [table_ii_library.index(c) for c in inside] == list(s.candidates)
            assert np.linalg.norm(cyc.fixed_point - goal) == min(np.linalg.norm(c.fixed_point - goal) for c in inside)
            if prev is not None and s.cycle != prev:
                assert s.cycle in s.candidates
            assert s.V_next <= (1 - s.alpha) * s.V + 1e-9
            prev = s.cycle


def test_bad_inputs_name_the_argument(table_ii_library):
    with pytest.raises(ValueError, match="start"):
        funnel_transition(table_ii_library, (np.nan, 1.2), (5.0, 2.0))
    with pytest.raises(ValueError, match="delta"):
        funnel_transition(table_ii_library, (2.0, 1.2), (5.0, 2.0), delta=0)
    lib = CycleLibrary("hopper")
    lib.add((5.0, 1.3))
    with pytest.raises(ValueError, match="estimate the ROAs"):
        funnel_transition(lib, (4.2, 1.48), (5.0, 1.3))
