"""The real-time planner's SQP (optim/planning/realtime.py: CasADi sqpmethod on eq 7.3, warm-started from
the previous plan): converged plans are KKT points of the converged planner's NLP, every plan has a
status, the N rule, the multiplier shift, bad settings."""

import dataclasses

import casadi as ca
import numpy as np
import pytest

from stepmap.optim.planning.mpc import Planner, run_mpc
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
            first = plan.candidates[0]
            assert first.ok and first.status is Status.SOLVED and first.message == "Solve_Succeeded"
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
        p = np.array([plan.states[0, 0], plan.states[0, 1], plan.positions[0], plan.distance])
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
        if warm.steps < 3 or warm.distance < horizon or np.all(lengths >= planner.settings.step_length[1] - 0.02):
            continue
        x1 = warm.positions[1]
        assert rt.step_count(warm, x1, horizon) == warm.steps                  # the horizon moved on: keep N
        assert rt.step_count(warm, x1, warm.positions[-1] - x1) == warm.steps - 1   # same end: one step fewer
        return
    pytest.skip("no full-horizon plan of three or more steps in the run")


def test_shift_multipliers_drops_the_first_step_and_repeats_the_last(planner):
    nlp3 = planner.nlp(3)
    n = 6 * 3 + int(ca.DM(nlp3.lbg).numel())
    lam = np.arange(n, dtype=float)
    out = nlp3.shift_multipliers(lam, 3)
    assert out["lam_x0"].shape == (18,) and out["lam_g0"].shape == (len(nlp3.lbg),)
    np.testing.assert_array_equal(out["lam_x0"][:9], [3, 4, 5, 6, 7, 8, 6, 7, 8])      # controls of steps 2, 3, 3
    np.testing.assert_array_equal(out["lam_x0"][9:15], [11, 12, 13, 14, 13, 14])      # apex states
    terminal = 18 + 6 + 3                                                              # after dynamics, positions
    assert out["lam_g0"][9] == lam[terminal]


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
    p = np.array([z1[0], z1[1], x1, d])
    if attempt.ok:
        assert nlp.feasible(w, p, tol=1e-6) and planner.on_stones(nlp, w, p)
    else:
        assert c.cost == np.inf and not c.ok
        plan = rt.plan(z1, x1, d, warm=warm)
        assert plan.ok and plan.solver == "ipopt (fallback)"
        assert plan.candidates[0].status is c.status and plan.seconds >= attempt.seconds
