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
    import types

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
