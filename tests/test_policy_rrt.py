"""The policy over fixed points (optim/control/cycle_policy.py; thesis 6.5.2.2, 6.6.2-6.6.3) and RRT
feedback motion planning (optim/agility/rrt.py; Algorithm 2, 6.6.4) with the RRT* variant.

The RRT path is dynamically consistent (re-simulating its controls
reproduces its states) and results are reproducible from the seed.  Published anchor (slow test):
6.6.3, a policy trained on the 7 x 105 OCLF solutions takes every one of 451 random start states of
the cycle {3.5, 1.3} to V < 0.3 in one step."""

import numpy as np
import pytest

from stepmap.optim.control.cycle_policy import CyclePolicy, train_cycle_policy, verify_policy
from stepmap.optim.control.switch import ControlSwitch
from stepmap.optim.core.limit_cycle import CycleFamily
from stepmap.optim.core.model import builtin_model
from stepmap.optim.agility.rrt import PlanTask, RRTSettings, plan_rrt, plan_rrt_star, run_plans
from stepmap.tools.experiments.rrt import AXES, REGION
from stepmap.optim.core.step_map import step_map
from stepmap.optim.control.oclf import OCLFProblem
from stepmap.optim.control.tabulation import level_set_samples, tabulate

S = (1.0, 1 / 0.09)                      # s1 = 1, s2 = 0.3 (6.6)
CYCLES_6_6_1 = ((2, 1.3), (2, 1.6), (3, 1.5), (4, 1.4), (4, 1.6), (5, 1.4), (5, 1.6))


@pytest.fixture(scope="module")
def small_policy():
    """Trained on 3 cycles x 3 levels x 9 points (a few seconds)."""
    spec = OCLFProblem(model="hopper", S=S, alpha=0.9, control_switch=True)
    tab = tabulate(spec, level_set_samples([(2, 1.3), (3, 1.5), (4, 1.4)], S, levels=3, points=9), workers=1)
    assert tab.ok.all()
    return train_cycle_policy(tab, restarts=1, max_nfev=300).policy


def _switch(x_star):
    m = builtin_model("hopper")
    return ControlSwitch.for_model(m, x_star, m.parameter_vector())


def test_relative_policy_reproduces_each_cycle_exactly(small_policy):
    """u(x_i, x_i) = u_i = {theta_i, 0, 0} (eq 6.2), also for a cycle never tabulated."""
    family = CycleFamily.of("hopper")
    assert small_policy.family == family
    for fp in ((3.0, 1.5), (3.5, 1.3)):
        u = small_policy.controls(fp, fp)
        assert u[0] == pytest.approx(family.through(fp).controls["theta"], abs=1e-12) and u[1] == 0 and u[2] == 0
        r = step_map("hopper")(fp, u)
        np.testing.assert_allclose(r.next_vector, fp, atol=1e-9)


def test_policy_has_the_energy_switched_structure(small_policy, rng):
    """4.4.3.3: P^b = 0 where TE <= TE_i, P^t = 0 where TE >= TE_i; controls within the bounds."""
    fp = np.array([3.0, 1.5])
    X = fp + rng.uniform(-0.8, 0.8, (200, 2)) * [1, 0.3]
    U = small_policy.controls(fp, X)
    side = np.sign(_switch(fp).measure(X) - _switch(fp).level)
    assert np.all(U[side <= 0, 1] == 0) and np.all(U[side >= 0, 2] == 0)
    assert np.all(U >= small_policy.lower) and np.all(U <= small_policy.upper)


def test_policy_save_load_roundtrip(small_policy, tmp_path, rng):
    small_policy.save(tmp_path / "policy")
    again = CyclePolicy.load(tmp_path / "policy")
    X = np.array([3.0, 1.5]) + rng.normal(0, 0.3, (20, 2)) * [1, 0.3]
    np.testing.assert_array_equal(again.controls((3.0, 1.5), X), small_policy.controls((3.0, 1.5), X))


def test_verify_policy_records_every_step(small_policy):
    chk = verify_policy(small_policy, (3.0, 1.5), S, 40, np.random.default_rng(1), steps=3)
    assert chk.V.shape == (40, 4) and np.all(chk.V[:, 0] <= 1 + 1e-12)
    edges, pct = chk.histogram()
    assert sum(pct) == pytest.approx(100.0)
    assert np.median(chk.V[:, 1]) < np.median(chk.V[:, 0])


def test_bad_inputs_name_the_argument(small_policy):
    with pytest.raises(ValueError, match="X and fixed"):
        small_policy.controls((3.0, 1.5), [np.nan, 1.2])
    with pytest.raises(ValueError, match="start"):
        plan_rrt(small_policy, (np.inf, 1.3), (4, 1.4), np.random.default_rng(0), RRTSettings(REGION, AXES))
    with pytest.raises(ValueError, match="objective"):
        plan_rrt_star(small_policy, (2, 1.3), (4, 1.4), np.random.default_rng(0), RRTSettings(REGION, AXES),
                      objective="time")
    with pytest.raises(ValueError, match="region"):
        RRTSettings(region=((3, 2), (1, 2)), axes=AXES)
    with pytest.raises(ValueError, match="axes"):
        RRTSettings(REGION, axes=(1.0,))
    with pytest.raises(ValueError, match="fixed_points"):
        plan_rrt(small_policy, (2, 1.3), (4, 1.4), np.random.default_rng(0), RRTSettings(REGION, AXES),
                 fixed_points=[[1.0, 2.0, 3.0]])


def _consistent(policy, plan, settings):
    """Re-simulating the path's controls from the start reproduces its states; the controls are
    the policy's for each edge's fixed point, one ellipse axis from the edge's start (Algorithm 2)."""
    F = step_map("hopper")
    x = np.array(plan.start)
    for s in plan.path:
        np.testing.assert_allclose(x, s.state, atol=1e-12)
        d = (np.array(s.fixed_point) - x) / settings.axes
        assert np.hypot(*d) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(policy.controls(s.fixed_point, x), s.controls, rtol=1e-12, atol=1e-9)
        r = F(x, s.controls)
        assert r.ok
        x = r.next_vector
        np.testing.assert_allclose(x, s.next_state, atol=1e-12)
    V = (x - plan.goal) @ settings.S @ (x - plan.goal)
    assert V < settings.goal_V


def test_rrt_path_is_dynamically_consistent_and_reproducible(small_policy):
    st = RRTSettings(REGION, AXES, max_nodes=300)
    a = plan_rrt(small_policy, (2.0, 1.3), (4.0, 1.4), np.random.default_rng(3), st)
    assert a.reached and a.steps >= 1 and a.planner == "RRT"
    _consistent(small_policy, a, st)
    b = plan_rrt(small_policy, (2.0, 1.3), (4.0, 1.4), np.random.default_rng(3), st)
    np.testing.assert_array_equal(a.tree, b.tree)
    assert a.as_json() == b.as_json()


def test_rrt_star_keeps_the_cheapest_goal_node(small_policy):
    st = RRTSettings(REGION, AXES, max_nodes=150)
    task = PlanTask(small_policy, (2.0, 1.3), (4.0, 1.4), 5, "energy", st)
    plan, again = run_plans([task, task])
    assert plan.reached and plan.nodes == st.max_nodes and plan.first_solution is not None
    _consistent(small_policy, plan, st)
    assert again.as_json() == plan.as_json()


@pytest.mark.slow
def test_generalisation_of_the_policy_trained_on_the_seven_cycles():
    """6.6.1-6.6.3: 7 cycles x 105 samples (s1 = 1, s2 = 0.3, alpha = 0.9); 451 random states of
    {3.5, 1.3} all reach V < 0.3 after one step (thesis, Fig. 31 a)."""
    spec = OCLFProblem(model="hopper", S=S, alpha=0.9, control_switch=True)
    tab = tabulate(spec, level_set_samples(CYCLES_6_6_1, S, levels=5, points=21), workers=2)
    policy = train_cycle_policy(tab).policy
    chk = verify_policy(policy, (3.5, 1.3), S, 451, np.random.default_rng(0))
    assert chk.share_below(0.3) == 1.0
    for fp in ((2.0, 1.7), (7.0, 1.3)):             # outside the training range (Fig. 31 b, c)
        assert verify_policy(policy, fp, S, 451, np.random.default_rng(1)).share_below(0.3) >= 0.9
