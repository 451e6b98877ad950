"""A model declared here (not in the package) through the cycle library and the transcription's
event trace: generic code reads what is model-specific from the model's declared defaults.

The toy is the ball on a kicking floor of toy_models (as in test_user_model): thrown up at speed v,
it flies ballistically, lands at speed v and leaves at e v + P.  Closed forms: the cycle through
v* needs the kick P* = (1 - e) v*; its multiplier is e.  It declares two failure codes of its own
(numbered from 100): one on entry, one on its flight path.
"""

import numpy as np
import pytest
import sympy as sp

import stepmap
import stepmap.optim as so
from stepmap.optim.agility.library import CycleLibrary
from stepmap.tools.experiments.funnels import leg_force_bound
from stepmap.optim.agility.roa import ROASettings
from stepmap.optim.core.shooting import trace_step
from toy_models import E, G, kicked_ball_declaration

CEILING = 2.0


def kicked_ball():
    """The toy of toy_models with a ceiling on its flight path and a path force bounded by default."""
    ball = kicked_ball_declaration("kicked_ball", kick=0.8, mass=0.5)
    b, fly = ball.builder, ball.flight
    b.failure_code("HIT_CEILING", "the ball reached the ceiling")
    fly.fails_if_negative("HIT_CEILING", CEILING - ball.z, "below the ceiling", at="path")
    F_floor = sp.Symbol("F_floor_max", real=True)
    fly.track(F_floor, "max", ball.mass * ball.g * (1 + ball.z / CEILING))
    b.output("F_floor", F_floor, "largest of a made-up path force (for a declared path bound)")
    b.defaults(path_bounds={"F_floor": 100.0}, free_controls=("P",))
    return b.freeze()


@pytest.fixture(scope="module")
def model():
    return stepmap.load_model(kicked_ball())


def test_the_trace_reports_failure_codes_the_model_declares(model):
    low = trace_step(model, [0.05], [0.5])                  # entry condition
    assert low.failure.name == "NO_LIFT" and int(low.failure) >= 100
    high = trace_step(model, [7.0], [0.5])                   # path condition: apex 2.5 m
    assert high.failure.name == "HIT_CEILING" and int(high.failure) >= 100
    assert so.step_map(model)([7.0], [0.5]).failure == high.failure
    ok = trace_step(model, [2.0], [0.5])
    assert ok.ok and ok.schedule is not None


def test_cycle_library_on_a_user_model(model):
    lib = CycleLibrary(model, alpha=0.5, roa=ROASettings(levels=2, points=8))
    assert not lib.control_switch                           # the toy declares no control switch
    cyc = lib.add((2.0,))                                   # the declared free control P is solved
    np.testing.assert_allclose(cyc.limit_cycle.controls["P"], (1 - E) * 2.0, rtol=1e-10)
    np.testing.assert_allclose(cyc.limit_cycle.max_multiplier, E, rtol=1e-9)
    row = cyc.summary()
    assert row.S == (1.0,)                                  # the declared S
    np.testing.assert_allclose(row.controls["P"], (1 - E) * 2.0, rtol=1e-10)  # the free control
    np.testing.assert_allclose(row.cost, ((1 - E) * 2.0) ** 2 / 2, rtol=1e-9)  # the declared cost
    assert set(row.outputs) == set(model.output_names)
    # from below the cycle the cheapest kick puts v' on the edge v* - sqrt(1 - alpha)(v* - v)
    sol = cyc.solver().solve([1.5])
    assert sol.ok, sol.message
    np.testing.assert_allclose(sol.controls["P"], 2.0 - np.sqrt(0.5) * 0.5 - E * 1.5, rtol=1e-6)
    with pytest.raises(ValueError, match="1 entries"):
        lib.add((2.0, 1.0))
    assert lib.index(cyc) == 1 and len(lib) == 1


def test_leg_force_bound_reads_the_declared_path_bound(model):
    assert leg_force_bound(model, weights=3.0) == {"F_floor": pytest.approx(3.0 * 0.5 * G)}
    hopper = so.step_map("hopper").model
    p = hopper.named("parameter", hopper.parameter_vector())
    assert leg_force_bound("hopper") == {"F_max": pytest.approx(12.0 * p["m"] * p["g"])}
    with pytest.raises(ValueError, match="one path bound"):
        leg_force_bound("compass_gait")
