"""The exact step as a planning model with compiled derivatives (optim/planning/planning_model.py,
``CompiledStep``) and the Hessian of the plan NLP's Lagrangian assembled from them
(``PlanNLP.hessian``), against CasADi's AD of the step map's MX graph (``compiled=False``)."""

import casadi as ca
import numpy as np
import pytest

from stepmap.optim.core.step_map import step_map
from stepmap.optim.planning.planner import Planner, PlannerSettings
from stepmap.optim.planning.planning_model import CompiledStep, exact_model
from stepmap.optim.planning.problem import PlanningProblem
from stepmap.optim.planning.run import execute_step
from stepmap.optim.planning.realtime import RealTimePlanner, RealTimeSettings
from stepmap.optim.planning.terrain import TerrainCost, random_terrain

F = step_map("hopper_nondim")
PROBLEM = PlanningProblem.of(F)
P = F.model.parameter_vector(eps=1e-3)
pytestmark = pytest.mark.skipif(not CompiledStep.available(F), reason="the step map is not compiled (no C compiler)")

#: apex states and controls inside the planner's box (7.4.2.1), all successful steps
POINTS = [np.array(v) for v in ([1.0, 1.1, 0.3, 1.0, 1.0], [1.6, 1.3, 0.5, 3.0, 0.5], [0.7, 1.05, 0.2, 0.2, 2.0])]


@pytest.fixture(scope="module")
def reference():
    """y(v), dy/dv and d2y_k/dv2 of (z_next, energy, step_length, t_rise) by AD of the MX graph."""
    v = ca.MX.sym("v", 5)
    xn, _, y = F.function(v[:2], v[2:], ca.DM(F.model.parameter_vector(eps=1e-3)))[:3]
    out = ca.vertcat(xn, *[y[F.model.output_names.index(n)] for n in PROBLEM.outputs])
    return ca.Function("ref", [v], [out, ca.jacobian(out, v)] + [ca.hessian(out[k], v)[0] for k in range(5)])


@pytest.fixture(scope="module")
def compiled():
    return CompiledStep(F, PROBLEM, P)


@pytest.mark.parametrize("v", POINTS, ids=range(len(POINTS)))
def test_compiled_values_and_jacobian_are_the_step_maps_ad(compiled, reference, v):
    ref = [np.asarray(a, dtype=float) for a in reference(v)]
    np.testing.assert_allclose(compiled.values(v), ref[0].ravel(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(compiled.jacobian(v), ref[1], rtol=0, atol=1e-10)
    for c in [*np.eye(5), np.array([0.7, -1.3, 0.4, 2.0, -0.5])]:     # each output alone, then a weighted sum
        W = compiled.output_hessian(v, c, reuse=0)
        expected = sum(ck * ref[2 + k] for k, ck in enumerate(c))
        # forward differences of the AD adjoint: error ~ step * third derivative
        np.testing.assert_allclose(W, expected, rtol=0, atol=1e-4 * max(1.0, np.abs(expected).max()))
        np.testing.assert_array_equal(W, W.T)


@pytest.mark.parametrize("v", POINTS, ids=range(len(POINTS)))
def test_the_compiled_adjoint_is_the_transposed_jacobian_times_the_weights(v):
    """StepMap.adjoint_function (one reverse sweep) against the forward-mode Jacobian."""
    p = F.model.parameter_vector(eps=1e-3)
    rng = np.random.default_rng(1)
    cx, cy = rng.normal(size=F.model.nx), rng.normal(size=len(F.model.output_names))
    dx, du, fail = (np.asarray(a, dtype=float).ravel() for a in F.adjoint_function(v[:2], v[2:], p, cx, cy))
    dxx, dxu, dyx, dyu, *_ = (np.asarray(a, dtype=float) for a in F.jacobian_function(v[:2], v[2:], p))
    assert fail[0] == 0
    np.testing.assert_allclose(dx, dxx.T @ cx + dyx.T @ cy, rtol=0, atol=1e-10)
    np.testing.assert_allclose(du, dxu.T @ cx + dyu.T @ cy, rtol=0, atol=1e-10)
    # StepMap.adjoint_batch: the same adjoint at nx + nu points (columns) in one call
    V = v[:, None] + rng.normal(scale=1e-2, size=(5, 5))
    bx, bu, bfail = F.adjoint_batch(V[:2], V[2:], p, cx, cy)
    for k in range(5):
        one = [np.asarray(a, dtype=float).ravel() for a in F.adjoint_function(V[:2, k], V[2:, k], p, cx, cy)]
        np.testing.assert_array_equal(np.concatenate([bx[:, k], bu[:, k], np.ravel(bfail)[k:k + 1]]), np.concatenate(one))


def test_the_steps_taken_at_once_are_the_steps_one_by_one(compiled):
    """CompiledStep.batch(N): the values column by column, and a block-diagonal Jacobian whose
    blocks (computed in parallel threads) are the single steps' Jacobians."""
    V = ca.MX.sym("V", 5, len(POINTS))
    Y = compiled.batch(len(POINTS))(V)
    f = ca.Function("f", [V], [Y, ca.jacobian(ca.vec(Y), ca.vec(V))])
    y, J = (np.asarray(a, dtype=float) for a in f(np.column_stack(POINTS)))
    for i, v in enumerate(POINTS):
        np.testing.assert_array_equal(y[:, i], compiled.values(v))
        np.testing.assert_array_equal(J[5 * i:5 * i + 5, 5 * i:5 * i + 5], compiled.jacobian(v))
        J[5 * i:5 * i + 5, 5 * i:5 * i + 5] = 0
    assert not np.any(J)                                  # nothing off the diagonal blocks


@pytest.mark.parametrize("v", POINTS, ids=range(len(POINTS)))
def test_the_difference_stencil_agrees_with_ad_of_the_mx_graph(reference, v):
    """derivatives="differences": the Jacobian and second derivatives from one stencil of the
    compiled values, against CasADi's AD of the MX graph (central first differences: truncation
    ~h^2 and round-off; second differences: ~h times the third derivative)."""
    fd = CompiledStep(F, PROBLEM, P, derivatives="differences")
    ref = [np.asarray(a, dtype=float) for a in reference(v)]
    J, H = fd.differences(v)
    np.testing.assert_allclose(J, ref[1], rtol=0, atol=1e-7 * max(1.0, np.abs(ref[1]).max()))
    np.testing.assert_array_equal(fd.jacobian(v), J)
    for k in range(5):
        np.testing.assert_allclose(H[k], ref[2 + k], rtol=0, atol=2e-3 * max(1.0, np.abs(ref[2 + k]).max()))
        np.testing.assert_array_equal(H[k], H[k].T)
    c = np.array([0.7, -1.3, 0.4, 2.0, -0.5])
    np.testing.assert_allclose(fd.output_hessian(v, c), np.tensordot(c, H, axes=1), rtol=0, atol=1e-12)
    bad = np.array([1.0, 1.1, 1.4, 1.0, 1.0])            # a flat leg: the body reaches the ground
    assert np.all(np.isnan(fd.jacobian(bad))) and np.all(np.isnan(fd.output_hessian(bad, np.ones(5))))


def test_a_failed_step_has_nan_values_and_derivatives(compiled):
    v = np.array([1.0, 1.1, 1.4, 1.0, 1.0])             # a flat leg: the body reaches the ground
    r = F(v[:2], v[2:], F.model.parameter_vector(eps=1e-3))
    assert r.failure.name == "BELOW_GROUND"
    assert np.all(np.isnan(compiled.values(v))) and np.all(np.isnan(compiled.jacobian(v)))
    assert np.all(np.isnan(compiled.output_hessian(v, np.ones(5))))


@pytest.fixture(scope="module")
def nlps(classifier):
    cost = TerrainCost(random_terrain(3, length=6.0, width=(0.35, 0.6), gap=(0.2, 0.45), start=(-1.0, 0.75)))
    fast = Planner(exact_model("hopper_nondim", classifier=classifier[0]), cost).nlp(2)
    slow = Planner(exact_model("hopper_nondim", classifier=classifier[0], compiled=False), cost).nlp(2)
    return fast, slow


def test_the_assembled_hessian_of_the_lagrangian_is_the_ad_hessian(nlps):
    """Same f, g and Jacobian as the MX graph's, and the Hessian of lam_f f + lam_g' g assembled
    from the steps' second derivatives equal to CasADi's AD Hessian to the forward-difference
    error (random multipliers: every block of the assembly counts)."""
    fast, slow = nlps
    assert slow.hessian() is None and fast.hessian() is not None
    p = fast.parameters([1.0, 1.1], 0.0, 2.0)
    w = fast.pack(np.array([[0.3, 1.0, 1.0], [0.35, 1.5, 1.2]]), np.array([[1.0, 1.15], [1.05, 1.2]]), [1.0, 2.0])
    lam_f, lam_g = 0.7, np.random.default_rng(0).normal(size=len(fast.lbg))
    terms = lambda nlp: ca.Function("t", [nlp.w, nlp.p], [nlp.f, nlp.g, ca.jacobian(nlp.g, nlp.w),   # noqa: E731
                                                          ca.gradient(nlp.f, nlp.w)])
    for a, b in zip(terms(fast)(w, p), terms(slow)(w, p)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-10)
    lf, lg = ca.MX.sym("lf"), ca.MX.sym("lg", slow.g.numel())
    ad = ca.Function("h", [slow.w, slow.p, lf, lg], [ca.hessian(lf * slow.f + ca.dot(lg, slow.g), slow.w)[0]])
    H_ad = np.asarray(ad(w, p, lam_f, lam_g), dtype=float)
    H = np.asarray(fast.hessian()(w, p, lam_f, lam_g), dtype=float)
    np.testing.assert_allclose(H, H_ad, rtol=0, atol=1e-4 * np.abs(H_ad).max())
    np.testing.assert_array_equal(np.asarray(fast.hessian(triangular=True)(w, p, lam_f, lam_g)), np.triu(H))


def test_a_real_time_exact_map_plan_is_a_kkt_point_of_the_ad_nlp(nlps, classifier):
    """Plan two steps, execute the first with the exact map, plan the remaining step in real
    time (the assembled Hessian); IPOPT on the MX graph's NLP (AD Hessian) started at that plan
    stays there: the same KKT point, reached by two routes to the derivatives."""
    fast, slow = nlps
    planner = Planner(exact_model("hopper_nondim", classifier=classifier[0]), fast.cost)
    z0, x0, d = np.array([1.0, 1.1]), 0.0, 2.0
    first = planner.plan(z0, x0, d, steps=[2])
    assert first.ok, first.status
    step = execute_step(F, fast.cost, z0, x0, first.controls[0])
    z1, x1 = step.next_state, x0 + step.step_length
    rest = first.positions[-1] - x1
    plan = RealTimePlanner(planner).attempt(z1, x1, rest, first, steps=[1])
    assert plan.ok, plan.candidates
    warm = PlannerSettings(ipopt={"mu_init": 1e-9, "bound_push": 1e-10, "bound_frac": 1e-10,
                                  "warm_start_init_point": "yes"})
    nlp = Planner(exact_model("hopper_nondim", classifier=classifier[0], compiled=False), fast.cost, warm).nlp(1)
    w, p = nlp.pack(plan.controls, plan.states[1:], plan.positions[1:] - x1), nlp.parameters(z1, x1, rest)
    assert nlp.feasible(w, p, tol=1e-6)
    ref = nlp.solve(w, p)
    assert ref.ok, ref.message
    assert float(nlp.info(ref.w, p)[0]) == pytest.approx(plan.cost, abs=1e-7)


def test_output_hessians_are_reused_only_near_where_they_were_computed():
    """Within the radius in the step's inputs and in its weights (relative to max(1, |c|)) the
    lagged one, the nearest; outside it computed again."""
    step = CompiledStep(F, PROBLEM, P, reuse=1e-3)
    v, c = POINTS[0], np.array([0.5, -1.0, 2.0, 0.3, 0.1])
    W = step.output_hessian(v, c)
    assert np.array_equal(step.output_hessian(v + 5e-4, c), W)              # within the reuse radius: lagged
    assert np.array_equal(step.output_hessian(v, c * 1.0004), W)            # weights within 1e-3 of max |c| = 2
    assert not np.array_equal(step.output_hessian(v, c + np.array([0, 0, 0, 3e-3, 0])), W)   # weights moved
    moved = step.output_hessian(v + np.array([0, 0, 5e-3, 0, 0]), c)        # inputs moved: differentiated again
    assert not np.array_equal(moved, W)
    assert np.array_equal(step.output_hessian(v + np.array([0, 0, 5e-3, 0, 0]), c, reuse=1e-2), moved)
    assert np.array_equal(step.output_hessian(v + np.array([0, 0, 4e-3, 0, 0]), c, reuse=1e-2), moved)  # the nearest
    fresh = CompiledStep(F, PROBLEM, P, reuse=1e-3).output_hessian(v + 5e-4, c)
    np.testing.assert_allclose(W, fresh, atol=1e-2 * np.abs(W).max())      # the lag's error: small, not zero


def test_the_steps_second_derivatives_at_once_are_those_one_by_one():
    """``output_hessians`` of several steps (computed in threads, the memo searched for all at
    once) equals ``output_hessian`` of each, and a step found in the memo is the one stored
    there, whatever its column."""
    V = np.column_stack(POINTS)
    C = np.column_stack([[0.5, -1.0, 2.0, 0.3, 0.1], [1.0, 0.2, -0.5, 0.0, 1.5], [-0.3, 0.7, 1.0, 2.0, 0.0]])
    alone = [CompiledStep(F, PROBLEM, P, reuse=0).output_hessian(v, c) for v, c in zip(V.T, C.T)]
    step = CompiledStep(F, PROBLEM, P, reuse=1e-3)
    together = step.output_hessians(V, C)
    for W, ref in zip(together, alone):
        np.testing.assert_array_equal(W, ref)
    again = step.output_hessians(V[:, ::-1] + 1e-4, C[:, ::-1])          # all within the radius, reversed
    np.testing.assert_array_equal(again, together[::-1])
    moved = V.copy()
    moved[2, 1] += 1e-2                                                   # the second step moved: computed again
    mixed = step.output_hessians(moved, C)
    np.testing.assert_array_equal(mixed[[0, 2]], together[[0, 2]])
    assert not np.array_equal(mixed[1], together[1])
    np.testing.assert_array_equal(mixed[1], CompiledStep(F, PROBLEM, P, reuse=0).output_hessian(moved[:, 1], C[:, 1]))


def test_asking_to_compile_an_nlp_with_the_compiled_step_falls_back_to_the_interpreted_solver(nlps, classifier):
    """The exact model's NLP calls Python callbacks, which CasADi cannot serialise or generate C
    for: ``compiled=True`` gives the interpreted solver (with a warning), which still plans."""
    fast, _ = nlps
    planner = Planner(exact_model("hopper_nondim", classifier=classifier[0]), fast.cost)
    forced = RealTimePlanner(planner, RealTimeSettings(compiled=True))
    assert forced.compiled and not RealTimePlanner(planner).compiled
    solver = forced.solver(1)
    nlp = planner.nlp(1)
    z0 = np.array([1.0, 1.1])
    w0 = planner._default_guess(nlp, z0, 1.0)
    sol = solver(x0=w0, p=nlp.parameters(z0, 0.0, 1.0), lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
    assert np.all(np.isfinite(np.asarray(sol["x"])))


def test_the_model_keeps_its_callback_alive():
    """The step calls back into a Python object that CasADi does not own: a model made from it
    with another ``output_hessians`` (the callback's only other reference) still steps."""
    import dataclasses
    import gc

    model = dataclasses.replace(exact_model("hopper_nondim"), output_hessians=None)
    gc.collect()
    s = model(POINTS[0][:2], POINTS[0][2:])
    r = F(POINTS[0][:2], POINTS[0][2:], F.model.parameter_vector(eps=1e-3))
    np.testing.assert_allclose(s.z_next, list(r.next_state.values()), rtol=1e-12)
    assert s.progress == pytest.approx(r.outputs["step_length"], rel=1e-12)


def test_on_the_exact_map_a_prepared_plan_is_the_plan_at_the_apex_reached(classifier):
    """The real-time planner prepares each plan during the step before its apex, from the apex
    the exact map predicts; with the apex measured exactly, the correction of the prepared plan
    converges at once: no SQP iteration, and no other start is tried."""
    from stepmap.optim.planning.run import run_mpc

    cost = TerrainCost(random_terrain(3, length=6.0, width=(0.35, 0.6), gap=(0.2, 0.45), start=(-1.0, 0.75)))
    rt = RealTimePlanner(Planner(exact_model("hopper_nondim", classifier=classifier[0]), cost))
    assert rt.prepares
    run = run_mpc(rt, name="exact prepared")
    assert run.ok and run.footholds_on_stones
    for plan in run.plans[run.initial_plans:]:
        assert plan.ok and plan.solver.endswith("(prepared)") and plan.preparation > 0, plan.candidates
        assert len(plan.candidates) == 1 and plan.candidates[0].iterations == 0, plan.candidates
