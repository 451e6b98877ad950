"""The Monte-Carlo rollout harness and the quadratic Lyapunov function."""

import numpy as np
import pytest

from stepmap.failures import Failure
from stepmap.optim.core.limit_cycle import fixed_point
from stepmap.optim.core.lyapunov import QuadraticLyapunov, check_alpha
from stepmap.optim.studies.robustness import Disturbance, rollout
from stepmap.optim.core.step_map import step_map


class RandomStepDown(Disturbance):
    def __init__(self, sigma):
        self.sigma = sigma

    def before_control(self, inputs, rng):
        inputs.parameters[:, 1] = rng.uniform(0, self.sigma, len(inputs.rows))     # h, eq 2.5


def test_passive_walker_stays_on_its_cycle_and_falls_on_rough_ground():
    F = step_map("simplest_walker")
    lc = fixed_point(F)
    x0 = np.tile(list(lc.state.values()), (3, 1))
    def passive(X):
        return np.full((len(X), 1), -0.4)
    flat = rollout(F, passive, x0, 30)
    assert flat.survived.all()
    np.testing.assert_allclose(flat.states[:, -1], x0, atol=1e-9)
    rough = rollout(F, passive, x0, 30, disturbance=RandomStepDown(0.02), seed=3)
    assert (rough.steps_to_failure < 30).all()                     # thesis 2.5.2: passive fails at once
    again = rollout(F, passive, x0, 30, disturbance=RandomStepDown(0.02), seed=3)
    np.testing.assert_array_equal(rough.steps_to_failure, again.steps_to_failure)


def test_controller_without_a_control_is_a_solver_failure():
    F = step_map("hopper")
    lc = fixed_point("hopper", [5.0, 1.3], free=("theta",))
    def ctrl(X):
        return np.where(X[:, :1] > 4.9, list(lc.controls.values()), np.nan)
    r = rollout(F, ctrl, np.array([[5.0, 1.3], [4.0, 1.3]]), 3)
    assert r.failure.tolist() == [0, int(Failure.SOLVER_FAILED)]
    assert r.steps_to_failure.tolist() == [3, 0]


def test_lyapunov_level_sets_and_decrease():
    V = QuadraticLyapunov.from_axes([5.0, 1.3], [1.0, 0.3])
    pts = V.level_set(0.25, 21)
    np.testing.assert_allclose(V(pts), 0.25)
    np.testing.assert_allclose(pts[0], pts[-1])                  # first and last coincide (4.3.3)
    inside = V.sample_inside(500, np.random.default_rng(0))
    assert (V(inside) <= 1).all() and V(inside).max() > 0.9
    assert V.decrease_holds([6.0, 1.3], [5.1, 1.3], 0.9)
    assert not V.decrease_holds([6.0, 1.3], [5.5, 1.3], 0.9)


@pytest.mark.parametrize("S", [[[1, 0], [0, -1]], [[1, 2], [0, 1]], [1, 0]])
def test_lyapunov_rejects_bad_S(S):
    with pytest.raises(ValueError, match="S must"):
        QuadraticLyapunov([5.0, 1.3], S)


@pytest.mark.parametrize("alpha", [0.0, 1.5, -0.1, float("nan")])
def test_alpha_range(alpha):
    with pytest.raises(ValueError, match="alpha"):
        check_alpha(alpha)
