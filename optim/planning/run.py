"""Stepping-stone runs in closed loop (thesis 7.4.3): receding-horizon MPC and the whole-terrain
baseline, every step executed with the model's exact step map.

:func:`run_mpc` plans at each section over the planner's horizon (or to the goal when it is
nearer), applies the first step with the exact map and repeats to the goal; :func:`run_baseline`
plans the whole terrain at once (x_N = the goal) and executes the plan.  A real-time planner that
prepares plans while a step is executed (:class:`~stepmap.optim.planning.realtime.RealTimePlanner`)
gets the section the exact map predicts for that step.
"""

from __future__ import annotations

import dataclasses
import math
import statistics
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ...errors import InputError
from ...failures import Failure
from ...result import Result, to_json
from ...status import Status
from ..core.step_map import StepMap
from . import clock
from .planner import Plan, Planner, PlannerSettings
from .planning_model import PlanningModel, exact_model
from .problem import PlanningProblem
from .realtime import RealTimePlanner
from .terrain import Terrain, TerrainCost


@dataclass(frozen=True)
class ExecutedStep:
    """One step applied with the exact map: the section state and planned controls, the next
    state, the body's position at the section, where the foot landed, the declared cost and
    progress (the step length), the failure, whether the foot is on a stone, and the step's
    duration (the declared duration output, in the model's time units)."""

    state: np.ndarray
    controls: np.ndarray
    next_state: np.ndarray
    x: float                  # the body's position at the section before the step
    foothold: float
    cost: float
    step_length: float
    failure: Failure          # Failure.NONE when the step succeeded (or a model's own failure code)
    on_stone: bool
    duration: float = math.nan

    @property
    def ok(self) -> bool:
        return self.failure == Failure.NONE


@dataclass(frozen=True)
class Run(Result):
    """A run across the terrain: the executed steps and the plans behind them.  ``status``:
    SOLVED when the run reached the goal, STEP_FAILED when an executed step failed,
    MAX_ITERATIONS at the plan limit, FAILED when the plan to execute failed; ``message`` says
    more; ``seconds``: the whole run on the planning :mod:`~stepmap.optim.planning.clock`
    (planning and executing).  ``initial_plans``: how many leading plans were made before the
    run started, with the robot at rest at its initial section; their time is reported apart from
    the in-flight plans' (:attr:`solve_times`).  ``cost_scale``: the declared normaliser of the
    cost per distance.  Its JSON (:meth:`as_json`) is the run's summary, every time in seconds."""

    name: str
    steps: tuple[ExecutedStep, ...]
    plans: tuple[Plan, ...]
    goal: float
    extra: dict = field(default_factory=dict)
    initial_plans: int = 0
    cost_scale: float = 1.0

    @property
    def distance(self) -> float:
        return float(sum(s.step_length for s in self.steps if s.ok))

    @property
    def mcot(self) -> float:
        """The run's cost of transport: sum of the steps' declared costs / (cost_scale distance)
        (the hopper's mechanical cost of transport, m g = 1)."""
        e = sum(s.cost for s in self.steps if s.ok)
        return float(e / (self.cost_scale * self.distance)) if self.distance > 0 else math.nan

    @property
    def mean_cost(self) -> float:
        """The mean of the declared cost over the executed steps that succeeded."""
        c = [s.cost for s in self.steps if s.ok]
        return float(np.mean(c)) if c else math.nan

    @property
    def step_mcot(self) -> np.ndarray:
        return np.array([s.cost / (self.cost_scale * s.step_length) for s in self.steps])

    @property
    def footholds_on_stones(self) -> bool:
        return bool(self.steps) and all(s.on_stone for s in self.steps)

    @property
    def solve_times(self) -> np.ndarray:
        """Seconds of each in-flight plan (the plans after the ``initial_plans``), from its
        section to the plan."""
        return np.array([p.seconds for p in self.plans[self.initial_plans:]])

    @property
    def preparation_times(self) -> np.ndarray:
        """Seconds each in-flight plan was prepared before its section, during the step to it
        (0: not prepared)."""
        return np.array([p.preparation for p in self.plans[self.initial_plans:]])

    @property
    def preparation_budgets(self) -> np.ndarray:
        """Seconds each in-flight plan could be prepared in: the step to its section (its
        duration in seconds, ``extra["time_unit"]`` per unit of the model's time) less the
        time the plan before it took after its own section (none for the first in-flight plan:
        the plan before it was made at rest)."""
        unit = self.extra.get("time_unit", math.nan)
        return np.array([preparation_budget(self.steps[i - 1], self.plans[i - 1], i == self.initial_plans, unit)
                         if i > 0 else math.nan for i in range(self.initial_plans, len(self.plans))])

    def as_json(self) -> dict:
        """The run's summary through :func:`~stepmap.result.to_json`: name, status, message and
        seconds, the cost per distance (:attr:`mcot`) and per step, steps, distance, goal,
        footholds on stones, plans made and solved, ``solve_seconds`` (median, max, total over
        the in-flight plans), ``initial_plan_seconds``, ``preparation_seconds`` (how many
        in-flight plans were prepared, median, max, how many within their step and the largest
        fraction of it), ``step_duration_seconds`` (median, min, max) and ``extra``'s entries."""
        t = self.solve_times
        return to_json({"name": self.name, "status": self.status, "message": self.message, "seconds": self.seconds,
                        "cost_per_distance": self.mcot, "cost": self.mean_cost, "steps": len(self.steps),
                        "distance": self.distance, "goal": self.goal, "footholds_on_stones": self.footholds_on_stones,
                        "plans": len(self.plans), "plans_solved": int(sum(p.ok for p in self.plans)),
                        "solve_seconds": {"median": float(statistics.median(t)) if len(t) else math.nan,
                                          "max": float(t.max()) if len(t) else math.nan,
                                          "total": float(t.sum())},
                        "initial_plan_seconds": [p.seconds for p in self.plans[:self.initial_plans]],
                        "preparation_seconds": self._preparation(),
                        "step_duration_seconds": self._durations(),
                        **self.extra})

    def _durations(self) -> dict:
        """The executed steps' durations (seconds: ``extra["time_unit"]`` per unit of the model's time)."""
        d = np.array([s.duration for s in self.steps if s.ok]) * self.extra.get("time_unit", math.nan)
        return {"median": float(np.median(d)), "min": float(d.min()), "max": float(d.max())} if len(d) else {}

    def _preparation(self) -> dict:
        """Preparation times (seconds) of the prepared in-flight plans, and how many fit their budget."""
        ahead, budget = self.preparation_times, self.preparation_budgets
        prepared = ahead > 0
        if not np.any(prepared):
            return {"prepared": 0}
        a, b = ahead[prepared], budget[prepared]
        return {"prepared": int(prepared.sum()), "median": float(statistics.median(a)), "max": float(a.max()),
                "within_step": int(np.sum(a <= b)), "max_fraction_of_step": float(np.max(a / b))}


def preparation_budget(step: ExecutedStep, plan: Plan, at_rest: bool, time_unit: float) -> float:
    """Seconds in which one planner can prepare the plan for the section ``step`` reaches: the
    step's duration (``time_unit`` seconds per unit of the model's time), less the time ``plan``,
    the plan the step executes, took after its own section (none when it was made ``at_rest``,
    before the run)."""
    return step.duration * time_unit - (0.0 if at_rest else plan.seconds)


def execute_step(F: StepMap, cost: TerrainCost, z, x: float, u) -> ExecutedStep:
    """Apply one step with the exact map ``F`` from section state ``z`` at ``x`` with planned
    controls ``u`` (the held controls and the declared parameters added); the foothold is
    checked against the stones."""
    problem = PlanningProblem.of(F)
    z, u = np.asarray(z, float), np.asarray(u, float)
    r = problem.execute(F, z, u)
    i = problem.interface
    xc = x + problem.executed_foothold(z, u, r)
    ok = r.failure == Failure.NONE
    out = r.outputs
    return ExecutedStep(z, u, r.next_vector, float(x), xc, out[i.cost] if ok else math.nan,
                        out[i.progress] if ok else math.nan, r.failure,
                        bool(cost.terrain.on_stone(xc)) if np.isfinite(xc) else False,
                        out[i.duration] if ok else math.nan)


def run_mpc(planner, z0=None, x0: float = 0.0, F: StepMap | None = None, name: str = "mpc",
            max_plans: int = 200, observe=None) -> Run:
    """Receding horizon: plan over the horizon (or to the goal), execute the first step with the
    exact map, repeat until the section is within the planner's goal tolerance of the goal.

    Parameters
    ----------
    planner : Planner or RealTimePlanner
        What plans each horizon (a real-time planner follows the settings of the planner it wraps).
    z0 : sequence of float, optional
        The initial section state (default the one the model's planning interface declares).
    x0 : float
        The initial horizontal position.
    F : StepMap, optional
        The exact map the steps are executed with (default the planning model's).
    name : str
        The run's name in reports.
    max_plans : int
        Plans before the run ends with ``Status.MAX_ITERATIONS``.
    observe : callable, optional
        ``observe(k, z, u_prev) -> z_seen``, the section state the planner sees at section k
        (the true state z; u_prev the planned controls applied before it, None at k = 0), e.g. a
        noisy measurement filtered by an estimator; default the true state.

    Returns
    -------
    Run
        Executed steps, plans, ``status`` and ``message``, MCOT, footholds on stones and plan
        times; ``extra["failed_plans"]``: the plans that failed, after which the run followed
        the previous plan (its next step, the foot moved onto a stone).

    See Also
    --------
    stepmap.optim.planning.planner.Planner : the converged planner.
    stepmap.optim.planning.realtime.RealTimePlanner : the real-time planner (prepare / correct).

    Notes
    -----
    The first plan is made before the run starts, with the robot at rest at its initial section
    (nothing moves yet, so it is not on the clock of a step): the run reports it as
    ``initial_plans = 1`` apart from the in-flight plans, which each have one step.

    A real-time planner that prepares (``RealTimeSettings.prepare``) plans, while a step is
    executed, for the section ``F`` predicts from the section the planner saw and the step's
    controls (:meth:`~stepmap.optim.planning.realtime.RealTimePlanner.prepare`), and the plan at
    the section reached starts from it; that plan's ``preparation`` is the time spent on it
    before, its ``seconds`` the time from the section to the plan: the correction, and first the
    time the preparation ran past the section when it did not finish within the step (one
    planner: the step's duration in seconds, the declared ``time_unit`` per unit of the model's
    time, less the time the plan before took after its own section).

    Examples
    --------
    >>> from stepmap.optim.planning.planning_model import exact_model
    >>> from stepmap.optim.planning.terrain import TerrainCost, stones
    >>> terrain = stones([[-1.0, 0.75], [0.95, 1.5], [1.7, 4.0]], goal=3.0)
    >>> run = run_mpc(Planner(exact_model("hopper_nondim"), TerrainCost(terrain)))   # doctest: +SKIP
    >>> run.ok, run.footholds_on_stones                                               # doctest: +SKIP
    (True, True)
    """
    # a RealTimePlanner wraps a converged Planner, whose settings (horizon, bounds) the run follows
    inner: Planner = getattr(planner, "planner", planner)
    problem, cfg, goal = inner.problem, inner.settings, planner.cost.terrain.goal
    F = F or problem.step_map
    Lmin, tolerance, k = inner.bounds.progress_range[0], inner.goal_tolerance, inner.placement
    if cfg.horizon < Lmin:
        raise InputError(f"horizon {cfg.horizon:g} is shorter than one step (progress_range[0] = {Lmin:g})")
    t0 = clock.now()
    z, x = np.asarray(problem.start if z0 is None else z0, float), float(x0)
    steps, plans, warm, status, message, failed_plans = [], [], None, Status.SOLVED, "reached", 0
    prepares, prepared, late = bool(getattr(planner, "prepares", False)), None, 0.0

    def horizon(x: float) -> tuple[float, dict]:
        """The distance planned from x and the plan's options: one last short step onto the goal."""
        d = min(cfg.horizon, goal - x)
        return d, ({"steps": [1], "min_step": 0.0} if d <= Lmin else {})

    while True:
        remaining = goal - x
        if remaining < tolerance:
            break
        d, last = horizon(x)
        seen = z if observe is None else np.asarray(observe(len(steps), z, steps[-1].controls if steps else None), float)
        try:
            plan = planner.plan(seen, x, d, warm=warm, **last, **({"prepared": prepared} if prepared is not None else {}))
        except InputError as exc:                    # no stone within reach of a section the run reached
            if not steps:
                raise                                # from the start: the terrain cannot be crossed
            status, message = Status.FAILED, str(exc).splitlines()[0]
            break
        if late > 0:                                 # the preparation ran past the section: the plan waited for it
            plan = dataclasses.replace(plan, seconds=plan.seconds + late)
        if not plan.ok and warm is not None and not last:   # every N from fresh starts before giving up
            retry = planner.plan(seen, x, d)
            plan = dataclasses.replace(retry, seconds=plan.seconds + retry.seconds,
                                       candidates=plan.candidates + retry.candidates, preparation=plan.preparation)
        plans.append(plan)
        u = plan.controls[0].copy()
        if not plan.ok:                              # the solver failed: follow the previous plan,
            if warm is not None and warm.steps > 1:      # its foot moved onto a stone
                u = warm.controls[1].copy()
            u[k] = planner.placement_onto_stone(x, seen, u)
            failed_plans += 1
        prepared = None
        if prepares and plan.ok and plan.steps > 1:      # while the step is executed: the next section's plan
            ahead = problem.execute(F, seen, u)          # where the step goes from the section the planner saw
            x_next = x + float(ahead.outputs[problem.interface.progress])
            if ahead.failure == Failure.NONE and goal - x_next >= tolerance:
                d_next, last_next = horizon(x_next)
                try:
                    prepared = planner.prepare(plan, d_next, section=(ahead.next_vector, x_next), **last_next)
                except InputError:                   # no stone within reach of the predicted section
                    prepared = None
        step = execute_step(F, planner.cost, z, x, u)
        steps.append(step)
        late = 0.0 if prepared is None else max(0.0, prepared.seconds - preparation_budget(step, plan, len(plans) == 1,
                                                                                           problem.time_unit))
        if not step.ok:
            status, message = Status.STEP_FAILED, f"step failed: {_name(step.failure)}"
            break
        z, x, warm = step.next_state, x + step.step_length, plan
        if d == remaining and plan.steps == 1:
            break
        if len(plans) >= max_plans:
            status, message = Status.MAX_ITERATIONS, "max_plans"
            break
    return Run(name, tuple(steps), tuple(plans), goal, {"goal_error": float(goal - x), "failed_plans": failed_plans,
                                                        "time_unit": problem.time_unit, "clock": clock.current()},
               initial_plans=min(1, len(plans)), cost_scale=problem.interface.cost_scale, status=status, message=message,
               seconds=clock.now() - t0)


def run_baseline(planner: Planner, z0=None, x0: float = 0.0, F: StepMap | None = None,
                 steps: Sequence[int] | None = None, seeds: Sequence[Run] = (), name: str = "baseline") -> Run:
    """Plan the whole terrain at once (x_N = the goal, eq 7.3 with d = goal - x0), then execute
    the plan with the exact map.  ``seeds``: runs whose executed steps seed extra initial guesses
    (the NLP is non-convex; the best local optimum over all starts, or a feasible start that is
    better, is kept); ``z0``: default the declared start; ``F``: default the planning model's
    exact map."""
    t0 = clock.now()
    problem = planner.problem
    F = F or problem.step_map
    z0 = problem.start if z0 is None else z0
    goal = planner.cost.terrain.goal
    guesses = [(np.array([s.controls for s in r.steps]), np.array([s.next_state for s in r.steps]),
                x0 + np.cumsum([s.step_length for s in r.steps])) for r in seeds if r.steps]
    counts = planner.step_counts(goal - x0) if steps is None else list(steps)
    cold = planner.plan(z0, x0, goal - x0, steps=counts)
    plan = cold
    if guesses:
        # from a good start IPOPT should stay near it: small initial barrier parameter and bound push
        warm_cfg = dataclasses.replace(planner.settings, ipopt={**planner.settings.ipopt, "mu_init": 1e-5,
                                                              "bound_push": 1e-8, "bound_frac": 1e-8})
        seeded = Planner(planner.model, planner.cost, warm_cfg).plan(z0, x0, goal - x0, guesses=guesses,
                                                                     steps=sorted({len(g[0]) for g in guesses}))
        if seeded.ok and (not cold.ok or seeded.cost < cold.cost):
            plan = seeded
    z, x, out = np.asarray(z0, float), float(x0), []
    status, message = (Status.SOLVED, "reached") if plan.ok else (Status.FAILED, f"plan {plan.status}")
    for u in plan.controls:
        s = execute_step(F, planner.cost, z, x, u)
        out.append(s)
        if not s.ok:
            status, message = Status.STEP_FAILED, f"step failed: {_name(s.failure)}"
            break
        z, x = s.next_state, x + s.step_length
    extra = {"goal_error": float(goal - x), "time_unit": problem.time_unit,
             "cold_start_cost": cold.cost, "cold_start_status": cold.status,
             "cold_start_steps": cold.steps, "chosen": "cold" if plan is cold else "seeded"}
    plans = (cold,) if plan is cold else (cold, plan)
    return Run(name, tuple(out), plans, goal, extra, cost_scale=problem.interface.cost_scale, status=status,
               message=message, seconds=clock.now() - t0)


def run_stepping_stones(model, terrain: Terrain, planning_model: PlanningModel | None = None, realtime: bool = True,
                        settings: PlannerSettings | None = None, margin: float = 0.05, z0=None, x0: float = 0.0,
                        name: str | None = None, derivatives: str = "ad") -> Run:
    """A stepping-stone run of any model with a planning interface across ``terrain``: receding
    horizon MPC (:func:`run_mpc`) by the real-time planner (prepared during each step) or the
    converged one, on the exact map or a fitted surrogate, every step executed with the exact
    map (what ``stepmap plan`` runs).

    Parameters
    ----------
    model
        The model (a name, a generated model or its step map).
    terrain : Terrain
        The stones and the goal.
    planning_model : PlanningModel, optional
        What the plans predict with (default the exact map, :func:`exact_model`; or
        :func:`~stepmap.optim.planning.planning_model.surrogate_model`).
    realtime : bool
        The real-time planner (:class:`~stepmap.optim.planning.realtime.RealTimePlanner`) or the
        converged IPOPT planner.
    settings : PlannerSettings, optional
        Horizon, narrower bounds and solver options.
    margin : float
        The terrain cost's margin: how far inside a stone's edges a foothold costs nothing.
    z0, x0
        The initial section state (default the declared start) and position.
    name : str, optional
        The run's name (default "MODEL: realtime|converged, exact|surrogate").
    derivatives : {"ad", "differences"}
        How the default exact planning model differentiates the step (:func:`exact_model`).

    Returns
    -------
    Run

    Examples
    --------
    >>> from stepmap.optim.planning.terrain import stones
    >>> terrain = stones([[-1.0, 0.2], [0.6, 0.85], [1.35, 1.65], [2.05, 3.5]], goal=2.8)
    >>> run = run_stepping_stones("kuo_walker", terrain)                       # doctest: +SKIP
    >>> run.ok, run.footholds_on_stones                                         # doctest: +SKIP
    (True, True)
    """
    planning_model = planning_model or exact_model(model, derivatives=derivatives)
    planner = Planner(planning_model, TerrainCost(terrain, margin=margin), settings)
    kind = "realtime" if realtime else "converged"
    name = name or f"{planning_model.problem.name}: {kind}, {planning_model.name}"
    return run_mpc(RealTimePlanner(planner) if realtime else planner, z0=z0, x0=x0, name=name)


def _name(failure) -> str:
    return getattr(failure, "name", str(failure))


__all__ = ["ExecutedStep", "Run", "run_mpc", "run_baseline", "execute_step", "preparation_budget",
           "run_stepping_stones"]
