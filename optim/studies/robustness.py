"""Monte-Carlo harness: many seeded episodes of a controlled step map, advanced in lockstep.

Every episode is one row; each step the controller maps the measured section states of the
live episodes to controls, a disturbance model may change what is measured, what is applied and
the parameters of that step (terrain height, damping, ...), and the whole batch goes through the
exact step map at once (compiled, threaded).  An episode stops at its first failure.

    roll = rollout(F, controller, x0, n_steps=400, disturbance=terrain, seed=1)
    roll.steps_to_failure        # per episode: steps completed before failing (n_steps if none)

Controllers and disturbances are plain callables (see :class:`Disturbance`); randomness comes
only from the ``numpy.random.Generator`` passed in, so results are reproducible from the seed.
A controller returns NaN controls for a row it has no control for: that episode fails with
``Failure.SOLVER_FAILED``.  Episodes may use different controllers: pass a sequence of them and
``groups`` (one index per episode), e.g. every controller of a comparison in one lockstep batch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ...errors import InputError
from ...failures import Failure
from ..core.step_map import StepMap


@dataclass
class StepInputs:
    """What one step of the live episodes sees; a disturbance edits it in place."""

    step: int
    true_state: np.ndarray     # (n, nx) actual section states
    measured: np.ndarray       # (n, nx) what the controller sees
    parameters: np.ndarray         # (n, np) parameters of this step
    rows: np.ndarray           # (n,) episode indices of the live rows


class Disturbance:
    """Override any of the hooks; the defaults change nothing."""

    def before_control(self, inputs: StepInputs, rng: np.random.Generator) -> None:
        """Sensor noise (edit ``inputs.measured``), per-step parameters (``inputs.parameters``)."""

    def applied_controls(self, controls: np.ndarray, inputs: StepInputs, rng: np.random.Generator) -> np.ndarray:
        """Actuator noise: the controls actually applied."""
        return controls


@dataclass(frozen=True)
class Rollout:
    states: np.ndarray          # (n, n_steps + 1, nx); NaN after failure
    controls: np.ndarray        # (n, n_steps, nu) applied
    outputs: np.ndarray         # (n, n_steps, ny)
    failure: np.ndarray         # (n,) Failure code of the step that failed (0: none)
    steps_to_failure: np.ndarray  # (n,) steps completed
    output_names: tuple[str, ...]

    def output(self, name: str) -> np.ndarray:
        return self.outputs[:, :, self.output_names.index(name)]

    @property
    def survived(self) -> np.ndarray:
        return self.failure == int(Failure.NONE)


def rollout(F: StepMap, controller: Callable[[np.ndarray], np.ndarray] | Sequence[Callable], x0: np.ndarray,
            n_steps: int, parameters: np.ndarray | None = None, disturbance: Disturbance | None = None, seed: int = 0,
            rng: np.random.Generator | None = None, groups: np.ndarray | None = None) -> Rollout:
    """Run seeded episodes of a controlled step map in lockstep: the Monte-Carlo studies of 2.5,
    3.5 and 4.4.3.5 (see the module doc).

    Parameters
    ----------
    F : StepMap
        The exact step map the episodes advance on.
    controller : callable or sequence of callable
        ``controller(measured (k, nx)) -> (k, nu)`` controls for the live rows; NaN controls fail
        that episode with ``Failure.SOLVER_FAILED``.  A sequence needs ``groups``.
    x0 : array_like, shape (n, nx) or (nx,)
        Start section state of each episode.
    n_steps : int
        Steps per episode, >= 0 (an episode stops at its first failure).
    parameters : array_like, shape (np,) or (n, np), optional
        The model's parameters, shared or per episode (default: the model's); a disturbance may
        change them per step.
    disturbance : Disturbance, optional
        Sensor noise, per-step parameters and actuator noise (default: none).
    seed : int
        Seed of the generator, when ``rng`` is not given.
    rng : numpy.random.Generator, optional
        The only source of randomness (default ``numpy.random.default_rng(seed)``).
    groups : array_like of int, shape (n,), optional
        Episode i uses ``controller[groups[i]]`` (e.g. every controller of a comparison in one
        batch).

    Returns
    -------
    Rollout
        States (n, n_steps + 1, nx; NaN after a failure), applied controls, outputs, the failure
        code of each episode and its steps completed before failing (``n_steps`` if none).

    Raises
    ------
    ValueError
        ``x0`` without ``nx`` columns; ``n_steps`` < 0; a sequence of controllers without
        ``groups``, or ``groups`` that are not one valid index per episode.

    See Also
    --------
    OCLFController : a controller.
    basins : basins of attraction from rollouts.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> import numpy as np
    >>> F = so.step_map("compass_gait")
    >>> cycle = so.fixed_point(F)
    >>> hold = lambda X: np.repeat(F.model.control_vector(cycle.controls)[None], len(X), 0)
    >>> x0 = np.array(list(cycle.state.values()))
    >>> run = so.rollout(F, hold, np.array([x0, x0 + [0, 0.01, 0]]), 5)
    >>> run.survived.tolist(), run.states.shape
    ([True, True], (2, 6, 3))
    """
    m = F.model
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    n = x0.shape[0]
    if x0.shape[1] != m.nx:
        raise InputError(f"{m.name}: x0 must have {m.nx} columns {m.state_names}, got {x0.shape}")
    if n_steps < 0:
        raise InputError(f"n_steps must be >= 0, got {n_steps}")
    base = m.parameter_vector() if parameters is None else np.asarray(parameters, dtype=float)
    P0 = np.broadcast_to(base, (n, m.np)).copy()
    rng = np.random.default_rng(seed) if rng is None else rng
    dist = disturbance or Disturbance()
    control = _grouped(controller, groups, n, m.nu)
    ny = len(m.output_names)
    states = np.full((n, n_steps + 1, m.nx), np.nan)
    controls = np.full((n, n_steps, m.nu), np.nan)
    outputs = np.full((n, n_steps, ny), np.nan)
    failure = np.zeros(n, dtype=int)
    survived = np.full(n, n_steps)
    states[:, 0] = x0
    live = np.arange(n)
    for k in range(n_steps):
        if live.size == 0:
            break
        inp = StepInputs(k, states[live, k].copy(), states[live, k].copy(), P0[live].copy(), live)
        dist.before_control(inp, rng)
        u = control(inp.measured, live)
        no_control = ~np.isfinite(u).all(axis=1)      # the controller found no control: its failure
        u = dist.applied_controls(u, inp, rng)
        res = F.batch(inp.true_state, np.where(no_control[:, None], 0.0, u), inp.parameters)
        controls[live, k] = u
        outputs[live, k] = res.outputs
        states[live, k + 1] = np.where(no_control[:, None], np.nan, res.next_state)
        codes = np.where(no_control, int(Failure.SOLVER_FAILED), res.failure)
        bad = codes != int(Failure.NONE)
        failure[live[bad]] = codes[bad]
        survived[live[bad]] = k
        live = live[~bad]
    return Rollout(states, controls, outputs, failure, survived, m.output_names)


def _grouped(controller, groups, n: int, nu: int) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """(measured rows, their episode indices) -> (rows, nu) controls."""
    if groups is None:
        if not callable(controller):
            raise InputError("controller: a sequence of controllers needs groups (one index per episode)")
        return lambda X, rows: np.asarray(controller(X), dtype=float).reshape(len(rows), nu)
    groups = np.asarray(groups)
    controllers = list(controller) if not callable(controller) else [controller]
    if groups.shape != (n,) or groups.min(initial=0) < 0 or groups.max(initial=0) >= len(controllers):
        raise InputError(f"groups must be {n} indices into the {len(controllers)} controllers, got shape "
                         f"{groups.shape}")

    def control(X, rows):
        u = np.empty((len(rows), nu))
        g = groups[rows]
        for i in np.unique(g):
            sel = g == i
            u[sel] = np.asarray(controllers[i](X[sel]), dtype=float).reshape(int(sel.sum()), nu)
        return u
    return control
