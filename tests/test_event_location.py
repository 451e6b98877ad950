"""Event location when the guard's rate vanishes at the grid state (optim/core/integrate.py).

Found on the ch. 7 grid (thesis 7.4.2.1): theta = 0.035, y = 1.01, Pb = Pt = 7 gives a stance so
short that the take-off guard 1 - l is crossed in the RK step that starts on the l' = 0 kink,
where d(1 - l)/dt = 0; the Henon step used to divide by it and returned a "successful" step
with a next apex of 1e27.  The independent scipy DOP853 reference (eqs 7.4-7.5) is the judge.
"""

import numpy as np
import pytest

from stepmap.failures import Failure

from stepmap.optim.core import reference
from stepmap.optim.core.step_map import step_map


@pytest.mark.parametrize("row", [(0.5, 1.01, 0.035, 7.0, 7.0), (0.8333, 1.01, 0.035, 6.2222, 5.4444),
                                 (1.0, 1.01, 0.035, 7.0, 6.2222)])
def test_short_stance_matches_reference(row):
    F = step_map("hopper_nondim")
    r = F(np.array(row[:2]), np.array(row[2:]))
    ref = reference.hopper_nondim_step(*row)
    assert r.failure == ref.failure
    np.testing.assert_allclose(r.next_vector, ref.next_state, rtol=0, atol=1e-7)
    assert r.outputs["t_stance"] == pytest.approx(ref.outputs["t_stance"], abs=1e-7)
    assert r.outputs["energy"] == pytest.approx(ref.outputs["energy"], abs=1e-7)


# -- guards that change sign between two grid states -----------------------------------------------
#: the compass gait of the event-location contract (docs/design-notes.md): near its unstable
#: period-one cycle the swing foot dips under the slope just after the legs pass each other, for less
#: than one RK step (0.1 sqrt(l/g) = 0.034 s)
CG = dict(M=12.0, m=4.0, l=1.1, a=0.7, gamma=0.06)
CG_CYCLE = (0.2672559732647897, -1.2447274030839808, -0.8434134220341252)   # fixed_point from the default guess


def _compass_samples():
    rng = np.random.default_rng(0)
    yield np.array(CG_CYCLE)
    for _ in range(3):
        yield np.array(CG_CYCLE) + 0.02 * rng.normal(size=3)


def test_compass_gait_matches_event_dense_reference():
    """Next state and step time agree to 1e-8 with an independent integration that locates every
    zero of the foot height on a 2 ms grid: no crossing is missed and none is invented."""
    F = step_map("compass_gait")
    p = F.model.parameter_vector(CG)
    h = 0.1 * np.sqrt(CG["l"] / 9.81)                       # the RK step
    dips = []
    for x in _compass_samples():
        ref = reference.compass_gait_step(*x, max_step=2e-3, **CG)
        got = F(x, [0.0], p)
        assert got.failure == ref.failure == Failure.NONE
        np.testing.assert_allclose(got.next_vector, ref.next_state, rtol=0, atol=1e-8)
        assert got.outputs["step_time"] == pytest.approx(ref.outputs["step_time"], abs=1e-8)
        assert got.grazes["swing"] == 0
        # the foot height vanishes at the legs passing, and the foot stays under the slope for a
        # while after it: a scuff (the foot never was above the slope while ahead), no strike
        assert ref.outputs["disabled_zeros"] >= 1
        dips += ref.outputs["disabled_dips"]
    assert min(dips) < h                                   # some of them shorter than one RK step


def test_scuff_is_skipped_from_mid_stance_with_the_swing_leg_behind():
    """The simplest walker from mid-stance with phi > 0 (the swing foot behind, after a large
    perturbation) passes the foot under the ground in mid-swing and strikes once it is ahead of
    the hip.  Three steps from theta_dot = -0.085 at gamma = 0.009 with the passive cycle's swing
    state; the second starts with phi > 0.  The scuffing variant takes the mid-swing zero."""
    from stepmap.optim.control.walker_control import passive_cycle

    cyc = passive_cycle()
    F, scuffing = step_map("simplest_walker"), step_map("simplest_walker", scuffing=True)
    x = np.array([-0.085, cyc.state["phi"], cyc.state["phi_dot"]])
    behind = 0
    for _ in range(3):
        ref = reference.walker_step(*x, max_step=0.01)
        got = F(x)
        assert got.ok and ref.failure == Failure.NONE
        np.testing.assert_allclose(got.next_vector, ref.next_state, rtol=0, atol=1e-8)
        assert got.outputs["t_to_strike"] == pytest.approx(ref.outputs["t_to_strike"], abs=1e-8)
        if x[1] > 0:
            behind += 1
            assert ref.outputs["disabled_zeros"] >= 1          # the scuff was passed over
            assert scuffing(x).failure == Failure.FLIGHT_PHASE
        x = ref.next_state
    assert behind >= 1


def _graze_step_map():
    """A model whose guard (t - center)^2 - depth dips under zero for 2 sqrt(depth), between two
    grid states of the integrator (h = 0.1): built through the declaration API and the printer."""

    import sympy as sp

    import stepmap
    from stepmap.optim.core.step_map import StepMap
    from stepmap.symbolic.model import ModelBuilder, t

    b = ModelBuilder("graze", "a guard that dips under zero briefly", "test of the event-location contract")
    depth = b.parameter("depth", 1e-4, "", (0, None), "depth of the dip")
    center = b.parameter("center", 0.55, "", (0, None), "time of the bottom of the dip")
    y_k = b.section_state("y", "", (None, None), "a state moving at unit rate", guess=0.0)
    y = sp.Symbol("y_s", real=True)
    b.enter({y: y_k})
    ph = b.numeric_phase("rise", (y,), "the only phase")
    ph.set_flow({y: 1})
    ph.event("dip", (t - center) ** 2 - depth, terminal=True, doc="the dip")
    ph.grid(1, max_duration=1.5, steps_per_scale=10, timeout_failure="EVENT_NOT_FOUND")
    ph.then({y_k: y})
    b.output("time", sp.Symbol("T_rise", real=True), "phase time")
    return StepMap(stepmap.load_model(b.freeze()), compile=False)


@pytest.mark.parametrize("depth", [1e-4, 1e-6, 1e-8])
@pytest.mark.parametrize("center", [0.55, 0.512, 0.598])
def test_a_dip_between_two_grid_states_is_located_and_called_a_graze(depth, center):
    """The guard is positive at every grid state (0.5 and 0.6 around the dip): the step is cut at
    the bottom of its Hermite interpolant and the crossing located, at center - sqrt(depth)."""
    F = _graze_step_map()
    r = F([0.0], [], F.parameters(depth=depth, center=center))
    assert r.ok
    assert r.outputs["time"] == pytest.approx(center - np.sqrt(depth), abs=1e-12)
    assert r.grazes == {"rise": 1}


# -- a real strike that is a short dip: the swing foot clips a bump ahead of the stance foot ----------
def _bump_walker(height: float, x_bump: float, width: float):
    """The simplest walker's swing (eqs 2.3-2.4, gamma = 0.009) up to the first foot contact with a
    Gaussian bump of ``height`` at ``x_bump`` (horizontal distance from the stance foot, in l): the
    guard is the foot height over the bump, enabled once the swing foot is ahead of the hip.  The
    section state is (theta, phi, theta_dot, phi_dot) at the start; the next state is the state at
    contact, the output ``time`` the contact time.  Built through the declaration API."""
    import sympy as sp

    import stepmap
    from stepmap.optim.core.step_map import StepMap
    from stepmap.symbolic.model import ModelBuilder

    b = ModelBuilder("bump_walker", "simplest walker swing to a bump", "test of the event-location contract")
    names = ("theta", "phi", "theta_dot", "phi_dot")
    ks = [b.section_state(n, "", (None, None), n, guess=0.0) for n in names]
    th, ph, thd, phd = zs = sp.symbols("th ph thd phd", real=True)
    b.enter(dict(zip(zs, ks)))
    swing = b.numeric_phase("swing", zs, "the swing over the bump")
    g = 0.009
    swing.set_flow({th: thd, ph: phd, thd: sp.sin(th - g),
                    phd: sp.sin(th - g) + (thd ** 2 - sp.cos(th - g)) * sp.sin(ph)})
    foot_x = sp.sin(th - ph) - sp.sin(th)
    swing.event("contact", sp.cos(th) - sp.cos(ph - th) - height * sp.exp(-((foot_x - x_bump) / width) ** 2),
                terminal=True, enabled=sp.sin(th - ph), doc="the foot touches the bump")
    swing.grid(1, max_duration=4.0, steps_per_scale=10)
    swing.then(dict(zip(ks, zs)))
    b.output("time", sp.Symbol("T_swing", real=True), "contact time")
    return StepMap(stepmap.load_model(b.freeze()), compile=False)


@pytest.mark.parametrize("depth", [1e-5, 3e-6])
def test_a_strike_that_dips_briefly_ahead_of_the_stance_foot_is_caught(depth):
    """Away from the legs' crossing (the scuff), a dip of the enabled guard is a real strike: the
    swing foot clips a narrow bump whose top is ``depth`` above the foot's path, below the guard
    for less than one RK step.  The step map stops there, agrees with an event-dense integration
    to 1e-8 in contact time and state, and reports the contact as a graze."""
    from scipy.integrate import solve_ivp
    from scipy.optimize import minimize_scalar

    from stepmap.optim.control.walker_control import passive_cycle

    c = passive_cycle()
    start = np.array([0.0, c.state["phi"], c.state["theta_dot"], c.state["phi_dot"]])
    g = 0.009
    def f(t, z):
        return [z[2], z[3], np.sin(z[0] - g), np.sin(z[0] - g) + (z[2] ** 2 - np.cos(z[0] - g)) * np.sin(z[1])]
    def height_of(z):
        return np.cos(z[0]) - np.cos(z[1] - z[0])
    def x_of(z):
        return np.sin(z[0] - z[1]) - np.sin(z[0])
    # the top of the foot's arc without the bump (ahead of the hip, before the strike); start the
    # swing so that it comes halfway between the grid states at t = 1.1 and 1.2 (h = 0.1)
    free = solve_ivp(f, (0, 2.0), start, rtol=1e-12, atol=1e-12, method="DOP853", dense_output=True)
    top = minimize_scalar(lambda t: -height_of(free.sol(t)), bounds=(0.5, 1.8), method="bounded",
                          options={"xatol": 1e-10}).x
    z0 = free.sol(top - 1.15)
    x_bump, clearance = x_of(free.sol(top)), height_of(free.sol(top))
    # a bump wider than the foot's travel in one RK step: the Hermite interpolant of the guard resolves it
    # (error h^4 max|g^(4)| / 384 below the depth), as the event-location contract asks
    width = 0.1
    height = clearance + depth            # the bump's top just above the path
    F = _bump_walker(height, x_bump, width)
    def guard(z):
        return height_of(z) - height * np.exp(-((x_of(z) - x_bump) / width) ** 2)
    hit = reference.first_enabled_crossing(f, z0, guard, lambda z: np.sin(z[0] - z[1]), 4.0, 1e-4)
    assert hit is not None                                          # at the bump, well before the strike
    # the guard is positive at the grid states 1.1 and 1.2 and dips below zero between them
    path = solve_ivp(f, (0, 1.2), z0, rtol=1e-12, atol=1e-12, method="DOP853", dense_output=True, max_step=1e-3)
    gs = guard(path.sol(np.linspace(1.1, 1.2, 20001)))
    assert hit.disabled_before == 0 and 1.1 < hit.t < 1.2
    assert gs[0] > 0 and gs[-1] > 0 and -10 * depth < gs.min() < 0
    r = F(z0, [], F.parameters())
    assert r.ok
    assert r.outputs["time"] == pytest.approx(hit.t, abs=1e-8)
    np.testing.assert_allclose(r.next_vector, hit.z, rtol=0, atol=1e-8)
    assert r.grazes == {"swing": 1}


# -- kernels inlined as SX or called as MX functions ----------------------------------------------
def test_inlined_kernels_give_the_same_step_and_derivatives(monkeypatch):
    """The hopper's stance kernels are inlined (integrate.inline, its straight-line C is the
    exact-map planner's inner loop); the same step with them called as MX functions (the walkers'
    form) agrees to round-off in values and in its AD Jacobian, at grid points of 7.4.2.1 that
    land, take off with the l' = 0 kink in the last RK step, and fail."""
    import casadi as ca

    from stepmap.optim.core import integrate
    from stepmap.optim.core.step_map import build_step_function

    F = step_map("hopper_nondim")
    assert all(integrate.PhaseIntegrator(F.model, i).inlined
               for i, ph in enumerate(F.model.meta.phases) if ph.is_numeric)
    monkeypatch.setattr(integrate, "INLINE_MAX_INSTRUCTIONS", 0)
    called = build_step_function(F.model)
    p = F.model.parameter_vector()
    x, u = ca.MX.sym("x", F.model.nx), ca.MX.sym("u", F.model.nu)

    def values_and_jacobian(f):
        xn, fail, y = f(x, u, p)[:3]
        out = ca.vertcat(xn, y)
        return ca.Function("f", [x, u], [out, fail, ca.jacobian(out, ca.vertcat(x, u))])

    inl, ref = values_and_jacobian(F.function), values_and_jacobian(called)
    for row in [(1.0, 1.1, 0.3, 1.0, 1.0), (0.5, 1.01, 0.035, 7.0, 7.0), (1.0, 1.1, 1.4, 1.0, 1.0)]:
        a, b = ([np.asarray(v, dtype=float) for v in f(row[:2], row[2:])] for f in (inl, ref))
        assert a[1] == b[1]                              # the same failure code
        np.testing.assert_allclose(a[0], b[0], rtol=1e-12, atol=1e-13, equal_nan=True)
        np.testing.assert_allclose(a[2], b[2], rtol=1e-10, atol=1e-11, equal_nan=True)


# -- the fold that skips the iterations after a phase's end ---------------------------------------
@pytest.mark.parametrize("n,block", [(23, 10), (20, 10), (7, 10), (23, 4)])
def test_skipping_fold_equals_the_plain_fold(n, block):
    """Blocks of iterations that start done are skipped whole; the result is the plain fold's for a
    step that leaves a done carry unchanged (a counter that stops at its target), the remainder
    block included, whether the target is reached in a full block, the remainder or never."""
    import casadi as ca

    from stepmap.optim.core.integrate import skipping_fold

    carry, par = ca.MX.sym("carry", 3), ca.MX.sym("par", 1)
    x, done, count = carry[0], carry[1], carry[2]
    grown = x + par[0]
    body = ca.vertcat(grown, grown >= 5.0, count + 1)
    step = ca.Function("count", [carry, par], [ca.if_else(done > 0.5, carry, body, True)])
    skipping, plain = skipping_fold(step, n, 1, block), step.fold(n)
    for rate in (0.3, 0.9, 2.5, 0.01):
        a = np.asarray(skipping([0, 0, 0], rate)).ravel()
        b = np.asarray(plain([0, 0, 0], rate)).ravel()
        np.testing.assert_array_equal(a, b)


def test_the_rk_tableau_is_scipys_dop853():
    """The tableau kept in optim/core/dop853.py (so that building a step map does not import
    scipy.integrate) is scipy's, bit for bit."""
    from scipy.integrate._ivp import dop853_coefficients as dc

    from stepmap.optim.core.integrate import tableau

    A, b, c = tableau()
    n = dc.N_STAGES
    np.testing.assert_array_equal(A, dc.A[:n, :n])
    np.testing.assert_array_equal(b, dc.B[:n])
    np.testing.assert_array_equal(c, dc.C[:n])
