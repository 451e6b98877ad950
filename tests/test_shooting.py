"""The multiple-shooting transcription of one step (optim/core/shooting.py).

Certificates: at the initial guess sampled from the exact step map, the transcription satisfies
its own constraints and reproduces the exact map's next state and outputs; a hopper fixed point
solved through the transcription agrees with optim.limit_cycle and with the thesis (5.5.1-5.5.2,
4 printed decimals)."""

import casadi as ca
import numpy as np
import pytest

from stepmap.failures import Failure
from stepmap.optim.core.limit_cycle import fixed_point
from stepmap.optim.core.shooting import Mesh, PhaseSchedule, Schedule, matched_mesh, trace_step, transcribe
from stepmap.optim.core.step_map import step_map


def _evaluate(T, x, u, p, w):
    g, xn, y, _, _ = T.functions()(x, u, p, w)
    g = np.asarray(g).ravel()
    violation = np.maximum(T.lbg - g, 0) + np.maximum(g - T.ubg, 0)
    return violation, np.asarray(xn).ravel(), dict(zip(T.model.output_names, np.asarray(y).ravel()))


def test_initial_guess_reproduces_the_exact_step(rng):
    """Random steps around the {5, 1.3} cycle, both event orders of the stance (kink before or
    after the compression -> restitution switch)."""
    F = step_map("hopper")
    m = F.model
    p = m.parameter_vector()
    schedules = set()
    n = 0
    while n < 12:
        x = np.array([rng.uniform(4.0, 6.0), rng.uniform(1.15, 1.6)])
        u = np.array([rng.uniform(0.2, 0.42), rng.uniform(0, 2500), rng.uniform(0, 2500)])
        r = F(x, u)
        if not r.ok:
            continue
        n += 1
        tr = trace_step(m, x, u)
        assert tr.ok and tr.schedule.phases[0].events[-1] == "takeoff"
        schedules.add(tr.schedule)
        T = transcribe(m, tr.schedule)
        w0 = T.initial_guess(x, u, p)
        violation, xn, y = _evaluate(T, x, u, p, w0)
        assert violation.max() < 1e-8, T.g_names[int(violation.argmax())]
        np.testing.assert_allclose(xn, r.next_vector, rtol=0, atol=1e-7)
        for k in ("step_length", "t_compression", "F_max"):
            assert y[k] == pytest.approx(r.outputs[k], rel=1e-7, abs=1e-7), k
        # the exact map's work integrals carry ~1e-5 J at each kink (docs/design-notes.md)
        for k in ("E_k", "E_b", "E_t"):
            assert y[k] == pytest.approx(r.outputs[k], abs=1e-4), k
        assert y["mcot"] == pytest.approx(r.outputs["mcot"], abs=1e-7)
    orders = {s.phases[0].events for s in schedules}
    assert orders == {("max_compression", "switch", "takeoff"), ("switch", "max_compression", "takeoff")}


@pytest.mark.parametrize("name, options", [("hopper_nondim", {}), ("simplest_walker", {"scuffing": True})])
def test_any_model(name, options):
    """Generic: the transcription of other models' steps at their limit cycles (the walker's
    variant whose foot strike is not gated by the foot being ahead)."""
    F = step_map(name, **options)
    m = F.model
    lc = fixed_point(F, [1.0, 1.1]) if name == "hopper_nondim" else fixed_point(F)
    x, u = (np.array(list(d.values())) for d in (lc.state, lc.controls))
    p = m.parameter_vector()
    tr = trace_step(m, x, u)
    T = transcribe(m, tr.schedule)
    violation, xn, _ = _evaluate(T, x, u, p, T.initial_guess(x, u, p))
    assert violation.max() < 1e-8
    np.testing.assert_allclose(xn, F(x, u).next_vector, atol=1e-7)


def test_gated_events_are_transcribed():
    """The compass gait's foot strike is enabled only with the swing leg ahead (the foot scuffs
    through the slope at mid-swing): no sign constraints on it between nodes, its enabling
    condition at the segment end; the transcription reproduces the exact step."""
    F = step_map("compass_gait")
    m = F.model
    lc = fixed_point(F)
    x, u, p = np.array(list(lc.state.values())), np.zeros(1), m.parameter_vector()
    tr = trace_step(m, x, u)
    T = transcribe(m, tr.schedule, matched_mesh(m, tr, x, u, p))
    violation, xn, _ = _evaluate(T, x, u, p, T.initial_guess(x, u, p))
    assert violation.max() < 1e-8, T.g_names[int(violation.argmax())]
    assert any(n.endswith(".enabled") for n in T.g_names)
    np.testing.assert_allclose(xn, F(x, u).next_vector, atol=1e-9)


UNSTABLE = {"M": 12.0, "m": 4.0, "l": 1.1, "a": 0.7, "gamma": 0.06}


def test_multiple_shooting_fixed_point_agrees_with_single_shooting():
    """The compass gait's unstable cycle (|lambda| about 4.8) by both formulations: the states
    agree to 1e-9 and the multiple-shooting answer is periodic when re-simulated on the exact map."""
    F = step_map("compass_gait")
    single = fixed_point(F, parameters=UNSTABLE, settle=0)
    multiple = fixed_point(F, parameters=UNSTABLE, settle=0, formulation="multiple")
    assert single.ok and multiple.ok, multiple.message
    assert multiple.formulation == "multiple" and not multiple.stable
    xs, xm = (np.array(list(c.state.values())) for c in (single, multiple))
    np.testing.assert_allclose(xm, xs, atol=1e-9)
    r = F(xm, [0.0], F.parameters(**UNSTABLE))
    assert r.ok and np.abs(r.next_vector - xm).max() < 1e-8
    assert multiple.residual == pytest.approx(np.abs(r.next_vector - xm).max(), abs=1e-15)


def test_multiple_shooting_refuses_non_square_problems():
    with pytest.raises(ValueError, match="square"):
        fixed_point("hopper", [5.0, 1.3], free=("theta",), formulation="multiple")
    with pytest.raises(ValueError, match="formulation"):
        fixed_point("hopper", [5.0, 1.3], free=("theta",), formulation="double")


def _solve_theta(xs):
    """Fixed point with the controls free (theta; Pb = Pt = 0), through the transcription: the
    apex height returns (the speed follows by energy conservation)."""
    F = step_map("hopper")
    m = F.model
    p = m.parameter_vector()
    theta0 = float(np.arcsin(xs[0] * np.pi * np.sqrt(80 / 32000) / 2))   # Raibert's neutral angle
    u0 = np.array([theta0, 0.0, 0.0])
    tr = trace_step(m, xs, u0)
    T = transcribe(m, tr.schedule)
    th = ca.SX.sym("theta")
    def sub(e):
        return ca.substitute([e], [T.u, T.x, T.p], [ca.vertcat(th, 0, 0), ca.DM(xs), ca.DM(p)])[0]
    nlp = {"x": ca.vertcat(th, T.w), "f": 0, "g": ca.vertcat(sub(T.g), sub(T.x_next)[1] - xs[1])}
    solver = ca.nlpsol("fp", "ipopt", nlp, {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                                            "ipopt.tol": 1e-12})
    res = solver(x0=np.r_[theta0, T.initial_guess(xs, u0, p)], lbx=np.r_[-1.0, T.lbw], ubx=np.r_[1.0, T.ubw],
                 lbg=np.r_[T.lbg, 0.0], ubg=np.r_[T.ubg, 0.0])
    assert solver.stats()["success"], solver.stats()["return_status"]
    theta = float(res["x"][0])
    xn = np.asarray(ca.Function("xn", [nlp["x"]], [sub(T.x_next)])(res["x"])).ravel()
    return theta, xn


@pytest.mark.parametrize("xs, thesis", [((5.0, 1.3), 0.3465), ((2.0, 1.3), 0.1603)])
def test_fixed_point_through_the_transcription(xs, thesis):
    theta, xn = _solve_theta(np.array(xs))
    lc = fixed_point("hopper", list(xs), free=("theta",))
    assert theta == pytest.approx(lc.controls["theta"], abs=1e-7)
    assert abs(theta - thesis) < 1e-4                     # thesis 5.5.1 / 5.5.2, 4 decimals
    np.testing.assert_allclose(xn, xs, atol=1e-8)         # the speed returns too


def test_schedules():
    tr = trace_step("hopper", [5.0, 1.3], [0.3, 500.0, 800.0])
    s = tr.schedule
    assert s.segments == (("stance", "max_compression"), ("stance", "switch"), ("stance", "takeoff"))
    assert s.swapped(1).phases[0].events == ("switch", "max_compression", "takeoff")
    assert s.swapped(0) is None and s.swapped(2) is None
    merged = tr.without({"max_compression"})
    assert merged.schedule.phases[0].events == ("switch", "takeoff")
    assert merged.durations.sum() == pytest.approx(tr.durations.sum())
    T = transcribe("hopper", merged.schedule)
    assert T.initial_guess([5.0, 1.3], [0.3, 500.0, 800.0], step_map("hopper").model.parameter_vector()) is not None


def test_bad_input_and_failing_steps():
    with pytest.raises(ValueError, match="intervals"):
        Mesh(intervals=0)
    with pytest.raises(ValueError, match="terminal"):
        transcribe("hopper", Schedule((PhaseSchedule("stance", ("switch",)),)))
    with pytest.raises(ValueError, match="no event"):
        transcribe("hopper", Schedule((PhaseSchedule("stance", ("bounce", "takeoff")),)))
    with pytest.raises(ValueError, match="Schedule"):
        transcribe("hopper", ("stance",))
    tr = trace_step("hopper", [5.0, 0.5], [0.3, 0.0, 0.0])     # apex below touchdown height
    assert tr.failure == Failure.NO_TOUCHDOWN and tr.schedule is None
