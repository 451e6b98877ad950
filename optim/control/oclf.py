"""OCLF control of one step by trajectory optimisation (thesis eqs 4.6-4.8, 5.3-5.4, 6.5-6.8).

For a start state x_k at the section, find the step's controls u that

    minimise  MCOT(x_k, u)                                  (eqs 4.6, 4.12, 5.4, 6.8)
    s.t.      V(F(x_k, u)) <= (1 - alpha) V(x_k)           (eqs 4.8, 5.3, 6.7)
              control ranges; path outputs <= bounds        (the hopper's leg force F_max)

with V(x) = (x - x*)' S (x - x*).  At x_k = x* the condition reads F(x*, u) = x*, which is imposed
as equalities (the inequality is degenerate there: its gradient vanishes on its feasible set).

Two formulations, IPOPT through CasADi, each NLP built once per model and process (the start
state, the fixed point, S and alpha are NLP parameters and every bound is a solve-time input, so
one NLP serves every sample of every fixed point):

* ``"single"`` (default): single shooting on the exact step map (``StepMap.function``), as the
  thesis does (6.5.1), derivatives by AD through the event-located integration (saltation-correct),
  limited-memory Hessian; its NLP functions are compiled C (cached).  Path bounds apply to the
  step map's tracked maxima (every integration grid and event state).
* ``"multiple"``: the multiple-shooting transcription of :mod:`.shooting`, exact Hessian,
  interpreted (its C is tens of MB).  The event order of the step changes with u; the solve follows
  the exact map's order and, when a segment between two events shrinks to zero, tries the swapped
  order.  Slower and less robust than single shooting here (see the peer-oclf report).

Whatever the formulation, the controls are re-simulated with the exact step map: a solve is
``"solved"`` only if the step succeeds there and the OCLF condition and all bounds hold there.
"""

from __future__ import annotations

import contextlib
import io
import sys
import time
from dataclasses import dataclass, field
from typing import Iterator, Mapping, Sequence

import casadi as ca
import numpy as np

from ...errors import InputError
from ...failures import Failure
from ..core.compile import compiled_nlpsol
from .energy_switch import EnergySwitch
from ..core.lyapunov import QuadraticLyapunov, check_alpha
from ..core.model import GeneratedModel
from ..core.shooting import Mesh, Schedule, StepTrace, StepTranscription, trace_step, transcribe
from ..core.step_map import StepMap, step_map

#: the OCLF condition as checked on the exact map: V_next <= (1 - alpha) V + FEASIBILITY_TOL
FEASIBILITY_TOL = 1e-9
#: the NLP asks for V_next <= (1 - alpha) V - BACKOFF (margin for the re-simulation)
BACKOFF = 1e-9
#: below this V(x_k) the start state is the fixed point and F(x_k, u) = x* is imposed
V_ZERO = 1e-12

SOLVED, INFEASIBLE, FAILED = "solved", "infeasible", "failed"
_IPOPT_SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
_IPOPT_INFEASIBLE = ("Infeasible_Problem_Detected",)

IPOPT_OPTIONS = {"ipopt.print_level": 0, "print_time": False, "show_eval_warnings": False, "calc_lam_p": False,
                 "ipopt.sb": "yes",
                 "ipopt.tol": 1e-10, "ipopt.acceptable_tol": 1e-7, "ipopt.acceptable_iter": 5,
                 "ipopt.max_iter": 200, "ipopt.constr_viol_tol": 1e-10, "ipopt.honor_original_bounds": "yes",
                 "ipopt.max_wall_time": 5.0}


@dataclass(frozen=True)
class OCLFBounds:
    """Control ranges by name and upper bounds on path outputs (for the hopper ``F_max``: the leg
    force, bounded at every node of the step)."""

    controls: Mapping[str, tuple[float, float]]
    path_max: Mapping[str, float] = field(default_factory=dict)

    @classmethod
    def default(cls, model: GeneratedModel, controls: Mapping[str, tuple[float, float]] | None = None,
                path_max: Mapping[str, float] | None = None) -> "OCLFBounds":
        """The model's declared defaults (``model.defaults.control_ranges`` and ``.path_bounds``),
        overridden by name."""
        ctl = dict(model.defaults.control_ranges)
        ctl.update(controls or {})
        pm = dict(model.defaults.path_bounds)
        pm.update(path_max or {})
        return cls(ctl, pm)

    def vectors(self, model: GeneratedModel) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) control vectors; InputError on unknown names, empty ranges, or a path
        bound that is not positive (``inf``: unbounded; NaN is refused)."""
        unknown = sorted(set(self.controls) - set(model.control_names))
        if unknown:
            raise InputError(f"bounds: unknown control(s) {unknown}; controls: {model.control_names}")
        lo, hi = [], []
        for q in model.controls:
            a, b = (float(v) for v in self.controls.get(q.name, (q.lower, q.upper)))
            if not a <= b:
                raise InputError(f"bounds: {q.name} range [{a}, {b}] is empty or NaN")
            lo.append(a)
            hi.append(b)
        unknown = sorted(set(self.path_max) - set(model.output_names))
        if unknown:
            raise InputError(f"bounds: unknown path output(s) {unknown}; outputs: {model.output_names}")
        for name, ub in self.path_max.items():
            if not float(ub) > 0:
                raise InputError(f"bounds: path_max {name} = {ub} must be positive (inf for no bound)")
        return np.array(lo), np.array(hi)


@dataclass(frozen=True)
class OCLFSolution:
    """One OCLF solve.  ``status``: "solved", "infeasible" or "failed"; ``solver_status``: IPOPT's
    return status (of the best attempt).  ``next_state``, ``V_next``, ``mcot`` and ``outputs``
    are the exact step map's at ``controls`` (NaN when that step fails or there are none)."""

    status: str
    solver_status: str
    state: dict[str, float]
    controls: dict[str, float]
    next_state: dict[str, float]
    V: float
    V_next: float
    mcot: float
    outputs: dict[str, float]
    failure: Failure
    solve_ms: float
    iterations: int
    attempts: int
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.status == SOLVED

    @property
    def control_vector(self) -> np.ndarray:
        return np.array(list(self.controls.values()))

    @property
    def state_vector(self) -> np.ndarray:
        return np.array(list(self.state.values()))

    def as_json(self) -> dict:
        return {"status": self.status, "solver_status": self.solver_status, "state": self.state,
                "controls": self.controls, "next_state": self.next_state, "V": self.V, "V_next": self.V_next,
                "mcot": self.mcot, "failure": None if self.failure == Failure.NONE else self.failure.name,
                "solve_ms": self.solve_ms, "iterations": self.iterations, "attempts": self.attempts,
                "message": self.message}


@dataclass(frozen=True)
class _Attempt:
    """A raw NLP solve, before the exact re-simulation."""

    u: np.ndarray
    w: np.ndarray
    solver_status: str
    iterations: int


@dataclass(frozen=True)
class _Verdict:
    """An attempt judged on the exact step map."""

    status: str
    cost: float
    u: np.ndarray
    solver_status: str
    message: str
    violation: float = 0.0     # V_next - (1 - alpha) V on the exact map (when it steps)

    def better_than(self, other: "_Verdict | None") -> bool:
        rank = {SOLVED: 0, INFEASIBLE: 1, FAILED: 2}
        return other is None or (rank[self.status], self.cost) < (rank[other.status], other.cost)


# -- NLPs: built once per process (parameters: x_k, x*, vec(S), alpha, control scales, then p) ----
@dataclass(frozen=True)
class _NLP:
    solver: ca.Function
    n_u: int
    lbw: np.ndarray             # bounds of the variables after the controls
    ubw: np.ndarray
    lbg: np.ndarray             # bounds of the constraint rows before the OCLF rows
    ubg: np.ndarray
    path_rows: dict             # path output name -> number of rows (after the OCLF rows, sorted by name),
    #                             each divided by the parameter path_scale (the last NLP parameters)
    transcription: StepTranscription | None
    problem: dict = field(repr=False)   # x, p, f, g expressions (for inspection and tests)


_NLPS: dict = {}


def _cached(key, build) -> _NLP:
    if key not in _NLPS:
        _NLPS[key] = build()
    return _NLPS[key]


def _oclf_rows(model: GeneratedModel, x, x_next, P):
    """[V(x_next) - (1 - alpha) V(x_k); x_next - x*], from P = [x_k; x*; vec(S); alpha; scale]."""
    nx = model.nx
    x_star = P[nx:2 * nx]
    S = ca.reshape(P[2 * nx:2 * nx + nx * nx], nx, nx)
    alpha = P[2 * nx + nx * nx]
    dn, dk = x_next - x_star, x - x_star
    return ca.vertcat(ca.bilin(S, dn, dn) - (1 - alpha) * ca.bilin(S, dk, dk), x_next - x_star)


def _n_params(model: GeneratedModel) -> int:
    return 2 * model.nx + model.nx ** 2 + 1 + model.nu


def _scale(model: GeneratedModel, P):
    """The controls' scales (the NLP's variables are u / scale), the last entries of P."""
    return P[P.numel() - model.nu:]


def _single_nlp(F: StepMap, cost: str) -> _NLP:
    def build():
        m = F.model
        P, p, v = ca.MX.sym("P", _n_params(m)), ca.MX.sym("p", m.np), ca.MX.sym("v", m.nu)
        x = P[:m.nx]
        out = F.function(x, v * _scale(m, P), p)
        x_next, y = out[0], out[2]
        names = m.output_names
        path = sorted(m.defaults.path_bounds)
        ps = ca.MX.sym("path_scale", len(path))
        g = ca.vertcat(_oclf_rows(m, x, x_next, P), *[y[names.index(n)] / ps[i] for i, n in enumerate(path)])
        problem = {"x": v, "p": ca.vertcat(P, p, ps), "f": y[names.index(cost)], "g": g}
        opts = dict(IPOPT_OPTIONS, **{"ipopt.hessian_approximation": "limited-memory"})
        tag = f"oclf_single_{m.module}"
        solver = compiled_nlpsol(tag, "ipopt", problem, opts, tag)
        return _NLP(solver, m.nu, np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), {n: 1 for n in path}, None,
                    problem)
    return _cached(("single", F.model.module, F.model.formulation_hash, cost), build)


def _multiple_nlp(model: GeneratedModel, schedule: Schedule, mesh: Mesh, cost: str) -> _NLP:
    def build():
        T = transcribe(model, schedule, mesh)
        P, p, v = ca.SX.sym("P", _n_params(model)), ca.SX.sym("p", model.np), ca.SX.sym("v", model.nu)
        x = P[:model.nx]

        def sub(e):
            return ca.substitute([e], [T.x, T.u, T.p], [x, v * _scale(model, P), p])[0]
        path = sorted(T.path)
        ps = ca.SX.sym("path_scale", len(path))
        g = ca.vertcat(sub(T.g), _oclf_rows(model, x, sub(T.x_next), P),
                       *[sub(T.path[n]) / ps[i] for i, n in enumerate(path)])
        problem = {"x": ca.vertcat(v, T.w), "p": ca.vertcat(P, p, ps), "f": sub(T.output(cost)), "g": g}
        solver = ca.nlpsol(f"oclf_multiple_{model.module}", "ipopt", problem, IPOPT_OPTIONS)
        return _NLP(solver, model.nu, T.lbw, T.ubw, T.lbg, T.ubg, {n: T.path[n].numel() for n in path}, T, problem)
    return _cached(("multiple", model.module, model.formulation_hash, schedule, mesh, cost), build)


def _quiet_overconstrained(solver: ca.Function, args: dict) -> dict:
    """Call ``solver`` without CasADi's "NLP is overconstrained" warning, which is expected at
    x_k = x* when controls are fixed (the energy switch's tie): F(x*, u) = x* has more rows than
    free controls but is consistent (the passive hopper conserves energy).  Other output passes."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        res = solver(**args)
    rest = "".join(line for line in buf.getvalue().splitlines(keepends=True) if "overconstrained" not in line)
    if rest:
        sys.stderr.write(rest)
    return res


# -- the problem -----------------------------------------------------------------------------------
class OCLF:
    """The OCLF trajectory optimisation of one step around the fixed point ``fixed_point``.

    >>> oc = OCLF([5.0, 1.3], S=[1.0, 11.1], alpha=0.9, model="hopper")
    >>> sol = oc.solve({"xdot": 4.2, "y": 1.48})
    >>> sol.status, sol.V_next <= 0.1 * sol.V
    ('solved', True)

    ``model``: a built-in name, a model from ``stepmap.load_model`` or a step map (required);
    ``S``: a positive-definite matrix or its diagonal (default: the model's declared S);
    ``bounds``: :class:`OCLFBounds` (default :meth:`OCLFBounds.default`, the model's declared
    ranges); ``u_star``: the fixed point's controls (default: the model's declared
    ``free_controls`` solved by :func:`~stepmap.optim.core.limit_cycle.fixed_point` with the state
    held at ``fixed_point``, else the control defaults); ``cost``: the output minimised (default:
    the model's declared cost); ``energy_switch``: impose the energy-switched structure of thesis Fig. 19 per start
    state (:class:`~stepmap.optim.control.energy_switch.EnergySwitch`: Pt = 0 above the fixed point's total
    energy TE0, Pb = 0 below, both 0 at TE0; hoppers only).  Off by default: the bounds alone.
    """

    def __init__(self, fixed_point, S=None, alpha: float = 0.9, bounds: OCLFBounds | None = None,
                 model=None, parameters=None, u_star=None, cost: str | None = None,
                 formulation: str = "single", mesh: Mesh | None = None, split_kinks: bool = True,
                 energy_switch: bool = False):
        if model is None:
            raise InputError("model: pass a built-in model name, a model from stepmap.load_model(...) or a step map")
        self.F = step_map(model)
        m = self.model = self.F.model
        S = m.defaults.require("S", S, m.name)
        cost = m.defaults.require("cost", cost, m.name)
        self.p = m.parameter_vector(parameters) if (parameters is None or isinstance(parameters, Mapping)) \
            else m.as_vector("parameters", parameters, m.np)
        self.x_star = self._state(fixed_point, "fixed_point")
        try:
            self.lyapunov = QuadraticLyapunov(self.x_star, np.asarray(S, dtype=float))
        except ValueError as exc:
            raise InputError(f"S: {exc}") from None
        self.alpha = check_alpha(alpha)
        self.bounds = bounds or OCLFBounds.default(m)
        self.lower, self.upper = self.bounds.vectors(m)
        if cost not in m.output_names:
            raise InputError(f"cost: unknown output {cost!r}; outputs: {m.output_names}")
        if formulation not in ("single", "multiple"):
            raise InputError(f"formulation must be 'single' or 'multiple', got {formulation!r}")
        if formulation == "single":
            missing = sorted(set(self.bounds.path_max) - set(m.defaults.path_bounds))
            if missing:
                raise InputError(f"bounds: path_max {missing} is only available with formulation='multiple'")
        self.cost, self.formulation, self.mesh, self.split_kinks = cost, formulation, mesh or Mesh(), bool(split_kinks)
        mag = np.maximum(np.where(np.isfinite(self.lower), np.abs(self.lower), 0),
                         np.where(np.isfinite(self.upper), np.abs(self.upper), 0))
        self.u_scale = tuple(float(s) for s in np.maximum(1.0, mag))     # NLP variables u / u_scale
        self.switch = EnergySwitch.for_model(m, self.x_star, self.p) if energy_switch else None
        self.u_star = self._u_star(u_star)
        self._P = np.r_[self.x_star, self.lyapunov.S.ravel(order="F"), self.alpha, self.u_scale]

    # -- inputs ----------------------------------------------------------------------------------
    def _state(self, x, what: str) -> np.ndarray:
        return self.model.section_point(x, what)

    def _controls(self, u, what: str) -> np.ndarray:
        m = self.model
        if isinstance(u, OCLFSolution):
            u = u.control_vector
        try:
            v = m.control_vector(u) if isinstance(u, Mapping) else m.as_vector("controls", u, m.nu)
        except ValueError as exc:
            raise InputError(f"{what}: {exc}") from None
        return v

    def _u_star(self, u_star) -> np.ndarray:
        if u_star is not None:
            u = self._controls(u_star, "u_star")
            if not np.all(np.isfinite(u)):
                raise InputError(f"u_star: controls must be finite, got {u}")
            return u
        free = self.model.defaults.free_controls
        if free:
            from ..core.limit_cycle import fixed_point

            lc = fixed_point(self.F, self.x_star, None, self.p, free=free)
            if lc.ok:
                return np.array(list(lc.controls.values()))
        return self.model.control_vector()

    def V(self, x) -> float:
        return float(self.lyapunov(x))

    def control_bounds(self, state) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) controls at start state ``state``: the bounds, with the force the energy
        switch disallows there fixed at 0 (when ``energy_switch``)."""
        if self.switch is None:
            return self.lower, self.upper
        return self.switch.bounds_at(self._state(state, "state"), self.lower, self.upper)

    # -- solving ---------------------------------------------------------------------------------
    def solve(self, state, warm=None) -> OCLFSolution:
        """Solve from section state ``state`` (mapping or vector).  ``warm``: controls to start
        from (mapping, vector, or an :class:`OCLFSolution` such as the nearest solved neighbour);
        then the fixed point's controls, then the best of a coarse grid over the bounds are tried
        until one start gives a solution."""
        x = self._state(state, "state")
        warm_u = None
        if warm is not None:
            warm_u = self._controls(warm, "warm")
            if not np.all(np.isfinite(warm_u)):
                warm_u = None                       # e.g. a failed neighbour: no controls
        t0 = time.perf_counter()
        Vk = self.V(x)
        box = self.control_bounds(x)
        best, attempts, iters = None, 0, 0
        for u0 in self._starts(x, warm_u, box):
            for att in self._attempts(x, Vk, u0, box):
                attempts += 1
                iters += att[0].iterations
                if att[1].better_than(best):
                    best = att[1]
            if best is not None and best.status == SOLVED:
                break
        ms = 1e3 * (time.perf_counter() - t0)
        if best is None:
            return self._result(x, Vk, np.full(self.model.nu, np.nan), FAILED, "not_run", ms, iters, attempts,
                                "no start controls within the bounds give a step the exact map can simulate")
        return self._result(x, Vk, best.u, best.status, best.solver_status, ms, iters, attempts, best.message)

    def solve_many(self, states, warm=None) -> list[OCLFSolution]:
        """Solve for every row of ``states`` in order, each warm-started from the nearest state
        already solved (in the metric S), the first from ``warm``."""
        X = np.atleast_2d(np.asarray(states, dtype=float))
        out, solved = [], []
        for x in X:
            w = warm
            if solved:
                d = [self.lyapunov(x - s.state_vector + self.x_star) for s in solved]
                w = solved[int(np.argmin(d))]
            sol = self.solve(x, warm=w)
            out.append(sol)
            if sol.ok:
                solved.append(sol)
        return out

    def _starts(self, x, warm_u, box) -> Iterator[np.ndarray]:
        """Start controls, clipped to the bounds ``box``: warm, the fixed point's, then a grid point."""
        seen = []
        for u in (warm_u, self.u_star):
            if u is None:
                continue
            u = np.clip(u, *box)
            if not any(np.array_equal(u, s) for s in seen):
                seen.append(u)
                yield u
        g = self._grid_start(x, box)
        if g is not None:
            yield g

    def _grid_start(self, x, box) -> np.ndarray | None:
        """The controls of a coarse grid over the bounds whose exact step comes closest to the
        OCLF condition (the grid spans u* +- 50% where a bound is infinite)."""
        axes = []
        for lo, hi, us in zip(*box, self.u_star):
            span = max(abs(us), 1.0) * 0.5
            a, b = (lo if np.isfinite(lo) else us - span), (hi if np.isfinite(hi) else us + span)
            axes.append(np.linspace(a, b, 5))
        U = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, self.model.nu)
        r = self.F.batch(np.repeat(x[None], len(U), axis=0), U, self.p)
        if not r.ok.any():
            return None
        V = np.where(r.ok, self.lyapunov(np.where(r.ok[:, None], r.next_state, self.x_star)), np.inf)
        return U[int(np.argmin(V))]

    def _attempts(self, x, Vk, u0, box) -> Iterator[tuple[_Attempt, _Verdict]]:
        if self.formulation == "single":
            if self.F(x, u0, self.p).ok:            # IPOPT cannot start from a failing step
                att = self._run(_single_nlp(self.F, self.cost), x, u0, np.zeros(0), BACKOFF, box)
                yield att, self._judge(x, Vk, att, box)
            return
        yield from self._attempts_multiple(x, Vk, u0, box)

    def _attempts_multiple(self, x, Vk, u0, box):
        """Multiple shooting: follow the event order of the exact map at the solution, try the
        swapped order across a segment that shrank to zero, and tighten the margin of the OCLF
        row by the transcription error seen on the exact map."""
        tr = self._trace(x, u0)
        if not tr.ok:
            return
        schedule, durations, seen, backoff, u = tr.schedule, tr.durations, set(), BACKOFF, u0
        for _ in range(5):
            nlp = _multiple_nlp(self.model, schedule, self.mesh, self.cost)
            w0 = nlp.transcription.guess(x, u, self.p, durations)
            att = self._run(nlp, x, u, w0, backoff, box)
            verdict = self._judge(x, Vk, att, box)
            yield att, verdict
            seen.add((schedule, backoff))
            if att.solver_status in _IPOPT_INFEASIBLE or not np.all(np.isfinite(att.u)):
                return
            # where next: the exact map's event order at the iterate, else the neighbouring order
            # across a segment that shrank to zero (IPOPT stalls at that corner), else a larger
            # margin on the OCLF row if the exact map found the transcription slightly off
            tr = self._trace(x, np.clip(att.u, *box))
            d = nlp.transcription.seconds(att.u, self.p, att.w)
            swaps = [schedule.swapped(int(s)) for s in np.flatnonzero(d < 1e-6)]
            swaps = [s for s in swaps if s is not None and (s, backoff) not in seen]
            if tr.ok and tr.schedule != schedule:
                schedule, durations, u = tr.schedule, tr.durations, att.u
            elif swaps:
                schedule, durations, u = swaps[0], d, att.u
            elif verdict.status == FAILED and verdict.violation > 0 and tr.ok:
                backoff, u, durations = BACKOFF + 2 * verdict.violation, att.u, tr.durations
            else:
                return
            if (schedule, backoff) in seen:
                return

    def _trace(self, x, u) -> StepTrace:
        tr = trace_step(self.model, x, u, self.p)
        if self.split_kinks:
            return tr
        return tr.without({e["name"] for ph in self.model.meta["phases"] if ph["kind"] == "numeric"
                           for e in ph["events"] if e["kind"] == "kink"})

    def _run(self, nlp: _NLP, x, u0, w0, backoff: float, box) -> _Attempt:
        nx = self.model.nx
        zero = self.V(x) < V_ZERO
        lbg = [nlp.lbg, [-np.inf], np.full(nx, 0.0 if zero else -np.inf)]
        ubg = [nlp.ubg, [np.inf if zero else -backoff], np.full(nx, 0.0 if zero else np.inf)]
        scales = []          # each path row is divided by its bound (1 when unbounded)
        for name, n in nlp.path_rows.items():
            bound = float(self.bounds.path_max.get(name, np.inf))
            scale = abs(bound) if np.isfinite(bound) and bound != 0 else 1.0
            scales.append(scale)
            lbg.append(np.full(n, -np.inf))
            ubg.append(np.full(n, bound / scale))
        sc = np.asarray(self.u_scale)
        args = dict(x0=np.r_[u0 / sc, w0], p=np.r_[x, self._P, self.p, scales],
                    lbx=np.r_[box[0] / sc, nlp.lbw], ubx=np.r_[box[1] / sc, nlp.ubw],
                    lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
        if zero and np.count_nonzero(box[0] == box[1]) + nx > self.model.nu:
            res = _quiet_overconstrained(nlp.solver, args)
        else:
            res = nlp.solver(**args)
        st = nlp.solver.stats()
        z = np.asarray(res["x"], dtype=float).ravel()
        return _Attempt(z[:nlp.n_u] * sc, z[nlp.n_u:], st["return_status"], int(st.get("iter_count", 0)))

    # -- the exact re-simulation ------------------------------------------------------------------
    def _judge(self, x, Vk, att: _Attempt, box) -> _Verdict:
        u = att.u
        if att.solver_status in _IPOPT_INFEASIBLE:
            return _Verdict(INFEASIBLE, np.inf, u, att.solver_status, "IPOPT: locally infeasible")
        if att.solver_status not in _IPOPT_SOLVED:
            return _Verdict(FAILED, np.inf, u, att.solver_status, f"IPOPT: {att.solver_status}")
        r = self.F(x, u, self.p)
        if not r.ok:
            return _Verdict(FAILED, np.inf, u, att.solver_status,
                            f"the exact step fails at the solution ({r.failure.name})")
        excess = self.V(r.next_vector) - (1 - self.alpha) * Vk
        msgs = []
        if not excess <= FEASIBILITY_TOL:
            msgs.append(f"OCLF condition violated on the exact map by {excess:.3g}")
        tol = 1e-9 * np.maximum(1.0, np.maximum(np.abs(self.lower), np.abs(self.upper)))
        if np.any(u < box[0] - tol) or np.any(u > box[1] + tol):
            msgs.append("controls outside their bounds")
        for name, ub in self.bounds.path_max.items():
            if not r.outputs[name] <= ub * (1 + 1e-9):
                msgs.append(f"{name} = {r.outputs[name]:.6g} above its bound {ub:g}")
        if msgs:
            return _Verdict(FAILED, np.inf, u, att.solver_status, "; ".join(msgs), max(excess, 0.0))
        return _Verdict(SOLVED, r.outputs[self.cost], u, att.solver_status, "")

    def _result(self, x, Vk, u, status, solver_status, ms, iters, attempts, message) -> OCLFSolution:
        m = self.model
        if np.all(np.isfinite(u)):
            r = self.F(x, u, self.p)
            xn, outputs, failure = r.next_vector, r.outputs, r.failure
        else:
            xn, outputs, failure = np.full(m.nx, np.nan), {n: float("nan") for n in m.output_names}, Failure.SOLVER_FAILED
        V_next = self.V(xn) if np.all(np.isfinite(xn)) else float("nan")
        return OCLFSolution(status=status, solver_status=solver_status, state=m.named("state", x),
                            controls=m.named("control", u), next_state=m.named("state", xn), V=Vk, V_next=V_next,
                            mcot=float(outputs.get(self.cost, np.nan)), outputs=dict(outputs), failure=failure,
                            solve_ms=ms, iterations=iters, attempts=attempts, message=message)


def oclf_solve(fixed_point, state, S: Sequence | np.ndarray | None = None, alpha: float = 0.9,
               bounds: OCLFBounds | None = None, model=None, warm=None, **kw) -> OCLFSolution:
    """One OCLF solve (the NLP is cached; building :class:`OCLF` solves the fixed point)."""
    return OCLF(fixed_point, S=S, alpha=alpha, bounds=bounds, model=model, **kw).solve(state, warm=warm)


__all__ = ["OCLF", "OCLFBounds", "OCLFSolution", "oclf_solve", "FEASIBILITY_TOL", "BACKOFF",
           "SOLVED", "INFEASIBLE", "FAILED"]
