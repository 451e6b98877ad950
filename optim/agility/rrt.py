"""Feedback motion planning over regions of attraction with rapidly-exploring random trees (thesis
6.5.2.2, Algorithm 2), and an RRT* variant (beyond the thesis: its 8.2 asks for better planners).

Algorithm 2: the tree starts at x_init.  Each iteration draws x_rand uniformly in ``region``, takes
the nearest node x_near (Euclidean), and places a new fixed point one ellipse axis away toward
x_rand, x_fixed = x_near + (dxdot cos(phi), dy sin(phi)) with phi the direction to x_rand and
(dxdot, dy) = (s1, s2) sqrt(c) (so x_near lies on the level V_fixed = c of the new cycle's ROA).
The policy over fixed points gives u = f(x_fixed, x_near) (:mod:`.cycle_policy`) and one exact step
gives the new node x_new = F(x_near, u).  A fixed point outside ``region``, a failed step or an apex
below ``min_height`` is rejected.  The search stops when V_goal(x_new) < ``goal_V`` for the goal's
fixed point (6.6.4) and the path is read back from that node to the root.

RRT* here: the step from a node is fixed by the fixed point chosen, so no edge can be re-steered
onto an existing state and RRT*'s rewiring does not apply.  The variant keeps what carries over to
such systems (as in SST, Li, Littlefield and Bekris 2016): the parent is the node of lowest
cost-to-come (steps, or actuator work) within ``radius`` of x_rand, not the nearest, and the
search continues after the first solution until ``max_nodes``, keeping the cheapest path found.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..control.cycle_policy import CyclePolicy
from ..core.lyapunov import QuadraticLyapunov
from ..infra.parallel import SerialExecutor
from ..core.step_map import step_map
from ..infra.store import job_key, run_chunked
from ...errors import InputError
from ...status import Status

OBJECTIVES = ("steps", "energy")


@dataclass(frozen=True)
class RRTSettings:
    """``region``: ((xdot_lo, xdot_hi), (y_lo, y_hi)) of random states and fixed points (the
    published planner's 0-6 m/s, 1-2 m); ``axes``: (dxdot, dy) = (s1, s2) sqrt(c) with the ROA's
    s1 = 1, s2 = 0.3, c = 1 (6.6); ``max_nodes``: N_P; ``radius``: RRT*'s neighbourhood (m/s, m)."""

    region: tuple = ((0.0, 6.0), (1.0, 2.0))
    axes: tuple = (1.0, 0.3)
    goal_V: float = 0.1
    max_nodes: int = 1000
    min_height: float = 1.0
    radius: float = 0.5

    def __post_init__(self):
        (a, b), (c, d) = self.region
        if not (a < b and c < d):
            raise InputError(f"region: ((xdot_lo, xdot_hi), (y_lo, y_hi)) with lo < hi expected, got {self.region}")
        if len(self.axes) != 2 or min(self.axes) <= 0:
            raise InputError(f"axes must be two positive semi-axes, got {self.axes}")
        if not self.goal_V > 0 or self.max_nodes < 2 or not self.radius > 0:
            raise InputError(f"goal_V, radius must be > 0 and max_nodes >= 2, got {self.goal_V}, {self.radius}, "
                             f"{self.max_nodes}")

    @property
    def S(self) -> np.ndarray:
        return np.diag(1.0 / np.square(self.axes))


@dataclass(frozen=True)
class PathStep:
    """One exact step of a plan: from ``state`` with the policy's controls for ``fixed_point``."""

    state: tuple[float, float]
    fixed_point: tuple[float, float]
    controls: tuple[float, float, float]
    next_state: tuple[float, float]
    energy: float                 # actuator work of the step, E^k + E^b + E^t (J)
    mcot: float


@dataclass(frozen=True)
class RRTPlan:
    """A plan: ``path`` from the start to the first (RRT) or cheapest (RRT*) node with
    V_goal < goal_V; ``nodes``: tree size; ``first_solution``: nodes when the first was found."""

    start: tuple[float, float]
    goal: tuple[float, float]
    planner: str
    reached: bool
    path: tuple[PathStep, ...]
    nodes: int
    iterations: int
    rejected: int
    first_solution: int | None
    tree: np.ndarray = field(repr=False)        # (nodes, 2) states
    parents: np.ndarray = field(repr=False)     # (nodes,) parent index (-1 at the root)

    @property
    def status(self) -> Status:
        """``SOLVED`` when a goal-reaching node was found, else ``MAX_ITERATIONS`` (the node budget ran out)."""
        return Status.SOLVED if self.reached else Status.MAX_ITERATIONS

    @property
    def ok(self) -> bool:
        """True when the plan reaches the goal."""
        return self.reached

    @property
    def steps(self) -> int:
        return len(self.path)

    @property
    def energy(self) -> float:
        return float(sum(s.energy for s in self.path))

    @property
    def states(self) -> np.ndarray:
        return np.array([self.start] + [s.next_state for s in self.path])

    @property
    def controls(self) -> np.ndarray:
        return np.array([s.controls for s in self.path]).reshape(-1, 3)

    def as_json(self) -> dict:
        return {"start": list(self.start), "goal": list(self.goal), "planner": self.planner, "reached": self.reached,
                "status": str(self.status),
                "steps": self.steps, "energy": self.energy, "nodes": self.nodes, "iterations": self.iterations,
                "rejected": self.rejected, "first_solution": self.first_solution,
                "path": [{"state": list(s.state), "fixed_point": list(s.fixed_point), "controls": list(s.controls),
                          "next_state": list(s.next_state), "energy": s.energy, "mcot": s.mcot} for s in self.path]}


def _point(x, what: str) -> np.ndarray:
    v = np.asarray(x, dtype=float).ravel()
    if v.shape != (2,) or not np.all(np.isfinite(v)):
        raise InputError(f"{what}: a finite apex state (xdot, y) expected, got {x}")
    return v


def _inside(x, region) -> bool:
    (a, b), (c, d) = region
    return bool(a <= x[0] <= b and c <= x[1] <= d)


def plan_rrt(policy: CyclePolicy, start, goal, rng: np.random.Generator, settings: RRTSettings | None = None) -> RRTPlan:
    """Feedback motion planning over regions of attraction by RRT (6.5.2.2, Algorithm 2).

    The tree grows from ``start`` (module doc) until a node's V_goal < ``settings.goal_V``; the
    path to that first node is returned.

    Parameters
    ----------
    policy : CyclePolicy
        The policy over fixed points, u = f(x_fixed, x) (:func:`train_cycle_policy`); its model
        is stepped exactly.
    start : array_like, shape (2,)
        The start apex state (xdot in m/s, y in m).
    goal : array_like, shape (2,)
        The goal's fixed point (xdot, y); reached when V_goal(x) < ``goal_V``, V_goal the ROA
        ellipse of ``settings.axes`` around it.
    rng : numpy.random.Generator
        Draws the random states (seed it for a repeatable plan).
    settings : RRTSettings, optional
        Region, ROA axes, goal level, node budget and minimum apex height (default
        ``RRTSettings()``).

    Returns
    -------
    RRTPlan
        ``reached`` says whether a goal-reaching node was found within ``max_nodes`` nodes (and
        20 ``max_nodes`` iterations); ``path`` holds its exact steps.

    Raises
    ------
    ValueError
        ``start`` or ``goal`` not a finite pair; ``start`` already within V_goal < ``goal_V``.

    See Also
    --------
    plan_rrt_star : the variant that rewires for fewer steps or less energy.
    train_cycle_policy : the policy.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> import numpy as np
    >>> from stepmap.optim.agility.rrt import RRTSettings
    >>> S = (1.0, 1 / 0.09)
    >>> problem = so.OCLFProblem(model="hopper", S=S, alpha=0.9, energy_switch=True)
    >>> table = so.tabulate(problem, so.level_set_samples([(2, 1.3), (3, 1.3), (4, 1.4)], S, levels=[0.5, 1.0], points=5), workers=1)
    >>> fit = so.train_cycle_policy(table, hidden=(6,), restarts=1, max_nfev=100)
    >>> plan = so.plan_rrt(fit.policy, (2.0, 1.3), (3.0, 1.3), np.random.default_rng(0), RRTSettings(max_nodes=60))
    >>> plan.status, plan.steps, plan.states.shape[1]
    (<Status.SOLVED: 'solved'>, 3, 2)
    """
    return _grow(policy, start, goal, rng, settings or RRTSettings(), objective=None)


def plan_rrt_star(policy: CyclePolicy, start, goal, rng: np.random.Generator, settings: RRTSettings | None = None,
                  objective: str = "steps") -> RRTPlan:
    """The RRT* variant (module doc; beyond the thesis, whose 8.2 asks for better planners).

    The parent of a new node is the cheapest node within ``settings.radius`` of the random state,
    and the tree grows to ``settings.max_nodes``; the cheapest goal-reaching path is returned.

    Parameters
    ----------
    policy, start, goal, rng, settings
        As for :func:`plan_rrt`.
    objective : {"steps", "energy"}
        The cost-to-come: the number of steps, or the actuator work of the path (J).

    Returns
    -------
    RRTPlan
        ``first_solution`` is the tree size when the first goal-reaching node was found.

    Raises
    ------
    ValueError
        An unknown ``objective``, and as :func:`plan_rrt`.

    See Also
    --------
    plan_rrt : the first path found.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> import numpy as np
    >>> from stepmap.optim.agility.rrt import RRTSettings
    >>> S = (1.0, 1 / 0.09)
    >>> problem = so.OCLFProblem(model="hopper", S=S, alpha=0.9, energy_switch=True)
    >>> table = so.tabulate(problem, so.level_set_samples([(2, 1.3), (3, 1.3), (4, 1.4)], S, levels=[0.5, 1.0], points=5), workers=1)
    >>> fit = so.train_cycle_policy(table, hidden=(6,), restarts=1, max_nfev=100)
    >>> plan = so.plan_rrt_star(fit.policy, (2.0, 1.3), (3.0, 1.3), np.random.default_rng(0), RRTSettings(max_nodes=60))
    >>> plan.planner, plan.nodes <= 60
    ('RRT* (steps)', True)
    """
    if objective not in OBJECTIVES:
        raise InputError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    return _grow(policy, start, goal, rng, settings or RRTSettings(), objective=objective)


def _grow(policy, start, goal, rng, st: RRTSettings, objective) -> RRTPlan:
    x0, xg = _point(start, "start"), _point(goal, "goal")
    F = step_map(policy.model)
    V_goal = QuadraticLyapunov(xg, st.S)
    n_max = st.max_nodes
    X = np.zeros((n_max, 2))
    parent = np.full(n_max, -1)
    cost = np.zeros(n_max)
    edges: list = [None]
    X[0], n = x0, 1
    (a, b), (c, d) = st.region
    lo, hi = np.array([a, c]), np.array([b, d])
    best, first, iters, rejected = None, None, 0, 0
    if V_goal(x0) < st.goal_V:
        raise InputError(f"start: already within V_goal < {st.goal_V} of the goal (nothing to plan)")
    while n < n_max and iters < 20 * n_max:
        iters += 1
        x_rand = lo + (hi - lo) * rng.random(2)
        d2 = np.sum((X[:n] - x_rand) ** 2, axis=1)
        i = int(np.argmin(d2))
        if objective is not None:
            near = np.flatnonzero(d2 <= st.radius ** 2)
            if near.size:
                i = int(near[np.argmin(cost[near])])
        x_near = X[i]
        phi = np.arctan2(x_rand[1] - x_near[1], x_rand[0] - x_near[0])
        x_fixed = x_near + np.array([st.axes[0] * np.cos(phi), st.axes[1] * np.sin(phi)])
        if not _inside(x_fixed, st.region):
            rejected += 1
            continue
        try:
            u = policy.controls(x_fixed, x_near)
        except ValueError:                      # no limit cycle through x_fixed
            rejected += 1
            continue
        r = F(x_near, u)
        if not r.ok or r.next_state["y"] <= st.min_height:
            rejected += 1
            continue
        x_new = r.next_vector
        X[n], parent[n] = x_new, i
        step = PathStep(tuple(x_near), tuple(x_fixed), tuple(float(v) for v in u), tuple(x_new),
                        float(r.outputs["energy"]), float(r.outputs["mcot"]))
        edges.append(step)
        cost[n] = cost[i] + (step.energy if objective == "energy" else 1.0)
        if V_goal(x_new) < st.goal_V:
            first = n + 1 if first is None else first
            if best is None or cost[n] < cost[best]:
                best = n
            if objective is None:
                n += 1
                break
        n += 1
    path = []
    j = best
    while j is not None and j > 0:
        path.append(edges[j])
        j = int(parent[j]) if parent[j] > 0 else None
    name = "RRT" if objective is None else f"RRT* ({objective})"
    return RRTPlan(tuple(x0), tuple(xg), name, best is not None, tuple(reversed(path)), n, iters, rejected, first,
                   X[:n].copy(), parent[:n].copy())


@dataclass(frozen=True)
class PlanTask:
    """One planning run (picklable): ``objective`` None for RRT, else RRT* with that cost."""

    policy: CyclePolicy
    start: tuple[float, float]
    goal: tuple[float, float]
    seed: int
    objective: str | None = None
    settings: RRTSettings = field(default_factory=RRTSettings)


def run_plan(task: PlanTask) -> RRTPlan:
    rng = np.random.default_rng(task.seed)
    if task.objective is None:
        return plan_rrt(task.policy, task.start, task.goal, rng, task.settings)
    return plan_rrt_star(task.policy, task.start, task.goal, rng, task.settings, task.objective)


def run_plans(tasks, executor=None) -> list[RRTPlan]:
    """Many runs (e.g. seeds x planners) in parallel on ``executor`` (serial when None)."""
    return (executor or SerialExecutor()).map(run_plan, list(tasks), desc=f"{len(tasks)} plans")


def plan_summaries(tasks) -> dict[str, np.ndarray]:
    """Run ``tasks`` in order; one row each: reached, steps, energy, nodes, first solution."""
    plans = [run_plan(t) for t in tasks]
    return {"reached": np.array([p.reached for p in plans]), "steps": np.array([p.steps for p in plans]),
            "energy": np.array([p.energy for p in plans]), "nodes": np.array([p.nodes for p in plans]),
            "first_solution": np.array([-1 if p.first_solution is None else p.first_solution for p in plans])}


def summarise_plans(tasks, directory, executor=None, resume: bool = False, chunk_size: int = 4) -> dict[str, np.ndarray]:
    """:func:`plan_summaries` of many tasks in chunks written to ``directory`` as they finish
    (``resume`` continues an interrupted run; :func:`~stepmap.optim.infra.store.run_chunked`)."""
    tasks = list(tasks)
    weights = {id(t.policy): t.policy for t in tasks}
    digest = job_key({"policies": [{n: w.nets[n].weights for n in w.nets} for w in weights.values()]})
    spec = {"what": "RRT plans", "policies": digest,
            "tasks": [[list(t.start), list(t.goal), t.seed, t.objective, t.settings.__dict__] for t in tasks]}
    return run_chunked(plan_summaries, tasks, directory, spec, executor=executor, chunk_size=chunk_size,
                       resume=resume, desc=f"{len(tasks)} plans")


__all__ = ["RRTSettings", "RRTPlan", "PathStep", "PlanTask", "plan_rrt", "plan_rrt_star", "run_plan", "run_plans",
           "plan_summaries", "summarise_plans", "OBJECTIVES"]
