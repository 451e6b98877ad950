"""The real-time planner's SQP (optim/planning/realtime.py: CasADi sqpmethod on eq 7.3, warm-started from
the previous plan): converged plans are KKT points of the converged planner's NLP, every plan has a
status, the N rule, the multiplier shift, bad settings."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

from stepmap.optim.planning.planner import Planner
from stepmap.optim.planning.run import run_mpc
from stepmap.optim.planning.planning_model import surrogate_model
from stepmap.optim.planning.realtime import RealTimePlanner, RealTimeSettings
from stepmap.optim.planning.terrain import TerrainCost, random_terrain
from stepmap.status import Status


@pytest.fixture(scope="module")
def planner(planning_fit, classifier):
    terrain = random_terrain(3, length=6.0, width=(0.35, 0.6), gap=(0.2, 0.45), start=(-1.0, 0.75))
    return Planner(surrogate_model(planning_fit.surrogate, classifier[0]), TerrainCost(terrain))


@pytest.fixture(scope="module")
def realtime_run(planner):
    return run_mpc(RealTimePlanner(planner), name="realtime")


def test_every_plan_has_a_status_and_accepted_real_time_plans_converged(realtime_run, planner):
    run = realtime_run
    assert run.ok, run.message
    assert run.footholds_on_stones
    clearance = planner.settings.clearance * planner.cost.margin
    realtime = 0
    for plan, step in zip(run.plans, run.steps):
        assert isinstance(plan.status, Status)
        assert plan.ok
        if plan.solver.startswith("realtime"):
            realtime += 1
            *failed, accepted = plan.candidates      # one per SQP run: three starts at N, two at N - 1, one at N + 1,
            assert accepted.ok and accepted.status is Status.SOLVED and accepted.message == "Solve_Succeeded"
            # each perhaps with its retry; then the search: up to four starts at each of N - 1, N + 1, N
            assert all(not c.ok for c in failed) and len(failed) <= (11 + 12 if plan.solver.endswith("(search)") else 11)
            assert abs(accepted.steps - plan.candidates[0].steps) <= 1
            # the executed foothold is the planned one, on a stone with the planner's clearance
            assert step.foothold == pytest.approx(plan.footholds[0], abs=1e-9)
            assert planner.cost.terrain.on_stone(step.foothold, clearance)
            assert np.all(planner.cost.terrain.on_stone(plan.footholds))
        else:
            assert "ipopt" in plan.solver
    assert realtime >= 1, [p.solver for p in run.plans]


def test_real_time_plans_are_kkt_points_of_the_converged_nlp(realtime_run, planner):
    """IPOPT started at an accepted real-time plan stays there: the same cost to 1e-7 (the
    real-time SQP converged to a KKT point of the same NLP, not merely stopped)."""
    checked = 0
    for plan in realtime_run.plans:
        if not plan.solver.startswith("realtime"):
            continue
        nlp = planner.nlp(plan.steps)
        w = nlp.pack(plan.controls, plan.states[1:], plan.positions[1:] - plan.positions[0])
        p = nlp.parameters(plan.states[0], plan.positions[0], plan.distance)
        assert nlp.feasible(w, p, tol=1e-6)
        warm = dataclasses.replace(planner.settings, ipopt={"mu_init": 1e-9, "bound_push": 1e-10, "bound_frac": 1e-10,
                                                           "warm_start_init_point": "yes"})
        ref = Planner(planner.model, planner.cost, warm).nlp(plan.steps).solve(w, p)
        assert ref.ok, ref.message
        assert float(nlp.info(ref.w, p)[0]) == pytest.approx(plan.cost, abs=1e-7)
        checked += 1
    assert checked >= 1


def test_step_count_keeps_n_and_drops_a_step_near_the_goal(realtime_run, planner):
    rt = RealTimePlanner(planner)
    horizon = planner.settings.horizon
    for warm in realtime_run.plans:
        lengths = np.diff(warm.positions)
        if warm.steps < 3 or warm.distance < horizon or np.all(lengths >= planner.bounds.progress_range[1] - 0.02):
            continue
        x1 = warm.positions[1]
        assert rt.step_count(warm, x1, horizon) == warm.steps                  # the horizon moved on: keep N
        assert rt.step_count(warm, x1, warm.positions[-1] - x1) == warm.steps - 1   # same end: one step fewer
        return
    pytest.skip("no full-horizon plan of three or more steps in the run")


def test_shift_multipliers_drops_the_first_step_and_repeats_the_last(planner):
    nlp3 = planner.nlp(3)
    n = 6 * 3 + len(nlp3.lbg)
    lam = np.arange(n, dtype=float)
    out = nlp3.shift_multipliers(lam, 3)
    assert out["lam_x0"].shape == (18,) and out["lam_g0"].shape == (len(nlp3.lbg),)
    np.testing.assert_array_equal(out["lam_x0"], np.r_[6:12, 12:18, 12:18])          # stages 2, 3, 3
    rows = nlp3.stage_rows
    np.testing.assert_array_equal(out["lam_g0"][:-1], 18 + np.r_[rows:2 * rows, 2 * rows:3 * rows, 2 * rows:3 * rows])
    assert out["lam_g0"][-1] == lam[-1]                                                # the terminal row's
    longer = planner.nlp(4).shift_multipliers(lam, 3)                                  # one step more
    np.testing.assert_array_equal(longer["lam_x0"], np.r_[6:12, 12:18, 12:18, 12:18])


def test_the_nlp_is_in_stage_order_for_structure_exploiting_qp_solvers(planner):
    """HPIPM's stage k is (x_k, u_k): the apex state and position before step k + 1 (none before
    the first) and that step's controls, so in the decision vector [u_1 z_1 X_1 u_2 ...] it is
    the entries [6k - 3, 6k + 3).  The constraint rows of stage k depend on stage k and, in the
    gap, on the next state only; the Hessian of the Lagrangian is block-diagonal by stage
    (PlanNLP's docstring)."""
    nlp = planner.nlp(3)
    stage_of = lambda c: (c + 3) // 6                                                  # noqa: E731
    rows = nlp.stage_rows
    J = ca.jacobian(nlp.g, nlp.w).sparsity()
    for r, c in zip(*J.get_triplet()):
        stage = min(r // rows, 3)                                                      # the terminal row: stage 3
        assert stage_of(c) == stage or (stage_of(c) == stage + 1 and r % rows < 3), (r, c)
    lam = (ca.SX if isinstance(nlp.w, ca.SX) else ca.MX).sym("lam", nlp.g.numel())
    H = ca.hessian(nlp.f + ca.dot(lam, nlp.g), nlp.w)[0].sparsity()
    assert all(stage_of(r) == stage_of(c) for r, c in zip(*H.get_triplet()))
    assert nlp.stages == {"N": 3, "nx": [0, 3, 3, 3], "nu": [3, 3, 3, 0], "ng": [rows - 3] * 3 + [1]}


def test_the_skipping_start_lands_on_the_foothold_after_the_next_and_keeps_the_rest(realtime_run, planner):
    """The start that skips the previous plan's next foothold: its first foot lands where the
    previous plan's step after the next did (when in reach), its later steps are the previous
    plan's from there (controls, apex states, positions), its last apex is the horizon's end."""
    rt, horizon = RealTimePlanner(planner), planner.settings.horizon
    warm = next((p for p in realtime_run.plans if p.steps >= 4), None)
    if warm is None:
        pytest.skip("no plan of four or more steps in the run")
    z1, x1 = warm.states[1], warm.positions[1]
    nlp = planner.nlp(warm.steps - 1)
    w = rt.shifted(nlp, warm, z1, x1, horizon, skip=2)
    U, Z, X = nlp.unpack(w)
    lo, hi = planner.reach(z1, x1)
    target = warm.footholds[2]
    assert planner.foothold(x1, z1, U[0]) == pytest.approx(min(max(target, lo), hi), abs=1e-9)
    kept = warm.steps - 2                                 # the previous plan's steps 3..N
    np.testing.assert_array_equal(U[0, 1:], warm.controls[2, 1:])          # the forces of the step it replaces
    np.testing.assert_array_equal(U[1:kept], warm.controls[3:])
    np.testing.assert_array_equal(Z[:kept], warm.states[3:])
    np.testing.assert_allclose(X[:kept - 1], warm.positions[3:-1] - x1, atol=1e-12)
    assert X[-1] == pytest.approx(horizon)
    assert np.array_equal(rt.shifted(nlp, warm, z1, x1, horizon, skip=1), rt.shifted(nlp, warm, z1, x1, horizon))


def test_neighbours_first_tries_n_plus_or_minus_one_after_a_run_off_the_stones(realtime_run, planner):
    """RealTimeSettings.neighbours_first (on by default only for an MX model, the exact map): on
    the run's in-flight problems, a first run at N that converges off the stones is followed by
    a run at N - 1 or N + 1, not by N's next start, and the attempt's plan is still SOLVED only
    from a converged run on the stones."""
    from stepmap.optim.planning.realtime import OFF_STONES
    from stepmap.tools.experiments.stepping_stones import planning_problems
    assert not RealTimePlanner(planner).neighbours_first                # the surrogate's NLP is SX
    rt = RealTimePlanner(planner, RealTimeSettings(neighbours_first=True))
    moved = 0
    for z, x, d, prev in planning_problems(realtime_run):
        if d <= planner.bounds.progress_range[0]:
            continue
        plan = rt.attempt(z, x, d, prev)
        first, *rest = plan.candidates
        if first.message == OFF_STONES and rest and {first.steps - 1, first.steps + 1} & set(planner.step_counts(d)):
            moved += 1
            assert abs(rest[0].steps - first.steps) == 1, [(c.steps, c.message) for c in plan.candidates]
        assert plan.ok == plan.candidates[-1].ok
    assert moved >= 1


def test_the_search_tries_n_minus_one_n_plus_one_then_n_with_the_sqp_as_the_inner_solver(realtime_run, planner):
    """RealTimePlanner.search on an in-flight problem of the run: the converged planner's starts
    with the SQP (not IPOPT) at N - 1, N + 1, N in turn, stopping at the first N that converges;
    the plan is feasible with its footholds on the stones, and the best converged run at its N."""
    rt, cfg = RealTimePlanner(planner), planner.settings
    assert rt.settings.search                                   # on by default
    step, warm = realtime_run.steps[2], realtime_run.plans[1]
    d = min(cfg.horizon, planner.cost.terrain.goal - step.x)
    assert d > planner.bounds.progress_range[0]
    plan = rt.search(step.state, step.x, d, warm)
    assert plan.ok and plan.solver == f"{rt.name} (search)"
    N, allowed = rt.step_count(warm, step.x, d), planner.step_counts(d)
    order = [n for n in (N - 1, N + 1, N) if n in allowed]
    tried = list(dict.fromkeys(c.steps for c in plan.candidates))
    assert tried == order[:order.index(plan.steps) + 1]
    assert all(not c.ok for c in plan.candidates if c.steps != plan.steps)
    nlp = planner.nlp(plan.steps)
    w, p = nlp.pack(plan.controls, plan.states[1:], plan.positions[1:] - step.x), nlp.parameters(step.state, step.x, d)
    assert nlp.feasible(w, p, tol=rt.settings.tol) and planner.on_stones(nlp, w, p)
    converged = [c for c in plan.candidates if c.ok]
    assert plan.cost == pytest.approx(min(c.cost for c in converged), abs=1e-12)
    assert any(c.iterations > 0 for c in converged)


def test_the_first_foothold_retry_holds_the_foot_on_the_nearest_stone_in_reach(planner):
    """From an apex where the shortest reach (theta at its lower bound) puts the foot at a
    stone's edge, the bounds on theta hold the foot on the next stone's flat part (the stone
    shrunk by the cost's margin), both bounds within reach and mapping onto that part; a theta
    whose foot is on a flat part already needs none."""
    terrain, m = planner.cost.terrain, planner.cost.margin
    th, z = (planner.bounds.controls[0][0], planner.bounds.controls[1][0]), np.array([0.9, 1.05])
    u = lambda theta: np.array([theta, 1.0, 1.0])                                  # noqa: E731
    stone, after = terrain.stones[1], terrain.stones[2]
    x0 = stone.end - 0.01 - planner.foothold(0.0, z, u(th[0]))              # shortest reach: 0.01 before the edge
    lo, hi = planner.first_foothold_bounds(x0, z, u(th[0]))
    assert th[0] <= lo < hi <= th[1]
    feet = [planner.foothold(x0, z, u(t)) for t in (lo, hi)]
    reach = planner.foothold(x0, z, u(th[1]))
    assert feet[0] == pytest.approx(after.start + m, abs=1e-9)
    assert feet[1] == pytest.approx(min(after.end - m, reach), abs=1e-9)
    assert np.all(terrain.on_stone(np.linspace(*feet, 7), m - 1e-9))
    inside = planner.placement_for_foothold(x0, z, (after.start + after.end) / 2)
    assert planner.first_foothold_bounds(x0, z, u(inside)) is None


def test_the_retry_bounds_theta_and_starts_inside_the_bounds(planner):
    """The retry from a failed run that left the first foot at a stone's edge: theta's bounds
    (scaled like the decision vector) are the first-foothold bounds, the start's theta lies
    within them, the failed run's multipliers warm-start it; no retry when that foot is on a
    stone's flat part already, or when the run ended in NaN."""
    terrain, z = planner.cost.terrain, np.array([0.9, 1.05])
    th = (planner.bounds.controls[0][0], planner.bounds.controls[1][0])
    x0 = terrain.stones[1].end - 0.01 - planner.foothold(0.0, z, [th[0], 1.0, 1.0])
    nlp, rt = planner.nlp(2), RealTimePlanner(planner, RealTimeSettings(first_foothold_retry=True))
    w = nlp.pack(np.array([[th[0], 1.0, 1.0], [0.3, 1.0, 1.0]]), np.array([[0.9, 1.05], [0.9, 1.05]]), [0.8, 1.6])
    bounds = dict(lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lbg, ubg=nlp.ubg)
    multipliers = np.arange(len(w) + len(nlp.lbg), dtype=float)
    start, out = rt._first_foothold_retry(nlp, w, z, x0, bounds, multipliers)
    lo, hi = planner.first_foothold_bounds(x0, z, [th[0], 1.0, 1.0])
    scale = nlp.scale[0]
    assert (out["lbx"][0], out["ubx"][0]) == pytest.approx((lo / scale, hi / scale))
    np.testing.assert_array_equal(out["lbx"][1:], nlp.lbx[1:])
    assert out["lbx"][0] <= start[0] <= out["ubx"][0]
    np.testing.assert_array_equal(start[1:], w[1:])
    np.testing.assert_array_equal(np.r_[out["lam_x0"], out["lam_g0"]], multipliers)
    inside = w.copy()
    inside[0] = planner.placement_for_foothold(x0, z, (terrain.stones[2].start + terrain.stones[2].end) / 2) / scale
    assert rt._first_foothold_retry(nlp, inside, z, x0, bounds, multipliers) is None
    assert rt._first_foothold_retry(nlp, np.full_like(w, np.nan), z, x0, bounds, None) is None


def test_bad_settings_are_value_errors():
    with pytest.raises(ValueError, match="qpsol"):
        RealTimeSettings(qpsol="snopt")
    with pytest.raises(ValueError, match="max_iterations"):
        RealTimeSettings(max_iterations=0)
    with pytest.raises(ValueError, match="convexify"):
        RealTimeSettings(convexify="flip")
    with pytest.raises(ValueError, match="hessian"):
        RealTimeSettings(hessian="gauss")
    with pytest.raises(ValueError, match="tol_dual"):
        RealTimeSettings(tol_dual=-1.0)
    with pytest.raises(ValueError, match="convexify_margin"):
        RealTimeSettings(convexify_margin=0.0)
    with pytest.raises(ValueError, match="line_search_factor"):
        RealTimeSettings(line_search_factor=1.0)
    with pytest.raises(ValueError, match="hessian_reuse"):
        RealTimeSettings(hessian_reuse=-1e-3)


def test_a_bounded_attempt_that_does_not_converge_is_not_a_plan(realtime_run, planner):
    """One SQP iteration from the shifted previous plan: the attempt says MAX_ITERATIONS (or
    another failure), never SOLVED unless it is a feasible plan on the stones; plan() then returns
    the converged planner's plan, its candidates starting with the failed attempt."""
    rt = RealTimePlanner(planner, RealTimeSettings(max_iterations=1))
    warm, step = realtime_run.plans[0], realtime_run.steps[0]
    x1, z1 = step.x + step.step_length, step.next_state
    d = min(planner.settings.horizon, planner.cost.terrain.goal - x1)
    attempt = rt.attempt(z1, x1, d, warm)
    c = attempt.candidates[0]
    assert isinstance(c.status, Status) and c.iterations <= 1
    nlp = planner.nlp(attempt.steps)
    w = nlp.pack(attempt.controls, attempt.states[1:], attempt.positions[1:] - x1)
    p = nlp.parameters(z1, x1, d)
    if attempt.ok:
        assert nlp.feasible(w, p, tol=1e-6) and planner.on_stones(nlp, w, p)
    else:
        assert c.cost == np.inf and not c.ok
        plan = rt.plan(z1, x1, d, warm=warm)
        assert plan.ok and plan.solver == "ipopt (fallback)"
        assert plan.candidates[0].status is c.status and plan.seconds >= attempt.seconds


def test_a_prepared_plan_is_corrected_at_the_apex_the_step_reached(planner):
    """RealTimePlanner.prepare plans for the apex the accepted plan predicts (its second apex);
    correct starts the SQP from that plan as it is: at the predicted apex itself the prepared plan
    is already a KKT point (no iteration, the same plan), and at the apex the exact map reached
    (the surrogate's prediction is off by its error) it converges to a plan from that apex."""
    from stepmap.optim.core.step_map import step_map
    from stepmap.optim.planning.run import execute_step

    rt = RealTimePlanner(planner)
    assert rt.prepares and not RealTimePlanner(planner, RealTimeSettings(prepare=False)).prepares
    first = rt.plan([1.0, 1.1], 0.0)
    assert first.ok and first.steps > 1
    d = min(planner.settings.horizon, planner.cost.terrain.goal - first.positions[1])
    prepared = rt.prepare(first, d)
    assert prepared.ok and np.allclose(prepared.states[0], first.states[1]) and prepared.positions[0] == first.positions[1]
    same = rt.correct(first.states[1], float(first.positions[1]), d, prepared)
    assert same.ok and same.candidates[0].iterations == 0 and same.solver.endswith("(prepared)")
    np.testing.assert_allclose(same.footholds, prepared.footholds, atol=1e-9)
    assert same.cost == pytest.approx(prepared.cost, abs=1e-12)
    step = execute_step(step_map("hopper_nondim"), planner.cost, first.states[0], 0.0, first.controls[0])
    assert step.ok and np.max(np.abs(step.next_state - first.states[1])) > 1e-6     # the surrogate's error
    x1 = step.x + step.step_length
    reached = rt.plan(step.next_state, x1, min(planner.settings.horizon, planner.cost.terrain.goal - x1),
                      warm=first, prepared=prepared)
    assert reached.ok and reached.preparation == prepared.seconds
    np.testing.assert_array_equal(reached.states[0], step.next_state)
    exact = rt.prepare(first, d, section=(step.next_state, x1))        # the apex the exact map predicts: it is the plan
    assert exact.ok and np.array_equal(exact.states[0], step.next_state)
    at_once = rt.correct(step.next_state, x1, exact.distance, exact)
    assert at_once.ok and at_once.candidates[0].iterations == 0
    assert planner.on_stones(planner.nlp(reached.steps), planner.nlp(reached.steps).pack(
        reached.controls, reached.states[1:], reached.positions[1:] - x1),
        planner.nlp(reached.steps).parameters(step.next_state, x1, reached.distance))
    assert rt.prepare(dataclasses.replace(first, status=Status.FAILED), d) is None


def test_a_prepared_run_reports_the_preparation_apart_from_the_plan_time(planner):
    """run_mpc with a planner that prepares: every in-flight plan was prepared during the step
    before its apex (its ``preparation``), from the apex the exact map predicts, so that with the
    apex measured exactly each is the prepared plan checked (no SQP iteration) and the run is
    the one planned after each apex; the run's summary reports the preparation apart."""
    run = run_mpc(RealTimePlanner(planner), name="prepared")
    assert run.ok
    inflight = run.plans[run.initial_plans:]
    assert all(p.preparation > 0 for p in inflight) and run.plans[0].preparation == 0
    assert all(p.solver.endswith("(prepared)") and p.candidates[0].iterations == 0 for p in inflight)
    summary = run.as_json()
    assert summary["preparation_seconds"]["prepared"] == len(inflight)
    assert summary["preparation_seconds"]["max"] == pytest.approx(max(p.preparation for p in inflight))
    assert 0 < summary["step_duration_seconds"]["min"] <= summary["step_duration_seconds"]["max"]
    after = run_mpc(RealTimePlanner(planner, RealTimeSettings(prepare=False)), name="unprepared")
    assert after.as_json()["preparation_seconds"] == {"prepared": 0}
    np.testing.assert_allclose([s.foothold for s in run.steps], [s.foothold for s in after.steps], atol=1e-6)


def test_a_preparation_that_runs_past_the_apex_delays_the_plan(planner):
    """One planner: a preparation that does not finish within the step (its duration less the
    time the plan before took after its apex) delays the plan at that apex by the overrun, so
    that a plan's ``seconds`` stay the time from the apex to the plan."""
    class Slow(RealTimePlanner):
        def prepare(self, plan, distance, steps=None, min_step=None, section=None):
            prepared = super().prepare(plan, distance, steps, min_step, section)
            return None if prepared is None else dataclasses.replace(prepared, seconds=prepared.seconds + 5.0)

    run = run_mpc(Slow(planner), name="slow preparation")
    unit = planner.problem.time_unit
    for i in range(run.initial_plans, len(run.plans)):
        plan, before = run.plans[i], run.plans[i - 1]
        budget = run.steps[i - 1].duration * unit - (before.seconds if i > run.initial_plans else 0.0)
        assert plan.preparation > 5.0 and budget < 1.0
        assert plan.seconds >= plan.preparation - budget - 1e-9
    assert run.as_json()["preparation_seconds"]["within_step"] == 0
