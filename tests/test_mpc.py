"""Step-level NMPC on stepping stones (thesis 7.3.4, eq 7.3; 7.4.3): footholds, runs, bad input."""

import json
import math

import numpy as np
import pytest

from stepmap.optim.planning.planner import Planner, PlannerSettings
from stepmap.optim.planning.planning_model import exact_model, surrogate_model
from stepmap.optim.planning.problem import PlanningProblem
from stepmap.optim.planning.run import execute_step, run_baseline, run_mpc
from stepmap.optim.core.step_map import step_map
from stepmap.optim.planning.terrain import TerrainCost, random_terrain, stones
from stepmap.failures import Failure
from stepmap.status import Status


def short_terrain(seed=3, length=2.8):
    return random_terrain(seed, length=length, width=(0.35, 0.6), gap=(0.2, 0.45), start=(-1.0, 0.75))


@pytest.fixture(scope="module")
def surrogate_planning_model(planning_fit, classifier):
    return surrogate_model(planning_fit.surrogate, classifier[0])


def test_foothold_is_ahead_of_the_body_at_touchdown():
    """The foot lands at x_touchdown + sin(theta): x_touchdown = x + xdot t_fall with the exact
    map's own apex-to-touchdown time (ch. 7 flight, eq 7.4)."""
    F = step_map("hopper_nondim")
    problem = PlanningProblem.of(F)
    assert problem.foothold_known                   # a closed form of the apex and theta
    for z, th in (((1.0, 1.1), 0.3), ((1.5, 1.3), 0.25), ((0.8, 1.2), 0.4)):
        r = F(np.array(z), np.array([th, 1.0, 1.0]))
        assert r.ok
        xc = 2.0 + problem.foothold(z, [th, 1.0, 1.0])
        assert xc == pytest.approx(2.0 + z[0] * r.outputs["t_fall"] + math.sin(th), abs=1e-12)
        assert xc > 2.0 + z[0] * r.outputs["t_fall"]


def test_step_counts_and_bad_horizon(surrogate_planning_model):
    P = Planner(surrogate_planning_model, TerrainCost(short_terrain()))
    assert P.step_counts(4.0) == [3, 4, 5, 6, 7]                  # 4 / 2 and 4 / 0.5 exactly are left out
    with pytest.raises(ValueError, match="shorter than one step"):
        P.step_counts(0.4)
    with pytest.raises(ValueError, match="shorter than one step"):
        P.plan((1.0, 1.1), 0.0, distance=0.3)
    with pytest.raises(ValueError, match="shorter than one step"):
        run_mpc(Planner(surrogate_planning_model, TerrainCost(short_terrain()), PlannerSettings(horizon=0.3)))
    with pytest.raises(ValueError, match="horizon"):
        PlannerSettings(horizon=-1.0)
    with pytest.raises(ValueError, match="solver"):
        PlannerSettings(solver="snopt")
    with pytest.raises(ValueError, match="^PlannerSettings.ipopt bound_psh: IPOPT has no such option$"):
        PlannerSettings(ipopt={"mu_init": 1e-5, "bound_psh": 1e-8})


def test_no_reachable_stone_is_an_error(surrogate_planning_model):
    far = stones([[-1.0, 0.2], [3.0, 6.0]], 5.0, "a gap nobody can cross")
    P = Planner(surrogate_planning_model, TerrainCost(far))
    lo, hi = P.reach((1.0, 1.1), 0.0)
    assert 0.2 < lo < hi < 3.0
    with pytest.raises(ValueError, match="no stone within reach"):
        P.plan((1.0, 1.1), 0.0)
    with pytest.raises(ValueError, match="no stone within reach"):
        run_mpc(P)


def test_surrogate_mpc_lands_every_foothold_on_a_stone_and_is_reproducible(surrogate_planning_model):
    terrain = short_terrain()
    cost = TerrainCost(terrain)
    a = run_mpc(Planner(surrogate_planning_model, cost), name="a")
    b = run_mpc(Planner(surrogate_planning_model, cost), name="b")
    assert a.ok and a.status is Status.SOLVED, a.message
    assert a.footholds_on_stones
    assert all(terrain.on_stone(s.foothold) for s in a.steps)
    assert abs(a.extra["goal_error"]) < 0.5
    np.testing.assert_array_equal([s.controls for s in a.steps], [s.controls for s in b.steps])
    assert a.mcot == b.mcot
    # the executed footholds are the planned first footholds (closed form, exact for either model)
    for s, p in zip(a.steps, a.plans):
        assert s.foothold == pytest.approx(p.footholds[0], abs=1e-9)


def test_baseline_sees_everything_and_is_no_worse(surrogate_planning_model):
    """7.4.3.1: the whole-terrain plan with the exact map, seeded by the MPC run, reaches an MCOT no
    higher than the MPC run's, with every foothold on a stone."""
    terrain = short_terrain()
    cost = TerrainCost(terrain)
    mpc = run_mpc(Planner(surrogate_planning_model, cost))
    base = run_baseline(Planner(exact_model("hopper_nondim"), cost, PlannerSettings(outer="all")), steps=[len(mpc.steps)], seeds=[mpc])
    assert base.ok and base.footholds_on_stones, base.message
    assert abs(base.extra["goal_error"]) < 1e-6
    assert base.mcot <= mpc.mcot + 1e-4          # up to the smoothing of |a| (eps = 1e-3) in the plans


def test_execute_step_reports_failures():
    F = step_map("hopper_nondim")
    cost = TerrainCost(short_terrain())
    s = execute_step(F, cost, np.array([0.5, 1.01]), 0.0, np.array([0.7854, 7.0, 0.0]))
    assert isinstance(s.failure, Failure) and s.failure != Failure.NONE and not s.ok and math.isnan(s.cost)


@pytest.mark.slow
def test_three_runs_of_figs_38_39(surrogate_planning_model):
    """Figs. 38-39 on a short terrain: MPC with the exact map and with the surrogate, and the
    baseline seeded by both; every executed foothold on a stone, baseline MCOT <= both MPC runs."""
    terrain = short_terrain(0, 5.5)
    cost = TerrainCost(terrain)
    sur = run_mpc(Planner(surrogate_planning_model, cost))
    exact = run_mpc(Planner(exact_model("hopper_nondim"), cost))
    base = run_baseline(Planner(exact_model("hopper_nondim"), cost, PlannerSettings(outer="all")), steps=[len(exact.steps)],
                        seeds=[exact, sur])
    for r in (sur, exact, base):
        assert r.ok, (r.name, r.message)
        assert r.footholds_on_stones, r.name
    assert base.mcot <= min(sur.mcot, exact.mcot) + 1e-4    # up to the smoothing of |a| in the plans


def test_observe_hook_and_the_noisy_closed_loop(surrogate_planning_model):
    """The closed loop with a noisy apex seen through the UKF: the planner plans from the estimate,
    the exact map steps from the true state; the estimate is closer to the truth than the noise's
    bound, and the executed footholds (from the true states) are the planned ones up to the estimate's
    error (a foothold can miss a stone by that much: the study reports how often)."""
    from stepmap.optim.planning.realtime import RealTimePlanner
    from stepmap.optim.studies.noisy_planning import noisy_run

    terrain = short_terrain()
    sigma = 0.01
    r = noisy_run(lambda t: RealTimePlanner(Planner(surrogate_planning_model, TerrainCost(t))), terrain, sigma, 0)
    assert r.error == ""
    assert r.reached
    assert r.estimate_errors.shape == (len(r.run.plans), 2)
    assert np.all(np.abs(r.estimate_errors[0]) <= sigma)          # the first estimate is the measurement
    assert np.sqrt(np.mean(r.estimate_errors ** 2)) < sigma
    # the plans were made from the estimates, not the true states
    seen = np.array([p.states[0] for p in r.run.plans])
    true = np.array([s.state for s in r.run.steps])
    np.testing.assert_allclose(seen - true, r.estimate_errors, atol=1e-12)
    planned = np.array([p.footholds[0] for p in r.run.plans])
    executed = np.array([s.foothold for s in r.run.steps])
    assert np.all(np.abs(executed - planned) <= 10 * np.abs(r.estimate_errors).max(axis=1))


def test_the_study_says_where_a_foot_missed_its_stone():
    """off_stone_footholds lists each executed foothold off the stones with its distance to the
    nearest stone and the plan's foothold; the report's sentence is made from those rows."""
    from types import SimpleNamespace

    from stepmap.optim.studies.noisy_planning import off_stone_footholds
    from stepmap.tools.experiments.stepping_stones import missed_footholds

    terrain = short_terrain()
    a, b = terrain.stones[1], terrain.stones[2]
    landed = [(a.start + a.end) / 2, a.end + 0.01, b.start - 0.02]
    meant = [landed[0], a.end - 0.03, b.start - 0.005]
    run = SimpleNamespace(plans=[SimpleNamespace(footholds=np.array([x, x + 1])) for x in meant],
                          steps=[SimpleNamespace(foothold=x, on_stone=bool(terrain.on_stone(x))) for x in landed])
    missed = off_stone_footholds(run, terrain)
    assert [m["step"] for m in missed] == [2, 3]
    assert missed[0]["off_by"] == pytest.approx(0.01) and missed[0]["planned_off_by"] == 0.0
    assert missed[0]["planned"] == pytest.approx(a.end - 0.03)
    assert missed[1]["off_by"] == pytest.approx(0.02) and missed[1]["planned_off_by"] == pytest.approx(0.005)
    text = missed_footholds([{"seed": 7, "off_stones": missed}, {"seed": 8, "off_stones": []}])
    assert "seed 7, step 2: 0.010 l0 off its stone, planned on the stone, 0.040 from where it landed" in text
    assert "seed 7, step 3: 0.020 l0 off its stone, planned 0.005 off too" in text and "seed 8" not in text
    assert missed_footholds([{"seed": 8, "off_stones": []}]).startswith("Every executed foothold")


def test_planner_bounds_are_the_declared_ones_narrowed_by_the_settings():
    problem = PlanningProblem.of("hopper_nondim")
    b = PlannerSettings().bounds(problem)
    np.testing.assert_array_equal(b.controls[0], [0.035, 0.0, 0.0])        # the 7.4.2.1 data box, declared
    np.testing.assert_array_equal(b.controls[1], [0.7854, 7.0, 7.0])
    np.testing.assert_array_equal(b.states[0], [0.5, 1.01])
    assert b.progress_range == (0.5, 2.0) and b.terminal == 0.0                # every distance beyond one step
    np.testing.assert_array_equal(b.constraints[0], [0.15])
    narrow = PlannerSettings(controls={"theta": (0.1, 2.0)}).bounds(problem)
    assert (narrow.controls[0][0], narrow.controls[1][0]) == (0.1, 1.5)    # clipped into [-1.5, 1.5]
    with pytest.raises(ValueError, match="outside the bounds"):
        PlannerSettings(controls={"Pb": (-3.0, -1.0)}).bounds(problem)
    with pytest.raises(ValueError, match="names 'speed'"):
        PlannerSettings(controls={"speed": (0.0, 1.0)}).bounds(problem)


def test_named_constraint_rows_partition_g_and_carry_the_bounds(surrogate_planning_model):
    planner = Planner(surrogate_planning_model, TerrainCost(short_terrain()))
    nlp, bounds = planner.nlp(3), planner.bounds
    rows = nlp.rows
    n = int(nlp.g.numel())
    covered = np.sort(np.concatenate([np.arange(n)[r] for r in rows.values()]))
    np.testing.assert_array_equal(covered, np.arange(n))                  # every row once, no gap, no overlap
    assert [len(rows[k]) for k in ("dynamics", "positions", "end_gap", "progress",
                                                    "t_rise", "margin")] == [6, 3, 1, 3, 3, 3]
    np.testing.assert_array_equal(nlp.lbg[rows["progress"]], bounds.progress_range[0])
    np.testing.assert_array_equal(nlp.ubg[rows["progress"]], bounds.progress_range[1])
    np.testing.assert_array_equal(nlp.lower_g(0.1)[rows["progress"]], 0.1)
    np.testing.assert_array_equal(nlp.lbg[rows["t_rise"]], 0.15)          # the declared take-off speed margin
    assert np.all(np.isinf(nlp.ubg[rows["t_rise"]])) and np.all(np.isinf(nlp.ubg[rows["margin"]]))
    for name in ("dynamics", "positions", "end_gap"):                     # equalities
        np.testing.assert_array_equal(nlp.lbg[rows[name]], 0.0)
        np.testing.assert_array_equal(nlp.ubg[rows[name]], 0.0)


def test_the_first_plan_is_reported_apart_from_the_in_flight_plans(surrogate_planning_model):
    r = run_mpc(Planner(surrogate_planning_model, TerrainCost(short_terrain())))
    assert r.ok and r.initial_plans == 1
    s = r.as_json()
    assert s["initial_plan_seconds"] == [r.plans[0].seconds]
    assert len(r.solve_times) == len(r.plans) - 1
    np.testing.assert_allclose(s["solve_seconds"]["total"], sum(p.seconds for p in r.plans[1:]))
    assert all(isinstance(c.status, Status) for p in r.plans for c in p.candidates)
    # the run's seconds hold every plan's and every step's
    assert s["status"] == "solved" and s["seconds"] == r.seconds >= sum(p.seconds for p in r.plans) > 0
    plan = json.loads(json.dumps(r.plans[0].as_json()))               # a plan's JSON: the one encoder
    assert plan["status"] == "solved" and plan["cost"] == r.plans[0].cost and "multipliers" not in plan
    assert [c["status"] for c in plan["candidates"]] == [c.status.value for c in r.plans[0].candidates]
    assert plan["seconds"] == r.plans[0].seconds
