"""The converged stepping-stone planner of eq 7.3 (thesis 7.3.4, 7.4.3) for any model that declares
a planning interface.

At a section (state z_0, position x_0) the planner solves the NLP of eq 7.3
(:class:`~stepmap.optim.planning.nlp.PlanNLP`) over a distance d, with the step count N in an
outer loop (every N that the step-length bounds allow) and the controls, section states (multiple
shooting) and hence the footholds in the inner NLP, by IPOPT from several starts.  The foothold
of a step moves monotonically with the declared placement control (the hopper's touchdown angle
theta, a walker's swing angle at foot-strike): a start moves each foot onto a stone with it
(:meth:`Planner.placement_onto_stone`).  The bounds come from the model's declaration
(:class:`PlannerSettings` may narrow them);
:class:`~stepmap.optim.planning.realtime.RealTimePlanner` solves the same NLPs online.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Iterable, Iterator, Mapping, Sequence

import numpy as np
from scipy.optimize import brentq

from ...errors import InputError
from ...result import Result
from ...status import Status
from ..core.ipopt import check_ipopt_options
from . import clock
from .nlp import PlanBounds, PlanNLP
from .planning_model import PlanningModel
from .problem import PlanningProblem
from .terrain import TerrainCost, distance_to


@dataclass(frozen=True)
class PlannerSettings:
    """Settings of the planners; the bounds of eq 7.3 are the model's declared ones
    (``ModelBuilder.planning``) unless narrowed here.

    Parameters
    ----------
    horizon : float
        The distance planned from each section (or less, to the goal), > 0.
    max_steps : int
        The most steps a plan has.
    outer : str
        The loop over N tries every N ("all"), or, once there is a previous plan, N near its N
        ("local", :meth:`Planner._local_search`).
    clearance : float
        An inner solution whose first foothold is closer than ``clearance`` times the terrain
        cost's margin to a stone's edge, or with any foothold off the stones (a poor local
        minimum of the terrain cost), is rejected and the next start tried; in [0, 1].
    goal_tolerance : float or None
        A run ends at a section this close to the goal (a last step shorter than the shortest
        step is allowed to get there); None: half the shortest step.
    terminal_tolerance : float or None
        How far the plan's end may be from x_0 + d; None: 0 when N steps cover every distance
        beyond one step (N L_max >= (N + 1) L_min), else half the widest distance that no N
        covers, at least half the shortest step (a walker whose steps are 0.68-0.84 cannot end
        a plan anywhere).
    progress_range, controls, states, constraints : optional
        Narrower bounds than the declared ones: (lo, hi) of the progress per step; name -> (lo,
        hi) of planned controls (clipped into the model's declared bounds), of section states, of
        constrained outputs.
    solver : str
        "ipopt" (the real-time SQP is :class:`~stepmap.optim.planning.realtime.RealTimePlanner`).
    tol, max_iter : float, int
        IPOPT's tolerance and iteration limit.
    ipopt : dict
        Extra IPOPT options (names without ``ipopt.``); one IPOPT refuses is an InputError here
        (:func:`~stepmap.optim.core.ipopt.check_ipopt_options`).

    See Also
    --------
    Planner : the planner these settings configure.
    stepmap.optim.planning.realtime.RealTimePlanner : the real-time planner over a Planner.

    Examples
    --------
    >>> from stepmap.optim import PlannerSettings, PlanningProblem
    >>> settings = PlannerSettings(horizon=2.0, progress_range=(0.7, 0.8))
    >>> settings.bounds(PlanningProblem.of("kuo_walker")).progress_range
    (0.7, 0.8)
    """

    horizon: float = 4.0
    max_steps: int = 30
    outer: str = "local"
    clearance: float = 0.5
    goal_tolerance: float | None = None
    terminal_tolerance: float | None = None
    progress_range: tuple[float, float] | None = None
    controls: Mapping[str, tuple[float, float]] | None = None
    states: Mapping[str, tuple[float, float]] | None = None
    constraints: Mapping[str, tuple[float, float]] | None = None
    solver: str = "ipopt"
    tol: float = 1e-8
    max_iter: int = 200
    ipopt: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.progress_range is not None:
            _interval("progress_range", self.progress_range)
            if self.progress_range[0] <= 0:
                raise InputError(f"PlannerSettings.progress_range lower bound must be > 0, got {self.progress_range}")
        for name in ("goal_tolerance", "terminal_tolerance"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v >= 0):
                raise InputError(f"PlannerSettings.{name} must be >= 0 (or None), got {v}")
        if not 0 <= self.clearance <= 1:
            raise InputError(f"PlannerSettings.clearance must be in [0, 1], got {self.clearance}")
        if not (np.isfinite(self.horizon) and self.horizon > 0):
            raise InputError(f"PlannerSettings.horizon must be > 0, got {self.horizon}")
        if self.outer not in ("all", "local"):
            raise InputError(f"PlannerSettings.outer must be 'all' or 'local', got {self.outer!r}")
        if self.solver != "ipopt":
            raise InputError(f"PlannerSettings.solver must be 'ipopt' (the real-time SQP is RealTimePlanner), "
                             f"got {self.solver!r}")
        if self.max_steps < 1:
            raise InputError(f"PlannerSettings.max_steps must be >= 1, got {self.max_steps}")
        check_ipopt_options(self.ipopt, "PlannerSettings.ipopt")    # as OCLFProblem.ipopt: refused here, not by a solve

    def bounds(self, problem: PlanningProblem) -> PlanBounds:
        """The bounds of eq 7.3 for ``problem``: its declared ones, narrowed by these settings
        (planned controls clipped into the model's declared control bounds).

        Raises
        ------
        InputError
            A name that is not a planned control, section state or constrained output, or a range
            outside the model's bounds.
        """
        i, m = problem.interface, problem.model
        declared = {q.name: (q.lower, q.upper) for q in m.controls}
        controls = {**i.controls, **_named("controls", self.controls, problem.control_names)}
        for n, (lo, hi) in controls.items():
            clipped = (max(lo, declared[n][0]), min(hi, declared[n][1]))
            if clipped[0] > clipped[1]:
                raise InputError(f"PlannerSettings.controls {n} {(lo, hi)} lies outside the bounds {declared[n]} "
                                 f"that model {m.name!r} declares")
            controls[n] = clipped
        states = {**i.states, **_named("states", self.states, problem.state_names)}
        constraints = {**i.constraints, **_named("constraints", self.constraints, problem.constraint_names)}
        L = tuple(float(v) for v in (self.progress_range or i.progress_range))
        terminal = self.terminal_tolerance if self.terminal_tolerance is not None else _terminal(L)
        arrays = (lambda d, names: (np.array([d[n][0] for n in names], dtype=float),     # noqa: E731
                                    np.array([d[n][1] for n in names], dtype=float)))
        return PlanBounds(arrays(controls, problem.control_names), arrays(states, problem.state_names), L,
                          arrays(constraints, problem.constraint_names), float(terminal))


def _interval(name: str, v) -> tuple[float, float]:
    lo, hi = (float(a) for a in v)
    if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
        raise InputError(f"PlannerSettings.{name} must be finite (lower, upper) with lower <= upper, got {v}")
    return lo, hi


def _named(what: str, values: Mapping | None, allowed: Sequence[str]) -> dict:
    """``values`` as name -> (lo, hi), every name one of ``allowed``."""
    out = {}
    for n, v in (values or {}).items():
        if n not in allowed:
            raise InputError(f"PlannerSettings.{what} names {n!r}; allowed: {list(allowed)}")
        out[n] = _interval(f"{what} {n}", v)
    return out


def _bounds(distance: float, Lmin: float, Lmax: float, w: float, max_steps: int) -> tuple[int, int]:
    """The least and the most steps N with N Lmin <= distance + w and N Lmax >= distance - w
    (strictly: all of N's steps at a bound left out), the most capped at ``max_steps``."""
    return (max(1, math.ceil((distance - w) / Lmax + 1e-6)),
            min(max_steps, math.floor((distance + w) / Lmin - 1e-6)))


def _terminal(step_length: tuple[float, float]) -> float:
    """The default terminal tolerance (:class:`PlannerSettings`): 0 when the distances N steps
    cover, [N L_min, N L_max], leave no gap beyond one step; else half the widest gap, at least
    half the shortest step."""
    lo, hi = step_length
    gaps = [(n + 1) * lo - n * hi for n in range(1, int(math.ceil(lo / max(hi - lo, 1e-12))) + 1)]
    widest = max([g for g in gaps if g > 0], default=0.0)
    return 0.0 if widest == 0 else max(widest / 2, lo / 2)


@dataclass(frozen=True)
class Candidate(Result):
    """One inner solve of the outer loop over N (or one real-time attempt): its step count, the
    cost (inf unless ok) and the iterations; its ``status``, the solver's own ``message`` and the
    ``seconds`` it took as every :class:`~stepmap.result.Result`."""

    steps: int
    cost: float
    iterations: int


@dataclass(frozen=True)
class Plan(Result):
    """The chosen solution of eq 7.3 from one section (``status`` SOLVED, or why not; ``seconds``:
    the whole outer loop, on the planning :mod:`~stepmap.optim.planning.clock`); ``multipliers``:
    the solver's bound and constraint multipliers [lam_x, lam_g] (for warm starts), if any.
    ``costs``: the declared cost of each planned step; ``cost``: the NLP's objective (including the
    terrain cost ``terrain_cost``).  Its JSON (:class:`~stepmap.result.Result`) leaves the
    multipliers out."""

    steps: int
    controls: np.ndarray        # (N, nu): the planned controls
    states: np.ndarray          # (N + 1, nz): section states, z_0 first
    positions: np.ndarray       # (N + 1,) section positions
    footholds: np.ndarray       # (N,)
    costs: np.ndarray           # (N,)
    cost: float
    terrain_cost: float
    distance: float
    candidates: tuple[Candidate, ...]
    solver: str
    model: str
    multipliers: np.ndarray | None = None
    preparation: float = 0.0    # seconds spent on it before its section (a real-time planner's prepare)
    cost_scale: float = 1.0

    json_omit = ("multipliers",)

    @property
    def mcot(self) -> float:
        """The planned cost of transport: sum of the steps' declared costs / (cost_scale d)."""
        return float(np.sum(self.costs) / (self.cost_scale * self.distance))


class Planner:
    """The converged stepping-stone planner of eq 7.3: IPOPT on the N-step NLP (built once per N),
    with N chosen from the distance and the step-length bounds (7.3.2).

    Parameters
    ----------
    model : PlanningModel
        The step the plan predicts with (:func:`~stepmap.optim.planning.planning_model.surrogate_model`
        or :func:`~stepmap.optim.planning.planning_model.exact_model`).
    cost : TerrainCost
        The terrain cost of the footholds.
    settings : PlannerSettings, optional
        Horizon, narrower bounds, clearance and IPOPT options (defaults: the thesis's; the
        bounds the model declares).

    See Also
    --------
    PlannerSettings : horizon, bounds and solver options.
    stepmap.optim.planning.run.run_mpc : the closed loop that calls the planner at each section.

    Examples
    --------
    >>> from stepmap.optim import Planner
    >>> from stepmap.optim.planning.planning_model import exact_model
    >>> from stepmap.optim.planning.terrain import TerrainCost, stones
    >>> terrain = stones([[-1.0, 0.75], [0.95, 1.5], [1.7, 4.0]], goal=3.0)
    >>> planner = Planner(exact_model("hopper_nondim"), TerrainCost(terrain))
    >>> plan = planner.plan([1.0, 1.1], 0.0, distance=2.0)                     # doctest: +SKIP
    >>> plan.ok, bool(terrain.on_stone(plan.footholds).all())                    # doctest: +SKIP
    (True, True)
    """

    def __init__(self, model: PlanningModel, cost: TerrainCost, settings: PlannerSettings | None = None):
        self.model, self.cost, self.settings = model, cost, settings or PlannerSettings()
        self.problem: PlanningProblem = model.problem
        self.bounds = self.settings.bounds(self.problem)
        self._nlps: dict[int, PlanNLP] = {}

    def nlp(self, N: int) -> PlanNLP:
        if N not in self._nlps:
            s = self.settings
            self._nlps[N] = PlanNLP(self.model, self.cost, self.bounds, N, s.tol, s.max_iter, s.ipopt)
        return self._nlps[N]

    @property
    def goal_tolerance(self) -> float:
        """How close to the goal a run ends (``PlannerSettings.goal_tolerance``, default half the
        shortest step)."""
        g = self.settings.goal_tolerance
        return self.bounds.progress_range[0] / 2 if g is None else g

    @property
    def placement(self) -> int:
        """The index of the placement control in a plan's controls."""
        return self.problem.placement

    def step_counts(self, distance: float) -> list[int]:
        """Every N with N L_min <= distance <= N L_max, or where there is none, within the
        terminal tolerance (the outer loop of eq 7.3)."""
        Lmin, Lmax = self.bounds.progress_range
        w = self.bounds.terminal
        if not (np.isfinite(distance) and distance > 0):
            raise InputError(f"distance must be a positive number, got {distance}")
        if distance + w <= Lmin:
            raise InputError(f"horizon {distance:.4g} is shorter than one step (the shortest step is "
                             f"progress_range[0] = {Lmin:g}); plan over at least {Lmin:g}")
        # N = distance / L exactly would pin every step at its bound: leave those out; the
        # terminal tolerance widens the counts only where no N covers the distance itself (an N
        # that needs it elsewhere crowds its steps against a bound: the walker's 6 steps of at
        # least 0.68 over 4 took IPOPT 200 iterations without converging)
        lo, hi = _bounds(distance, Lmin, Lmax, 0.0, self.settings.max_steps)
        if lo > hi and w:
            lo, hi = _bounds(distance, Lmin, Lmax, w, self.settings.max_steps)
        if lo > hi:
            raise InputError(f"distance {distance:.4g} needs between {lo} and {math.floor((distance + w) / Lmin)} "
                             f"steps, more than max_steps = {self.settings.max_steps}")
        return list(range(lo, hi + 1))

    # -- footholds -----------------------------------------------------------------------
    @cached_property
    def reference_controls(self) -> np.ndarray:
        """Planned controls for a foothold where no plan gives them: the first declared guess of
        the other controls, the middle of their ranges otherwise (the placement's value is
        replaced wherever it is used)."""
        lo, hi = self.bounds.controls
        u = (lo + hi) / 2
        guesses = self.problem.interface.guesses
        for n, v in (guesses[0] if guesses else {}).items():
            u[self.problem.control_names.index(n)] = v
        return u

    def foothold(self, x: float, z, u) -> float:
        """Where the foot of the step from ``z`` at ``x`` with planned controls ``u`` lands."""
        if self.problem.foothold_known:
            return x + self.problem.foothold(z, u)
        rel = self.model(z, u).foothold
        return x + rel

    def _with_placement(self, u, value: float) -> np.ndarray:
        """A copy of the planned controls ``u`` (None: :attr:`reference_controls`) with the placement ``value``."""
        out = np.array(self.reference_controls if u is None else u, dtype=float)
        out[self.placement] = value
        return out

    #: placements tried across the range when a step at one of its ends fails (:meth:`reach`)
    REACH_SAMPLES = 9

    def reach(self, z0, x0: float, u=None) -> tuple[float, float]:
        """The interval the next foothold can land in (the placement control over its range).
        Where the step fails at an end of the range (a walker's strongest torque tips it back),
        the footholds of :attr:`REACH_SAMPLES` placements across it that succeed (NaN, NaN when
        none does)."""
        lo, hi = self.bounds.controls[0][self.placement], self.bounds.controls[1][self.placement]
        a, b = (float(self.foothold(x0, z0, self._with_placement(u, v))) for v in (lo, hi))
        if not (np.isfinite(a) and np.isfinite(b)):
            feet = [float(self.foothold(x0, z0, self._with_placement(u, v)))
                    for v in np.linspace(lo, hi, self.REACH_SAMPLES)]
            feet = [f for f in feet if np.isfinite(f)]
            a, b = (min(feet), max(feet)) if feet else (math.nan, math.nan)
        return (a, b) if not a > b else (b, a)

    def check_reachable(self, z0, x0: float) -> None:
        lo, hi = self.reach(z0, x0)
        if not self.cost.terrain.stones_within(lo, hi, self.cost.margin):
            k = self.placement
            state = ", ".join(f"{n} = {v:.4g}" for n, v in zip(self.problem.state_names, np.ravel(z0)))
            raise InputError(f"terrain: no stone within reach of the section at x = {x0:.4g} ({state}): the next "
                             f"foot lands in [{lo:.4g}, {hi:.4g}] for {self.problem.control_names[k]} in "
                             f"{(float(self.bounds.controls[0][k]), float(self.bounds.controls[1][k]))}")

    def placement_for_foothold(self, x: float, z, target: float, u=None) -> float:
        """The placement control (within its range) that puts the foot at ``target`` from the
        section z at x (the other planned controls those of ``u``): bisection to round-off on a
        foothold known in closed form (its 40 halvings in 5 calls of compiled C, 255 points
        each), Brent's method (scipy.optimize.brentq) on one through the step, where each
        evaluation is a step; the nearer end of the range when the target is out of reach."""
        k = self.placement
        a, b = float(self.bounds.controls[0][k]), float(self.bounds.controls[1][k])
        base = self._with_placement(u, a)
        if not self.problem.foothold_known:
            def f(v):
                return self.foothold(x, z, self._with_placement(base, v)) - target
            fa, fb = f(a), f(b)
            if not (np.isfinite(fa) and np.isfinite(fb)) or fa * fb > 0:
                return a if abs(fa) <= abs(fb) or not np.isfinite(fb) else b
            return float(brentq(f, a, b, xtol=1e-12, rtol=4 * np.finfo(float).eps))
        increasing = not self.foothold(x, z, self._with_placement(base, b)) < self.foothold(x, z, base)
        return _bisect(lambda values: x + self.problem.footholds(z, _rows(base, k, values)), a, b, target,
                       increasing, levels=40, per_call=8)

    def placement_onto_stone(self, x: float, z, u) -> float:
        """The placement that puts the foot of the step with controls ``u`` on the stone nearest
        to where ``u`` puts it, at the point of that stone nearest to it but at least twice the
        terrain cost's margin inside its edges (mid-stone on a stone narrower than four margins);
        ``u``'s own placement when the foot is on a stone already or no stone is in reach.  The
        nearest point, not the middle: on a long stone the middle can be a whole step away (the
        placement at its bound)."""
        u = np.asarray(u, dtype=float)
        margin = self.cost.margin
        here = float(self.foothold(x, z, u))
        if self.cost.terrain.on_stone(here, margin):
            return float(u[self.placement])
        lo, hi = self.reach(z, x, u)
        stones = self.cost.terrain.stones_within(lo, hi, margin)
        if not stones:
            return float(u[self.placement])
        inside = [(s.start + 2 * margin, s.end - 2 * margin) if s.width > 4 * margin else
                  ((s.start + s.end) / 2,) * 2 for s in stones]
        a, b = min(inside, key=lambda ab: distance_to(here, *ab))
        return self.placement_for_foothold(x, z, min(max(min(max(here, a), b), lo), hi), u)

    def first_foothold_bounds(self, x0: float, z0, u) -> tuple[float, float] | None:
        """Bounds on the first step's placement that hold its foot, from section ``z0`` at
        ``x0``, on the stone in reach nearest to where the controls ``u`` put it, on the part
        where the terrain cost is zero (the stone shrunk by the cost's margin); None when ``u``
        puts it there already or no stone is in reach.  The first foothold is a monotone
        function of the placement alone (the section is given): a relaxed plan whose placement
        is at a bound can end with that foot at a stone's edge, on the near side of a stone it
        could cross to."""
        m = self.cost.margin
        here = float(self.foothold(x0, z0, u))
        if self.cost.terrain.on_stone(here, m):
            return None
        lo, hi = self.reach(z0, x0, u)
        parts = [(max(s.start + m, lo), min(s.end - m, hi)) for s in self.cost.terrain.stones_within(lo, hi, m)]
        parts = [(a, b) for a, b in parts if a < b]
        if not parts:
            return None
        a, b = min(parts, key=lambda ab: distance_to(here, *ab))
        ends = sorted((self.placement_for_foothold(x0, z0, a, u), self.placement_for_foothold(x0, z0, b, u)))
        return ends[0], ends[1]

    # -- starts ----------------------------------------------------------------------------
    def _default_guess(self, nlp: PlanNLP, z0, distance: float) -> np.ndarray:
        """Constant controls whose first step has length closest to distance / N (the placement
        over 9 values of its range, with each declared guess of the other controls); states z_0;
        evenly spaced positions."""
        target = distance / nlp.N
        best, best_err = None, math.inf
        ul, uu = self.bounds.controls
        k = self.placement
        levels = self.problem.interface.guesses or ({},)
        for value in np.linspace(ul[k], uu[k], 9):
            for level in levels:
                u = self._with_placement(self.reference_controls, value)
                for n, v in level.items():
                    u[self.problem.control_names.index(n)] = v
                s = self.model(z0, u)
                if s.ok and abs(s.progress - target) < best_err:
                    best, best_err = u, abs(s.progress - target)
        u = best if best is not None else (ul + uu) / 2
        return nlp.pack(np.tile(u, (nlp.N, 1)), np.tile(np.clip(z0, *self.bounds.states), (nlp.N, 1)),
                        target * np.arange(1, nlp.N + 1))

    @staticmethod
    def resize(U: np.ndarray, Z: np.ndarray, X: np.ndarray, N: int, x0: float, distance: float,
               tolerance: float = 0.0):
        """A guess of N steps from one of another length with absolute positions X: keep the
        first steps where they were, move the last section to within ``tolerance`` (the NLP's
        terminal tolerance) of x0 + distance, spread appended sections evenly up to x0 +
        distance.  Returns positions relative to x0."""
        U, Z, X = np.atleast_2d(U), np.atleast_2d(Z), np.asarray(X, float).ravel()
        end = x0 + distance
        if len(U) >= N:
            U, Z, X = U[:N], Z[:N], X[:N].copy()
            X[-1] = np.clip(X[-1], end - tolerance, end + tolerance)
        else:
            k = N - len(U)
            last = X[-1] if len(X) else x0
            U, Z = np.vstack([U, np.repeat(U[-1:], k, 0)]), np.vstack([Z, np.repeat(Z[-1:], k, 0)])
            X = np.concatenate([X, last + (end - last) * np.arange(1, k + 1) / k])
        return U, Z, X - x0

    def plan(self, z0, x0: float, distance: float | None = None, warm: Plan | None = None,
             steps: Sequence[int] | None = None, guesses: Sequence[tuple[np.ndarray, ...]] = (),
             min_step: float | None = None, solve=None) -> Plan:
        """Solve eq 7.3 from section state ``z0`` at position ``x0`` over ``distance`` (default
        the horizon).

        Parameters
        ----------
        z0 : sequence of float
            The section state (every section state of the model, in its order).
        x0 : float
            The body's horizontal position at the section.
        distance : float, optional
            The distance to plan over (default ``PlannerSettings.horizon``).
        warm : Plan, optional
            The previous plan (its tail seeds the guesses).
        steps : sequence of int, optional
            The N to try (default :meth:`step_counts`).
        guesses : sequence of tuple, optional
            Extra (controls, states, positions) initial guesses.
        min_step : float, optional
            A lower step-length bound other than the configured one.
        solve : callable, optional
            ``solve(nlp, w0, p, min_step) -> InnerSolve``: the inner solver (default IPOPT,
            :meth:`PlanNLP.solve`).

        Returns
        -------
        Plan
            The best plan over the N tried (``status`` SOLVED), or the last iterate with FAILED.
        """
        z0 = np.asarray(z0, dtype=float).ravel()
        nz = self.problem.nz
        if z0.shape != (nz,) or not np.all(np.isfinite(z0)):
            raise InputError(f"z0 must be a finite section state {self.problem.state_names}, got {z0}")
        distance = self.settings.horizon if distance is None else float(distance)
        counts = self.step_counts(distance) if steps is None else [int(n) for n in steps]
        if not counts:
            raise InputError("steps must name at least one step count")
        self.check_reachable(z0, x0)
        p = self.nlp(counts[0]).parameters(z0, x0, distance)
        t0 = clock.now()
        cands: list[Candidate] = []
        results: dict[int, tuple[float, np.ndarray, np.ndarray | None]] = {}
        seeds = list(guesses)
        if warm is not None and warm.steps > 1:
            seeds.insert(0, (warm.controls[1:], warm.states[2:], warm.positions[2:]))

        def solve_n(N: int) -> float:
            nlp = self.nlp(N)

            def guesses():                              # made only when the starts before them failed
                for sd in seeds:
                    yield nlp.pack(*self.resize(*sd, N, x0, distance, self.bounds.terminal))
                yield self._default_guess(nlp, z0, distance)

            for w0 in self._starts(nlp, guesses(), z0, x0):
                if nlp.feasible(w0, p, min_step) and self.on_stones(nlp, w0, p):
                    f0 = float(nlp.info(w0, p)[0])         # a feasible start is a plan already
                    cands.append(Candidate(N, f0, 0, status=Status.SOLVED, message="feasible start", seconds=0.0))
                    if N not in results or f0 < results[N][0]:
                        results[N] = (f0, w0, None)
                r = nlp.solve(w0, p, min_step) if solve is None else solve(nlp, w0, p, min_step)
                status, message = r.status, r.message
                if r.ok and not self.on_stones(nlp, r.w, p):
                    status, message = Status.FAILED, "off_stones"
                ok = status is Status.SOLVED
                f = float(nlp.info(r.w, p)[0]) if ok else math.inf
                cands.append(Candidate(N, f, r.iterations, status=status, message=message, seconds=r.seconds))
                if N not in results or f < results[N][0]:
                    results[N] = (f, r.w, r.multipliers)
                if ok or status is Status.INFEASIBLE:   # another start rarely helps
                    break
            return results[N][0]

        if steps is None and warm is not None and self.settings.outer == "local":
            self._local_search(solve_n, counts, warm.steps)
        else:
            for N in counts:
                solve_n(N)
        seconds = clock.now() - t0
        N = min(results, key=lambda k: results[k][0])
        f, w, lam = results[N]
        return self.make_plan(self.nlp(N), w, p, z0, distance, Status.SOLVED if np.isfinite(f) else Status.FAILED,
                              seconds, cands, lam)

    def on_stones(self, nlp: PlanNLP, w, p) -> bool:
        """The first foothold (the one executed next) keeps the clearance from the stone's edges; the
        later ones, replanned before they are reached, lie on stones."""
        feet = np.asarray(nlp.info(w, p)[3], dtype=float).ravel()
        terrain = self.cost.terrain
        return bool(terrain.on_stone(feet[0], self.settings.clearance * self.cost.margin) and np.all(terrain.on_stone(feet)))

    def stone_rollout(self, nlp: PlanNLP, w0: np.ndarray, z0, x0: float) -> np.ndarray | None:
        """A start consistent with the model: step the guess's controls from z0, each placement
        moved so that the foot lands on a stone, the section states and positions those of the
        rollout."""
        U, _, _ = nlp.unpack(w0.copy())
        zl, zu = self.bounds.states
        k = self.placement
        Z, X, F, z, x = [], [], [], np.asarray(z0, float), float(x0)
        for i in range(nlp.N):
            U[i, k] = self.placement_onto_stone(x, z, U[i])
            s = self.model(z, U[i])
            if not s.ok:
                return None
            F.append(s.foothold)
            z, x = np.clip(s.z_next, zl, zu), x + s.progress
            Z.append(z)
            X.append(x - x0)
        return nlp.pack(U, np.array(Z), np.array(X), F if nlp.lifted else None)

    def _starts(self, nlp: PlanNLP, guesses: Iterable[np.ndarray], z0, x0: float) -> Iterator[np.ndarray]:
        """Each guess rolled out onto the stones, then the guesses as they are (duplicates dropped),
        each made only when asked for: the rollouts and the default guess are model calls
        (through CasADi, about 0.2 ms each for the surrogate), two thirds of a real-time search
        that converged from its first start."""
        made, seen = [], []

        def new(w) -> bool:
            if w is None or any(np.array_equal(w, v) for v in seen):
                return False
            seen.append(w)
            return True

        for g in guesses:
            made.append(g)
            w = self.stone_rollout(nlp, g, z0, x0)
            if new(w):
                yield w
        for g in made:
            if new(g):
                yield g

    @staticmethod
    def _local_search(solve_n, counts: list[int], guess: int) -> None:
        """The outer loop over N near the previous plan's N: solve there and at N +- 1, go on in a
        direction while the cost improves; if nothing converges, every N."""
        allowed = set(counts)
        start = min(max(guess, counts[0]), counts[-1])
        best = solve_n(start)
        for step in (1, -1):
            n, prev = start + step, best
            while n in allowed:
                f = solve_n(n)
                if not f < prev:
                    break
                prev, n = f, n + step
            best = min(best, prev)
        if not np.isfinite(best):
            for n in counts:
                if n != start and abs(n - start) > 1:
                    solve_n(n)

    def make_plan(self, nlp: PlanNLP, w, p, z0, distance, status, seconds, cands, multipliers=None) -> Plan:
        """The :class:`Plan` of decision vector ``w`` of ``nlp`` (its steps' costs predicted by the model)."""
        U, Z, _ = nlp.unpack(w)
        f, gaps, _, feet, xs = (np.asarray(v, dtype=float).ravel() for v in nlp.info(w, p))
        costs = []
        z = z0
        for i in range(nlp.N):
            costs.append(self.model(z, U[i]).cost)
            z = Z[i]
        return Plan(nlp.N, U, np.vstack([z0, Z]), np.concatenate([[p[self.problem.nz]], xs]), feet, np.array(costs),
                    float(f[0]), float(gaps[0]), distance, tuple(cands), self.settings.solver, self.model.name,
                    multipliers, cost_scale=self.problem.interface.cost_scale, status=status, seconds=seconds)


def _rows(u: np.ndarray, k: int, values: np.ndarray) -> np.ndarray:
    """Copies of ``u`` with entry k set to each of ``values``, one per row."""
    U = np.repeat(np.asarray(u, dtype=float)[None, :], len(values), axis=0)
    U[:, k] = values
    return U


def _bisect(f, a: float, b: float, target: float, increasing: bool, levels: int, per_call: int) -> float:
    """Bisection of the monotone ``f`` for ``target`` on [a, b], ``levels`` halvings: the midpoint
    of the last bracket.  The midpoints of ``per_call`` levels at a time (the tree of the 2^k - 1
    brackets bisection can visit, each midpoint computed from its bracket as sequential bisection
    computes it) are evaluated in one call of ``f`` (an array of points -> values), so the result
    is the sequential bisection's to the last bit."""
    done = 0
    while done < levels:
        k = min(per_call, levels - done)
        mids = np.empty(2 ** k)                         # heap order: node n's children are 2n, 2n + 1
        brackets = {1: (a, b)}
        for node in range(1, 2 ** k):
            lo, hi = brackets[node]
            mids[node] = (lo + hi) / 2
            if node < 2 ** (k - 1):
                brackets[2 * node], brackets[2 * node + 1] = (lo, mids[node]), (mids[node], hi)
        values = f(mids[1:])
        node = 1
        for _ in range(k):
            mid, value = mids[node], values[node - 1]
            if (value < target) == increasing:
                a, node = mid, 2 * node + 1
            else:
                b, node = mid, 2 * node
        done += k
    return (a + b) / 2


__all__ = ["PlannerSettings", "Planner", "Plan", "Candidate"]
