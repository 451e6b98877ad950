"""Funnel transitions between limit cycles (thesis 5.4.5, Algorithm 1).

At every section crossing k, among the library's cycles whose estimated ROA contains x_k
(V_i(x_k) <= c_i), take the one whose fixed point is closest to the goal (Euclidean in the section
state; the hopper's (xdot, y)), apply its OCLF control for one exact step, and repeat until
|x_k - x_goal| < delta.  Because the OCLF condition
holds at every step, each controller drives V_i down by (1 - alpha) until the state enters the ROA
of a cycle closer to the goal (a funnel, Burridge et al. 1999).  A run ends with a
:class:`~stepmap.status.Status` and a ``reason``: ``SOLVED`` "reached"; ``INFEASIBLE`` "outside
every ROA" or "no control" (no OCLF solution); ``FAILED`` "stalled at a fixed point" (converged to
a cycle whose fixed point lies in no ROA closer to the goal); ``MAX_ITERATIONS`` "max steps".

Optional actuator bounds (the hopper's 5.5.3: leg force <= 12 m g) replace the library's path bounds during the
transition while the ROAs stay those estimated for the library; where the bounded OCLF has no
solution at the library's alpha, the decay is relaxed along ``relax`` (a slower convergence, as the
thesis observes with actuator limits).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from ..core.lyapunov import check_alpha
from ..core.step_map import step_map
from ...errors import InputError
from ...result import Result
from ...status import Status
from .library import Cycle, CycleLibrary
from ..control.oclf import OCLFSolution

REACHED, OUTSIDE, NO_CONTROL, STALLED, MAX_STEPS = ("reached", "outside every ROA", "no control",
                                                   "stalled at a fixed point", "max steps")
#: the status each ending reports
STATUS = {REACHED: Status.SOLVED, OUTSIDE: Status.INFEASIBLE, NO_CONTROL: Status.INFEASIBLE,
          STALLED: Status.FAILED, MAX_STEPS: Status.MAX_ITERATIONS}


@dataclass(frozen=True)
class FunnelStep:
    """Step k of a transition: the cycle chosen at x_k, its OCLF control and the exact step."""

    k: int
    cycle: int                           # 1-based number of the cycle in the library (speed order)
    fixed_point: tuple[float, ...]
    state: tuple[float, ...]
    V: float                             # V_i(x_k) for the chosen cycle
    c: float                             # its ROA level
    candidates: tuple[int, ...]          # every cycle whose ROA contains x_k
    controls: dict[str, float]
    next_state: tuple[float, ...]
    V_next: float
    alpha: float                         # the decay imposed (the library's unless relaxed)
    outputs: dict[str, float] = field(repr=False)
    cycle_outputs: dict[str, float] = field(repr=False, default_factory=dict)   # one step of the chosen cycle

    def row(self) -> dict:
        """The thesis's columns (Tables I and III: the controls and the step's outputs) and the
        Lyapunov values."""
        return {"k": self.k, "cycle": self.cycle, "x": list(self.state), **self.controls,
                **self.outputs, "V": self.V, "V_next": self.V_next, "alpha": self.alpha,
                "fixed_point": list(self.fixed_point), "candidates": list(self.candidates)}


@dataclass(frozen=True)
class FunnelPlan(Result):
    """A transition: its steps, how it ended (``status``, ``SOLVED`` when the goal was reached,
    and ``reason``: see the module docstring) and the final state."""

    start: tuple[float, ...]
    goal: tuple[float, ...]
    delta: float
    steps: tuple[FunnelStep, ...]
    reason: str
    final_state: tuple[float, ...]

    json_omit = ("steps",)

    @property
    def n_steps(self) -> int:
        return len(self.steps)

    @property
    def states(self) -> np.ndarray:
        """x_0, ..., x_n."""
        return np.array([s.state for s in self.steps] + [self.final_state])

    @property
    def controls(self) -> np.ndarray:
        """u_0, ..., u_{n-1}, one column per control in declaration order."""
        names = list(self.steps[0].controls) if self.steps else []
        return np.array([[s.controls[n] for n in names] for s in self.steps]).reshape(-1, len(names))

    def total(self, output: str) -> float:
        """The output ``output`` summed over the steps (the hopper's ``"energy"``: actuator work)."""
        return float(sum(s.outputs[output] for s in self.steps))

    def rows(self) -> list[dict]:
        return [s.row() for s in self.steps]

    def as_json(self) -> dict:
        """The fields (:meth:`~stepmap.result.Result.as_json`), the number of steps and the steps'
        rows."""
        return super().as_json() | {"steps": self.n_steps, "rows": self.rows()}


def _state(x, what: str, names: Sequence[str]) -> np.ndarray:
    v = np.asarray(list(x.values()) if isinstance(x, Mapping) else x, dtype=float).ravel()
    if v.shape != (len(names),) or not np.all(np.isfinite(v)):
        raise InputError(f"{what}: a finite section state ({', '.join(names)}) expected, got {x}")
    return v


def choose_cycle(library: CycleLibrary, x, goal) -> Cycle | None:
    """Algorithm 1 steps 5-6: of the cycles whose ROA contains x, the one whose fixed point is
    closest to the goal (None if no ROA contains x)."""
    inside = library.containing(x)
    if not inside:
        return None
    return inside[int(np.argmin([np.linalg.norm(c.fixed_point - np.asarray(goal, dtype=float)) for c in inside]))]


def funnel_transition(library: CycleLibrary, start, goal, delta: float = 0.01, max_steps: int = 30,
                      path_max: Mapping[str, float] | None = None, relax: Sequence[float] = ()) -> FunnelPlan:
    """Algorithm 1 (5.4.5): funnel from ``start`` to ``goal`` through the library's cycles.

    At each step the cycle whose ROA contains the state and whose fixed point is closest to the
    goal applies its OCLF control for one exact step.

    Parameters
    ----------
    library : CycleLibrary
        The cycles, with their ROAs estimated (:meth:`CycleLibrary.estimate_roas`).
    start, goal : sequence of float or mapping
        Section states (e.g. the hopper's apex speed and height).
    delta : float
        The goal is reached within this Euclidean distance, > 0.
    max_steps : int
        Steps before the run ends with ``Status.MAX_ITERATIONS``.
    path_max : mapping of str to float, optional
        Actuator bounds for the transition instead of the library's (by output name, e.g. the
        hopper's leg force at 12 m g).
    relax : sequence of float
        Smaller decay rates tried, in order, where the OCLF has no solution at the library's alpha.

    Returns
    -------
    FunnelPlan
        The steps, the final state, ``status`` and ``reason`` (the module doc lists them).

    Raises
    ------
    ValueError
        A non-finite or wrongly sized state, ``delta`` <= 0, ``max_steps`` < 1, an empty library
        or one whose ROAs are not estimated.

    See Also
    --------
    CycleLibrary : the cycles and their ROAs.
    stepmap.tools.animate.animate_funnel : draws the plan.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> from stepmap.optim.agility.roa import ROASettings
    >>> lib = so.CycleLibrary("hopper", controls={"Pb": (0, 1e4), "Pt": (0, 1e4)}, path_max={"F_max": float("inf")},
    ...                       S=(1.0, 11.1), roa=ROASettings(levels=1, points=4))    # thesis 5.5.1, no force bound
    >>> _ = lib.add((5.0, 1.3))
    >>> _ = lib.estimate_roas()
    >>> plan = so.funnel_transition(lib, (4.2, 1.48), (5.0, 1.3))
    >>> plan.status, plan.n_steps
    (<Status.SOLVED: 'solved'>, 3)
    """
    names = tuple(q.name for q in step_map(library.model).model.section)
    x, g = _state(start, "start", names), _state(goal, "goal", names)
    if not (np.isfinite(delta) and delta > 0):
        raise InputError(f"delta must be positive, got {delta}")
    if max_steps < 1:
        raise InputError(f"max_steps must be >= 1, got {max_steps}")
    if len(library) == 0:
        raise InputError("library: no cycles")
    missing = [c.problem.fixed_point for c in library.cycles if c.roa is None]
    if missing:
        raise InputError(f"library: estimate the ROAs first (none for {missing})")
    alphas = [library.alpha] + [check_alpha(a, "relax") for a in relax]
    steps, reason, warm = [], MAX_STEPS, None
    for k in range(max_steps):
        if np.linalg.norm(x - g) < delta:
            reason = REACHED
            break
        cyc = choose_cycle(library, x, g)
        if cyc is None:
            reason = OUTSIDE
            break
        if np.linalg.norm(x - cyc.fixed_point) < delta:
            reason = STALLED            # converged to a cycle whose fixed point no closer ROA contains
            break
        sol, alpha = _control(cyc, x, warm, path_max, alphas)
        if sol is None:
            reason = NO_CONTROL
            break
        steps.append(FunnelStep(k, library.index(cyc), tuple(cyc.problem.fixed_point), tuple(x), sol.V, cyc.c,
                                tuple(library.index(c) for c in library.containing(x)), dict(sol.controls),
                                tuple(sol.next_state.values()), sol.V_next, alpha, dict(sol.outputs),
                                dict(cyc.limit_cycle.outputs)))
        x, warm = np.array(list(sol.next_state.values())), sol
    else:
        if np.linalg.norm(x - g) < delta:
            reason = REACHED
    return FunnelPlan(tuple(_state(start, "start", names)), tuple(g), float(delta), tuple(steps), reason, tuple(x),
                      status=STATUS[reason])


def _control(cyc: Cycle, x, warm, path_max, alphas) -> tuple[OCLFSolution | None, float]:
    """The cycle's OCLF control at x under the transition's bounds, relaxing alpha if needed."""
    for a in alphas:
        sol = cyc.solver(path_max, a).solve(x, warm=warm)
        if sol.ok:
            return sol, a
    return None, float("nan")


__all__ = ["FunnelStep", "FunnelPlan", "funnel_transition", "choose_cycle", "REACHED", "OUTSIDE", "NO_CONTROL",
           "STALLED", "MAX_STEPS", "STATUS"]
