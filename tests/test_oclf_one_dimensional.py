"""OCLF on a one-dimensional section finds the closed-form smallest push from below and above the
target rate (thesis 4.3, eq 4.7 with V = S (omega - omega*)^2).

The rimless wheel of ``examples/models/rimless_wheel.py`` (a user's model file) is pushed by an
impulse P along the trailing spoke at impact.  Stance conserves energy, so the spoke rate before
impact is theta_dot = sqrt(omega^2 + 2 (g/l) (cos(gamma - a) - cos(gamma + a))) and the next
rate is omega' = cos(2a) theta_dot + sin(2a) P / (m l) (a: half the angle between spokes).  The
cheapest push meeting (omega' - omega*)^2 <= (1 - alpha)(omega - omega*)^2 puts omega' on the
lower edge omega* - sqrt(1 - alpha)|omega - omega*| when the unpushed omega' is below it, and is
zero when the unpushed omega' already lies inside.  A wheel too slow to vault over its stance
spoke (omega^2 < 2 (g/l)(1 - cos(a - gamma))) has no step whatever the push, which acts at impact.
"""

import itertools
from pathlib import Path

import numpy as np
import pytest

import stepmap
import stepmap.optim as so

MODEL_FILE = Path(__file__).resolve().parents[1] / "examples" / "models" / "rimless_wheel.py"


@pytest.fixture(scope="module")
def wheel():
    model = stepmap.load_model(MODEL_FILE)
    return model, so.step_map(model)


def closed_form_push(p: dict, omega: float, omega_star: float, alpha: float) -> float | None:
    """The smallest push meeting the OCLF condition, or None when none in [0, P_max] does."""
    a, g, leg, m, gamma = p["alpha"], p["g"], p["l"], p["m"], p["gamma"]
    if omega**2 < 2 * (g / leg) * (1 - np.cos(min(gamma - a, 0.0))):
        return None                                           # does not vault over the stance spoke
    rate = np.sqrt(omega**2 + 2 * (g / leg) * (np.cos(gamma - a) - np.cos(gamma + a)))
    free = np.cos(2 * a) * rate                               # omega' without a push
    lo = omega_star - np.sqrt(1 - alpha) * abs(omega - omega_star)
    hi = omega_star + np.sqrt(1 - alpha) * abs(omega - omega_star)
    if free > hi:
        return None                                           # too fast even unpushed
    push = max(0.0, (lo - free) * m * leg / np.sin(2 * a))
    return push if push <= 2.0 else None                     # the model's declared range P <= 2


@pytest.mark.parametrize("declared_S", [True, False])
def test_closed_form_push_from_below_and_above(wheel, declared_S):
    model, F = wheel
    p = model.named("parameter", model.parameter_vector())
    passive = so.fixed_point(F, [1.5], {"P": 0.0})
    assert passive.ok
    solved = set()
    # above the passive cycle (multiplier cos^2 2a = 0.5) no push is needed for alpha = 0.5 and
    # none helps for alpha = 0.9 (a push only adds speed)
    for omega_star, alpha in itertools.product((passive.state["omega"], 2.0), (0.9, 0.5)):
        kw = {} if declared_S else {"S": (4.0,)}
        oc = so.OCLF([omega_star], model=F, alpha=alpha, **kw)
        for omega in omega_star * np.array([0.5, 0.7, 0.8, 0.9, 0.97, 1.03, 1.1, 1.3, 1.6]):
            expected = closed_form_push(p, omega, omega_star, alpha)
            sol = oc.solve([omega])
            if expected is None:
                assert not sol.ok, (omega_star, omega, sol.controls)
                continue
            assert sol.ok, (omega_star, omega, sol.status, sol.message)
            # no push needed: the cost's gradient vanishes on the bound P = 0 as well, so the
            # interior point stops at P ~ sqrt(barrier parameter) from it
            np.testing.assert_allclose(sol.controls["P"], expected, atol=1e-7 if expected > 0 else 1e-4,
                                       err_msg=f"omega* {omega_star}, omega {omega}")
            assert sol.V_next <= (1 - alpha) * sol.V + 1e-9
            solved.add((omega_star, omega < omega_star))
    assert len(solved) == 4            # solved from below and from above each target
