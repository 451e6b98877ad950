"""The upper layers on a model the package has never seen: the compass gait with push-off and hip
torque declared in the user's file ``examples/models/compass_push_off.py`` (section just after
foot-strike, state (theta, theta_dot, phi_dot), controls tau and P, its own failure code
SCUFFED), through the dataset on its declared grid, the surrogate and success classifier, a
cycle library by continuation in the push-off over its ``speed`` output, ROA estimates, funnels
(Algorithm 1), an RRT (Algorithm 2) between two walking speeds, and tabulated OCLF policies
verified like ch. 4.

Every claim is checked on the exact step map (rows against single steps, each funnel and RRT step
re-simulated, cycles periodic, every tabulated OCLF row's decrease).  Its step moves all three
section coordinates with two controls, so at a fixed point the OCLF's equalities leave u* as the
only solution (:attr:`OCLF.only_u_star`)."""

from pathlib import Path

import numpy as np
import pytest

import stepmap
import stepmap.optim as so
from stepmap.models import declaration
from stepmap.optim.agility.roa import ROASettings
from stepmap.optim.agility.rrt import RRTSettings
from stepmap.optim.control.oclf.solve import AT_U_STAR
from stepmap.optim.control.policy import POLICY_KINDS, verification_states
from stepmap.optim.core.limit_cycle import CycleFamily
from stepmap.optim.core.lyapunov import QuadraticLyapunov
from stepmap.optim.learning.dataset import dataset_grid, step_dataset
from stepmap.optim.learning.feasibility import fit_success_classifier
from stepmap.optim.learning.surrogate import fit_step_surrogate

FILE = Path(__file__).resolve().parent.parent / "examples" / "models" / "compass_push_off.py"
#: the library's Lyapunov weight: semi-axes 0.02 rad, 0.1 rad/s, 0.05 rad/s
S = (2500.0, 100.0, 400.0)
HELD = {"tau": 0.0}                              # the library's cycles push off without hip torque
PUSHES = np.linspace(1.8, 2.6, 5)


@pytest.fixture(scope="module")
def walker():
    model = stepmap.load_model(declaration(str(FILE)))
    return so.step_map(model)


def test_a_dataset_on_its_declared_grid_counts_its_own_failure_and_fits_a_surrogate(walker):
    """The declared region (defaults state_ranges, control_ranges) as the grid; every row equal
    to a single exact step; the model's own code SCUFFED (>= 100) counted; the surrogate and the
    success classifier fitted on its section state, controls and outputs."""
    m = walker.model
    grid = dataset_grid(m, counts=4)
    declared = m.meta.defaults.state_ranges | m.meta.defaults.control_ranges
    np.testing.assert_array_equal(np.transpose(grid.bounds()), [declared[n] for n in grid.names])
    data = step_dataset(m, grid.points())
    counts = data.failure_counts()
    assert set(counts) == set(m.declared_failures) and counts["SCUFFED"] > 0
    assert m.failure_codes(["SCUFFED"])[0] >= 100 and 0 < data.ok.sum() < len(data)
    for i in range(0, len(data), 37):
        r = walker(data.inputs[i, :3], data.inputs[i, 3:])
        assert int(r.failure) == data.failure[i]
        if r.ok:
            np.testing.assert_allclose([data.outputs[f"next_{s}"][i] for s in m.state_names], r.next_vector, rtol=1e-12)
            np.testing.assert_allclose(data.outputs["speed"][i], r.outputs["speed"], rtol=1e-12)
    fit = fit_step_surrogate(data)
    assert set(fit.quality) == {*data.map_names, *m.output_names}
    assert fit.quality["speed"].within_90pct > 0.9 and fit.quality["next_theta_dot"].within_90pct > 0.9
    classifier, quality = fit_success_classifier(data)
    assert quality.accuracy > 0.9 and quality.accepted_failing == 0.0
    cycle = so.fixed_point(walker, None, {**HELD, "P": 2.0})
    x = np.r_[list(cycle.state.values()), [0.0, 2.0]]
    assert classifier.probability(x[None])[0] > 0.5                # a cycle's step is classified a success


@pytest.fixture(scope="module")
def library(walker):
    """Five cycles over walking speed by continuation in the push-off, ROAs estimated."""
    first = so.fixed_point(walker, None, {**HELD, "P": PUSHES[0]})
    family = so.continuation(walker, "P", PUSHES, state=first.state, controls={**HELD, "P": PUSHES[0]})
    assert family.ok
    lib = so.CycleLibrary(walker, alpha=0.5, cost="effort", S=S, roa=ROASettings(levels=2, points=6, tol=0.125))
    lib.extend(family.cycles)
    lib.estimate_roas()
    return lib


def test_at_a_fixed_point_the_oclf_returns_its_controls(library, walker):
    """Three equalities F(x*, u) = x* for two controls: u* itself, judged on the exact map."""
    cyc = library.cycles[1]
    oc = cyc.solver()
    assert oc.only_u_star and oc.moved.all()
    sol = oc.solve(cyc.fixed_point)
    assert sol.ok and sol.solver_status == AT_U_STAR
    np.testing.assert_allclose(sol.control_vector, cyc.controls, atol=1e-12)
    np.testing.assert_allclose(sol.state_vector, cyc.fixed_point, atol=0)
    assert sol.V_next < 1e-12


def test_the_library_holds_periodic_cycles_of_increasing_speed(library, walker):
    speeds = [c.limit_cycle.outputs["speed"] for c in library.cycles]
    assert np.all(np.diff(speeds) > 0) and speeds[-1] - speeds[0] > 0.05
    for c in library.cycles:
        r = walker(c.fixed_point, c.controls)
        np.testing.assert_allclose(r.next_vector, c.fixed_point, atol=1e-9)
        assert c.limit_cycle.controls["tau"] == 0.0 and 0 < c.c <= 1
        assert c.summary().cost == pytest.approx(r.outputs["effort"], rel=1e-9)


@pytest.mark.parametrize("direction", ["faster", "slower"])
def test_funnels_change_its_walking_speed(library, walker, direction):
    slow, fast = library.cycles[0], library.cycles[-1]
    start, goal = (slow, fast) if direction == "faster" else (fast, slow)
    plan = so.funnel_transition(library, start.fixed_point, goal.fixed_point, delta=0.005)
    assert plan.ok and plan.n_steps >= len(library) - 1
    x = np.array(plan.start)
    for s in plan.steps:
        cyc = library.cycles[s.cycle - 1]
        assert cyc.V(s.state) <= cyc.c + 1e-12 and s.V_next <= 0.5 * s.V + 1e-9
        r = walker(x, [s.controls[n] for n in walker.model.control_names])
        np.testing.assert_allclose(r.next_vector, s.next_state, atol=1e-10)
        x = r.next_vector
    assert np.linalg.norm(x - goal.fixed_point) < 0.005


def test_an_rrt_between_two_walking_speeds_steps_consistently(library, walker):
    """From the fastest cycle to the slowest: a policy over the library's fixed points trained on
    their tabulated OCLF, every step of the path re-simulated with the policy's controls."""
    table = so.tabulate(library.cycles[0].spec, so.level_set_samples([c.limit_cycle for c in library.cycles], S,
                                                                     levels=(0.0, 0.5, 1.0), points=6), workers=1)
    at_fixed = table["c"] == 0.0
    assert table.ok[at_fixed].all()                               # u* at every x_i (only_u_star)
    family = CycleFamily.of(walker, free=("P",), controls=HELD)
    fit = so.train_cycle_policy(table, family=family, restarts=1, max_nfev=200)
    assert max(fit.anchor_gap.values()) < 1e-9
    fast, slow = library.cycles[-1], library.cycles[0]
    fps = np.array([c.fixed_point for c in library.cycles])
    settings = RRTSettings(tuple((a - 0.03, b + 0.03) for a, b in zip(fps.min(0), fps.max(0))), (0.02, 0.1, 0.05),
                           max_nodes=100)
    plan = so.plan_rrt(fit.policy, fast.fixed_point, slow.fixed_point, np.random.default_rng(0), settings,
                       fixed_points=fps)
    assert plan.ok and plan.steps >= 2
    x = np.array(plan.start)
    for s in plan.path:
        assert np.any(np.all(fps == s.fixed_point, axis=1))                   # a library cycle
        np.testing.assert_allclose(fit.policy.controls(s.fixed_point, x), s.controls, rtol=1e-12)
        r = walker(x, s.controls)
        np.testing.assert_allclose(r.next_vector, s.next_state, atol=1e-12)
        x = r.next_vector
    assert QuadraticLyapunov(slow.fixed_point, settings.S)(x) < settings.goal_V


def test_policies_are_verified_like_chapter_4(library, walker):
    """A tabulation around the middle cycle (every solved row's decrease re-checked on the exact
    map), linear, quadratic and network policies fitted to it, one exact step from random states
    inside V <= 1: the shares with V below 0.1, 0.2 and 0.3 after it (printed)."""
    cyc = library.cycles[2]
    S2 = (1e4, 400.0, 1600.0)                    # semi-axes 0.01 rad, 0.05 rad/s, 0.025 rad/s
    problem = so.OCLFProblem(model=walker, S=S2, alpha=0.9, cost="effort")
    table = so.tabulate(problem, so.level_set_samples([cyc.limit_cycle], S2, levels=4, points=16), workers=1)
    ok = table.ok
    assert ok.mean() > 0.8
    ly = QuadraticLyapunov(cyc.fixed_point, np.diag(S2))
    b = walker.batch(table.states[ok], table.controls[ok])
    assert b.ok.all() and np.all(ly(b.next_state) <= 0.1 * ly(table.states[ok]) + 1e-9)
    policies = {k: so.fit_policy(table, k, **({"restarts": 1} if k == "network" else {})) for k in POLICY_KINDS}
    X = verification_states(policies["linear"].context, 200, seed=0)
    shares = {}
    for kind, policy in policies.items():
        v = so.verify(policy, X)
        r = walker.batch(X, policy.batch(X))
        np.testing.assert_array_equal(v.V_next, np.where(r.ok, ly(r.next_state), np.inf))
        shares[kind] = [v.share_below(t) for t in (0.1, 0.2, 0.3)]
        print(f"push-off walker, {kind}: V after one step below 0.1 / 0.2 / 0.3 for "
              f"{' / '.join(f'{s:.3f}' for s in shares[kind])} of {len(X)} states")
    assert shares["quadratic"][2] >= 0.8 and shares["linear"][2] >= 0.5
