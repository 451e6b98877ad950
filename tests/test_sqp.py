"""The SQP with OSQP subproblems (optim/planning/sqp.py) on problems with known solutions."""

import casadi as ca
import numpy as np
import pytest

from stepmap.optim.planning.sqp import SQP


def test_equality_constrained_quadratic():
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 0)
    s = SQP(x, p, (x[0] - 1) ** 2 + (x[1] - 2) ** 2, x[0] + x[1])
    r = s.solve([5.0, -3.0], [], [-10, -10], [10, 10], [1.0], [1.0])
    assert r.success, r.status
    np.testing.assert_allclose(r.x, [0.0, 1.0], atol=1e-6)
    assert r.lam_g[0] == pytest.approx(2.0, abs=1e-4)          # grad f + lam grad g = 0 at (0, 1)


def test_rosenbrock_with_an_active_bound_and_a_nonlinear_constraint():
    x = ca.SX.sym("x", 2)
    p = ca.SX.sym("p", 1)
    f = (1 - x[0]) ** 2 + p[0] * (x[1] - x[0] ** 2) ** 2
    s = SQP(x, p, f, x[0] ** 2 + x[1] ** 2)
    r = s.solve([-1.2, 1.0], [100.0], [-2, -2], [0.8, 2], [-np.inf], [1.5])
    assert r.success, r.status
    # the unconstrained minimum (1, 1) is cut off by x0 <= 0.8 and x0^2 + x1^2 <= 1.5
    ref = ca.nlpsol("r", "ipopt", {"x": x, "p": p, "f": f, "g": x[0] ** 2 + x[1] ** 2},
                    {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"})
    sol = ref(x0=[-1.2, 1.0], p=[100.0], lbx=[-2, -2], ubx=[0.8, 2], lbg=[-np.inf], ubg=[1.5])
    np.testing.assert_allclose(r.x, np.asarray(sol["x"]).ravel(), atol=1e-5)
    assert r.f == pytest.approx(float(sol["f"]), abs=1e-8)


def test_failed_evaluation_is_a_status():
    x = ca.SX.sym("x")
    s = SQP(x, ca.SX.sym("p", 0), ca.log(x), x)
    r = s.solve([-1.0], [], [-2], [2], [-1], [1])
    assert r.status == "eval_failed" and not r.success
