"""A noisy-sensor state estimator at the Poincare section: filterpy's unscented Kalman filter.

The process model is the exact step map under the control applied in that step,
x_{k+1} = F(x_k, u_k) (thesis eq 4.1), evaluated for all sigma points in one batch; the
measurement is the noisy section state, z_k = x_k + v_k.  filterpy >= 2.0 is required (1.4.5
fails on NumPy 2: ``np.array(..., copy=False)`` in ``filterpy.stats`` and ``float()`` of arrays
in the Mahalanobis distance), see pyproject.toml.

:class:`EstimatedSensor` is a :class:`~stepmap.optim.studies.robustness.Disturbance` that wraps a sensor
noise model and replaces what the controller sees by the filter's estimate (one filter per
episode), so the sensor-noise studies of 4.4.3.5 run with and without the estimator.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from ...errors import InputError
from .disturbances import SensorNoise
from .robustness import Disturbance, StepInputs
from ..core.step_map import StepMap


def _cov(C, n: int, what: str) -> np.ndarray:
    C = np.asarray(C, dtype=float)
    C = np.diag(C) if C.ndim == 1 else C
    if C.shape != (n, n) or not np.all(np.isfinite(C)) or not np.allclose(C, C.T):
        raise InputError(f"{what} must be a symmetric {n}x{n} matrix or {n} variances, got {C.tolist()}")
    if np.linalg.eigvalsh(C).min() <= 0:
        raise InputError(f"{what} must be positive definite, got eigenvalues {np.linalg.eigvalsh(C).tolist()}")
    return C


class SectionUKF(UnscentedKalmanFilter):
    """filterpy's UKF with a batched process model ``fx_batch(sigmas (2n+1, n), **fx_args) ->
    (2n+1, n)`` (NaN rows: steps that failed).  A failed sigma point takes the mapped mean
    sigma point; if that fails too the prediction keeps the state and adds Q."""

    def __init__(self, fx_batch, x0, P0, R, Q, hx=None, alpha: float = 0.5, beta: float = 2.0, kappa: float = 0.0):
        n = np.size(x0)
        points = MerweScaledSigmaPoints(n, alpha=alpha, beta=beta, kappa=kappa)
        super().__init__(dim_x=n, dim_z=n if hx is None else np.size(hx(np.asarray(x0, float))), dt=1.0,
                         hx=hx or (lambda x: x), fx=lambda x, dt: x, points=points)
        self.fx_batch = fx_batch
        self.x = np.array(x0, dtype=float)
        self.P, self.R, self.Q = _cov(P0, n, "P0"), _cov(R, self._dim_z, "R"), _cov(Q, n, "Q")
        self.failed_predictions = 0

    def compute_process_sigmas(self, dt, fx=None, **fx_args):
        sigmas = self.points_fn.sigma_points(self.x, self.P)
        mapped = np.asarray(self.fx_batch(sigmas, **fx_args), dtype=float)
        bad = ~np.isfinite(mapped).all(axis=1)
        if bad.any():
            self.failed_predictions += 1
            mapped[bad] = mapped[0] if not bad[0] else sigmas[bad]
        self.sigmas_f = mapped


class ApexEstimator:
    """Unscented Kalman filters of the section state, one per episode (sensor-noise studies, 4.4.3.5).

    The process model is the exact step map under the applied controls (eq 4.1), the
    measurement the noisy section state.  :meth:`start` opens an episode's filter at its first
    measurement, :meth:`predict` steps it with the applied controls, :meth:`update` corrects it
    with a measurement and returns the estimate.

    Parameters
    ----------
    F : StepMap
        The exact step map (the process model).
    R : array_like, shape (nx,) or (nx, nx)
        Measurement-noise covariance, as variances or a symmetric positive definite matrix.
    Q : array_like, shape (nx,) or (nx, nx)
        Process-noise covariance, likewise (small: the map is exact, Q keeps the filter listening
        to the measurements).
    parameters : array_like, shape (np,), optional
        The model's parameters of the process model (default: the model's).
    P0 : array_like, shape (nx,) or (nx, nx), optional
        Covariance of a filter at its first measurement (default ``R``).

    Raises
    ------
    ValueError
        A covariance of the wrong shape, not symmetric or not positive definite.

    See Also
    --------
    rollout : its sensor-noise studies filter through it.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> import numpy as np
    >>> F = so.step_map("hopper")
    >>> ukf = so.ApexEstimator(F, R=[1e-4, 1e-4], Q=[1e-8, 1e-8])
    >>> u = [0.3465, 0.0, 0.0]
    >>> x = ukf.start(0, [5.0, 1.3])
    >>> ukf.predict(0, u)
    >>> np.round(ukf.update(0, F([5.0, 1.3], u).next_vector), 3)
    array([5. , 1.3])
    """

    def __init__(self, F: StepMap, R, Q, parameters=None, P0=None):
        self.F = F
        m = F.model
        self.R, self.Q = _cov(R, m.nx, "R"), _cov(Q, m.nx, "Q")
        self.P0 = self.R if P0 is None else _cov(P0, m.nx, "P0")
        self.p = m.parameter_vector() if parameters is None else np.asarray(parameters, dtype=float)
        self.filters: dict[int, SectionUKF] = {}

    def _fx(self, sigmas, u):
        r = self.F.batch(sigmas, np.repeat(np.asarray(u, dtype=float)[None], len(sigmas), 0), self.p)
        return r.next_state

    def start(self, episode: int, z) -> np.ndarray:
        """A filter for ``episode`` at its first measurement (covariance P0, default R)."""
        self.filters[episode] = SectionUKF(self._fx, z, self.P0, self.R, self.Q)
        return self.filters[episode].x.copy()

    def predict(self, episode: int, u) -> None:
        self.filters[episode].predict(u=u)

    def update(self, episode: int, z) -> np.ndarray:
        f = self.filters[episode]
        f.update(np.asarray(z, dtype=float))
        return f.x.copy()

    @property
    def failed_predictions(self) -> int:
        return int(sum(f.failed_predictions for f in self.filters.values()))


class EstimatedSensor(Disturbance):
    """The wrapped disturbance's noisy measurement, filtered: the controller sees the UKF estimate
    (first step: the measurement itself).  Controls are recorded as commanded (what the robot
    knows) before the wrapped disturbance's actuator hook."""

    def __init__(self, inner: Disturbance, estimator: ApexEstimator):
        self.inner, self.est = inner, estimator
        self._last_u: dict[int, np.ndarray] = {}

    def before_control(self, inputs: StepInputs, rng):
        self.inner.before_control(inputs, rng)
        for i, ep in enumerate(inputs.rows):
            ep = int(ep)
            z = inputs.measured[i]
            if ep not in self.est.filters or ep not in self._last_u:
                inputs.measured[i] = self.est.start(ep, z)
            else:
                self.est.predict(ep, self._last_u[ep])
                inputs.measured[i] = self.est.update(ep, z)

    def applied_controls(self, controls, inputs: StepInputs, rng):
        for i, ep in enumerate(inputs.rows):
            self._last_u[int(ep)] = np.array(controls[i], dtype=float)
        return self.inner.applied_controls(controls, inputs, rng)


def uniform_variance(sigma: float) -> float:
    """Variance of sigma U(-1, 1): sigma^2 / 3 (the studies' noise)."""
    return float(sigma) ** 2 / 3.0


#: process-noise variance per state of :func:`filtered_sensor` ((1 cm/s)^2, (1 cm)^2 for the
#: hopper): the step map is exact, Q only keeps the filter listening to the measurements
DEFAULT_Q = 1e-4
#: measurement variance floor of the coordinates without noise (keeps R positive definite)
R_FLOOR = 1e-8


def filtered_sensor(F: StepMap, names, sigma: float, Q: float = DEFAULT_Q, parameters=None) -> EstimatedSensor:
    """Sensor noise sigma U(-1, 1) on the states ``names``, seen through the UKF (R: the uniform
    noise's variance, floored at R_FLOOR)."""
    S = F.model.state_names
    var = [max(uniform_variance(sigma) if n in names else 0.0, R_FLOOR) for n in S]
    return EstimatedSensor(SensorNoise(S, names, sigma), ApexEstimator(F, var, [Q] * len(S), parameters))


__all__ = ["SectionUKF", "ApexEstimator", "EstimatedSensor", "uniform_variance", "filtered_sensor", "DEFAULT_Q",
           "R_FLOOR"]
