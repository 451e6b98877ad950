"""Region-of-attraction estimates of OCLF-controlled limit cycles at the section (thesis 5.4.3).

The Lyapunov weight S_i of each cycle is the problem's (the hopper's of 5.4.3 is the ellipse that
touches the state constraint y = l0, chosen by its report).  c_i: the largest c <= 1 such that the
OCLF control (eq 5.3) exists at every sampled point of the level sets V = c' <= c.  Grid levels
c' = 1/L, ..., 1 (n points each, at equally spaced angles on a 2-D section, 4.3.3; see
:meth:`~stepmap.optim.core.lyapunov.QuadraticLyapunov.level_set`) are solved first; then c is
bisected between the last grid level below which every point is feasible and the first with an
infeasible point.  "Exists" means the solve's status is ``Status.SOLVED``: IPOPT converged and the
controls, re-simulated on the exact step map, satisfy the decrease condition and every bound.

Samples are solved in parallel by :func:`~stepmap.optim.control.tabulation.tabulate` (chunks of
neighbouring points, each warm-started from the nearest solved one) through the executor; several
cycles are estimated in lockstep so that every bisection round fills the workers.  :func:`certify_by_sampling` checks an estimate on
random states inside it, re-simulating each solution in this process.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..core.lyapunov import QuadraticLyapunov
from ..infra.parallel import Executor, SerialExecutor
from ..core.step_map import step_map
from ..control.oclf import OCLFProblem
from ..control.tabulation import Samples, tabulate
from ...errors import InputError
from ...status import Status


@dataclass(frozen=True)
class ROAProblem:
    """One cycle's OCLF problem: its fixed point x_i, the OCLF settings (S_i, alpha, bounds,
    control switch) as a picklable :class:`~stepmap.optim.control.oclf.problem.OCLFProblem`, and
    the cycle's controls u_i when known (None: the OCLF's default, the model's declared free
    controls solved at x_i)."""

    fixed_point: tuple[float, ...]
    spec: OCLFProblem
    controls: tuple[float, ...] | None = None

    def __post_init__(self):
        object.__setattr__(self, "fixed_point", tuple(float(v) for v in self.fixed_point))
        if self.controls is not None:
            object.__setattr__(self, "controls", tuple(float(v) for v in self.controls))

    @property
    def lyapunov(self) -> QuadraticLyapunov:
        return QuadraticLyapunov(np.array(self.fixed_point), self.spec.S_matrix)

    @property
    def alpha(self) -> float:
        return self.spec.alpha

    def as_json(self) -> dict:
        return {"fixed_point": list(self.fixed_point), "spec": self.spec.as_json(),
                "controls": None if self.controls is None else list(self.controls)}


@dataclass(frozen=True)
class ROASettings:
    """``levels``: grid levels 1/L..c_max; ``points``: distinct points per level; ``tol``: final
    bracket width of the bisection on c; ``chunk``: samples per parallel task."""

    levels: int = 4
    points: int = 20
    tol: float = 0.02
    c_max: float = 1.0
    chunk: int = 5

    def __post_init__(self):
        if self.levels < 1 or self.points < 1 or self.chunk < 1:
            raise InputError(f"levels, points and chunk must be >= 1, got {self.levels}, {self.points}, {self.chunk}")
        if not (0 < self.tol < self.c_max):
            raise InputError(f"tol must be in (0, c_max), got {self.tol}")
        if not (0 < self.c_max <= 1.0):
            raise InputError(f"c_max must be in (0, 1] (the thesis restricts c <= 1), got {self.c_max}")


@dataclass(frozen=True)
class StateSolves:
    """OCLF solves of a set of start states: status per state, controls, exact-map V_next and the
    cost output (the hopper's MCOT)."""

    states: np.ndarray
    status: tuple[Status, ...]
    controls: np.ndarray
    V_next: np.ndarray
    cost: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "status", tuple(Status(s) for s in self.status))

    @property
    def ok(self) -> np.ndarray:
        """Per state: its OCLF solve ended ``SOLVED`` (re-checked on the exact map)."""
        return np.array([s.ok for s in self.status], dtype=bool)

    @classmethod
    def empty(cls, nx: int, nu: int) -> "StateSolves":
        return cls(np.zeros((0, nx)), (), np.zeros((0, nu)), np.zeros(0), np.zeros(0))


@dataclass(frozen=True)
class LevelCheck:
    """The samples of one level set V = c and their solves (``complete``: every sample was
    solved; a level is left incomplete once one of its samples is known infeasible)."""

    c: float
    solves: StateSolves = field(repr=False)
    complete: bool = True

    @property
    def feasible(self) -> bool:
        return self.complete and bool(self.solves.ok.all())


@dataclass(frozen=True)
class ROAEstimate:
    """c: the estimated ROA is V_i(x) <= c.  ``bracket``: (c, first level with an infeasible
    sample), the second None when every level up to c_max was feasible."""

    problem: ROAProblem
    c: float
    bracket: tuple[float, float | None]
    levels: tuple[LevelCheck, ...] = field(repr=False)
    settings: ROASettings = field(repr=False, default_factory=ROASettings)

    def V(self, x) -> np.ndarray | float:
        return self.problem.lyapunov(x)

    def contains(self, x) -> np.ndarray | bool:
        v = self.V(x)
        return v <= self.c if np.ndim(v) else bool(v <= self.c)

    @property
    def n_solves(self) -> int:
        return sum(len(lv.solves.status) for lv in self.levels)

    @property
    def infeasible_states(self) -> np.ndarray:
        """The samples without an OCLF control (on the levels above c)."""
        bad = [lv.solves.states[~lv.solves.ok] for lv in self.levels]
        return np.vstack(bad) if bad else np.zeros((0, len(self.problem.fixed_point)))

    def as_json(self) -> dict:
        return {"problem": self.problem.as_json(), "c": self.c, "bracket": list(self.bracket), "n_solves": self.n_solves,
                "levels": [{"c": lv.c, "points": len(lv.solves.status), "solved": int(lv.solves.ok.sum())}
                           for lv in self.levels]}


# -- parallel solves ---------------------------------------------------------------------------
def _join(parts: Sequence[StateSolves]) -> StateSolves:
    return StateSolves(np.vstack([p.states for p in parts]), tuple(s for p in parts for s in p.status),
                       np.vstack([p.controls for p in parts]), np.concatenate([p.V_next for p in parts]),
                       np.concatenate([p.cost for p in parts]))


def _in_domain(model, X: np.ndarray) -> np.ndarray:
    """Per row of X: finite and inside the model's declared section bounds."""
    lo = np.array([q.lower for q in model.section])
    hi = np.array([q.upper for q in model.section])
    return np.all(np.isfinite(X) & (X >= lo) & (X <= hi), axis=1)


def solve_states(jobs: Sequence[tuple[ROAProblem, np.ndarray]], executor: Executor | None = None,
                 chunk: int = 5) -> list[StateSolves]:
    """Solve the OCLF problem at every state of every (problem, states) job: one tabulation per
    distinct OCLFProblem (its chunks in parallel on ``executor``), every job's rows in its order.
    A state outside the model's section bounds (a level set reaching past them) has no step: its
    row is ``STEP_FAILED`` with NaN controls, unsolved."""
    ex = executor or SerialExecutor()
    out: list = [None] * len(jobs)
    by_spec: dict = {}
    for j, (prob, X) in enumerate(jobs):
        by_spec.setdefault(prob.spec, []).append(j)
    for spec, idx in by_spec.items():
        fixed, controls, states, job, index = [], [], [], [], []
        m = spec.load()
        inside = {j: _in_domain(m, np.atleast_2d(np.asarray(jobs[j][1], dtype=float)).reshape(-1, m.nx)) for j in idx}
        for j in idx:
            X = np.atleast_2d(np.asarray(jobs[j][1], dtype=float))
            u = jobs[j][0].controls
            for k in np.flatnonzero(inside[j]):
                fixed.append(jobs[j][0].fixed_point)
                controls.append(np.full(m.nu, np.nan) if u is None else u)
                states.append(X[k])
                job.append(j)
                index.append(k)
        given = [jobs[j][0].controls is not None for j in idx]
        if any(given) and not all(given):
            raise InputError("solve_states: give every job's cycle controls or none (same OCLFProblem)")
        tab = None
        if states:
            samples = Samples(np.array(fixed), np.array(states), np.array(job), np.array(index), np.zeros(len(job)),
                              {"kind": "ROA samples"}, np.array(controls) if all(given) else None)
            tab = tabulate(spec, samples, executor=ex, chunk_size=chunk)
        for j in idx:
            X = np.atleast_2d(np.asarray(jobs[j][1], dtype=float)).reshape(-1, m.nx)
            n = len(X)
            status = [Status.STEP_FAILED.value] * n
            U, V_next, cost = np.full((n, m.nu), np.nan), np.full(n, np.nan), np.full(n, np.nan)
            if tab is not None:
                r = np.flatnonzero(tab["level"] == j)
                k = np.asarray(tab["index"][r], dtype=int)
                for kk, s in zip(k, tab["status"][r]):
                    status[kk] = str(s)
                U[k], V_next[k], cost[k] = tab.controls[r], tab["V_next"][r], tab[spec.cost][r]
            out[j] = StateSolves(X, tuple(status), U, V_next, cost)
    return out


def level_points(problem: ROAProblem, c: float, n: int) -> np.ndarray:
    """n distinct points on V = c at equally spaced angles."""
    return problem.lyapunov.level_set(c, n + 1)[:-1]


# -- the estimate ------------------------------------------------------------------------------
@dataclass
class _Search:
    problem: ROAProblem
    checks: dict = field(default_factory=dict)
    suspects: set = field(default_factory=set)     # angle indices infeasible at some level
    lo: float = 0.0
    hi: float | None = None


def estimate_roas(problems: Sequence[ROAProblem], executor: Executor | None = None,
                  settings: ROASettings | None = None) -> list[ROAEstimate]:
    """The ROA estimate of every problem (5.4.3): the largest c <= c_max such that every sampled
    state on the level sets V <= c has an OCLF control; all bisections run in lockstep, so each
    round's solves go to the executor together.

    Parameters
    ----------
    problems : sequence of ROAProblem
        One OCLF problem per fixed point.
    executor : Executor, optional
        Where the solves run (:func:`executor`); in-process if None.
    settings : ROASettings, optional
        Grid levels, points per level, bisection tolerance, c_max and chunk size.

    Returns
    -------
    list of ROAEstimate
        One per problem, in order: c, the levels checked and their solves.

    See Also
    --------
    CycleLibrary.estimate_roas : the same for a library's cycles.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> from stepmap.optim.agility.roa import ROAProblem, ROASettings
    >>> problem = ROAProblem((5.0, 1.3), so.OCLFProblem(model="hopper", S=(1.0, 11.1)))
    >>> (roa,) = so.estimate_roas([problem], settings=ROASettings(levels=1, points=4))
    >>> 0 < roa.c <= 1
    True
    """
    st = settings or ROASettings()
    searches = [_Search(p) for p in problems]
    grid = [st.c_max * (j + 1) / st.levels for j in range(st.levels)]
    _check([(s, grid[-1]) for s in searches], st, executor)
    _check([(s, c) for s in searches for c in grid[:-1]], st, executor)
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
        _check(todo, st, executor)
        for s, c in todo:
            if s.checks[c].feasible:
                s.lo = c
            else:
                s.hi = c
    return [ROAEstimate(s.problem, s.lo, (s.lo, s.hi), tuple(s.checks[c] for c in sorted(s.checks)), st)
            for s in searches]


def _check(todo, st: ROASettings, executor) -> None:
    """Solve the levels ``todo`` [(search, c)]: first the angles already found infeasible at
    another level (one failure decides a level), then the rest of the undecided levels."""
    points = [level_points(s.problem, c, st.points) for s, c in todo]
    first = [np.array(sorted(s.suspects), dtype=int) for s, _ in todo]
    done = solve_states([(s.problem, P[i]) for (s, _), P, i in zip(todo, points, first)], executor, st.chunk) \
        if any(i.size for i in first) else [None] * len(todo)
    rest, jobs = [], []
    for (s, c), P, i, d in zip(todo, points, first, done):
        if d is not None and not d.ok.all():
            continue
        r = np.setdiff1d(np.arange(len(P)), i)
        rest.append((s, c, r))
        jobs.append((s.problem, P[r]))
    more = dict(((id(s), c), res) for (s, c, _), res in zip(rest, solve_states(jobs, executor, st.chunk)))
    for (s, c), P, i, d in zip(todo, points, first, done):
        parts = [p for p in (d, more.get((id(s), c))) if p is not None and len(p.status)]
        solves = _join(parts)
        order = np.r_[i, np.setdiff1d(np.arange(len(P)), i)][:len(solves.status)]
        s.suspects.update(int(k) for k in order[~solves.ok])
        s.checks[c] = LevelCheck(c, solves, complete=len(solves.status) == len(P))


def estimate_roa(problem: ROAProblem, executor: Executor | None = None,
                 settings: ROASettings | None = None) -> ROAEstimate:
    return estimate_roas([problem], executor, settings)[0]


# -- certification by sampling -----------------------------------------------------------------
@dataclass(frozen=True)
class Certificate:
    """Random states inside V <= c: ``solves.ok`` (an OCLF control was found) and ``holds`` (its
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


def certify_by_sampling(problem: ROAProblem, c: float, n: int, rng: np.random.Generator,
                        executor: Executor | None = None, tol: float = 1e-9) -> Certificate:
    """Solve ``n`` uniform random states inside V <= c and re-simulate every solution."""
    if n < 1:
        raise InputError(f"n must be >= 1, got {n}")
    lyap = problem.lyapunov
    X = lyap.sample_inside(n, rng, c=c)
    d = X - lyap.x_star
    # neighbours next to each other (warm starts): by angle on a 2-D section, else lexicographically
    order = np.argsort(np.arctan2(d[:, 1], d[:, 0])) if d.shape[1] == 2 else np.lexsort(d.T[::-1])
    X = X[order]
    sol = solve_states([(problem, X)], executor)[0]
    F = step_map(problem.spec.model, **dict(problem.spec.options))
    p = problem.spec.parameter_vector()
    V = lyap(X)
    Vn = np.full(n, np.nan)
    for i in np.flatnonzero(sol.ok):
        r = F(X[i], sol.controls[i], p)
        Vn[i] = lyap(r.next_vector) if r.ok else np.nan
    holds = sol.ok & (Vn <= (1 - problem.alpha) * V + tol)
    return Certificate(float(c), sol, V, Vn, holds)


__all__ = ["ROAProblem", "ROASettings", "ROAEstimate", "LevelCheck", "StateSolves", "solve_states",
           "level_points", "estimate_roa", "estimate_roas", "Certificate", "certify_by_sampling"]
