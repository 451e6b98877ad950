"""Disturbances and Monte-Carlo studies of a controlled step map (thesis 2.5.2, 4.4.3.5, Figs. 22-24).

Disturbances plug into :func:`~stepmap.optim.studies.robustness.rollout` (see its
:class:`~stepmap.optim.studies.robustness.Disturbance` hooks), each one factor, uniform noise drawn every
step from the rollout's seeded generator:

* :class:`ControlNoise`: actuator noise, control_i + sigma U(low, high) (4.4.3.5: theta with
  U(-1, 1), the stance forces Pb and Pt with U(0, 1));
* :class:`SensorNoise`: the measured section state, x_i + sigma U(-1, 1) (apex height, speed);
* either with ``distribution="normal"``: sigma N(0, 1) instead (sigma read as a standard deviation);
* :class:`StepHeight`: a step of height h ~ sigma U(-1, 1) at touchdown: the step starts from the
  apex height above the new ground (y - h), the controller still sees y above the old ground, and
  the next apex is measured from the new ground;
* :class:`ParameterChange`: a fixed per-step parameter (the leg damping c_v, unmodelled dynamics).

:func:`noise_study` runs ``runs`` episodes of ``n_steps`` steps from one start state per sigma
(Fig. 23, 24); :func:`damping_study` runs many start states for a few steps per parameter value
(Fig. 22).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from ..core.lyapunov import QuadraticLyapunov
from ...errors import InputError
from .robustness import Disturbance, Rollout, StepInputs, rollout
from ..core.step_map import StepMap


def _index(names: Sequence[str], wanted: Sequence[str], what: str) -> list[int]:
    bad = [n for n in wanted if n not in names]
    if bad:
        raise InputError(f"{what}: unknown name(s) {bad}; known: {list(names)}")
    return [list(names).index(n) for n in wanted]


def _sigma(sigma: float) -> float:
    s = float(sigma)
    if not (np.isfinite(s) and s >= 0):
        raise InputError(f"sigma must be finite and >= 0, got {sigma}")
    return s


#: the noise distributions: "uniform", sigma U(low, high) (the thesis's, 4.4.3.5), or "normal",
#: sigma N(0, 1) (sigma a standard deviation; one-sided, low >= 0: sigma |N(0, 1)|)
DISTRIBUTIONS = ("uniform", "normal")


def _draw(rng, distribution: str, low: float, high: float, shape) -> np.ndarray:
    if distribution == "uniform":
        return rng.uniform(low, high, shape)
    z = rng.standard_normal(shape)
    return np.abs(z) if low >= 0 else z


def _distribution(distribution: str) -> str:
    if distribution not in DISTRIBUTIONS:
        raise InputError(f"distribution must be one of {DISTRIBUTIONS}, got {distribution!r}")
    return distribution


class ControlNoise(Disturbance):
    """Applied controls ``names`` + sigma U(low, high) (``distribution="normal"``: + sigma N(0, 1),
    or sigma |N(0, 1)| when ``low >= 0``), independently per control and step."""

    def __init__(self, control_names: Sequence[str], names: Sequence[str], sigma: float,
                 low: float = -1.0, high: float = 1.0, distribution: str = "uniform"):
        self.idx, self.sigma, self.low, self.high = _index(control_names, names, "controls"), _sigma(sigma), low, high
        self.distribution = _distribution(distribution)

    def applied_controls(self, controls, inputs, rng):
        u = np.array(controls, dtype=float)
        u[:, self.idx] += self.sigma * _draw(rng, self.distribution, self.low, self.high, (u.shape[0], len(self.idx)))
        return u


class SensorNoise(Disturbance):
    """Measured state ``names`` + sigma U(-1, 1) (``distribution="normal"``: + sigma N(0, 1))."""

    def __init__(self, state_names: Sequence[str], names: Sequence[str], sigma: float, distribution: str = "uniform"):
        self.idx, self.sigma = _index(state_names, names, "states"), _sigma(sigma)
        self.distribution = _distribution(distribution)

    def before_control(self, inputs: StepInputs, rng):
        inputs.measured[:, self.idx] += self.sigma * _draw(rng, self.distribution, -1.0, 1.0,
                                                           (inputs.measured.shape[0], len(self.idx)))


class StepHeight(Disturbance):
    """Ground height change h = sigma U(-1, 1) at each touchdown (``height``: the section state
    measured from the ground, e.g. the hopper's apex height)."""

    def __init__(self, state_names: Sequence[str], sigma: float, height: str):
        self.idx, self.sigma = _index(state_names, [height], "height")[0], _sigma(sigma)

    def before_control(self, inputs: StepInputs, rng):
        inputs.true_state[:, self.idx] -= self.sigma * rng.uniform(-1.0, 1.0, inputs.true_state.shape[0])


class ParameterChange(Disturbance):
    """Parameters set to ``values`` (name -> value) in every step."""

    def __init__(self, parameter_names: Sequence[str], values: dict):
        self.idx = _index(parameter_names, list(values), "parameters")
        self.values = np.array([float(v) for v in values.values()])

    def before_control(self, inputs: StepInputs, rng):
        inputs.parameters[:, self.idx] = self.values


@dataclass(frozen=True)
class Factor:
    """One factor of a noise study: ``make(sigma)`` builds its disturbance."""

    name: str
    label: str
    units: str
    make: Callable[[float], Disturbance] = field(repr=False)


# -- studies -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class NoiseStudy:
    """Per sigma: ``steps`` (n_sigma, runs) completed; means over every step taken of the applied
    controls; V per step (NaN after a failure)."""

    factor: str
    sigmas: np.ndarray
    steps: np.ndarray
    n_steps: int
    mean_controls: np.ndarray          # (n_sigma, nu)
    control_names: tuple[str, ...]
    V: np.ndarray = field(repr=False)                 # (n_sigma, runs, n_steps + 1)
    states: np.ndarray = field(repr=False)            # (n_sigma, runs, n_steps + 1, nx)

    @property
    def mean_steps(self) -> np.ndarray:
        return self.steps.mean(axis=1)

    def threshold(self) -> float:
        """The largest sigma up to which every run of every sigma took all ``n_steps`` steps
        (thesis: 'the maximum deviation for which the hopper can take average 100 steps')."""
        full = np.all(self.steps == self.n_steps, axis=1)
        if not full[0]:
            return float("nan")
        first_bad = np.flatnonzero(~full)
        return float(self.sigmas[first_bad[0] - 1] if first_bad.size else self.sigmas[-1])

    def first_failure(self) -> float:
        """The smallest sigma at which some run failed (NaN if none)."""
        bad = np.flatnonzero(~np.all(self.steps == self.n_steps, axis=1))
        return float(self.sigmas[bad[0]]) if bad.size else float("nan")

    def summary(self) -> dict:
        return {"factor": self.factor, "sigmas": self.sigmas.tolist(), "mean_steps": self.mean_steps.tolist(),
                "threshold": self.threshold(), "first_failure": self.first_failure(), "n_steps": self.n_steps,
                "mean_controls": {n: self.mean_controls[:, j].tolist() for j, n in enumerate(self.control_names)}}


def noise_study(F: StepMap, controller: Callable, x0, factor: str, sigmas: Sequence[float],
                disturbance: Callable[[float], Disturbance], lyapunov: QuadraticLyapunov, runs: int = 10,
                n_steps: int = 100, seed: int = 0, parameters=None) -> NoiseStudy:
    """``runs`` episodes of ``n_steps`` steps from ``x0`` for each sigma (``disturbance(sigma)``
    builds the disturbance); sigma i uses seed ``seed + i`` (4.4.3.5, Figs. 23-24)."""
    if runs < 1 or n_steps < 1:
        raise InputError(f"runs and n_steps must be >= 1, got {runs}, {n_steps}")
    sig = np.asarray(sigmas, dtype=float)
    if sig.ndim != 1 or sig.size == 0 or np.any(~np.isfinite(sig)) or np.any(sig < 0):
        raise InputError(f"sigmas must be a non-empty list of finite values >= 0, got {sigmas}")
    X0 = np.repeat(np.asarray(x0, dtype=float)[None], runs, axis=0)
    steps, means, Vs, states = [], [], [], []
    for i, s in enumerate(sig):
        roll = rollout(F, controller, X0, n_steps, parameters=parameters, disturbance=disturbance(float(s)), seed=seed + i)
        steps.append(roll.steps_to_failure)
        U = roll.controls.reshape(-1, roll.controls.shape[-1])
        taken = np.isfinite(U).all(axis=1)
        means.append(U[taken].mean(axis=0) if taken.any() else np.full(U.shape[1], np.nan))
        Vs.append(_V(lyapunov, roll))
        states.append(roll.states)
    return NoiseStudy(factor, sig, np.array(steps), int(n_steps), np.array(means), F.model.control_names,
                      np.array(Vs), np.array(states))


def _V(lyapunov: QuadraticLyapunov, roll: Rollout) -> np.ndarray:
    X = roll.states
    ok = np.isfinite(X).all(axis=-1)
    return np.where(ok, lyapunov(np.where(ok[..., None], X, lyapunov.x_star)), np.nan)


@dataclass(frozen=True)
class DampingStudy:
    """V per step (value, start state, step 0..n_steps; NaN after a failure) for each value of
    the parameter, and the one-step energy change of the fixed point's passive cycle."""

    parameter: str
    values: np.ndarray
    V: np.ndarray = field(repr=False)
    failures: np.ndarray                # (n_values,) episodes that failed
    energy_drop: np.ndarray             # (n_values,) 1 - TE(F(x*, u*)) / TE0, the fixed point's step

    def mean_V(self) -> np.ndarray:
        return np.nanmean(self.V, axis=1)

    def max_V(self) -> np.ndarray:
        return np.nanmax(self.V, axis=1)

    def summary(self) -> dict:
        return {"parameter": self.parameter, "values": self.values.tolist(), "mean_V": self.mean_V().tolist(),
                "max_V": self.max_V().tolist(), "failures": self.failures.tolist(),
                "energy_drop": self.energy_drop.tolist(), "starts": int(self.V.shape[1])}


def damping_study(F: StepMap, controller: Callable, states, parameter: str, values: Sequence[float],
                  lyapunov: QuadraticLyapunov, u_star, energy: Callable, n_steps: int = 5, parameters=None,
                  seed: int = 0) -> DampingStudy:
    """Episodes from every row of ``states`` for ``n_steps`` steps with ``parameter`` set to each
    of ``values`` (Fig. 22); ``energy(X)`` is the section energy (the drop is reported for the
    fixed point's own step under ``u_star``)."""
    m = F.model
    base = m.parameter_vector() if parameters is None else np.asarray(parameters, dtype=float)
    j = _index(m.parameter_names, [parameter], "parameter")[0]
    Vs, fails, drops = [], [], []
    for v in values:
        roll = rollout(F, controller, states, n_steps, parameters=base, seed=seed,
                       disturbance=ParameterChange(m.parameter_names, {parameter: v}))
        p = base.copy()
        p[j] = float(v)
        Vs.append(_V(lyapunov, roll))
        fails.append(int((~roll.survived).sum()))
        r = F(lyapunov.x_star, u_star, p)
        drops.append(1.0 - energy(r.next_vector) / energy(lyapunov.x_star) if r.ok else np.nan)
    return DampingStudy(parameter, np.asarray(values, dtype=float), np.array(Vs), np.array(fails), np.array(drops))


__all__ = ["DISTRIBUTIONS", "ControlNoise", "SensorNoise", "StepHeight", "ParameterChange", "Factor",
           "NoiseStudy", "noise_study",
           "DampingStudy", "damping_study"]
