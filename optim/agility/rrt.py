"""Feedback motion planning over regions of attraction with rapidly-exploring random trees (thesis
6.5.2.2, Algorithm 2), and an RRT* variant (beyond the thesis: its 8.2 asks for better planners).

Algorithm 2: the tree starts at x_init.  Each iteration draws x_rand uniformly in ``region`` (a
box of the section state), takes the nearest node x_near (Euclidean), and places a new fixed point
one ellipse axis away toward x_rand, x_fixed = x_near + axes * d with d the unit direction to
x_rand (on the hopper's apex section (xdot, y): x_near + (dxdot cos(phi), dy sin(phi)), phi the
direction's angle, (dxdot, dy) = (s1, s2) sqrt(c), so x_near lies on the level V_fixed = c of the
new cycle's ROA).  With ``fixed_points`` (a library of cycles, e.g. a continuation's walking
speeds) x_fixed is instead the library's fixed point nearest to that point in the axes' metric.
The policy over fixed points gives u = f(x_fixed, x_near) (:mod:`.cycle_policy`) and one exact step
gives the new node x_new = F(x_near, u).  A fixed point outside ``region`` or without a cycle, a
failed step (the model's failure rules: the hopper's next apex below l0) and a node already in the
tree are rejected.  The search stops when V_goal(x_new) < ``goal_V`` for the goal's fixed point
(6.6.4) and the path is read back from that node to the root.

RRT* here: the step from a node is fixed by the fixed point chosen, so no edge can be re-steered
onto an existing state and RRT*'s rewiring does not apply.  The variant keeps what carries over to
such systems (as in SST, Li, Littlefield and Bekris 2016): the parent is the node of lowest
cost-to-come (steps, or the sum of a step output such as the hopper's actuator work) within
``radius`` of x_rand, not the nearest, and the search continues after the first solution until
``max_nodes``, keeping the cheapest path found.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial

import numpy as np

from ..control.cycle_policy import CyclePolicy
from ..core.lyapunov import QuadraticLyapunov
from ..infra.parallel import SerialExecutor
from ..core.step_map import step_map
from ..infra.store import job_key, run_chunked
from ...errors import InputError
from ...result import Result
from ...status import Status

#: new nodes closer than this (in the axes' metric) to a node of the tree are duplicates
SAME_NODE = 1e-12


@dataclass(frozen=True)
class RRTSettings:
    """``region``: one (low, high) per section state, the box of random states and fixed points
    (the hopper's published planner: 0-6 m/s, 1-2 m); ``axes``: the ROA's semi-axes, one per state
    (the hopper's (s1, s2) sqrt(c) = (1, 0.3), 6.6); ``goal_V``: the goal region V_goal < goal_V;
    ``max_nodes``: N_P; ``radius``: RRT*'s neighbourhood (in the section's units)."""

    region: tuple
    axes: tuple
    goal_V: float = 0.1
    max_nodes: int = 1000
    radius: float = 0.5

    def __post_init__(self):
        region = tuple(tuple(float(v) for v in r) for r in self.region)
        if not region or any(len(r) != 2 or not r[0] < r[1] for r in region):
            raise InputError(f"region: one (low, high) with low < high per section state expected, got {self.region}")
        axes = tuple(float(a) for a in self.axes)
        if len(axes) != len(region) or min(axes) <= 0:
            raise InputError(f"axes must be {len(region)} positive semi-axes (one per state of the region), "
                             f"got {self.axes}")
        if not self.goal_V > 0 or self.max_nodes < 2 or not self.radius > 0:
            raise InputError(f"goal_V, radius must be > 0 and max_nodes >= 2, got {self.goal_V}, {self.radius}, "
                             f"{self.max_nodes}")
        object.__setattr__(self, "region", region)
        object.__setattr__(self, "axes", axes)

    @property
    def S(self) -> np.ndarray:
        return np.diag(1.0 / np.square(self.axes))


@dataclass(frozen=True)
class PathStep:
    """One exact step of a plan: from ``state`` with the policy's controls for ``fixed_point``."""

    state: tuple[float, ...]
    fixed_point: tuple[float, ...]
    controls: tuple[float, ...]
    next_state: tuple[float, ...]
    outputs: dict[str, float] = field(repr=False)    # the step's outputs (the hopper's energy, MCOT, ...)


@dataclass(frozen=True)
class RRTPlan(Result):
    """A plan: ``path`` from the start to the first (RRT) or cheapest (RRT*) node with
    V_goal < goal_V; ``nodes``: tree size; ``first_solution``: nodes when the first was found."""

    start: tuple[float, ...]
    goal: tuple[float, ...]
    planner: str
    path: tuple[PathStep, ...]
    nodes: int
    iterations: int
    rejected: int
    first_solution: int | None
    tree: np.ndarray = field(repr=False)        # (nodes, nx) states
    parents: np.ndarray = field(repr=False)     # (nodes,) parent index (-1 at the root)

    json_omit = ("tree", "parents")
    json_extra = ("reached", "steps")

    @property
    def reached(self) -> bool:
        """True when the plan reaches the goal (``status`` is ``SOLVED``; ``MAX_ITERATIONS``: the
        node budget ran out)."""
        return self.ok

    @property
    def steps(self) -> int:
        return len(self.path)

    def total(self, output: str) -> float:
        """The output ``output`` summed over the path's steps (the hopper's ``"energy"``: actuator work)."""
        return float(sum(s.outputs[output] for s in self.path))

    @property
    def states(self) -> np.ndarray:
        return np.array([self.start] + [s.next_state for s in self.path])

    @property
    def controls(self) -> np.ndarray:
        """(steps, nu); (0, 0) for an empty path."""
        return np.array([s.controls for s in self.path]) if self.path else np.zeros((0, 0))


def _point(x, what: str, names) -> np.ndarray:
    v = np.asarray(x, dtype=float).ravel()
    if v.shape != (len(names),) or not np.all(np.isfinite(v)):
        raise InputError(f"{what}: a finite section state ({', '.join(names)}) expected, got {x}")
    return v


def _inside(x, lo, hi) -> bool:
    return bool(np.all(lo <= x) and np.all(x <= hi))


def plan_rrt(policy: CyclePolicy, start, goal, rng: np.random.Generator, settings: RRTSettings,
             fixed_points=None) -> RRTPlan:
    """Feedback motion planning over regions of attraction by RRT (6.5.2.2, Algorithm 2).

    The tree grows from ``start`` (module doc) until a node's V_goal < ``settings.goal_V``; the
    path to that first node is returned.

    Parameters
    ----------
    policy : CyclePolicy
        The policy over fixed points, u = f(x_fixed, x) (:func:`train_cycle_policy`); its model
        is stepped exactly, with its family's parameters.
    start : array_like, shape (nx,)
        The start section state (the hopper's apex speed in m/s and height in m).
    goal : array_like, shape (nx,)
        The goal's fixed point; reached when V_goal(x) < ``goal_V``, V_goal the ROA ellipse of
        ``settings.axes`` around it.
    rng : numpy.random.Generator
        Draws the random states (seed it for a repeatable plan).
    settings : RRTSettings
        Region, ROA axes, goal level and node budget.
    fixed_points : array_like, shape (m, nx), optional
        A library of fixed points (e.g. :attr:`CycleLibrary.cycles`' or a continuation's) to
        choose each new fixed point from; None: any point of the region (through the policy's
        family of cycles, as for the hopper).

    Returns
    -------
    RRTPlan
        ``reached`` says whether a goal-reaching node was found within ``max_nodes`` nodes (and
        20 ``max_nodes`` iterations); ``path`` holds its exact steps.

    Raises
    ------
    ValueError
        ``start``, ``goal`` or ``fixed_points`` not finite section states, a region of another
        dimension; ``start`` already within V_goal < ``goal_V``.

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
    >>> problem = so.OCLFProblem(model="hopper", S=S, alpha=0.9, control_switch=True)
    >>> table = so.tabulate(problem, so.level_set_samples([(2, 1.3), (3, 1.3), (4, 1.4)], S, levels=[0.5, 1.0], points=5), workers=1)
    >>> fit = so.train_cycle_policy(table, hidden=(6,), restarts=1, max_nfev=100)
    >>> settings = RRTSettings(region=((0, 6), (1, 2)), axes=(1.0, 0.3), max_nodes=60)   # 6.6's planner
    >>> plan = so.plan_rrt(fit.policy, (2.0, 1.3), (3.0, 1.3), np.random.default_rng(0), settings)
    >>> plan.status, plan.steps, plan.states.shape[1]
    (<Status.SOLVED: 'solved'>, 3, 2)
    """
    return _grow(policy, start, goal, rng, settings, None, fixed_points)


def plan_rrt_star(policy: CyclePolicy, start, goal, rng: np.random.Generator, settings: RRTSettings,
                  objective: str = "steps", fixed_points=None) -> RRTPlan:
    """The RRT* variant (module doc; beyond the thesis, whose 8.2 asks for better planners).

    The parent of a new node is the cheapest node within ``settings.radius`` of the random state,
    and the tree grows to ``settings.max_nodes``; the cheapest goal-reaching path is returned.

    Parameters
    ----------
    policy, start, goal, rng, settings, fixed_points
        As for :func:`plan_rrt`.
    objective : str
        The cost-to-come: ``"steps"``, or the name of a step output summed over the path (the
        hopper's ``"energy"``: actuator work in J).

    Returns
    -------
    RRTPlan
        ``first_solution`` is the tree size when the first goal-reaching node was found.

    Raises
    ------
    ValueError
        An ``objective`` that is neither ``"steps"`` nor an output of the model, and as
        :func:`plan_rrt`.

    See Also
    --------
    plan_rrt : the first path found.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> import numpy as np
    >>> from stepmap.optim.agility.rrt import RRTSettings
    >>> S = (1.0, 1 / 0.09)
    >>> problem = so.OCLFProblem(model="hopper", S=S, alpha=0.9, control_switch=True)
    >>> table = so.tabulate(problem, so.level_set_samples([(2, 1.3), (3, 1.3), (4, 1.4)], S, levels=[0.5, 1.0], points=5), workers=1)
    >>> fit = so.train_cycle_policy(table, hidden=(6,), restarts=1, max_nfev=100)
    >>> settings = RRTSettings(region=((0, 6), (1, 2)), axes=(1.0, 0.3), max_nodes=60)   # 6.6's planner
    >>> plan = so.plan_rrt_star(fit.policy, (2.0, 1.3), (3.0, 1.3), np.random.default_rng(0), settings)
    >>> plan.planner, plan.nodes <= 60
    ('RRT* (steps)', True)
    """
    names = ("steps",) + policy.model.output_names
    if objective not in names:
        raise InputError(f"objective must be one of {names}, got {objective!r}")
    return _grow(policy, start, goal, rng, settings, objective, fixed_points)


def _grow(policy, start, goal, rng, st: RRTSettings, objective, fixed_points) -> RRTPlan:
    m = policy.model
    x0, xg = _point(start, "start", m.state_names), _point(goal, "goal", m.state_names)
    if len(st.region) != m.nx:
        raise InputError(f"settings: a region of {len(st.region)} states for {m.name}'s {m.nx} {m.state_names}")
    library = None
    if fixed_points is not None:
        library = np.atleast_2d(np.asarray(fixed_points, dtype=float))
        if library.shape[1] != m.nx or not np.all(np.isfinite(library)) or len(library) == 0:
            raise InputError(f"fixed_points: finite section states {m.state_names} expected, got shape "
                             f"{library.shape}")
    F = step_map(policy.family.model)
    p = policy.parameters
    axes = np.asarray(st.axes)
    V_goal = QuadraticLyapunov(xg, st.S)
    n_max = st.max_nodes
    X = np.zeros((n_max, m.nx))
    parent = np.full(n_max, -1)
    cost = np.zeros(n_max)
    edges: list = [None]
    X[0], n = x0, 1
    lo, hi = np.array([r[0] for r in st.region]), np.array([r[1] for r in st.region])
    best, first, iters, rejected = None, None, 0, 0
    if V_goal(x0) < st.goal_V:
        raise InputError(f"start: already within V_goal < {st.goal_V} of the goal (nothing to plan)")
    while n < n_max and iters < 20 * n_max:
        iters += 1
        x_rand = lo + (hi - lo) * rng.random(m.nx)
        d2 = np.sum((X[:n] - x_rand) ** 2, axis=1)
        i = int(np.argmin(d2))
        if objective is not None:
            near = np.flatnonzero(d2 <= st.radius ** 2)
            if near.size:
                i = int(near[np.argmin(cost[near])])
        x_near = X[i]
        d = x_rand - x_near
        x_fixed = x_near + axes * d / np.linalg.norm(d)
        if library is not None:
            x_fixed = library[int(np.argmin(np.sum(((library - x_fixed) / axes) ** 2, axis=1)))]
        if not _inside(x_fixed, lo, hi):
            rejected += 1
            continue
        try:
            u = policy.controls(x_fixed, x_near)
        except ValueError:                      # no limit cycle through x_fixed
            rejected += 1
            continue
        r = F(x_near, u, p)
        if not r.ok or np.min(np.sum(((X[:n] - r.next_vector) / axes) ** 2, axis=1)) < SAME_NODE ** 2:
            rejected += 1
            continue
        x_new = r.next_vector
        X[n], parent[n] = x_new, i
        step = PathStep(tuple(x_near), tuple(x_fixed), tuple(float(v) for v in u), tuple(x_new), dict(r.outputs))
        edges.append(step)
        cost[n] = cost[i] + (1.0 if objective in (None, "steps") else step.outputs[objective])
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
    return RRTPlan(tuple(x0), tuple(xg), name, tuple(reversed(path)), n, iters, rejected, first, X[:n].copy(),
                   parent[:n].copy(), status=Status.SOLVED if best is not None else Status.MAX_ITERATIONS)


@dataclass(frozen=True)
class PlanTask:
    """One planning run (picklable): ``objective`` None for RRT, else RRT* with that cost;
    ``fixed_points`` a library of fixed points (None: any point of the region)."""

    policy: CyclePolicy
    start: tuple[float, ...]
    goal: tuple[float, ...]
    seed: int
    objective: str | None
    settings: RRTSettings
    fixed_points: tuple | None = None


def run_plan(task: PlanTask) -> RRTPlan:
    rng = np.random.default_rng(task.seed)
    if task.objective is None:
        return plan_rrt(task.policy, task.start, task.goal, rng, task.settings, task.fixed_points)
    return plan_rrt_star(task.policy, task.start, task.goal, rng, task.settings, task.objective, task.fixed_points)


def run_plans(tasks, executor=None) -> list[RRTPlan]:
    """Many runs (e.g. seeds x planners) in parallel on ``executor`` (serial when None)."""
    return (executor or SerialExecutor()).map(run_plan, list(tasks), desc=f"{len(tasks)} plans")


def plan_summaries(tasks, totals=()) -> dict[str, np.ndarray]:
    """Run ``tasks`` in order; one row each: reached, steps, nodes, first solution (-1 if none) and,
    for each output name of ``totals``, its sum over the path (``total_<name>``)."""
    plans = [run_plan(t) for t in tasks]
    out = {"reached": np.array([p.reached for p in plans]), "steps": np.array([p.steps for p in plans]),
           "nodes": np.array([p.nodes for p in plans]),
           "first_solution": np.array([-1 if p.first_solution is None else p.first_solution for p in plans])}
    out.update({f"total_{n}": np.array([p.total(n) for p in plans]) for n in totals})
    return out


def summarise_plans(tasks, directory, executor=None, resume: bool = False, chunk_size: int = 4,
                    totals=()) -> dict[str, np.ndarray]:
    """:func:`plan_summaries` of many tasks in chunks written to ``directory`` as they finish
    (``resume`` continues an interrupted run; :func:`~stepmap.optim.infra.store.run_chunked`)."""
    tasks = list(tasks)
    weights = {id(t.policy): t.policy for t in tasks}
    digest = job_key({"policies": [{n: w.nets[n].weights for n in w.nets} for w in weights.values()]})
    spec = {"what": "RRT plans", "policies": digest, "totals": list(totals),
            "tasks": [[list(t.start), list(t.goal), t.seed, t.objective, t.settings.__dict__,
                       None if t.fixed_points is None else np.asarray(t.fixed_points).tolist()] for t in tasks]}
    return run_chunked(partial(plan_summaries, totals=tuple(totals)), tasks, directory, spec, executor=executor,
                       chunk_size=chunk_size, resume=resume, desc=f"{len(tasks)} plans")


__all__ = ["RRTSettings", "RRTPlan", "PathStep", "PlanTask", "plan_rrt", "plan_rrt_star", "run_plan", "run_plans",
           "plan_summaries", "summarise_plans", "SAME_NODE"]
