"""OCLF trajectory optimisation (optim/control/oclf/; thesis eqs 4.6-4.8, 5.3-5.4, 6.5-6.8).

Every solution reported "solved" is re-simulated here with the exact step map and with the
independent scipy DOP853 reference: the OCLF condition V(x_{k+1}) <= (1 - alpha) V(x_k) must hold
there.  Published anchor: thesis 5.5.1, from x0 = {4.20, 1.48} (V = 1) the controller reaches
V(x1) = 0.1 and V(x2) = 0.01 (alpha = 0.9)."""

import numpy as np
import pytest

from stepmap.optim.core import reference
from stepmap.optim.control.oclf import OCLF, MultipleShooting, OCLFProblem, OCLFSolution
from stepmap.status import Status
from stepmap.optim.core.step_map import step_map

S0 = np.diag([1.0, 11.1])     # thesis 4.4.1


@pytest.fixture(scope="module")
def oc():
    return OCLF([5.0, 1.3], S=S0, alpha=0.9, model="hopper")


def _holds(oc: OCLF, sol: OCLFSolution, tol: float = 1e-9) -> None:
    """The OCLF condition and the bounds at the solution, on the exact map and on scipy's."""
    x, u = sol.state_vector, sol.control_vector
    r = step_map("hopper")(x, u)
    assert r.ok
    V, Vn = oc.V(x), oc.V(r.next_vector)
    assert Vn <= 0.1 * V + tol
    assert sol.V_next == pytest.approx(Vn, abs=1e-15) and sol.cost == pytest.approx(r.outputs["mcot"]) \
        and sol.cost_name == "mcot"
    assert np.all(u >= oc.lower - 1e-9) and np.all(u <= oc.upper + 1e-9)
    assert r.outputs["F_max"] <= oc.bounds.path_max["F_max"] * (1 + 1e-9)
    ref = reference.hopper_step(*x, *u)
    assert oc.V(ref.next_state) <= 0.1 * V + 1e-7          # scipy agrees to ~1e-9 in the state


def test_samples_inside_the_roa_are_solved_and_hold_on_the_exact_map(oc, rng):
    X = oc.lyapunov.sample_inside(8, rng, c=1.0)
    for sol in oc.solve_many(X):
        assert sol.status is Status.SOLVED, (sol.state, sol.message)
        assert sol.solver_status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        _holds(oc, sol)


def test_thesis_example_two_steps(oc):
    """5.5.1: x0 = {4.20, 1.48}, V(x0) = 1 (printed to 2 decimals: 0.9996 here); V(x1) <= 0.1,
    V(x2) <= 0.01."""
    s1 = oc.solve({"xdot": 4.20, "y": 1.48})
    assert s1.V == pytest.approx(1.0, abs=5e-3)
    assert s1.ok and s1.V_next <= 0.1 * s1.V + 1e-9
    s2 = oc.solve(s1.next_state, warm=s1)
    assert s2.ok and s2.V_next <= 0.01 * s1.V + 1e-9
    _holds(oc, s1)
    _holds(oc, s2)


def test_at_the_fixed_point_the_step_returns_to_it(oc):
    sol = oc.solve([5.0, 1.3])
    assert sol.ok and sol.V == 0.0
    np.testing.assert_allclose(list(sol.next_state.values()), [5.0, 1.3], atol=1e-8)


def test_warm_start_reaches_the_same_solution(oc):
    a = oc.solve([4.6, 1.45])
    b = oc.solve([4.6, 1.45], warm=a)
    c = oc.solve([4.6, 1.45], warm={"theta": 0.3, "Pb": 100.0, "Pt": 100.0})
    assert a.ok and b.ok and c.ok
    assert b.cost == pytest.approx(a.cost, abs=1e-7) and c.cost == pytest.approx(a.cost, abs=1e-6)
    assert b.iterations <= a.iterations


def test_impossible_bounds_are_a_status_not_a_solution():
    """From V = 1 with almost no force and a pinned angle the condition cannot be met."""
    oc = OCLF([5.0, 1.3], S=S0, alpha=0.9, controls={"theta": (0.34, 0.35), "Pb": (0.0, 1.0), "Pt": (0.0, 1.0)},
              path_max={"F_max": 10000.0}, model="hopper")
    sol = oc.solve([4.2, 1.48])
    assert sol.status in (Status.INFEASIBLE, Status.FAILED)
    assert sol.message and sol.solver_status
    if np.all(np.isfinite(sol.control_vector)):
        assert not sol.V_next <= 0.1 * sol.V      # what it found really violates the condition


def test_leg_force_bound_is_enforced_along_the_step(oc):
    """F_max (largest leg force along stance, including just before the switch) <= the bound."""
    free = oc.solve([5.6, 1.45])
    assert free.ok
    bound = 0.97 * free.outputs["F_max"]
    capped = OCLF([5.0, 1.3], S=S0, alpha=0.9, path_max={"F_max": bound}, model="hopper")
    sol = capped.solve([5.6, 1.45], warm=free)
    assert sol.ok, sol.message
    assert sol.outputs["F_max"] <= bound * (1 + 1e-9)
    assert sol.cost >= free.cost - 1e-9
    _holds(capped, sol)


def test_multiple_shooting_agrees_with_single_shooting(oc):
    ms = OCLF([5.0, 1.3], S=S0, alpha=0.9, transcription=MultipleShooting(), model="hopper")
    for x in ([4.5, 1.4], [5.5, 1.2]):
        a, b = oc.solve(x), ms.solve(x)
        assert a.ok and b.ok, b.message
        assert b.cost == pytest.approx(a.cost, abs=1e-5)
        _holds(ms, b)


@pytest.mark.parametrize("kwargs, match", [
    ({"alpha": 0.0}, "alpha"), ({"alpha": 1.5}, "alpha"), ({"alpha": float("nan")}, "alpha"),
    ({"S": [[1.0, 2.0], [2.0, 1.0]]}, "S:.*positive definite"), ({"S": [1.0, -1.0]}, "S"),
    ({"S": [1.0, 2.0, 3.0]}, "S"), ({"fixed_point": [-1.0, 1.3]}, "fixed_point"),
    ({"controls": {"phi": (0, 1)}}, "phi"), ({"controls": {"Pb": (10, 0)}}, "Pb"),
    ({"cost": "speed"}, "cost"), ({"transcription": "collocation"}, "transcription"),
    ({"path_max": {"mcot": 1.0}}, "path_max"), ({"problem": OCLFProblem("hopper")}, "problem"),
])
def test_bad_problem_raises(kwargs, match):
    args = {"fixed_point": [5.0, 1.3], "S": S0, "alpha": 0.9, "model": "hopper", **kwargs}
    with pytest.raises(ValueError, match=match):
        OCLF(args.pop("fixed_point"), **args)


@pytest.mark.parametrize("state, match", [([-1.0, 1.3], "state: xdot"), ([5.0, -0.2], "state: y"),
                                          ([float("nan"), 1.3], "state"), ([5.0], "state"),
                                          ({"xdot": 5.0}, "state")])
def test_bad_state_raises(oc, state, match):
    with pytest.raises(ValueError, match=match):
        oc.solve(state)


def test_a_state_that_cannot_step_is_a_failure_not_an_exception(oc):
    sol = oc.solve([5.0, 0.3])         # apex below any touchdown height
    assert sol.status in (Status.INFEASIBLE, Status.FAILED) and not sol.ok
    assert np.isnan(sol.V_next) or not sol.V_next <= 0.1 * sol.V


def test_control_switch_uses_one_force_by_the_start_state_energy():
    """Thesis 4.4.2 / Fig. 19 (and every solved row of data/peer): Pb > 0 only where
    TE = 0.5 m xdot^2 + m g y exceeds the fixed point's TE0, Pt > 0 only below; both 0 at x*."""
    sw = OCLF([5.0, 1.3], S=S0, alpha=0.9, control_switch=True, model="hopper")

    def TE(x):
        return 0.5 * 80.0 * x[0] ** 2 + 80.0 * 10.0 * x[1]
    TE0 = TE([5.0, 1.3])
    for x in ([5.6, 1.35], [4.4, 1.25], [4.2, 1.48], [5.0, 1.3]):
        sol = sw.solve(x)
        assert sol.ok, sol.message
        _holds(sw, sol)
        pb, pt = sol.controls["Pb"], sol.controls["Pt"]
        if TE(x) > TE0:
            assert pt == 0.0 and pb > 0.0
        elif TE(x) < TE0:
            assert pb == 0.0 and pt > 0.0
        else:
            assert pb == pt == 0.0
    lo, hi = sw.control_bounds([5.6, 1.35])
    assert hi[2] == 0.0 and hi[1] == sw.upper[1]
    assert np.array_equal(OCLF([5.0, 1.3], S=S0, model="hopper").control_bounds([5.6, 1.35])[1], sw.upper)


def test_control_switch_is_refused_for_models_that_declare_none():
    with pytest.raises(ValueError, match="control_switch"):
        OCLF([-0.06, -0.05, -0.34], S=[1.0, 1.0, 1.0], model="simplest_walker", control_switch=True, u_star=[-0.4],
             cost="step_length")


def test_the_problem_is_one_frozen_picklable_description(oc):
    """OCLFProblem is what tabulation ships to workers: picklable, hashable, equal when equal
    (S as a matrix or its diagonal), and its solver gives the same solve as the keyword form."""
    import pickle

    prob = OCLFProblem("hopper", S=np.diag(S0), alpha=0.9)
    assert pickle.loads(pickle.dumps(prob)) == prob
    assert hash(prob) == hash(OCLFProblem("hopper", S=(1.0, 11.1), alpha=0.9)) and prob.S == (1.0, 11.1)
    assert prob.cost == "mcot" and prob.control_switch is False          # the model's declared cost
    a, b = OCLF([5.0, 1.3], problem=prob).solve([4.6, 1.45]), oc.solve([4.6, 1.45])
    assert a.status is Status.SOLVED and a.controls == b.controls and a.cost == b.cost
    assert a.as_json()["status"] == "solved"


def test_ipopt_options_are_set_on_the_problem_like_the_planners(oc):
    """``ipopt=`` (names without "ipopt.", as PlannerSettings.ipopt) is part of the problem, and
    what IPOPT refuses is refused when the problem is made (that the options reach the solver:
    tests/test_cli.py::test_oclf_ipopt_options, one iteration per attempt solves nothing)."""
    capped = OCLF([5.0, 1.3], S=S0, alpha=0.9, model="hopper", ipopt={"max_iter": 1})
    assert capped.problem.ipopt == (("max_iter", 1),) and capped.problem != oc.problem
    assert OCLFProblem("hopper", S=S0, alpha=0.9, ipopt=[("max_iter", 1)]) == capped.problem
    with pytest.raises(ValueError, match="without 'ipopt.'"):
        OCLFProblem("hopper", ipopt={"ipopt.max_iter": 1})
    with pytest.raises(ValueError, match="number or a string"):
        OCLFProblem("hopper", ipopt={"max_iter": None})
    with pytest.raises(ValueError, match="^ipopt max_itr: IPOPT has no such option$"):
        OCLFProblem("hopper", ipopt={"max_iter": 1, "max_itr": 1})
    with pytest.raises(ValueError, match=r"ipopt tol=-1.0: not a valid setting for IPOPT; allowed: 0 < \(1e-08\)"):
        OCLFProblem("hopper", ipopt={"tol": -1.0})


def test_no_default_option_depends_on_the_machine_load(oc, monkeypatch):
    """A solve's work is bounded by iterations, never by wall time: the first solve of a model runs
    interpreted while its NLP compiles in the background, and under load a 5 s cap failed it
    (Maximum_WallTime_Exceeded).  Interpreted, the solve reaches the compiled one's controls."""
    from stepmap.optim.control.oclf.transcription import IPOPT_OPTIONS

    assert not [k for k in IPOPT_OPTIONS if k.endswith(("wall_time", "cpu_time"))]
    monkeypatch.setenv("STEPMAP_JIT", "0")          # interpreted: a problem of its own, nothing compiled
    interpreted = OCLF([5.0, 1.3], S=S0, alpha=0.9, model="hopper", ipopt={"max_iter": 200})
    a, b = interpreted.solve([4.2, 1.48]), oc.solve([4.2, 1.48])
    assert a.ok and b.ok
    np.testing.assert_allclose(list(a.controls.values()), list(b.controls.values()), rtol=1e-6, atol=1e-6)


def test_the_nlp_parameters_are_laid_out_by_name(oc):
    """The NLP reads x_k, x*, S and alpha by name from one flat vector (infra.layout)."""
    from stepmap.optim.control.oclf.transcription import parameter_layout

    lay = parameter_layout(oc.model)
    assert lay.names == ("x_k", "x_star", "S", "alpha", "u_scale") and lay.size == 2 + 2 + 4 + 1 + 3
    P = lay.pack(x_k=[4.6, 1.45], x_star=oc.x_star, S=oc.lyapunov.S, alpha=0.9, u_scale=oc.u_scale)
    blocks = lay.unpack(P)
    assert np.array_equal(blocks["S"], oc.lyapunov.S) and blocks["alpha"][0] == 0.9


def test_period_one_steps_at_the_fixed_point_cost_less_with_a_force_bound():
    """Fig. 20's MCOT at {5, 1.3} (0.39 printed, 0.4246 for the passive cycle): at V = 0 eq 4.8
    forces the next apex onto the fixed point, and with P^b, P^t allowed the cheapest such step
    pushes both forces to the bound with a smaller theta.  Each step is checked on the
    independent scipy reference (a period-one step) and the passive one against the cycle."""
    from stepmap.optim.core.limit_cycle import fixed_point
    from stepmap.tools.experiments.fixed_points import _oclf_at_fixed_point

    cyc = fixed_point("hopper", [5.0, 1.3], free=("theta",))
    fam = _oclf_at_fixed_point(cyc, bounds=(0.0, 1000.0, 2000.0))
    assert all(r["status"] == "solved" for r in fam)
    assert fam[0]["mcot"] == pytest.approx(cyc.outputs["mcot"], abs=1e-6)
    assert fam[0]["theta"] == pytest.approx(0.3465, abs=5e-5)                 # thesis 4.4.1
    assert fam[0]["mcot"] > fam[1]["mcot"] > fam[2]["mcot"]
    for r in fam:
        ref = reference.hopper_step(5.0, 1.3, r["theta"], r["Pb"], r["Pt"])
        assert np.allclose(ref.next_state, [5.0, 1.3], atol=1e-5)
    assert fam[2]["Pb"] == pytest.approx(2000.0) and fam[2]["Pt"] == pytest.approx(2000.0)
