"""The continuous motion of one or more steps: phase states over time and the drawing's points.

The step map returns only the next section state; an animation or a phase plot needs the states
in between.  Each numeric phase is integrated by the step map's own event-located RK8
(:class:`~stepmap.optim.core.integrate.PhaseTracer` records every grid and event state), and a
state at a time between two records is one RK8 step of the phase flow from the earlier record (a
step no longer than the integrator's, so as accurate as the step map, and never across an event
or its reset).  Closed-form phases are evaluated at any time by ``<phase>_state_at``.  Where the
model declares a drawing (:mod:`stepmap.symbolic.drawing`), ``<phase>_points`` gives its points
at every sample, and :func:`trajectory` places successive phases and steps in one world frame by
keeping the drawing's anchor point continuous.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import casadi as ca
import numpy as np

from ...failures import Failure
from ...meta import DeclaredDrawing
from ..infra import registry
from .integrate import PhaseIntegrator, PhaseTracer, rk_step
from ...errors import InputError
from .model import GeneratedModel, ModelFailure, generated_model


@dataclass(frozen=True)
class PhaseMotion:
    """One phase of a step, sampled: ``t`` in seconds since the step's start, ``z`` its states
    (rows), ``points`` the drawing's points (samples x points x 2, model frame) or None."""

    phase: str
    states: tuple[str, ...]
    t: np.ndarray
    z: np.ndarray
    points: np.ndarray | None


@dataclass(frozen=True)
class StepMotion:
    """A step's phases up to where it ended, the next section state (None if it failed)."""

    failure: Failure
    phases: tuple[PhaseMotion, ...]
    next_state: np.ndarray | None
    duration: float

    @property
    def ok(self) -> bool:
        return self.failure == Failure.NONE


@dataclass(frozen=True)
class Trajectory:
    """Successive steps in one world frame.

    ``t`` (seconds from the first step's start), ``phase`` (the phase name of every sample),
    ``step`` (the step index of every sample), ``points`` (samples x points x 2, the drawing in
    the world frame, or None without a drawing), ``sections`` (the section states x_0 ... x_n of
    the steps that succeeded), ``failure`` (of the step that failed, or NONE)."""

    model: str
    drawing: DeclaredDrawing | None
    steps: tuple[StepMotion, ...]
    t: np.ndarray
    phase: np.ndarray
    step: np.ndarray
    points: np.ndarray | None
    sections: np.ndarray
    failure: Failure

    @property
    def ok(self) -> bool:
        return self.failure == Failure.NONE

    def states(self, name: str) -> np.ndarray:
        """The phase state ``name`` at every sample (NaN in phases that do not have it)."""
        out = []
        for s in self.steps:
            for ph in s.phases:
                col = ph.states.index(name) if name in ph.states else None
                out.append(ph.z[:, col] if col is not None else np.full(len(ph.t), np.nan))
        return np.concatenate(out) if out else np.zeros(0)

    @property
    def common_states(self) -> tuple[str, ...]:
        """Phase states that every phase has (e.g. the walkers' angles), in declaration order."""
        phases = [ph.states for s in self.steps for ph in s.phases]
        return tuple(n for n in phases[0] if all(n in p for p in phases)) if phases else ()


class _PhaseSampler:
    """A numeric phase's tracer and the RK8 step from a record to a sample time."""

    def __init__(self, model: GeneratedModel, index: int):
        integrator = PhaseIntegrator(model, index)
        self.tracer = PhaseTracer(integrator)
        nz, nc = integrator.layout.nz, integrator.nc
        z, t, h = ca.SX.sym("z", nz), ca.SX.sym("t"), ca.SX.sym("h")
        c, u, p = ca.SX.sym("c", nc), ca.SX.sym("u", model.nu), ca.SX.sym("p", model.np)

        def f(w):
            return ca.vertcat(integrator.flow(w[:nz], w[nz], c, u, p)[0], 1)

        w = rk_step(f, ca.vertcat(z, t), h)
        self.advance = ca.Function("advance", [z, t, h, c, u, p], [w[:nz]])


def _samplers(m: GeneratedModel) -> dict[str, _PhaseSampler]:
    """The samplers of the model's numeric phases by name (built once per model and process)."""
    return registry.get("phase_samplers", m, (), lambda: {
        ph.name: _PhaseSampler(m, i) for i, ph in enumerate(m.meta.phases) if ph.is_numeric})


def _first_negative(m: GeneratedModel, values, names) -> Failure | ModelFailure:
    """The failure named first in ``names`` whose condition in ``values`` is negative (a
    built-in or a model-declared code), else ``Failure.NONE``."""
    v = np.asarray(values, dtype=float).ravel()
    return next((m.failure(code) for i, code in enumerate(m.failure_codes(names)) if not v[i] >= 0), Failure.NONE)


def _times(T: float, dt: float) -> np.ndarray:
    """Sample times of a phase of duration T: every dt, and its end."""
    n = max(int(np.floor(T / dt)), 0)
    s = np.arange(n + 1) * dt
    return np.r_[s[s < T], T] if T > 0 else np.zeros(1)


def _points(m: GeneratedModel, phase: str, ts, Z, c, u, p) -> np.ndarray | None:
    """The drawing's points at phase times ``ts`` and states ``Z`` (rows), or None."""
    if m.meta.drawing is None:
        return None
    f = m.functions[f"{phase}_points"]
    xy = np.asarray(f.map(len(ts))(Z.T, ts[None, :], c, u, p), dtype=float)
    return xy.T.reshape(len(ts), -1, 2)


def step_motion(model, x, controls=None, parameters=None, *, dt: float) -> StepMotion:
    """Simulate one step and sample its phases every ``dt`` seconds (and at each phase's end).

    Parameters
    ----------
    model
        A model name, a loaded :class:`~stepmap.optim.core.model.GeneratedModel` or a ``StepMap``.
    x, controls, parameters
        Section state, controls and parameters (by name or as vectors; None: the defaults).
    dt
        Sample spacing in seconds (> 0).

    Returns
    -------
    StepMotion

    See Also
    --------
    trajectory : several steps, for drawing.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> motion = so.step_motion("hopper", [5.0, 1.3], {"theta": 0.35}, dt=0.01)
    >>> [p.phase for p in motion.phases], motion.failure.name
    (['fall', 'stance', 'rise'], 'NONE')
    """
    m = generated_model(model)          # a StepMap carries its GeneratedModel
    if not (np.isfinite(dt) and dt > 0):
        raise InputError(f"dt must be a positive number of seconds, got {dt!r}")
    xv = m.state_vector(x)
    u, p = controls, parameters
    uv = m.control_vector() if u is None else (m.control_vector(u) if isinstance(u, Mapping)
                                               else m.as_vector("controls", u, m.nu))
    pv = m.parameter_vector() if p is None else (m.parameter_vector(p) if isinstance(p, Mapping)
                                                 else m.as_vector("parameters", p, m.np))
    fns, meta = m.functions, m.meta
    c = np.asarray(fns["constants"](xv, uv, pv), dtype=float).ravel()
    z, fail = fns["entry"](xv, uv, pv, c)
    z = np.asarray(z, dtype=float).ravel()
    failure = _first_negative(m, fail, meta.entry_failures)
    phases, t0 = [], 0.0
    samplers = _samplers(m)
    q0 = np.zeros(len(meta.quadratures))
    for ph in meta.phases if not failure else ():
        name = ph.name
        if ph.is_numeric:
            s = samplers[name]
            tr = s.tracer(z, q0, c, uv, pv)
            T = float(tr.t[-1])
            ts = _times(T, dt)
            idx = np.clip(np.searchsorted(tr.t, ts, side="right") - 1, 0, len(tr.t) - 1)
            Z = np.asarray(s.advance.map(len(ts))(tr.z[idx].T, tr.t[idx][None, :], (ts - tr.t[idx])[None, :],
                                                  c, uv, pv), dtype=float).T
            Z[-1] = tr.z[-1]
            z_end = tr.z[-1]
            failure = m.failure(tr.fail) if tr.fail else Failure.NONE
        else:
            T = float(np.asarray(fns[f"{name}_solution"](z, c, uv, pv)[0]).ravel()[0])
            ts = _times(T, dt) if np.isfinite(T) else np.zeros(1)
            Z = np.asarray(fns[f"{name}_state_at"].map(len(ts))(z, ts[None, :], c, uv, pv), dtype=float).T
            z_end = Z[-1]
        phases.append(PhaseMotion(name, ph.states, t0 + ts, Z, _points(m, name, ts, Z, c, uv, pv)))
        t0 += T
        if failure:
            break
        z, fail = fns[f"{name}_transition"](z_end, T, c, uv, pv)
        z = np.asarray(z, dtype=float).ravel()
        failure = _first_negative(m, fail, ph.transition_failures)
        if failure:
            break
    if not failure:
        failure = _first_negative(m, fns["exit_failures"](z, uv, pv, c), meta.exit_failures)
    return StepMotion(failure, tuple(phases), None if failure else z, t0)


def trajectory(model, x, controls=None, parameters=None, *, steps: int = 1, dt: float | None = None,
               samples_per_step: int = 60) -> Trajectory:
    """Simulate ``steps`` steps from ``x`` and place them in one world frame.

    Parameters
    ----------
    model
        A model name, a loaded GeneratedModel or a StepMap.
    x
        The first section state.
    controls
        One set of controls for every step, or a sequence of one per step (e.g. a controller's
        choices, as in a funnel transition); None: the model's defaults.
    parameters
        The model's parameters (None: defaults).
    steps
        How many steps (>= 1); the run stops early at a failed step.
    dt
        Sample spacing in seconds; None: the first step's duration / ``samples_per_step``.
    samples_per_step
        Used only when ``dt`` is None.

    Returns
    -------
    Trajectory
        With the drawing's points shifted so that its anchor point moves continuously.

    See Also
    --------
    step_motion : one step at a fixed time step.
    stepmap.tools.animate.animate_trajectory : draws it.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> cycle = so.fixed_point("compass_gait")
    >>> traj = so.trajectory("compass_gait", cycle.state, cycle.controls, steps=2, samples_per_step=20)
    >>> traj.ok, len(traj.steps), sorted(map(str, set(traj.phase)))
    (True, 2, ['swing'])
    >>> traj.points.shape[1:] == (len(traj.drawing.points), 2)
    True
    """
    m = generated_model(model)          # a StepMap carries its GeneratedModel
    if not isinstance(steps, (int, np.integer)) or steps < 1:
        raise InputError(f"steps must be an integer >= 1, got {steps!r}")
    per_step = isinstance(controls, (list, tuple)) and len(controls) > 0 \
        and isinstance(controls[0], (Mapping, list, tuple, np.ndarray))
    if per_step and len(controls) < steps:
        raise InputError(f"controls: {len(controls)} sets given for {steps} steps")
    xs = [m.state_vector(x)]
    motions: list[StepMotion] = []
    failure = Failure.NONE
    for k in range(steps):
        u = controls[k] if per_step else controls
        if dt is None:
            first = step_motion(m, xs[-1], u, parameters, dt=1e9)
            dt = max(first.duration, 1e-6) / samples_per_step
        mo = step_motion(m, xs[-1], u, parameters, dt=dt)
        motions.append(mo)
        if not mo.ok:
            failure = mo.failure
            break
        xs.append(mo.next_state)
    phases = [(k, ph) for k, mo in enumerate(motions) for ph in mo.phases]
    starts = np.cumsum([0.0] + [mo.duration for mo in motions])
    t = np.concatenate([starts[k] + ph.t for k, ph in phases]) if phases else np.zeros(0)
    drawing = m.meta.drawing
    points = _world(drawing, [ph.points for _, ph in phases]) if drawing is not None and phases else None
    return Trajectory(model=m.name, drawing=drawing, steps=tuple(motions), t=t,
                      phase=np.concatenate([[ph.phase] * len(ph.t) for _, ph in phases]) if phases else np.zeros(0, str),
                      step=np.concatenate([[k] * len(ph.t) for k, ph in phases]) if phases else np.zeros(0, int),
                      points=points, sections=np.array(xs), failure=failure)


def _world(drawing: DeclaredDrawing, pieces: list[np.ndarray]) -> np.ndarray:
    """Shift each phase's points so that the anchor continues where the previous phase ended."""
    a = drawing.points.index(drawing.anchor)
    out, offset, last = [], np.zeros(2), None
    for P in pieces:
        if last is not None:
            offset = last - P[0, a]
        Q = P + offset
        out.append(Q)
        last = Q[-1, a]
    return np.concatenate(out)


__all__ = ["PhaseMotion", "StepMotion", "Trajectory", "step_motion", "trajectory"]
