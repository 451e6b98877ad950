"""Fixed points and Floquet multipliers against the thesis's printed values (thesis 2.5, 5.5)."""

import numpy as np
import pytest

from stepmap.optim.core.limit_cycle import fixed_point, floquet_multipliers, hopper_fixed_point
from stepmap.optim.core.step_map import step_map


def within_printed(value, printed, decimals):
    """The thesis truncates (2.5 prints -0.0593 for -0.05938): allow one unit of the last digit."""
    return abs(value - printed) <= 10.0 ** (-decimals)


def test_simplest_walker_passive_cycle_matches_thesis_2_5():
    """Thesis 2.5, gamma = 0.009: theta_dot0 = -0.0593, phi0 = -0.0532, phi_dot0 = -0.3397,
    phi^- = -0.4006, largest |eigenvalue| = 0.5891, A = 0.3711."""
    lc = fixed_point("simplest_walker", parameters={"gamma": 0.009})
    assert lc.converged and lc.residual < 1e-11
    assert within_printed(lc.state["theta_dot"], -0.0593, 4)
    assert within_printed(lc.state["phi"], -0.0532, 4)
    assert within_printed(lc.state["phi_dot"], -0.3397, 4)
    assert within_printed(lc.outputs["phi_at_strike"], -0.4006, 4)
    assert within_printed(lc.max_multiplier, 0.5891, 4)
    assert within_printed(lc.jacobian[0, 0], 0.3711, 4)


def test_simplest_walker_cycle_from_another_guess_is_the_same():
    a = fixed_point("simplest_walker", state=[-0.05, -0.1, -0.3])
    b = fixed_point("simplest_walker")
    assert a.converged and b.converged
    np.testing.assert_allclose(list(a.state.values()), list(b.state.values()), atol=1e-10)


def test_hopper_fixed_points_match_thesis_5_5():
    """5.5.1: {5, 1.3} needs theta = 0.3465, maximum eigenvalue 1.33; 5.5.2: {2, 1.3}: 0.1603."""
    a = hopper_fixed_point(5.0, 1.3)
    assert a.converged and a.residual < 1e-10
    assert abs(a.controls["theta"] - 0.3465) <= 1e-4
    assert abs(np.abs(a.nontrivial_multipliers()).max() - 1.33) <= 5e-3
    assert abs(np.abs(a.multipliers).min() - 1.0) < 1e-8        # conservative: one unit multiplier
    b = hopper_fixed_point(2.0, 1.3)
    assert b.converged and abs(b.controls["theta"] - 0.1603) <= 1e-4


def test_hopper_cycle_is_periodic_when_re_stepped():
    lc = hopper_fixed_point(3.4, 1.6)
    r = step_map("hopper")([3.4, 1.6], lc.controls)
    np.testing.assert_allclose(r.next_vector, [3.4, 1.6], atol=1e-10)


def test_compass_gait_has_a_stable_passive_cycle():
    """Goswami et al. 1998 / Drake defaults: a passive period-one gait with |multipliers| < 1."""
    lc = fixed_point("compass_gait")
    assert lc.converged and lc.residual < 1e-10
    assert lc.max_multiplier < 1
    assert lc.state["theta"] > 0 and lc.state["theta_dot"] < 0
    m = floquet_multipliers("compass_gait", list(lc.state.values()), [0.0])
    np.testing.assert_allclose(np.abs(m), np.abs(lc.multipliers), rtol=1e-10)


def test_fixed_point_reports_failure_status():
    lc = hopper_fixed_point(5.0, 0.5)              # apex below the leg: no cycle
    assert not lc.converged and "NO_TOUCHDOWN" in lc.status


def test_fixed_point_rejects_unknown_free_names():
    with pytest.raises(ValueError, match="free"):
        fixed_point("hopper", [5, 1.3], free=("angle",))
