"""The apex UKF (optim/studies/estimation.py): filterpy's unscented
filter with a batched process model equals the Kalman filter on a linear system (the unscented
transform is exact for linear maps), runs warning-free on NumPy 2, and on the hopper its estimate
is closer to the true apex state than the noisy measurement."""

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from stepmap.optim.studies.disturbances import SensorNoise
from stepmap.optim.studies.estimation import ApexEstimator, EstimatedSensor, SectionUKF, uniform_variance
from stepmap.optim.core.limit_cycle import fixed_point
from stepmap.optim.studies.robustness import rollout
from stepmap.optim.core.step_map import step_map


@pytest.mark.filterwarnings("error")
def test_ukf_equals_the_kalman_filter_on_a_linear_system():
    A = np.array([[0.95, 0.1], [-0.2, 0.9]])
    B = np.array([[0.0], [0.5]])
    Q, R = np.diag([1e-3, 2e-3]), np.diag([0.04, 0.01])
    x0, P0 = np.array([1.0, 0.5]), np.eye(2) * 0.5
    ukf = SectionUKF(lambda S, u: S @ A.T + (B @ np.atleast_1d(u)), x0, P0, R, Q)
    kf = KalmanFilter(dim_x=2, dim_z=2, dim_u=1)
    kf.F, kf.B, kf.H, kf.Q, kf.R, kf.x, kf.P = A, B, np.eye(2), Q, R, x0.copy(), P0.copy()
    rng = np.random.default_rng(3)
    x = np.array([1.3, 0.2])
    for k in range(40):
        u = np.array([np.sin(0.3 * k)])
        x = A @ x + B @ u + rng.multivariate_normal(np.zeros(2), Q)
        z = x + rng.multivariate_normal(np.zeros(2), R)
        ukf.predict(u=u)
        kf.predict(u=u)
        np.testing.assert_allclose(ukf.x, kf.x, rtol=0, atol=1e-10)
        ukf.update(z)
        kf.update(z)
        np.testing.assert_allclose(ukf.x, kf.x, rtol=0, atol=1e-10)
        np.testing.assert_allclose(ukf.P, kf.P, rtol=0, atol=1e-12)
    assert ukf.log_likelihood == pytest.approx(kf.log_likelihood, rel=1e-8)
    assert np.isfinite(ukf.mahalanobis)


def test_estimate_beats_the_raw_measurement_on_the_hopper():
    """Passive hopper at its {5, 1.3} cycle, apex speed measured with U(-0.3, 0.3) noise: the
    filter (process model: the exact step under the applied control) estimates better."""
    F = step_map("hopper")
    cyc = fixed_point("hopper", [5.0, 1.3], free=("theta",))
    u_star = np.array(list(cyc.controls.values()))
    names = F.model.state_names
    sigma = 0.3

    class Passive:
        """The cycle's controls whatever is measured; records what the controller saw."""

        def __init__(self):
            self.seen = []

        def __call__(self, measured):
            self.seen.append(measured.copy())
            return np.repeat(u_star[None], len(measured), 0)

    def error(disturbance):
        ctl = Passive()
        roll = rollout(F, ctl, np.repeat([[5.0, 1.3]], 4, axis=0), 30, disturbance=disturbance, seed=5)
        assert roll.survived.all()
        seen = np.array(ctl.seen).transpose(1, 0, 2)             # (episode, step, state)
        return np.abs(seen[:, 5:, 0] - roll.states[:, 5:30, 0]).mean()

    est = ApexEstimator(F, [uniform_variance(sigma), 1e-8], [1e-6, 1e-6])
    filtered = error(EstimatedSensor(SensorNoise(names, ["xdot"], sigma), est))
    raw = error(SensorNoise(names, ["xdot"], sigma))
    assert est.failed_predictions == 0
    assert filtered < 0.5 * raw, (filtered, raw)


@pytest.mark.parametrize("kw, match", [({"R": [1.0, -1.0]}, "R"), ({"R": [[1, 2], [2, 1]]}, "R"),
                                       ({"Q": [1.0]}, "Q"), ({"P0": [0.0, 1.0]}, "P0")])
def test_bad_covariances_raise(kw, match):
    args = {"R": [1e-2, 1e-2], "Q": [1e-6, 1e-6], **kw}
    with pytest.raises(ValueError, match=match):
        ApexEstimator(step_map("hopper"), **args)
