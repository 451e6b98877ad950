"""The exact step map: agreement with independent DOP853 integrations, event certificates,
AD Jacobians, batch = single calls, failure codes."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from stepmap.failures import Failure
from stepmap.optim.core import reference as R
from stepmap.optim.core.step_map import step_map

STATE_RTOL = 1e-8        # the bound; measured ~1e-11 (hoppers), ~1e-12 (walkers)


def _close(a, b, rtol):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert np.all(np.abs(a - b) <= rtol * np.maximum(1.0, np.abs(b))), (a, b, np.abs(a - b))


def both_succeeded(F, reference, X, U):
    """(stepmap batch row, reference step) for the samples where both succeed."""
    for x, u in zip(X, U):
        ref = reference(x, u)
        got = F.batch(x[None], u[None])
        if ref.failure == Failure.NONE and got.ok[0]:
            yield got, ref


def hopper_samples(rng, n):
    X = np.c_[rng.uniform(1.5, 6.0, n), rng.uniform(1.05, 1.8, n)]
    U = np.c_[rng.uniform(0.05, 0.45, n), rng.uniform(0, 2500, n), rng.uniform(0, 2500, n)]
    return X, U


@pytest.mark.parametrize("switch", ["ydot", "ldot"])
def test_hopper_matches_dop853(switch, rng):
    F = step_map("hopper", switch=switch)
    X, U = hopper_samples(rng, 25)
    compared = 0
    for got, ref in both_succeeded(F, lambda x, u: R.hopper_step(*x, *u, switch=switch), X, U):
        compared += 1
        _close(got.next_state[0], ref.next_state, STATE_RTOL)
        for k in ("step_length", "t_fall", "t_compression", "t_restitution", "t_rise"):
            _close(got.output(k)[0], ref.outputs[k], STATE_RTOL)
        # work integrals of sqrt(a^2 + eps^2): at a located kink a = 0 one RK stage samples the
        # eps-high, ~eps/|da/dt|-wide bump of the smoothed |a|, an error of order eps * h per kink
        # (~1e-5 J of ~1e3 J); exact |a| (eps = 0) agrees at 1e-8 (next test)
        total = ref.outputs["E_k"] + ref.outputs["E_b"] + ref.outputs["E_t"]
        for k in ("E_k", "E_b", "E_t"):
            assert abs(got.output(k)[0] - ref.outputs[k]) < 1e-7 * total, k
        _close(got.output("mcot")[0], ref.outputs["mcot"], 1e-7)
    assert compared >= 12


def test_hopper_work_integrals_are_exact_without_smoothing(rng):
    """With eps = 0 the kinks of |F ldot| are located exactly: agreement at 1e-8 relative."""
    F = step_map("hopper")
    p = F.parameters(eps=0.0)
    X, U = hopper_samples(rng, 12)
    for x, u in zip(X, U):
        ref = R.hopper_step(*x, *u, eps=0.0)
        got = F.batch(x[None], u[None], p)
        if ref.failure == Failure.NONE and got.ok[0]:
            for k in ("E_k", "E_b", "E_t", "mcot"):
                _close(got.output(k)[0], ref.outputs[k], 1e-8)


def test_hopper_nondim_matches_dop853(rng):
    F = step_map("hopper_nondim")
    X = np.c_[rng.uniform(0.5, 2, 25), rng.uniform(1.01, 1.5, 25)]
    U = np.c_[rng.uniform(0.035, 0.6, 25), rng.uniform(0, 4, 25), rng.uniform(0, 4, 25)]
    compared = 0
    for got, ref in both_succeeded(F, lambda x, u: R.hopper_nondim_step(*x, *u), X, U):
        compared += 1
        _close(got.next_state[0], ref.next_state, STATE_RTOL)
        for k in ("energy", "step_length", "t_fall", "t_stance", "t_rise"):
            _close(got.output(k)[0], ref.outputs[k], STATE_RTOL)
    assert compared >= 8


@pytest.mark.parametrize("model,kw", [("simplest_walker", {}), ("kuo_walker", {"gamma": 0.0, "k": 2.11})])
def test_passive_walkers_match_dop853(model, kw, rng):
    F = step_map(model)
    compared = 0
    for _ in range(8):
        # (phi near 0 at mid-stance starts a degenerate, grazing "step" of a few hundredths)
        x = np.array([rng.uniform(-0.4, -0.1), rng.uniform(-0.2, -0.05), rng.uniform(-0.6, -0.1)])
        if model == "kuo_walker":
            u = np.array([-0.4, rng.uniform(0, 0.2)])
            ref = R.walker_step(*x, P=u[1], **kw)
        else:
            u = np.array([-0.4])
            ref = R.walker_step(*x, gamma=0.009)
        got = F.batch(x[None], u[None])
        # (the reference has no path checks: a flight phase, eq 2.10, only fails here)
        if ref.failure == Failure.NONE and got.ok[0]:
            compared += 1
            _close(got.next_state[0], ref.next_state, STATE_RTOL)
            for k in ("step_time", "t_to_strike", "phi_at_strike", "step_length"):
                _close(got.output(k)[0], ref.outputs[k], STATE_RTOL)
    assert compared >= 3


def test_compass_gait_matches_dop853_of_its_flow():
    """The generated compass-gait flow integrated by scipy to the same guard and impact."""
    F = step_map("compass_gait")
    fns, m = F.model.functions, F.model
    p = m.parameter_vector()
    x = np.array([0.26, -1.15, -0.8])
    u = np.array([0.0])
    c = fns["constants"](x, u, p)
    z0 = np.asarray(fns["entry"](x, u, p, c)[0]).ravel()
    def f(t, z):
        return np.asarray(fns["swing_flow"](z, t, c, u, p)[0]).ravel()

    def guard(t, z):
        g, _, en = fns["swing_events"](z, t, c, u, p)
        return float(g[0]) if float(en[0]) > 0 else 1.0
    guard.terminal, guard.direction = True, -1
    sol = solve_ivp(f, (0, 3), z0, method="DOP853", rtol=1e-12, atol=1e-12, events=guard)
    z_end = sol.y_events[0][0]
    want = np.asarray(fns["swing_transition"](z_end, sol.t_events[0][0], c, u, p)[0]).ravel()
    got = F(x, u)
    assert got.ok
    _close(got.next_vector, want, STATE_RTOL)
    _close(got.outputs["step_time"], sol.t_events[0][0], STATE_RTOL)


@pytest.mark.parametrize("model", ["hopper", "hopper_nondim", "simplest_walker", "kuo_walker", "compass_gait"])
def test_terminal_guards_vanish_at_phase_ends(model):
    """Certificate: each numeric phase ends exactly on its terminal guard."""
    F = step_map(model)
    m = F.model
    x = m.state_guess
    u = m.control_vector()
    if model.startswith("hopper"):
        u = m.control_vector(theta=0.3 if model == "hopper" else 0.25)
    assert F(x, u).ok
    ends = F.phase_ends(x, u)
    p = m.parameter_vector()
    c = m.functions["constants"](x, u, p)
    for ph in m.meta.phases:
        if not ph.is_numeric:
            continue
        k = ph.terminal_event
        g = np.asarray(m.functions[f"{ph.name}_events"](ends[ph.name], 0, c, u, p)[0]).ravel()
        assert abs(g[k]) < 1e-10, (ph.name, g[k])


def test_passive_hopper_conserves_energy():
    """Certificate: Pb = Pt = 0, no damping: apex energy 0.5 m xdot^2 + m g y is conserved."""
    F = step_map("hopper")
    for x, th in (([5.0, 1.3], 0.3), ([3.0, 1.5], 0.2), ([4.0, 1.1], 0.33)):
        r = F(x, [th, 0, 0])
        assert r.ok
        e0 = 0.5 * x[0] ** 2 + 10 * x[1]
        e1 = 0.5 * r.next_state["xdot"] ** 2 + 10 * r.next_state["y"]
        assert abs(e1 - e0) < 1e-10 * e0


@pytest.mark.parametrize("model", ["hopper", "simplest_walker"])
def test_jacobian_matches_central_differences(model):
    """AD through the located events (saltation-correct) against finite differences of the map."""
    F = step_map(model)
    if model == "hopper":
        x, u = np.array([4.6, 1.35]), np.array([0.31, 400.0, 150.0])
    else:
        x, u = np.array([-0.06, -0.05, -0.34]), np.array([-0.4])
    J = F.jacobian(x, u)
    h = 1e-6
    for j in range(len(x)):
        d = np.zeros_like(x)
        d[j] = h * max(1.0, abs(x[j]))
        fd = (F(x + d, u).next_vector - F(x - d, u).next_vector) / (2 * d[j])
        np.testing.assert_allclose(J.dx_dx[:, j], fd, rtol=2e-5, atol=2e-6)
    for j in range(len(u)):
        d = np.zeros_like(u)
        d[j] = h * max(1.0, abs(u[j]))
        fd = (F(x, u + d).next_vector - F(x, u - d).next_vector) / (2 * d[j])
        np.testing.assert_allclose(J.dx_du[:, j], fd, rtol=2e-5, atol=2e-6)


def test_batch_equals_single_calls(rng):
    F = step_map("hopper")
    X, U = hopper_samples(rng, 600)          # spans several chunks and threads
    b = F.batch(X, U)
    for i in rng.choice(len(X), 15, replace=False):
        r = F(X[i], U[i])
        assert b.failure[i] == int(r.failure)
        if r.ok:
            np.testing.assert_array_equal(b.next_state[i], r.next_vector)
            np.testing.assert_array_equal(b.outputs[i], list(r.outputs.values()))


def test_small_batches_equal_the_chunked_path(rng):
    """Rows after the full chunks go in SMALL_CHUNK-row chunks: the same numbers, bit for bit, as
    the full chunks (failures and NaN rows included)."""
    from stepmap.optim.core.step_map import BATCH_CHUNK, SMALL_CHUNK

    F = step_map("hopper")
    n = SMALL_CHUNK + 5
    X, U = hopper_samples(rng, BATCH_CHUNK)
    X[2, 1], U[4, 0] = 0.3, np.nan
    big, small = F.batch(X, U), F.batch(X[:n], U[:n])
    for k in ("next_state", "failure", "outputs", "durations"):
        np.testing.assert_array_equal(getattr(small, k), getattr(big, k)[:n], err_msg=k)
    assert small.failure[2] != 0 and small.failure[4] == int(Failure.NON_FINITE_INPUT)


def test_failure_codes_not_exceptions():
    F = step_map("hopper")
    cases = [([5.0, 0.8], [0.3, 0, 0], Failure.NO_TOUCHDOWN),                # apex below touchdown height
             ([2.254, 1.66], [0.762, 1003.0, 1948.3], Failure.FELL_BACKWARDS),  # slow with a far foot
             ([5.33, 2.119], [1.2, 696.5, 1176.7], Failure.BELOW_GROUND),       # leg near horizontal
             # foot behind, leg lengthening at touchdown: takes off at once (the scipy reference
             # agrees; before the take-off guard counted only when it started above zero)
             ([4.335, 0.988], [-0.164, 1006.9, 2797.3], Failure.TOOK_OFF_DOWNWARDS),
             ([4.707, 1.685], [-0.161, 696.6, 905.0], Failure.TOOK_OFF_DOWNWARDS),   # foot behind the body
             ([5.242, 1.508], [0.066, 1880.4, 3237.2], Failure.APEX_BELOW_LEG_LENGTH)]
    for x, u, code in cases:
        r = F(x, u)
        assert r.failure == code, (x, u, r.failure)
        assert np.isnan(r.next_vector).all()
    W = step_map("simplest_walker")
    assert W([-1.2, -0.05, -0.3], [-0.4]).failure == Failure.FLIGHT_PHASE   # eq 2.10: theta_dot^2 > cos(gamma)
    b = F.batch(np.array([[5.0, 1.3], [np.nan, 1.3]]), np.array([[0.3, 0, 0], [0.3, 0, 0]]))
    assert b.failure.tolist() == [0, int(Failure.NON_FINITE_INPUT)]


def test_bad_input_raises_naming_the_argument():
    F = step_map("hopper")
    with pytest.raises(ValueError, match="state"):
        F([5.0], [0.3, 0, 0])
    with pytest.raises(ValueError, match="controls"):
        F([5.0, 1.3], [0.3, 0])
    with pytest.raises(ValueError, match="unknown state"):
        F({"xdot": 5.0, "height": 1.3}, None)
    with pytest.raises(ValueError, match="unknown parameter"):
        F([5.0, 1.3], [0.3, 0, 0], {"mass": 80})
    with pytest.raises(ValueError, match="xdot"):
        F([np.nan, 1.3], [0.3, 0, 0])
    with pytest.raises(ValueError, match="parameter k"):
        F.parameters(k=-1.0)
    with pytest.raises(ValueError, match="unknown model"):
        step_map("biped")
    with pytest.raises(ValueError, match="X must have shape"):
        F.batch(np.zeros((3, 3)), np.zeros((3, 3)))
