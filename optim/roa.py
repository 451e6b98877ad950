"""Region-of-attraction estimates of OCLF-controlled limit cycles at the apex (thesis 5.4.3).

1. S_i = diag(1/s1^2, 1/s2^2) with s2 = y_i - l0: the level-1 ellipse touches the state
   constraint y = l0 (the leg, vertical at its rest length, would stub the ground below it)
   (:func:`ground_touching_axes`).
2. c_i: the largest c <= 1 such that the OCLF control (eq 5.3) exists at every sampled point of
   the level sets V = c' <= c.  Grid levels c' = 1/L, ..., 1 (n points each at equally spaced
   angles, 4.3.3) are solved first; then c is bisected between the last grid level below which
   every point is feasible and the first with an infeasible point.  "Exists" means the solve's
   status is "solved": IPOPT converged and the controls, re-simulated on the exact step map,
   satisfy the decrease condition and every bound.

Samples are solved in parallel through :func:`~stepmap.optim.parallel.executor`, in arcs of
neighbouring points warm-started one from the other; several cycles are estimated in lockstep so
that every bisection round fills the workers.  :func:`certify_by_sampling` checks an estimate on
random states inside it, re-simulating each solution in this process.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from .cycle_control import ControllerSpec, controller
from .parallel import Executor, SerialExecutor
from .stepmap import step_map


def ground_touching_axes(fixed_point, l0: float = 1.0, s1: float = 1.0) -> tuple[float, float]:
    """(s1, y_i - l0): the semi-axes whose level-1 ellipse touches y = l0 (5.4.3, Table II)."""
    y = float(fixed_point[1])
    if not np.isfinite(y) or y <= l0:
        raise ValueError(f"fixed_point: apex height {y} must be above the leg length l0 = {l0}")
    if not (np.isfinite(s1) and s1 > 0):
        raise ValueError(f"s1 must be positive, got {s1}")
    return float(s1), y - float(l0)


@dataclass(frozen=True)
class ROASettings:
    """``levels``: grid levels 1/L..c_max; ``points``: distinct points per level; ``tol``: final
    bracket width of the bisection on c; ``arc``: points per parallel task."""

    levels: int = 4
    points: int = 20
    tol: float = 0.02
    c_max: float = 1.0
    arc: int = 5

    def __post_init__(self):
        if self.levels < 1 or self.points < 1 or self.arc < 1:
            raise ValueError(f"levels, points and arc must be >= 1, got {self.levels}, {self.points}, {self.arc}")
        if not (0 < self.tol < self.c_max):
            raise ValueError(f"tol must be in (0, c_max), got {self.tol}")
        if not (0 < self.c_max <= 1.0):
            raise ValueError(f"c_max must be in (0, 1] (the thesis restricts c <= 1), got {self.c_max}")


@dataclass(frozen=True)
class StateSolves:
    """OCLF solves of a set of start states: status per state, controls, exact-map V_next, MCOT."""

    states: np.ndarray
    status: tuple[str, ...]
    controls: np.ndarray
    V_next: np.ndarray
    mcot: np.ndarray

    @property
    def solved(self) -> np.ndarray:
        return np.array([s == "solved" for s in self.status], dtype=bool)


@dataclass(frozen=True)
class LevelCheck:
    """The samples of one level set V = c and their solves (``complete``: every sample was
    solved; a level is left incomplete once one of its samples is known infeasible)."""

    c: float
    solves: StateSolves = field(repr=False)
    complete: bool = True

    @property
    def feasible(self) -> bool:
        return self.complete and bool(self.solves.solved.all())


@dataclass(frozen=True)
class ROAEstimate:
    """c: the estimated ROA is V_i(x) <= c.  ``bracket``: (c, first level with an infeasible
    sample), the second None when every level up to c_max was feasible."""

    spec: ControllerSpec
    c: float
    bracket: tuple[float, float | None]
    levels: tuple[LevelCheck, ...] = field(repr=False)
    settings: ROASettings = field(repr=False, default_factory=ROASettings)

    def V(self, x) -> np.ndarray | float:
        return self.spec.lyapunov(x)

    def contains(self, x) -> np.ndarray | bool:
        v = self.V(x)
        return v <= self.c if np.ndim(v) else bool(v <= self.c)

    @property
    def n_solves(self) -> int:
        return sum(len(lv.solves.status) for lv in self.levels)

    @property
    def infeasible_states(self) -> np.ndarray:
        """The samples without an OCLF control (on the levels above c)."""
        bad = [lv.solves.states[~lv.solves.solved] for lv in self.levels]
        return np.vstack(bad) if bad else np.zeros((0, len(self.spec.fixed_point)))

    def as_json(self) -> dict:
        return {"spec": self.spec.as_json(), "c": self.c, "bracket": list(self.bracket), "n_solves": self.n_solves,
                "levels": [{"c": lv.c, "points": len(lv.solves.status), "solved": int(lv.solves.solved.sum())}
                           for lv in self.levels]}


# -- parallel solves ---------------------------------------------------------------------------
@dataclass(frozen=True)
class _Arc:
    spec: ControllerSpec
    states: np.ndarray


def _solve_arc(arc: _Arc) -> StateSolves:
    """Worker: solve neighbouring states in order, each warm-started from the last solved."""
    ctl = controller(arc.spec)
    status, U, Vn, mc, warm = [], [], [], [], None
    for x in arc.states:
        sol = ctl.solve(x, warm=warm)
        status.append(sol.status)
        U.append(sol.control_vector)
        Vn.append(sol.V_next)
        mc.append(sol.mcot)
        warm = sol if sol.ok else warm
    return StateSolves(np.asarray(arc.states, dtype=float), tuple(status), np.array(U), np.array(Vn), np.array(mc))


def _join(parts: Sequence[StateSolves]) -> StateSolves:
    return StateSolves(np.vstack([p.states for p in parts]), tuple(s for p in parts for s in p.status),
                       np.vstack([p.controls for p in parts]), np.concatenate([p.V_next for p in parts]),
                       np.concatenate([p.mcot for p in parts]))


def solve_states(jobs: Sequence[tuple[ControllerSpec, np.ndarray]], executor: Executor | None = None,
                 arc: int = 5, desc: str = "OCLF solves") -> list[StateSolves]:
    """Solve every (spec, states) job in parallel, in arcs of ``arc`` consecutive states."""
    tasks, owner = [], []
    for j, (spec, X) in enumerate(jobs):
        X = np.atleast_2d(np.asarray(X, dtype=float))
        for s in range(0, len(X), arc):
            tasks.append(_Arc(spec, X[s:s + arc]))
            owner.append(j)
    results = (executor or SerialExecutor()).map(_solve_arc, tasks, desc=desc) if tasks else []
    out = []
    for j, (_, X) in enumerate(jobs):
        parts = [r for r, o in zip(results, owner) if o == j]
        out.append(_join(parts) if parts else StateSolves(np.zeros((0, np.shape(X)[-1])), (), np.zeros((0, 0)),
                                                          np.zeros(0), np.zeros(0)))
    return out


def level_points(spec: ControllerSpec, c: float, n: int) -> np.ndarray:
    """n distinct points on V = c at equally spaced angles."""
    return spec.lyapunov.level_set(c, n + 1)[:-1]


# -- the estimate ------------------------------------------------------------------------------
@dataclass
class _Search:
    spec: ControllerSpec
    checks: dict = field(default_factory=dict)
    suspects: set = field(default_factory=set)     # angle indices infeasible at some level
    lo: float = 0.0
    hi: float | None = None


def estimate_roas(specs: Sequence[ControllerSpec], executor: Executor | None = None,
                  settings: ROASettings | None = None) -> list[ROAEstimate]:
    """The ROA estimate of every spec (5.4.3), all bisections in lockstep."""
    st = settings or ROASettings()
    searches = [_Search(s) for s in specs]
    grid = [st.c_max * (j + 1) / st.levels for j in range(st.levels)]
    _check([(s, grid[-1]) for s in searches], st, executor, "ROA level c_max")
    _check([(s, c) for s in searches for c in grid[:-1]], st, executor, "ROA grid levels")
    for s in searches:
        for c in grid:
            if not s.checks[c].feasible:
                s.hi = c
                break
            s.lo = c
    while True:
        todo = [(s, 0.5 * (s.lo + s.hi)) for s in searches if s.hi is not None and s.hi - s.lo > st.tol]
        if not todo:
            break
        _check(todo, st, executor, "ROA bisection")
        for s, c in todo:
            if s.checks[c].feasible:
                s.lo = c
            else:
                s.hi = c
    return [ROAEstimate(s.spec, s.lo, (s.lo, s.hi), tuple(s.checks[c] for c in sorted(s.checks)), st)
            for s in searches]


def _check(todo, st: ROASettings, executor, desc) -> None:
    """Solve the levels ``todo`` [(search, c)]: first the angles already found infeasible at
    another level (one failure decides a level), then the rest of the undecided levels."""
    points = [level_points(s.spec, c, st.points) for s, c in todo]
    first = [np.array(sorted(s.suspects), dtype=int) for s, _ in todo]
    done = solve_states([(s.spec, P[i]) for (s, _), P, i in zip(todo, points, first)], executor, st.arc,
                        desc + " (suspects)") if any(i.size for i in first) else [None] * len(todo)
    rest, jobs = [], []
    for (s, c), P, i, d in zip(todo, points, first, done):
        if d is not None and not d.solved.all():
            continue
        r = np.setdiff1d(np.arange(len(P)), i)
        rest.append((s, c, r))
        jobs.append((s.spec, P[r]))
    more = dict(((id(s), c), res) for (s, c, _), res in zip(rest, solve_states(jobs, executor, st.arc, desc)))
    for (s, c), P, i, d in zip(todo, points, first, done):
        parts = [p for p in (d, more.get((id(s), c))) if p is not None and len(p.status)]
        solves = _join(parts)
        order = np.r_[i, np.setdiff1d(np.arange(len(P)), i)][:len(solves.status)]
        s.suspects.update(int(k) for k in order[~solves.solved])
        s.checks[c] = LevelCheck(c, solves, complete=len(solves.status) == len(P))


def estimate_roa(spec: ControllerSpec, executor: Executor | None = None,
                 settings: ROASettings | None = None) -> ROAEstimate:
    return estimate_roas([spec], executor, settings)[0]


# -- certification by sampling -----------------------------------------------------------------
@dataclass(frozen=True)
class Certificate:
    """Random states inside V <= c: ``solved`` (an OCLF control was found) and ``holds`` (its
    one-step decrease V(F(x, u)) <= (1 - alpha) V(x) re-simulated here on the exact map)."""

    c: float
    solves: StateSolves = field(repr=False)
    V: np.ndarray = field(repr=False)
    V_next: np.ndarray = field(repr=False)
    holds: np.ndarray = field(repr=False)

    @property
    def certified(self) -> bool:
        return bool(self.holds.all())

    @property
    def share(self) -> float:
        return float(self.holds.mean()) if self.holds.size else float("nan")


def certify_by_sampling(spec: ControllerSpec, c: float, n: int, rng: np.random.Generator,
                        executor: Executor | None = None, tol: float = 1e-9) -> Certificate:
    """Solve ``n`` uniform random states inside V <= c and re-simulate every solution."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    lyap = spec.lyapunov
    X = lyap.sample_inside(n, rng, c=c)
    order = np.argsort(np.arctan2(*(X - lyap.x_star).T[::-1]))      # neighbours in one arc
    X = X[order]
    sol = solve_states([(spec, X)], executor)[0]
    F = step_map(spec.model)
    V = lyap(X)
    Vn = np.full(n, np.nan)
    for i in np.flatnonzero(sol.solved):
        r = F(X[i], sol.controls[i])
        Vn[i] = lyap(r.next_vector) if r.ok else np.nan
    holds = sol.solved & (Vn <= (1 - spec.alpha) * V + tol)
    return Certificate(float(c), sol, V, Vn, holds)


__all__ = ["ground_touching_axes", "ROASettings", "ROAEstimate", "LevelCheck", "StateSolves", "solve_states",
           "level_points", "estimate_roa", "estimate_roas", "Certificate", "certify_by_sampling"]
