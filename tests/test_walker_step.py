"""The controlled walker step (inner loop of thesis 2.4.3 / 3.4.5) against an independent reference.

The reference (``stepmap.optim.core.reference.controlled_walker_step``) integrates eqs 2.3-2.9 /
3.1-3.6 with scipy's adaptive DOP853 at rtol 1e-12, with the swing trajectory written by hand
from 2.4.3 and the durations of eqs 2.19-2.20 by adaptive quadrature.  Cases are drawn at random
(step-downs and step-ups); failures must agree exactly and successful steps closely.
"""

import numpy as np
import pytest

from stepmap.failures import Failure
from stepmap.optim.core import reference
from stepmap.optim.core.step_map import step_map
from stepmap.symbolic.models.swing_control import Cubic

PASSIVE = {"theta_dot": -0.059377, "phi": -0.053210, "phi_dot": -0.339775}   # gamma = 0.009 (measured)


def _cases(model, n, seed):
    rng = np.random.default_rng(seed)
    X = np.c_[rng.uniform(-0.6, -0.01, n), rng.uniform(-0.2, 0.05, n), rng.uniform(-1.0, 0.2, n)]
    U = rng.uniform(-0.7, -0.1, (n, 1))
    H = rng.uniform(-0.05, 0.06, n)
    if model == "kuo_walker":
        U = np.c_[U, rng.uniform(0.0, 0.3, n)]
    return X, U, H


@pytest.mark.parametrize("model,seed", [("simplest_walker", 11), ("kuo_walker", 12)])
def test_controlled_step_matches_reference(model, seed):
    F = step_map(model)
    m = F.model
    X, U, H = _cases(model, 30, seed)
    ref_swing = (-0.05, -0.34) if model == "simplest_walker" else (-0.1, -0.4)
    P = np.array([m.parameter_vector(actuated=1, phi_ref=ref_swing[0], phi_dot_ref=ref_swing[1], h=h) for h in H])
    b = F.batch(X, U, P)
    ok = 0
    for i in range(len(X)):
        kw = {"h": H[i]} if model == "simplest_walker" else {"h": H[i], "gamma": 0.0, "k": 2.11, "P": U[i, 1]}
        r = reference.controlled_walker_step(*X[i], U[i, 0], *ref_swing, **kw)
        assert Failure(int(b.failure[i])) == r.failure, (i, X[i], U[i], H[i])
        if r.failure == Failure.NONE:
            ok += 1
            np.testing.assert_allclose(b.next_state[i], r.next_state, atol=1e-6)
            for name in ("step_time", "step_length", "phi_at_strike", "t_to_strike"):
                assert b.output(name)[i] == pytest.approx(r.outputs[name], abs=1e-7), name
            for name in ("hip_work", "tau_max"):
                assert b.output(name)[i] == pytest.approx(r.outputs[name], rel=1e-4, abs=1e-6), name
    assert ok >= 5                         # the sample exercises successful steps too


def test_strike_and_trajectory_end_coincide_on_level_ground():
    """With h = 0 the stance leg reaches phi^-/2 exactly at the predicted time of eq 2.19, where
    the swing trajectory ends: foot-strike must be found there, at phi^- (it used to be missed or
    misplaced by ~1e-3 when the trajectory's end and the strike fell in one integration step)."""
    F = step_map("simplest_walker")
    m = F.model
    p = m.parameter_vector(actuated=1, phi_ref=PASSIVE["phi"], phi_dot_ref=PASSIVE["phi_dot"])
    x = m.state_vector(PASSIVE)
    for phi_minus in np.linspace(-0.45, -0.25, 9):
        r = F(x, [phi_minus], p)
        assert r.ok, phi_minus
        assert r.outputs["t_to_strike"] == pytest.approx(r.outputs["T_mid_fs"], abs=1e-8)
        assert r.outputs["phi_at_strike"] == pytest.approx(phi_minus, abs=1e-8)
        # the second trajectory ends on the reference swing state at mid-stance
        assert r.next_state["phi"] == pytest.approx(PASSIVE["phi"], abs=1e-7)
        assert r.next_state["phi_dot"] == pytest.approx(PASSIVE["phi_dot"], abs=1e-6)


def test_swing_trajectory_boundary_conditions():
    """Each cubic of 2.4.3 meets its four boundary conditions, and once held goes on at its end rate."""
    import sympy as sp

    t = sp.Symbol("t")
    q0, v0, q1, v1, T = 0.1, -0.4, -0.35, 0.2, 1.7
    pos, vel, acc = Cubic(q0, v0, q1, v1, T).desired(t, 0)
    assert float(pos.subs(t, 0)) == pytest.approx(q0) and float(vel.subs(t, 0)) == pytest.approx(v0)
    assert float(pos.subs(t, T)) == pytest.approx(q1) and float(vel.subs(t, T)) == pytest.approx(v1)
    assert sp.simplify(sp.diff(pos, t) - vel) == 0 and sp.simplify(sp.diff(vel, t) - acc) == 0
    held = Cubic(q0, v0, q1, v1, T).desired(t, 1)
    assert float(held[0].subs(t, T + 0.5)) == pytest.approx(q1 + 0.5 * v1)
    assert float(held[1]) == pytest.approx(v1) and float(held[2]) == 0


def test_step_up_foot_that_barely_clears_is_found():
    """A step up (h < 0): the swing foot starts below the raised ground, clears it for less than
    one integration step and lands on it; the reference finds that strike, so must the step map."""
    x, u, h = [-0.3905208262462557, -0.09093113672449385, -0.03296545623162661], [-0.31283216], -0.006507529932031984
    F = step_map("simplest_walker")
    p = F.model.parameter_vector(actuated=1, phi_ref=-0.05, phi_dot_ref=-0.34, h=h)
    r = F(x, u, p)
    ref = reference.controlled_walker_step(*x, u[0], -0.05, -0.34, h=h)
    assert ref.failure == Failure.NONE and r.ok
    assert r.outputs["t_to_strike"] == pytest.approx(ref.outputs["t_to_strike"], abs=1e-8)


def test_hermite_root_and_peak():
    """The integrator's event estimates: a root of the Hermite cubic over a step, and its peak."""
    import casadi as ca

    from stepmap.optim.core.integrate import hermite_peak, hermite_root

    rng = np.random.default_rng(3)
    s_grid = np.linspace(0, 1, 20001)
    for _ in range(200):
        g0, g1, d0, d1 = rng.random(), -rng.random(), 3 * rng.normal(), 3 * rng.normal()
        def cubic(s):
            return ((2 * s**3 - 3 * s**2 + 1) * g0 + (s**3 - 2 * s**2 + s) * d0
                    + (-2 * s**3 + 3 * s**2) * g1 + (s**3 - s**2) * d1)

        s = float(hermite_root(ca.DM(g0), ca.DM(d0), ca.DM(g1), ca.DM(d1)))
        assert 0 <= s <= 1 and abs(cubic(s)) < 1e-12
        lo = -rng.random()
        if d0 > 0 and d1 < 0:
            s_pk, value = (float(v) for v in hermite_peak(ca.DM(lo), ca.DM(abs(d0)), ca.DM(g1), ca.DM(d1)))
            ref = ((2 * s_grid**3 - 3 * s_grid**2 + 1) * lo + (s_grid**3 - 2 * s_grid**2 + s_grid) * abs(d0)
                   + (-2 * s_grid**3 + 3 * s_grid**2) * g1 + (s_grid**3 - s_grid**2) * d1)
            assert value == pytest.approx(ref.max(), abs=1e-8)
    # no sign change (a guard just below zero at the start): reached at once
    assert float(hermite_root(ca.DM(-1e-14), ca.DM(-1.0), ca.DM(-0.5), ca.DM(-1.0))) == 0
