"""Fixed points and Floquet multipliers against the thesis's printed values (thesis 2.5, 5.5)."""

import numpy as np
import pytest

from stepmap.failures import Failure
from stepmap.status import Status

from stepmap.optim.core.limit_cycle import continuation, fixed_point, floquet_multipliers
from stepmap.optim.core.step_map import step_map


def within_printed(value, printed, decimals):
    """The thesis truncates (2.5 prints -0.0593 for -0.05938): allow one unit of the last digit."""
    return abs(value - printed) <= 10.0 ** (-decimals)


def test_simplest_walker_passive_cycle_matches_thesis_2_5():
    """Thesis 2.5, gamma = 0.009: theta_dot0 = -0.0593, phi0 = -0.0532, phi_dot0 = -0.3397,
    phi^- = -0.4006, largest |eigenvalue| = 0.5891, A = 0.3711."""
    lc = fixed_point("simplest_walker", parameters={"gamma": 0.009})
    assert lc.ok and lc.residual < 1e-11
    assert within_printed(lc.state["theta_dot"], -0.0593, 4)
    assert within_printed(lc.state["phi"], -0.0532, 4)
    assert within_printed(lc.state["phi_dot"], -0.3397, 4)
    assert within_printed(lc.outputs["phi_at_strike"], -0.4006, 4)
    assert within_printed(lc.max_multiplier, 0.5891, 4)
    assert within_printed(lc.jacobian[0, 0], 0.3711, 4)


def test_simplest_walker_cycle_from_another_guess_is_the_same():
    a = fixed_point("simplest_walker", state=[-0.05, -0.1, -0.3])
    b = fixed_point("simplest_walker")
    assert a.ok and b.ok
    np.testing.assert_allclose(list(a.state.values()), list(b.state.values()), atol=1e-10)


def test_hopper_fixed_points_match_thesis_5_5():
    """5.5.1: {5, 1.3} needs theta = 0.3465, maximum eigenvalue 1.33; 5.5.2: {2, 1.3}: 0.1603."""
    a = fixed_point("hopper", [5.0, 1.3], free=("theta",))
    assert a.ok and a.residual < 1e-10
    assert abs(a.controls["theta"] - 0.3465) <= 1e-4
    assert abs(np.abs(a.nontrivial_multipliers()).max() - 1.33) <= 5e-3
    assert abs(np.abs(a.multipliers).min() - 1.0) < 1e-8        # conservative: one unit multiplier
    b = fixed_point("hopper", [2.0, 1.3], free=("theta",))
    assert b.ok and abs(b.controls["theta"] - 0.1603) <= 1e-4


def test_hopper_cycle_is_periodic_when_re_stepped():
    lc = fixed_point("hopper", [3.4, 1.6], free=("theta",))
    r = step_map("hopper")([3.4, 1.6], lc.controls)
    np.testing.assert_allclose(r.next_vector, [3.4, 1.6], atol=1e-10)


def test_compass_gait_has_a_stable_passive_cycle():
    """Goswami et al. 1998 / Drake defaults: a passive period-one gait with |multipliers| < 1."""
    lc = fixed_point("compass_gait")
    assert lc.ok and lc.residual < 1e-10
    assert lc.max_multiplier < 1
    assert lc.state["theta"] > 0 and lc.state["theta_dot"] < 0
    m = floquet_multipliers("compass_gait", list(lc.state.values()), [0.0])
    np.testing.assert_allclose(np.abs(m), np.abs(lc.multipliers), rtol=1e-10)


def test_fixed_point_reports_failure_status():
    lc = fixed_point("hopper", [5.0, 0.5], free=("theta",))              # apex below the leg: no cycle
    assert not lc.ok and lc.status is Status.STEP_FAILED and lc.failure == Failure.NO_TOUCHDOWN


def test_fixed_point_rejects_unknown_free_names():
    with pytest.raises(ValueError, match="free"):
        fixed_point("hopper", [5, 1.3], free=("angle",))


# -- regressions: free controls in any order, singular Newton matrices, stability ----------------
def test_free_controls_in_any_order():
    """Free controls that do not come first in declaration order (theta, Pb, Pt) solve the same
    cycle: free=("Pt", "theta") from a perturbed start returns the passive cycle (Pt = 0)."""
    a = fixed_point("hopper", [5.0, 1.3], free=("theta",))
    u0 = dict(a.controls, theta=a.controls["theta"] + 0.01, Pt=20.0)
    for free in (("Pt", "theta"), ("theta", "Pt")):
        b = fixed_point("hopper", [5.0, 1.3], u0, free=free)
        assert b.ok and b.residual < 1e-10, (free, b.message)
        assert b.controls["theta"] == pytest.approx(a.controls["theta"], abs=1e-8)
        assert abs(b.controls["Pt"]) < 1e-5


def test_one_free_control_behind_others():
    """free=("Pt",) alone (the last control) used to index a one-column Jacobian with column 2."""
    a = fixed_point("hopper", [5.0, 1.3], free=("theta",))
    b = fixed_point("hopper", [5.0, 1.3], dict(a.controls, Pt=30.0), free=("Pt",))
    assert b.status in (Status.SOLVED, Status.FAILED, Status.MAX_ITERATIONS)
    r = step_map("hopper")([5.0, 1.3], b.controls)
    assert r.ok and abs(b.residual - np.abs(r.next_vector - [5.0, 1.3]).max()) < 1e-12


def _toy_with_a_carried_state():
    """A user model whose second section state is carried through the step unchanged: its
    multiplier is exactly 1, so the Newton matrix dF/dx - I is exactly singular."""
    import sympy as sp

    from stepmap.optim.core.step_map import StepMap
    from stepmap.symbolic.model import ModelBuilder
    import stepmap

    b = ModelBuilder("carried", doc="a contraction in a and a carried b", thesis="test")
    k = b.parameter("k", 0.5, "", (0, 1), "contraction")
    a_k = b.section_state("a", guess=0.3)
    b_k = b.section_state("b", guess=0.1)
    a, c = sp.symbols("a c", real=True)
    b.enter({a: a_k, c: b_k})
    ph = b.closed_form_phase("jump", (a, c))
    ph.solution(sp.Integer(1), {a: k * a + 1})
    ph.then({a_k: a, b_k: c})
    return StepMap(stepmap.load_model(b.freeze()))


def test_singular_newton_matrix_returns_a_status():
    lc = fixed_point(_toy_with_a_carried_state(), settle=0)
    assert lc.status is Status.SINGULAR and not lc.ok and "singular" in lc.message.lower()


def test_stability_is_reported():
    """The compass gait's cycle at M = 12, m = 4, l = 1.1, a = 0.7, gamma = 0.06 is unstable
    (|lambda| about 4.8): Newton converges, and the result says it is not stable.  Its swing foot
    dips under the slope ahead of the stance foot as the legs pass, a failed step by default: the
    cycle is the declared variant's that ignores the dip."""
    lc = fixed_point(step_map("compass_gait", under_slope="ignore"), parameters=UNSTABLE, settle=0)
    assert lc.ok and lc.max_multiplier > 1 and not lc.stable
    assert lc.as_json()["stable"] is False
    assert fixed_point("compass_gait").stable


UNSTABLE = {"M": 12.0, "m": 4.0, "l": 1.1, "a": 0.7, "gamma": 0.06}


def test_continuation_follows_the_compass_gait_in_the_slope():
    """From the stable default cycle up the slope: every member periodic on the exact map, and
    the largest multiplier changes continuously along the family."""
    fam = continuation("compass_gait", "gamma", np.linspace(0.0525, 0.062, 5))
    assert fam.ok, fam.message
    assert len(fam.cycles) == 5 and all(c.ok and c.residual < 1e-10 for c in fam.cycles)
    F = step_map("compass_gait")
    for g, c in zip(fam.values, fam.cycles):
        assert c.parameters["gamma"] == pytest.approx(g)
        x = np.array(list(c.state.values()))
        np.testing.assert_allclose(F(x, [0.0], F.parameters(gamma=g)).next_vector, x, atol=1e-10)
    assert np.all(np.abs(np.diff(fam.max_multipliers)) < 0.5)


def test_continuation_stops_and_reports_a_failure():
    """A jump to a slope far outside the family: halved three times, then the family stops with
    a status and a message, every cycle it kept still periodic."""
    fam = continuation("compass_gait", "gamma", [0.0525, 0.45])
    assert not fam.ok and fam.status is not Status.SOLVED and fam.message
    assert fam.values[0] == 0.0525 and all(v < 0.45 for v in fam.values)
    assert all(c.ok and c.residual < 1e-10 for c in fam.cycles)
    with pytest.raises(ValueError, match="name"):
        continuation("compass_gait", "slope", [0.05])
    with pytest.raises(ValueError, match="free"):
        continuation("hopper", "theta", [0.3], [5.0, 1.3], free=("theta",))
