"""Walker controllers of thesis ch. 2-3: nominal cycles, OCLF / dead-beat, pole placement.

Published anchors (thesis 2.5, printed to 4 decimals, truncated) are compared with a tolerance of
one unit in the last printed digit.  The OCLF is solved on the energy map of eqs 2.12-2.13; with
the inner loop on and h = 0 the controlled step map's theta_dot equals that map up to the
integration error (tested below to 1e-7; measured ~1e-9), because the stance dynamics do not see
the swing leg and the foot strikes exactly at phi^- at the predicted time of eq 2.19.
"""

import math

import numpy as np
import pytest

from stepmap.failures import Failure
from stepmap.optim.control import walker_control as wc
from stepmap.optim.studies.robustness import rollout


@pytest.fixture(scope="module")
def cycle():
    return wc.passive_cycle()


@pytest.fixture(scope="module")
def kuo():
    return wc.kuo_nominal_cycle()


def _rows(thd, cycle):
    return np.array([[v, cycle.state["phi"], cycle.state["phi_dot"]] for v in thd])


def test_passive_cycle_matches_thesis(cycle):
    """Thesis 2.5: theta_dot_0 = -0.0593, phi_0 = -0.0532, phi_dot_0 = -0.3397, phi^- = -0.4006,
    largest multiplier 0.5891, A = 0.3711 (4 decimals, truncated)."""
    assert cycle.ok
    for ours, printed in [(cycle.state["theta_dot"], -0.0593), (cycle.state["phi"], -0.0532),
                          (cycle.state["phi_dot"], -0.3397), (cycle.controls["phi_minus"], -0.4006),
                          (abs(cycle.multipliers[0]), 0.5891),
                          (wc.EigenvalueController(cycle, 0.9, A="passive").A, 0.3711)]:
        assert math.trunc(ours * 1e4) / 1e4 == pytest.approx(printed, abs=1.01e-4)
    assert cycle.outputs["hip_work"] == 0


def test_energy_map_is_eqs_2_12_2_13_and_3_10_3_11(cycle, kuo):
    """The generated energy map against the printed equations at random points."""
    rng = np.random.default_rng(0)
    for cyc, gamma, with_push in ((cycle, 0.009, False), (kuo, 0.0, True)):
        ctl = wc.OCLFController(cyc, 1.0)
        thd = rng.uniform(-0.8, -0.02, 20)
        phi = rng.uniform(-0.9, -0.1, 20)
        P = rng.uniform(0, 0.4, 20) if with_push else np.zeros(20)
        U = np.c_[phi, P] if with_push else phi[:, None]
        ours = ctl.energy.evaluate(thd, U)[0]
        thd_m = -np.sqrt(thd**2 + 2 * (np.cos(gamma) - np.cos(phi / 2 - gamma)))               # 2.12 / 3.10
        printed = (thd_m * np.cos(phi) + P * np.sin(phi))**2 + 2 * (np.cos(phi / 2 + gamma) - np.cos(gamma))
        np.testing.assert_allclose(ours, printed, rtol=1e-12, atol=1e-14)


def test_B_as_printed_at_the_printed_fixed_point(cycle):
    """Thesis 2.5: B = -0.4026.  At our fixed point dF/dphi^- = -0.40241; at the thesis's rounded
    fixed point (theta_dot_0 = -0.0593, phi^- = -0.4006) it is -0.40266, printed (truncated) -0.4026."""
    e = wc.EigenvalueController(cycle, 0.9)
    assert e.B == pytest.approx(-0.40241, abs=1e-5)
    E, dU, _, _ = e.energy.evaluate(np.array([-0.0593]), np.array([[-0.4006]]))
    B_printed_point = dU[0, 0] / (2 * -np.sqrt(E[0]))
    assert math.trunc(B_printed_point * 1e4) / 1e4 == pytest.approx(-0.4026, abs=1e-9)


@pytest.mark.parametrize("c", [1.0, 0.5, 0.25, 0.9])
def test_oclf_rate_on_energy_map_and_full_step(cycle, c):
    """Eq 2.17: |theta_dot_{k+1} - theta_dot_0| = sqrt(1 - c) |theta_dot_k - theta_dot_0| (c = 1:
    the fixed point in one step), exactly on the energy map and to 1e-7 on the controlled step."""
    ctl = wc.OCLFController(cycle, c)
    X = _rows([-0.5, -0.3, -0.12, -0.04], cycle)
    sol = ctl.solve(X)
    d0 = X[:, 0] - ctl.theta_dot_0
    assert sol.exact.all()
    np.testing.assert_allclose(sol.predicted - ctl.theta_dot_0, math.sqrt(1 - c) * d0, atol=1e-12)
    roll = rollout(ctl.F, ctl, X, 4, parameters=ctl.parameters())
    assert roll.survived.all()
    d = roll.states[:, :, 0] - ctl.theta_dot_0
    np.testing.assert_allclose(d[:, 1:], math.sqrt(1 - c) * d[:, :-1], atol=1e-7)


def test_push_off_dead_beat_kuo(kuo):
    """Eq 3.19, c = 1: the push-off alone returns the Kuo walker to theta_dot_0 in one step from
    a slower state (a faster one needs a negative push-off: saturated at 0, not exact)."""
    ctl = wc.OCLFController(kuo, 1.0, control="P")
    sol = ctl.solve(np.array([[-0.3, 0, 0], [-0.7, 0, 0]]))
    assert sol.exact.tolist() == [True, False] and sol.controls[1, 1] == 0
    r = ctl.F(np.array([-0.3, kuo.state["phi"], kuo.state["phi_dot"]]), sol.controls[0], ctl.parameters())
    assert r.next_state["theta_dot"] == pytest.approx(kuo.state["theta_dot"], abs=1e-7)
    assert sol.controls[0, 0] == kuo.controls["phi_minus"]          # foot placement held at phi_0^-


@pytest.mark.parametrize("c", [0.9, 0.5])
def test_eigenvalue_controller_places_the_eigenvalue(cycle, c):
    """Eqs 2.21-2.23: with A from the energy map the controlled walker's linearised eigenvalue is
    sqrt(1 - c); with the thesis's A (full passive map) it is A_energy - B K instead."""
    e = wc.EigenvalueController(cycle, c, A="energy")
    assert abs(wc.closed_loop_multipliers(e)[0]) == pytest.approx(math.sqrt(1 - c), abs=1e-6)
    p = wc.EigenvalueController(cycle, c, A="passive")
    assert p.K == pytest.approx((0.37111 - math.sqrt(1 - c)) / p.B, rel=1e-4)
    lam = abs(wc.closed_loop_multipliers(p)[0])
    assert lam == pytest.approx(p.A_energy - p.B * p.K, abs=1e-6)
    assert abs(lam - math.sqrt(1 - c)) > 0.1
    # the OCLF's linearisation is the same pole
    assert abs(wc.closed_loop_multipliers(wc.OCLFController(cycle, c))[0]) == pytest.approx(math.sqrt(1 - c), abs=1e-5)


def test_kuo_nominal_cycle(kuo):
    """3.5.1: a passive-swing cycle (zero hip work) at speed 0.41 with k = 2.11, periodic."""
    assert kuo.ok and kuo.parameters["k"] == 2.11 and kuo.parameters["actuated"] == 0
    F = wc.walker_model("kuo_walker")
    m = F.model
    r = F(m.state_vector(kuo.state), m.control_vector(kuo.controls), m.parameter_vector(kuo.parameters))
    np.testing.assert_allclose(r.next_vector, m.state_vector(kuo.state), atol=1e-9)
    assert r.outputs["hip_work"] == 0 and r.outputs["speed"] == pytest.approx(0.41, abs=1e-10)
    assert kuo.controls["P"] > 0 and kuo.controls["phi_minus"] == pytest.approx(r.outputs["phi_at_strike"])
    assert abs(kuo.multipliers[0]) < 1                                # stable
    assert r.outputs["push_off_work"] == pytest.approx(kuo.controls["P"]**2 / 2)


def test_kuo_cycle_family_follows_the_nominal_branch(kuo):
    """Continuation in speed from the 3.5.1 cycle: every member is periodic on the exact map at
    its speed, passive in the swing (zero hip work), and the family changes continuously
    (neighbouring members' states within a few substeps' change of each other)."""
    speeds = [0.395, 0.40, 0.42]
    family = wc.kuo_cycle_family(kuo, speeds, speed=0.41)
    assert list(family) == [0.395, 0.40, 0.41, 0.42] and family[0.41] is kuo
    F = wc.walker_model("kuo_walker")
    m = F.model
    states = []
    for v, c in family.items():
        assert c.ok, c.message
        x = m.state_vector(c.state)
        r = F(x, m.control_vector(c.controls), m.parameter_vector(c.parameters))
        np.testing.assert_allclose(r.next_vector, x, atol=1e-9)
        assert r.outputs["speed"] == pytest.approx(v, abs=1e-10) and r.outputs["hip_work"] == 0
        states.append(np.r_[x, c.controls["P"]])
    assert np.abs(np.diff(states, axis=0)).max() < 0.1
    with pytest.raises(ValueError, match="substep"):
        wc.kuo_cycle_family(kuo, speeds, speed=0.41, substep=0.0)


def test_belief_changes_the_controller_model_only(cycle):
    """Fig. 6: the controller believes gamma = 0.01; the plant keeps gamma = 0.009."""
    ctl = wc.OCLFController(cycle, 1.0, belief={"gamma": 0.01})
    assert ctl.parameters()[ctl.model.parameter_names.index("gamma")] == 0.009
    x = _rows([-0.2], cycle)
    assert ctl(x)[0, 0] != wc.OCLFController(cycle, 1.0)(x)[0, 0]


def test_model_error_shortfall_explains_fig6_ordering(cycle):
    """Fig. 6 (our reading, see walker-model-error): with gamma believed 0.01 every step falls short
    by about delta, so the error settles near delta / (1 - sqrt(1 - c)): dead-beat (c = 1) settles one
    delta slower than the cycle, c = 0.25 loses its speed and falls backwards without step-downs."""
    delta = wc.belief_shortfall(cycle, 0.01)
    assert 0 < delta < abs(cycle.state["theta_dot"]) / 2            # slower (theta_dot < 0 walks forward)
    x0 = np.array([[cycle.state["theta_dot"], cycle.state["phi"], cycle.state["phi_dot"]]])

    def walk(c, n):
        ctl = wc.OCLFController(cycle, c, belief={"gamma": 0.01})
        x, rates = x0.copy(), []
        for _ in range(n):
            b = ctl.F.batch(x, ctl(x), ctl.parameters())
            if b.failure[0] != 0:
                return rates, int(b.failure[0])
            x = b.next_state
            rates.append(float(x[0, 0]))
        return rates, 0

    rates, fail = walk(1.0, 8)
    assert fail == 0 and rates[-1] == pytest.approx(cycle.state["theta_dot"] + delta, abs=5e-4)
    rates, fail = walk(0.25, 20)
    assert Failure(fail) == Failure.FELL_BACKWARDS and rates == sorted(rates)   # slower every step, then falls


def test_bad_input(cycle):
    for c in (0.0, -0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="c must be"):
            wc.OCLFController(cycle, c)
        with pytest.raises(ValueError, match="c must be"):
            wc.EigenvalueController(cycle, c)
    with pytest.raises(ValueError, match="control"):
        wc.OCLFController(cycle, 0.5, control="P")                    # the simplest walker has no push-off
    with pytest.raises(ValueError, match="control"):
        wc.OCLFController(cycle, 0.5, control="tau")
    with pytest.raises(ValueError, match="A must be"):
        wc.EigenvalueController(cycle, 0.5, A="full")
    with pytest.raises(ValueError, match="infeasible"):
        wc.OCLFController(cycle, 0.5, infeasible="ignore")
    with pytest.raises(ValueError, match="unknown parameter"):
        wc.OCLFController(cycle, 0.5, belief={"slope": 0.01})
    with pytest.raises(ValueError, match="measured"):
        wc.OCLFController(cycle, 0.5)(np.zeros((2, 2)))
    with pytest.raises(ValueError, match="not a mid-stance walker"):
        wc.walker_model("hopper")
    with pytest.raises(ValueError, match="speed"):
        wc.kuo_nominal_cycle(speed=-1)
