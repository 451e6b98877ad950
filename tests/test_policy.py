"""Fitted policies with the energy-switched structure (optim/control/policy.py; thesis 4.4.3.1-4.4.3.4):
fits recover known polynomials exactly, the switch (Pb only above TE0, Pt only below), the CasADi
expression, the compiled call and generated C agree with NumPy, save/load, verification (Fig. 21)."""

import subprocess

import numpy as np
import pytest

from stepmap.optim.core.compile import NativeFunction, compiler
from stepmap.optim.core.lyapunov import QuadraticLyapunov
from stepmap.optim.control.policy import (NetworkPolicy, PolynomialPolicy, fit_network_policy, fit_policy, fit_polynomial_policy,
                                  load_policy, verification_states, verify)
from stepmap.optim.core.step_map import step_map
from stepmap.optim.control.tabulation import Tabulation

X_STAR = np.array([5.0, 1.3])
S0 = np.diag([1.0, 11.1])


def TE(X):
    """Total energy of the hopper's apex states (g = 10, the model's default)."""
    return 0.5 * 80.0 * X[:, 0] ** 2 + 80.0 * 10.0 * X[:, 1]


TE0 = TE(X_STAR[None])[0]
# known coefficients on [1, dxdot, dy, dxdot^2, dxdot*dy, dy^2] (rows theta, Pb, Pt)
QUAD = np.array([[0.3465, 0.04, -0.15, 0.01, 0.03, -0.1],
                 [1500.0, 400.0, 900.0, 100.0, 50.0, 200.0],
                 [1400.0, -500.0, -800.0, 60.0, -40.0, 150.0]])


def table_of(X, U, status=None) -> Tabulation:
    """A tabulation with the given rows (the fields a policy fit reads)."""
    n = len(X)
    cols = {"fixed_xdot": np.full(n, X_STAR[0]), "fixed_y": np.full(n, X_STAR[1]), "xdot": X[:, 0], "y": X[:, 1],
            "theta": U[:, 0], "Pb": U[:, 1], "Pt": U[:, 2],
            "status": np.array(status if status is not None else ["solved"] * n)}
    meta = {"model": "hopper", "spec": {"options": [], "parameters": []}, "S": S0.tolist(),
            "bounds": {"controls": {"theta": [0.0, 0.6], "Pb": [0.0, 3000.0], "Pt": [0.0, 3000.0]},
                       "path_max": {"F_max": 10000.0}},
            "state_names": ["xdot", "y"], "control_names": ["theta", "Pb", "Pt"]}
    return Tabulation(cols, meta)


def feats(X):
    d = X - X_STAR
    return np.column_stack([np.ones(len(X)), d[:, 0], d[:, 1], d[:, 0] ** 2, d[:, 0] * d[:, 1], d[:, 1] ** 2])


def switched(X, coef):
    U = feats(X) @ coef.T
    U[TE(X) <= TE0, 1] = 0.0
    U[TE(X) >= TE0, 2] = 0.0
    return U


@pytest.fixture(scope="module")
def states():
    return QuadraticLyapunov(X_STAR, S0).sample_inside(300, np.random.default_rng(2))


@pytest.mark.parametrize("degree", [1, 2])
def test_fit_recovers_a_known_polynomial_exactly(states, degree):
    coef = QUAD.copy()
    if degree == 1:
        coef[:, 3:] = 0.0
    X = np.vstack([states, X_STAR])                     # the tie row: both forces 0
    pol = fit_polynomial_policy(table_of(X, switched(X, coef)), degree)
    np.testing.assert_allclose(pol.coef, coef[:, :3 * degree], rtol=1e-9, atol=1e-9 * np.abs(coef).max())
    assert pol.n_params == 9 * degree and pol.kind == ("linear", "quadratic")[degree - 1]
    assert all(v["method"] == "lstsq" for v in pol.fit_info.values())
    assert pol.fit_info["Pb"]["rows"] == int(np.sum(TE(X) > TE0))      # Pb fitted above TE0 only
    np.testing.assert_allclose(pol.batch(X), switched(X, coef), rtol=1e-9, atol=1e-6)


def test_quadratic_fit_of_linear_data_has_no_quadratic_terms(states):
    coef = QUAD.copy()
    coef[:, 3:] = 0.0
    pol = fit_polynomial_policy(table_of(states, switched(states, coef)), 2)
    np.testing.assert_allclose(pol.coef[:, 3:], 0.0, atol=1e-8)


def test_energy_switch_and_bounds_at_evaluation(states):
    pol = fit_polynomial_policy(table_of(states, switched(states, QUAD)), 2)
    U = pol.batch(states)
    above, below = TE(states) > TE0, TE(states) < TE0
    assert np.all(U[~above, 1] == 0.0) and np.all(U[~below, 2] == 0.0) and (U[above, 1] > 0).all()
    assert pol(X_STAR)[1] == pol(X_STAR)[2] == 0.0
    far = np.array([[6.5, 2.5]])                        # outside the data: clipped to the force bound
    assert pol.batch(far)[0, 1] == 3000.0


def test_negative_forces_are_constrained_with_cvxpy(states):
    """Pb data that a least-squares plane would make negative at some training states."""
    U = switched(states, QUAD)
    above = TE(states) > TE0
    U[above, 1] = np.maximum(0.0, 4000.0 * (states[above, 1] - 1.3))     # zero on part of the region
    pol = fit_polynomial_policy(table_of(states, U), 1)
    assert pol.fit_info["Pb"]["method"].startswith("cvxpy")
    assert (pol.raw_batch(states[above])[:, 1] >= -1e-3).all()


def test_casadi_expression_native_call_and_numpy_agree(states):
    pol = fit_polynomial_policy(table_of(states, switched(states, QUAD)), 2)
    f = pol.function()
    for x in np.vstack([states[:25], X_STAR, [[5.0, 2.5]]]):
        u = pol.batch(x[None])[0]
        np.testing.assert_allclose(np.array(f(x)).ravel(), u, rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(pol(x), u, rtol=1e-12, atol=1e-9)


@pytest.mark.skipif(compiler() is None, reason="needs a C compiler")
def test_generated_c_computes_the_policy(states, tmp_path):
    pol = fit_polynomial_policy(table_of(states, switched(states, QUAD)), 2)
    src = pol.generate_c(tmp_path / "policy.c")
    lib = tmp_path / "libpolicy.so"
    subprocess.run([compiler(), "-O2", "-shared", "-fPIC", str(src), "-o", str(lib), "-lm"], check=True)
    native = NativeFunction(lib, pol.function())
    for x in states[:20]:
        np.testing.assert_allclose(native(x)[0], pol.batch(x[None])[0], rtol=1e-12, atol=1e-9)


def test_save_and_load_every_kind(states, tmp_path):
    table = table_of(states, switched(states, QUAD))
    for pol in (fit_polynomial_policy(table, 1), fit_polynomial_policy(table, 2),
                fit_network_policy(table, hidden=(4,), restarts=1)):
        pol.save(tmp_path / pol.kind)
        back = load_policy(tmp_path / pol.kind)
        assert type(back) is type(pol) and back.kind == pol.kind and back.n_params == pol.n_params
        np.testing.assert_array_equal(back.batch(states), pol.batch(states))


def test_network_policy_fits_a_smooth_map(states):
    """Three networks (thesis 4.4.3.3): each control recovered to a small fraction of its range."""
    U = switched(states, QUAD)
    pol = fit_network_policy(table_of(states, U), hidden=(6,), restarts=1)
    assert isinstance(pol, NetworkPolicy) and pol.n_params == 3 * (2 * 6 + 6 + 6 + 1)
    err = np.abs(pol.batch(states) - U).max(axis=0)
    assert np.all(err < 5e-3 * np.ptp(U, axis=0)), err


def test_verification_is_one_exact_step_of_the_policy(states):
    pol = fit_polynomial_policy(table_of(states, switched(states, QUAD)), 1)
    X = verification_states(pol.context, 50, seed=1)
    assert np.all(QuadraticLyapunov(X_STAR, S0)(X) <= 1.0)
    v = verify(pol, X)
    r = step_map("hopper").batch(X, pol.batch(X))
    ly = QuadraticLyapunov(X_STAR, S0)
    np.testing.assert_array_equal(v.V_next[r.ok], ly(r.next_state[r.ok]))
    assert np.all(np.isinf(v.V_next[~r.ok]))
    h = v.histogram()
    assert sum(h["shares"]) + h["above"] + h["failed"] == pytest.approx(1.0)
    assert v.share_below(0.1) == pytest.approx(h["shares"][0])


@pytest.mark.parametrize("make, match", [
    (lambda t: fit_policy(t, "cubic"), "kind"),
    (lambda t: fit_policy(t, "quadratic", hidden=(4,)), "apply to kind='network' only"),
    (lambda t: fit_polynomial_policy(t, 3), "degree"),
    (lambda t: fit_polynomial_policy(Tabulation({**t.columns, "fixed_xdot": np.r_[4.0, t["fixed_xdot"][1:]]}, t.metadata), 1),
     "table"),
    (lambda t: fit_polynomial_policy(Tabulation({**t.columns, "status": np.full(len(t), "failed")}, t.metadata), 1), "table"),
    (lambda t: fit_polynomial_policy(t, 2).batch(np.zeros((3, 3))), "X must have columns"),
])
def test_bad_input_raises(states, make, match):
    with pytest.raises(ValueError, match=match):
        make(table_of(states, switched(states, QUAD)))


def test_rows_not_solved_are_left_out_of_the_fit(states):
    U = switched(states, QUAD)
    bad = U.copy()
    bad[:20] = 1e4                                       # garbage controls on rows that did not solve
    status = ["failed"] * 20 + ["solved"] * (len(states) - 20)
    pol = fit_polynomial_policy(table_of(states, bad, status), 2)
    assert isinstance(pol, PolynomialPolicy)
    np.testing.assert_allclose(pol.coef, QUAD, rtol=1e-9, atol=1e-9 * np.abs(QUAD).max())
