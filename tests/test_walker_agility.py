"""The upper layers on a model that is not a hopper: the Kuo walker (thesis ch. 3) with its inner
loop on (``actuated = 1``), through tabulation, fitted policies, a cycle library over walking speed
(a continuation in the push-off), ROA estimates, funnels (Algorithm 1) and an RRT (Algorithm 2).

Every claim is checked on the exact step map: the OCLF condition at every tabulated row, each
funnel and RRT step re-simulated from its state with its controls, the library's cycles periodic.
The walker's section has three states and its step moves only one of them (the inner loop resets
the swing leg to the cycle's mid-stance state), which the OCLF at a fixed point has to respect."""

import numpy as np
import pytest
import stepmap.optim as so
from stepmap.optim.agility.roa import ROASettings
from stepmap.optim.agility.rrt import RRTSettings
from stepmap.optim.core.limit_cycle import CycleFamily
from stepmap.optim.core.lyapunov import QuadraticLyapunov
from stepmap.optim.control.policy import POLICY_KINDS
from stepmap.optim.learning.dataset import dataset_grid, step_dataset
from stepmap.optim.learning.feasibility import fit_success_classifier
from stepmap.optim.learning.surrogate import fit_step_surrogate

S = (1 / 0.15**2, 1 / 0.1**2, 1 / 0.3**2)
BOX = {"phi_minus": (-0.87, -0.69), "P": (0.0, 0.6)}
STEP = -0.69                                   # foot placement of the library's cycles (the box's shortest step)


@pytest.fixture(scope="module")
def walker():
    nominal = so.kuo_nominal_cycle()
    return so.step_map("kuo_walker"), nominal.controlled_parameters(), nominal


def _problem(parameters):
    return so.OCLFProblem(model="kuo_walker", S=S, alpha=0.9, cost="push_off_work", parameters=parameters,
                          controls=BOX)


def test_level_sets_of_a_3d_section_are_quasi_uniform_and_the_same_on_every_level():
    ly = QuadraticLyapunov(np.array([-0.37, 0.0, -1.25]), np.diag(S))
    a, b = ly.level_set(0.25, 30), ly.level_set(1.0, 30)
    np.testing.assert_allclose(ly(a), 0.25, rtol=1e-12)
    np.testing.assert_allclose(b - ly.x_star, 2 * (a - ly.x_star), rtol=1e-12)     # same directions
    d = (b - ly.x_star) / np.sqrt(np.diag(np.linalg.inv(np.diag(S))))
    assert np.all(np.abs(d.mean(axis=0)) < 0.25) and len(np.unique(np.round(d, 9), axis=0)) == 30


def test_the_oclf_at_a_walker_fixed_point_imposes_only_the_coordinates_its_controls_move(walker):
    """At x* the OCLF condition is F(x*, u) = x*: three equalities for two controls, of which the
    swing angle and rate rows do not depend on u (IPOPT refused the square count:
    Not_Enough_Degrees_Of_Freedom); imposed on theta_dot only, the cheapest cycle control is found."""
    F, parameters, nominal = walker
    x_star, u_star = F.model.state_vector(nominal.state), F.model.control_vector(nominal.controls)
    r = F(x_star, u_star, F.model.parameter_vector(parameters))
    np.testing.assert_allclose(r.next_vector, x_star, atol=1e-9)           # still a cycle with the inner loop on
    oc = so.OCLF(x_star, problem=_problem(parameters), u_star=u_star)
    np.testing.assert_array_equal(oc.moved, [True, False, False])
    assert not oc.only_u_star                   # one equality, two controls: the NLP chooses
    sol = oc.solve(x_star)
    assert sol.ok, sol.message
    np.testing.assert_allclose(F(x_star, sol.control_vector, oc.p).next_vector, x_star, atol=1e-8)
    assert sol.controls["phi_minus"] == pytest.approx(STEP, abs=1e-7)   # the shortest step: least push-off
    assert sol.controls["P"] < u_star[1]


@pytest.fixture(scope="module")
def library(walker):
    """Five cycles over walking speed by continuation in P (the step held), ROAs estimated."""
    F, parameters, nominal = walker
    pushes = np.linspace(0.16, 0.24, 5)
    family = so.continuation(F, "P", pushes, state=nominal.state, controls={"phi_minus": STEP, "P": pushes[0]},
                             parameters=parameters)
    assert family.ok
    lib = so.CycleLibrary(F, alpha=0.9, cost="push_off_work", controls=BOX, S=S, parameters=parameters,
                          roa=ROASettings(levels=1, points=4, tol=0.5))
    lib.extend(family.cycles)
    lib.estimate_roas()
    return lib


def test_the_library_holds_periodic_cycles_of_increasing_speed(library, walker):
    F, parameters, _ = walker
    p = F.model.parameter_vector(parameters)
    speeds = [c.limit_cycle.outputs["speed"] for c in library.cycles]
    assert speeds == sorted(speeds, reverse=True) and speeds[0] - speeds[-1] > 0.2      # sorted by theta_dot
    for c in library.cycles:
        r = F(c.fixed_point, c.controls, p)
        np.testing.assert_allclose(r.next_vector, c.fixed_point, atol=1e-9)
        assert c.limit_cycle.controls["phi_minus"] == STEP and 0 < c.c <= 1
        assert c.summary().cost == pytest.approx(r.outputs["push_off_work"], rel=1e-9)
    with pytest.raises(ValueError, match="declares no free controls"):
        library.add(library.cycles[0].fixed_point + [0.01, 0, 0])


def test_funnels_take_the_walker_from_its_slowest_cycle_to_its_fastest(library, walker):
    F, parameters, _ = walker
    p = F.model.parameter_vector(parameters)
    slow, fast = library.cycles[-1], library.cycles[0]
    plan = so.funnel_transition(library, slow.fixed_point, fast.fixed_point, delta=0.005)
    assert plan.ok and 3 <= plan.n_steps <= 12
    x = np.array(plan.start)
    for s in plan.steps:
        cyc = library.cycles[s.cycle - 1]
        assert cyc.V(s.state) <= cyc.c + 1e-12 and s.V_next <= 0.1 * s.V + 1e-9
        r = F(x, [s.controls[n] for n in F.model.control_names], p)
        np.testing.assert_allclose(r.next_vector, s.next_state, atol=1e-10)
        x = r.next_vector
    assert np.linalg.norm(x - fast.fixed_point) < 0.005
    assert plan.total("push_off_work") == pytest.approx(sum(s.outputs["push_off_work"] for s in plan.steps))


@pytest.fixture(scope="module")
def cycle_policy(library, walker):
    F, parameters, _ = walker
    table = so.tabulate(library.cycles[0].spec, so.level_set_samples([c.limit_cycle for c in library.cycles], S,
                                                                     levels=(0.0, 0.5, 1.0), points=4), workers=1)
    assert table.ok.all()
    family = CycleFamily.of(F, free=("P",), controls={"phi_minus": STEP}, parameters=parameters)
    fit = so.train_cycle_policy(table, family=family, restarts=1, max_nfev=200)
    assert max(fit.anchor_gap.values()) < 1e-6          # the OCLF steers each x_i with u_i itself
    with pytest.raises(ValueError, match="family"):
        so.train_cycle_policy(table, family=CycleFamily.of(F, free=("P",), controls={"phi_minus": -0.78},
                                                           parameters=parameters))
    return fit.policy


def test_an_rrt_over_the_library_reaches_the_fast_cycle_with_consistent_steps(library, cycle_policy, walker):
    F, parameters, _ = walker
    p = F.model.parameter_vector(parameters)
    slow, fast = library.cycles[-1], library.cycles[0]
    settings = RRTSettings(((-0.65, -0.2), (-0.1, 0.1), (-1.6, -0.9)), (0.15, 0.1, 0.3), max_nodes=100)
    fps = np.array([c.fixed_point for c in library.cycles])
    plan = so.plan_rrt(cycle_policy, slow.fixed_point, fast.fixed_point, np.random.default_rng(0), settings,
                       fixed_points=fps)
    assert plan.ok and plan.steps >= 2
    x = np.array(plan.start)
    for s in plan.path:
        assert np.any(np.all(np.isclose(fps, s.fixed_point, rtol=0, atol=0), axis=1))    # a library cycle
        np.testing.assert_allclose(cycle_policy.controls(s.fixed_point, x), s.controls, rtol=1e-12)
        r = F(x, s.controls, p)
        np.testing.assert_allclose(r.next_vector, s.next_state, atol=1e-12)
        x = r.next_vector
    assert QuadraticLyapunov(fast.fixed_point, settings.S)(x) < settings.goal_V
    u = cycle_policy.controls(fast.fixed_point, fast.fixed_point)       # u(x_i, x_i) = u_i
    np.testing.assert_allclose(u, fast.controls, atol=1e-9)


def test_walker_policies_are_verified_like_chapter_4(walker):
    """A tabulation around the speed-0.40 cycle (every row re-checked on the exact map), the
    linear, quadratic and network policies fitted to it, one exact step from random states inside
    V <= 1: the shares with V below 0.1, 0.2 and 0.3 after it (printed)."""
    F, parameters, nominal = walker
    cycle = so.fixed_point(F, nominal.state, {"phi_minus": STEP, "P": 0.18}, parameters, free=())
    table = so.tabulate(_problem(parameters), so.level_set_samples([cycle], S, levels=(0.0, 0.5, 1.0), points=6),
                        workers=1)
    assert table.ok.all() and len(table) == 18
    x_star = np.array(list(cycle.state.values()))
    ly = QuadraticLyapunov(x_star, np.diag(S))
    b = F.batch(table.states, table.controls, F.model.parameter_vector(parameters))
    assert b.ok.all() and np.all(ly(b.next_state) <= 0.1 * ly(table.states) + 1e-9)
    X = so.verify(so.fit_policy(table, "linear"), ly.sample_inside(200, np.random.default_rng(3))).states
    for kind in POLICY_KINDS:
        policy = so.fit_policy(table, kind, **({"restarts": 1} if kind == "network" else {}))
        v = so.verify(policy, X)
        r = F.batch(X, policy.batch(X), F.model.parameter_vector(parameters))
        np.testing.assert_array_equal(v.V_next, np.where(r.ok, ly(r.next_state), np.inf))
        shares = [v.share_below(t) for t in (0.1, 0.2, 0.3)]
        print(f"Kuo walker, {kind}: V after one step below 0.1 / 0.2 / 0.3 for "
              f"{' / '.join(f'{s:.3f}' for s in shares)} of {len(X)} states")
        assert int(np.sum(v.failure != 0)) == 0
        if kind != "network":                  # 18 rows fit the network loosely: its shares are printed
            assert shares[2] >= 0.9


def test_a_walker_surrogate_and_classifier_on_its_declared_grid(walker):
    """The dataset on the walker's declared region with the parameters of its actuated swing,
    the step surrogate and the success classifier fitted to it; the surrogate's next state at a
    cycle within 10% of the cycle's own."""
    F, parameters, nominal = walker
    grid = dataset_grid(F.model, counts=3)
    p = F.model.parameter_vector(parameters)
    data = step_dataset(F.model, grid.points(), parameters=p)
    assert data.metadata["parameters"]["actuated"] == 1.0 and data.ok.sum() > 0.5 * len(data)
    fit = fit_step_surrogate(data, outputs=("speed", "push_off_work"))
    assert fit.quality["speed"].within_90pct > 0.9
    cycle = so.fixed_point(F, nominal.state, {"phi_minus": STEP, "P": 0.18}, parameters, free=())
    x = np.r_[list(cycle.state.values()), [STEP, 0.18]]
    predicted = [fit.surrogate.polynomials[n](x[None])[0] for n in data.map_names]
    np.testing.assert_allclose(predicted[0], cycle.state["theta_dot"], rtol=0.1)
    classifier, quality = fit_success_classifier(data)
    assert quality.accuracy > 0.8 and classifier.logit(x[None])[0] >= classifier.threshold
