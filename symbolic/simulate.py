"""An independent reference step of a declaration: SymPy lambdified to NumPy, scipy's DOP853.

The generated step map (``stepmap codegen`` -> CasADi -> fixed-step RK8 with located events) is
checked against this simulation of the same frozen :class:`~stepmap.symbolic.model.Model`, which
shares nothing with it but the declaration: the expressions are lambdified here (no CasADi), each
numeric phase is integrated by scipy's adaptive ``solve_ivp`` (DOP853, or Radau where it is stiff)
at tight tolerances, and every event is found on its dense output, sampled at several points in
every solver step and at most a fraction of the declared grid step apart (event-dense).

What a step means is written out here as the declaration API documents it (docs/own-model.md):

* constants from (x_k, u, p) in order; the entry map; the entry failures, in order, then the
  declared section bounds (``OUTSIDE_SECTION``); a non-finite input is ``NON_FINITE_INPUT``;
* a numeric phase integrates its flow and the quadratures' integrands from t = 0.  A guard event
  fires where its guard goes from positive to zero: a guard counts as positive once it has been
  above ``event_tol`` since the phase began or since it last crossed zero (a guard that starts at
  zero and moves away never fires), and its zero is an event only where its enabling condition
  is above ``enable_tol`` there.  An event declared ``once`` fires at most once in the phase; an
  internal event applies its reset and the phase goes on, the terminal event ends it.  Events at
  one instant fire in turn (a guard within ``event_tol`` below zero when another event fired has
  not fired yet), internal ones before the terminal one.  A kink (a zero of an absolute value's
  argument) only splits the integration.  Path failures are checked along the whole phase (the
  earliest zero of a condition), at its start and at every event state after its reset.  The
  phase fails with its timeout failure after ``max_duration`` time scales without its terminal
  event (``GUARD_STARTS_NEGATIVE`` when the terminal guard started below ``-event_tol`` while
  enabled);
* tracked path outputs are the max or min of their expression at the phase's start, at every
  grid state (every declared grid step h after the phase's start or its last event) and at every
  event state before and after its reset (the declared semantics; :attr:`SimulatedStep.tracked_gap`
  says how far the continuous extremum lies beyond);
* a closed-form phase gives its duration and end state; then the end failures, in order, and the
  transition; after the last phase the exit failures on x_{k+1}, then the outputs.

A located crossing of a terminal or internal guard is a *graze* when the guard, were the motion
continued without the event, comes back above zero within one grid step.

The event tolerances are passed in by the caller (``stepmap.check`` passes the step map's own:
the same convention for both).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import sympy as sp
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from ..failures import Failure
from ..meta import MODEL_CODES_START
from .model import Model, Phase, t

#: points at which the guards are sampled inside every solver step (the solver's own steps are at
#: most ``1 / GRID_SHARE`` of the declared grid step)
SAMPLES_PER_STEP = 8
GRID_SHARE = 4


@dataclass(frozen=True)
class SimulatedStep:
    """One step of the reference simulation.

    Attributes
    ----------
    next_state : ndarray
        x_{k+1} (NaN on failure).
    failure : int
        The failure code (0: none; a model's own codes from 100), as the step map numbers them.
    failure_name : str
        Its name (``"NONE"`` on success).
    outputs : ndarray
        The declared outputs (NaN on failure).
    durations : ndarray
        Time in each phase (NaN from the failing phase on).
    grazes : ndarray of int
        Per phase, the located guard crossings that were grazes.
    tracked_gap : float
        Largest distance between a tracked path output's continuous extremum and the declared
        one (grid and event states), relative to its size (0 when the model tracks nothing).
    """

    next_state: np.ndarray
    failure: int
    failure_name: str
    outputs: np.ndarray
    durations: np.ndarray
    grazes: np.ndarray
    tracked_gap: float = 0.0

    @property
    def ok(self) -> bool:
        return self.failure == 0


class _Fail(Exception):
    """A failure found on the way (its code ends the step)."""

    def __init__(self, code: int):
        self.code = code


def _safe(fn):
    def call(x, *rest):
        try:
            return fn(x, *rest)
        except (ValueError, OverflowError):
            return math.nan
    return call


#: the scalar namespace: math, with NaN where math raises (as CasADi gives NaN or inf)
_MATH = {"sqrt": _safe(math.sqrt), "log": _safe(math.log), "acos": _safe(math.acos), "asin": _safe(math.asin),
         "exp": _safe(math.exp)}


@dataclass(frozen=True)
class _Numeric:
    """Expressions as one function of grouped arguments: a fast scalar version (math) and a
    vectorised one (NumPy, for samples; also the fallback where math raises)."""

    scalar: Callable
    vector: Callable
    size: int

    def __call__(self, *args) -> np.ndarray:
        if not self.size:
            return np.zeros(0)
        try:
            out = self.scalar(*args)
            return np.array([complex(v).real if isinstance(v, complex) and v.imag == 0 else
                             (math.nan if isinstance(v, complex) else v) for v in out], dtype=float)
        except (ZeroDivisionError, ValueError, OverflowError, TypeError):
            return self.many(*args)

    def many(self, *args) -> np.ndarray:
        """The values for arguments whose entries may be arrays (broadcast): (size, ...)."""
        if not self.size:
            return np.zeros(0)
        with np.errstate(all="ignore"):
            out = self.vector(*[np.asarray(a, dtype=float) if not isinstance(a, list) else
                                [np.asarray(v, dtype=float) for v in a] for a in args])
            return np.array(np.broadcast_arrays(*[np.asarray(v, dtype=float) for v in out]), dtype=float)


def _numeric(args, exprs) -> _Numeric:
    exprs = [sp.sympify(e) for e in exprs]
    if not exprs:
        return _Numeric(lambda *a: [], lambda *a: [], 0)
    # real argument names unless two symbols share one (dummify rebuilds every expression: slow)
    names = [str(s) for s in _flat(args)]
    kw = {"dummify": len(set(names)) < len(names), "cse": True}
    return _Numeric(sp.lambdify(args, exprs, modules=[_MATH, "math"], **kw),
                    sp.lambdify(args, exprs, modules=["scipy", "numpy"], **kw), len(exprs))


def _flat(args):
    for a in args:
        if isinstance(a, (list, tuple)):
            yield from _flat(a)
        else:
            yield a


def _first_negative(values: np.ndarray, codes: list[int]) -> int:
    """The code of the first negative condition (0 if none; NaN is not negative, as in the map)."""
    for v, code in zip(values, codes):
        if v < 0:
            return code
    return 0


@dataclass
class _PhaseFunctions:
    phase: Phase
    flow: _Numeric
    guards: _Numeric
    enabled: _Numeric
    resets: dict
    path_fail: _Numeric
    track: _Numeric
    timescale: _Numeric | None
    transition: _Numeric
    end_fail: _Numeric
    solution: _Numeric | None = None
    end_state: _Numeric | None = None
    path_codes: list[int] = field(default_factory=list)
    end_codes: list[int] = field(default_factory=list)
    timeout_code: int = 0


class ReferenceSimulator:
    """The reference step of a frozen declaration (see the module docstring for what it means).

    Parameters
    ----------
    model : stepmap.symbolic.Model
        The frozen declaration.
    event_tol : float
        A guard within this of zero has not fired yet (and must rise above it to count as positive).
    enable_tol : float
        A guard's zero is an event only where its enabling condition exceeds this.
    rtol, atol : float
        Tolerances of ``solve_ivp``.
    method : {"DOP853", "Radau"}
        The integrator; a phase where DOP853 gives up (a stiff flow) is integrated again by Radau.

    Examples
    --------
    >>> from stepmap.symbolic.models import MODELS
    >>> sim = ReferenceSimulator(MODELS["hopper"](), event_tol=1e-12, enable_tol=1e-9)
    >>> r = sim.step([5.0, 1.3], [0.3465, 0.0, 0.0], sim.default_parameters)
    >>> r.failure_name, round(float(r.next_state[1]), 4)
    ('NONE', 1.2999)
    """

    def __init__(self, model: Model, *, event_tol: float, enable_tol: float, rtol: float = 1e-12,
                 atol: float = 1e-12, method: str = "DOP853"):
        self.model = model
        self.event_tol, self.enable_tol = float(event_tol), float(enable_tol)
        self.rtol, self.atol, self.method = rtol, atol, method
        self.codes = {f.name: int(f) for f in Failure}
        self.codes.update({name: MODEL_CODES_START + i for i, (name, _) in enumerate(model.failure_codes)})
        self.names = {v: k for k, v in self.codes.items()}

    @property
    def default_parameters(self) -> np.ndarray:
        return np.array([q.default for q in self.model.parameters], dtype=float)

    # -- the declaration as numeric functions ------------------------------------------------
    @cached_property
    def _base(self):
        m = self.model
        x, u, p = ([q.symbol for q in qs] for qs in (m.section, m.controls, m.parameters))
        c = [s for s, _ in m.constants]
        return x, u, p, c

    @cached_property
    def _constants(self) -> list[_Numeric]:
        x, u, p, c = self._base
        return [_numeric([x, u, p, c], [e]) for _, e in self.model.constants]

    @cached_property
    def _entry(self):
        x, u, p, c = self._base
        m = self.model
        return (_numeric([x, u, p, c], m.entry), _numeric([x, u, p, c], [f.expr for f in m.entry_failures]),
                [self.codes[f.code] for f in m.entry_failures])

    @cached_property
    def _exit(self):
        x, u, p, c = self._base
        m = self.model
        return _numeric([x, u, p, c], [f.expr for f in m.exit_failures]), [self.codes[f.code] for f in m.exit_failures]

    @cached_property
    def _outputs(self) -> _Numeric:
        m = self.model
        x, u, p, c = self._base
        ends = [list(syms) for _, syms in m.final_states()]
        durations = [m.duration_symbol(ph.name) for ph in m.phases]
        track = [s for ph in m.phases for s, _, _ in ph.path_outputs]
        return _numeric([x, u, p, c, ends, durations, list(m.quadratures), track], [e for _, e, _ in m.outputs])

    @cached_property
    def _phases(self) -> list[_PhaseFunctions]:
        m = self.model
        _, u, p, c = self._base
        out = []
        for ph in m.phases:
            z = list(ph.states)
            T = m.duration_symbol(ph.name)
            ctx = [z, t, c, u, p]
            trans = [e.xreplace({T: t}) for e in ph.transition]
            fns = _PhaseFunctions(
                phase=ph, flow=None, guards=None, enabled=None, resets={}, path_fail=None, track=None,
                timescale=None, transition=_numeric(ctx, trans),
                end_fail=_numeric(ctx, [f.expr for f in ph.transition_failures]),
                end_codes=[self.codes[f.code] for f in ph.transition_failures])
            if ph.kind == "numeric":
                dq = [dict(ph.quadratures).get(q, sp.Integer(0)) for q in m.quadratures]
                fns.flow = _numeric(ctx, list(ph.flow) + dq)
                fns.guards = _numeric(ctx, [ev.guard for ev in ph.events])
                fns.enabled = _numeric(ctx, [sp.Integer(1) if ev.enabled is None else ev.enabled for ev in ph.events])
                fns.resets = {i: _numeric(ctx, [dict(ev.reset).get(s, s) for s in z])
                              for i, ev in enumerate(ph.events) if ev.reset}
                fns.path_fail = _numeric(ctx, [f.expr for f in ph.path_failures])
                fns.track = _numeric(ctx, [e for _, _, e in ph.path_outputs])
                fns.timescale = _numeric([c, u, p], [ph.time_scale])
                fns.path_codes = [self.codes[f.code] for f in ph.path_failures]
                fns.timeout_code = self.codes[ph.timeout_failure]
            else:
                fns.solution = _numeric([z, c, u, p], [ph.duration])
                fns.end_state = _numeric([z, T, c, u, p], list(ph.end_state))
            out.append(fns)
        return out

    # -- a step -----------------------------------------------------------------------------
    def step(self, x, u, parameters) -> SimulatedStep:
        """One step from section state ``x`` with controls ``u`` and parameters ``p`` (vectors in
        the declaration's order).

        Parameters
        ----------
        x, u, parameters : array_like
            The section state, the controls and the parameters.

        Returns
        -------
        SimulatedStep
        """
        m = self.model
        x, u, p = (np.asarray(v, dtype=float).ravel() for v in (x, u, parameters))
        nphase = len(m.phases)
        durations = np.full(nphase, np.nan)
        grazes = np.zeros(nphase, dtype=int)
        gaps = [0.0]

        def failed(code: int) -> SimulatedStep:
            return SimulatedStep(np.full(len(m.section), np.nan), code, self.names.get(code, str(code)),
                                 np.full(len(m.outputs), np.nan), durations, grazes, max(gaps))

        if not (np.isfinite(x).all() and np.isfinite(u).all() and np.isfinite(p).all()):
            return failed(int(Failure.NON_FINITE_INPUT))
        xl, ul, pl = x.tolist(), u.tolist(), p.tolist()
        c: list[float] = [0.0] * len(m.constants)
        for i, f in enumerate(self._constants):
            c[i] = float(f(xl, ul, pl, c)[0])
        entry, entry_fail, entry_codes = self._entry
        z = entry(xl, ul, pl, c)
        code = _first_negative(entry_fail(xl, ul, pl, c), entry_codes)
        if code:
            return failed(code)
        if any(not (q.bounds[0] is None or xi >= q.bounds[0]) or not (q.bounds[1] is None or xi <= q.bounds[1])
               for q, xi in zip(m.section, xl)):
            return failed(int(Failure.OUTSIDE_SECTION))
        q = np.zeros(len(m.quadratures))
        ends, tracks = [], []
        for i, fns in enumerate(self._phases):
            ph = fns.phase
            try:
                if ph.kind == "numeric":
                    z_end, q, T, track, grazes[i], gap = self._integrate(fns, z, q, c, ul, pl)
                    tracks += list(track)
                    gaps.append(gap)
                else:
                    T = float(fns.solution(z.tolist(), c, ul, pl)[0])
                    z_end = fns.end_state(z.tolist(), T, c, ul, pl)
            except _Fail as exc:
                return failed(exc.code)
            if ph.kind == "numeric" and not ph.instant and T <= 0:
                return failed(int(Failure.ZERO_DURATION))
            durations[i] = T
            args = (z_end.tolist(), T, c, ul, pl)
            code = _first_negative(fns.end_fail(*args), fns.end_codes)
            if code:
                return failed(code)
            ends.append(z_end)
            z = fns.transition(*args)
        x_next = z
        exit_fail, exit_codes = self._exit
        code = _first_negative(exit_fail(x_next.tolist(), ul, pl, c), exit_codes)
        if code:
            return failed(code)
        final = [[float(e[ph.states.index(s)]) for s in syms] for e, (ph, syms) in zip(ends, m.final_states())]
        y = self._outputs(xl, ul, pl, c, final, durations.tolist(), q.tolist(), tracks)
        return SimulatedStep(x_next, 0, "NONE", y, durations, grazes, max(gaps))

    # -- a numeric phase --------------------------------------------------------------------
    def _integrate(self, fns: _PhaseFunctions, z0, q0, c, u, p):
        """(z_end, q_end, duration, tracked extrema, grazes, tracked gap) of one numeric phase;
        raises _Fail with the failure code."""
        ph = fns.phase
        nz, ne = len(ph.states), len(ph.events)
        tau = float(fns.timescale(c, u, p)[0])
        if not (np.isfinite(tau) and tau > 0):
            raise _Fail(fns.timeout_code)
        h = tau / ph.steps_per_scale
        t_max = ph.max_duration * tau
        is_guard = np.array([ev.kind == "guard" for ev in ph.events], dtype=bool)
        k_term = next(i for i, ev in enumerate(ph.events) if ev.terminal)

        def rhs(s, w):
            return fns.flow(w[:nz].tolist(), s, c, u, p)

        def path_check(s, zz):
            code = _first_negative(fns.path_fail(zz.tolist(), s, c, u, p), fns.path_codes)
            if code:
                raise _Fail(code)

        w = np.concatenate([np.asarray(z0, dtype=float), np.asarray(q0, dtype=float)])
        g_start = fns.guards(w[:nz].tolist(), 0.0, c, u, p)
        en_start = fns.enabled(w[:nz].tolist(), 0.0, c, u, p)
        path_check(0.0, w[:nz])
        state = _EventState(positive=g_start > self.event_tol, pending=np.zeros(ne, dtype=bool),
                            fired=np.zeros(ne, dtype=bool))
        if abs(g_start[k_term]) <= self.event_tol and en_start[k_term] > self.enable_tol:
            # the terminal guard at zero at the start: if it is not rising (a forward difference
            # along the flow), the phase would end where it starts: a failure unless it is declared
            # instant, when it ends at once (docs/design-notes.md, "Guards at zero")
            d = 1e-7 * tau
            z_d = w[:nz] + d * np.asarray(rhs(0.0, w), dtype=float)[:nz]
            if fns.guards(z_d.tolist(), d, c, u, p)[k_term] - g_start[k_term] <= 0:
                if not ph.instant:
                    raise _Fail(int(Failure.ZERO_DURATION))
                state.pending[k_term] = True
        declared = [self._tracked(fns, w[:nz, None], np.zeros(1), c, u, p)]   # what the declaration tracks
        continuous = list(declared)
        grazes, s0, origin = 0, 0.0, 0.0        # origin: where the grid restarts (the last event)
        while True:
            if s0 >= t_max:
                if en_start[k_term] > 0 and g_start[k_term] + self.event_tol < 0:
                    raise _Fail(int(Failure.GUARD_STARTS_NEGATIVE))
                raise _Fail(fns.timeout_code)
            sol = self._solve(rhs, s0, min(s0 + max(tau, 4 * h), t_max), w, h)
            pieces = np.linspace(0, 1, SAMPLES_PER_STEP + 1)[:-1]
            times = np.concatenate([a + (b - a) * pieces for a, b in zip(sol.t[:-1], sol.t[1:])] + [sol.t[-1:]])
            W = sol.sol(times)
            W[:, 0] = w
            event = self._first_event(fns, sol, times, W[:nz], state, s0, tau, c, u, p)
            upto = times[-1] if event is None else event[0]
            if fns.track.size:
                grid = origin + h * np.arange(1, int(np.floor((upto - origin) / h)) + 1)
                grid = grid[(grid > s0) & (grid < upto)]
                if len(grid):
                    declared.append(self._tracked(fns, sol.sol(grid)[:nz], grid, c, u, p))
                inside = times <= upto
                continuous.append(self._tracked(fns, W[:nz, inside], times[inside], c, u, p))
            if event is None:
                s0, w = float(times[-1]), sol.y[:, -1].copy()
                continue
            s_e, kind, i = event
            if kind == "path":
                raise _Fail(fns.path_codes[i])
            w_e = sol.sol(s_e)
            s0 = origin = s_e
            if kind == "kink":
                w = w_e
                if fns.track.size:
                    declared.append(self._tracked(fns, w_e[:nz, None], np.array([s_e]), c, u, p))
                continue
            if self._grazes(fns, rhs, s_e, w_e, h, i, c, u, p):
                grazes += 1
            z_e = w_e[:nz]
            firing = [i]
            if ph.events[i].terminal:
                # internal events at the same instant (their guards within event_tol of zero) fire
                # first, in declaration order: the phase ends after them
                g_e = fns.guards(z_e.tolist(), s_e, c, u, p)
                firing = [j for j, ev in enumerate(ph.events) if j != i and ev.kind == "guard" and state.positive[j]
                          and not (ev.once and state.fired[j]) and g_e[j] <= self.event_tol] + [i]
            for j in firing:
                if ph.events[j].once:
                    state.fired[j] = True
                if fns.track.size:
                    declared.append(self._tracked(fns, z_e[:, None], np.array([s_e]), c, u, p))
                if j in fns.resets:
                    z_e = fns.resets[j](z_e.tolist(), s_e, c, u, p)
                path_check(s_e, z_e)
                if fns.track.size:
                    declared.append(self._tracked(fns, z_e[:, None], np.array([s_e]), c, u, p))
            w = np.concatenate([z_e, w_e[nz:]])
            if ph.events[i].terminal:
                track = _combine(ph, declared)
                return z_e, w[nz:], s_e, track, grazes, _gap(track, _combine(ph, continuous + declared))
            # a guard that was positive and is now within event_tol of zero fires next, at this
            # instant (events at one instant fire in turn)
            g_now = fns.guards(z_e.tolist(), s_e, c, u, p)
            state.pending = is_guard & state.positive & (g_now <= 0) & (g_now > -self.event_tol)

    def _solve(self, rhs, s0, s1, w, h):
        """solve_ivp from s0 to s1 with dense output, steps at most h / GRID_SHARE; Radau where
        the chosen method gives up."""
        max_step = h / GRID_SHARE
        sol = solve_ivp(rhs, (s0, s1), w, method=self.method, rtol=self.rtol, atol=self.atol, max_step=max_step,
                        dense_output=True)
        if sol.status < 0 and self.method != "Radau":
            sol = solve_ivp(rhs, (s0, s1), w, method="Radau", rtol=self.rtol, atol=self.atol, max_step=max_step,
                            dense_output=True)
        if sol.status < 0:
            raise RuntimeError(f"{self.model.name}: the reference integration failed at t = {sol.t[-1]}: {sol.message}")
        return sol

    def _first_event(self, fns, sol, times, Z, state: _EventState, s0, tau, c, u, p):
        """(time, kind, index) of the first event or path failure on the samples (None if there is
        none), ``state.positive`` brought up to then.  kind: "guard" (an enabled zero of a guard
        that was positive), "kink" or "path" (a path failure's condition going negative)."""
        ph = fns.phase
        nz, ne = len(ph.states), len(ph.events)
        for i in range(ne):           # guards at zero when the previous event fired: at once, in order
            if state.pending[i] and not (ph.events[i].once and state.fired[i]):
                state.pending[:] = False
                state.positive[i] = False
                return s0, "guard", i
        G = fns.guards.many(list(Z), times, c, u, p) if ne else np.zeros((0, len(times)))
        PF = fns.path_fail.many(list(Z), times, c, u, p) if fns.path_codes else np.zeros((0, len(times)))
        live = np.array([not (ev.kind == "guard" and ev.once and state.fired[i]) for i, ev in enumerate(ph.events)],
                        dtype=bool)
        for j in range(len(times) - 1):
            a, b = times[j], times[j + 1]
            if ne:
                state.positive |= G[:, j] > self.event_tol
            found = []
            for i, ev in enumerate(ph.events):
                g0, g1 = G[i, j], G[i, j + 1]
                if ev.kind == "kink":
                    if g0 > 0 > g1 or g0 < 0 < g1:
                        root = self._root(fns.guards, i, sol, a, b, nz, c, u, p)
                        if root - s0 > 1e-12 * tau:         # not the kink just located
                            found.append((root, 1, i, "kink"))
                elif live[i] and state.positive[i] and g0 > 0 >= g1:
                    found.append((self._root(fns.guards, i, sol, a, b, nz, c, u, p), 0, i, "guard"))
            for k in range(PF.shape[0]):
                if PF[k, j] >= 0 > PF[k, j + 1]:
                    found.append((self._root(fns.path_fail, k, sol, a, b, nz, c, u, p), -1, k, "path"))
            for root, _, i, kind in sorted(found):
                if kind == "guard":
                    state.positive[i] = False            # it crossed zero: it must be positive again
                    zr = sol.sol(root)[:nz]
                    if fns.enabled(zr.tolist(), root, c, u, p)[i] <= self.enable_tol:
                        continue                         # a zero while disabled is no event
                return root, kind, i
        if ne:
            state.positive |= G[:, -1] > self.event_tol
        state.pending[:] = False
        return None

    @staticmethod
    def _root(fn: _Numeric, i, sol, a, b, nz, c, u, p) -> float:
        """The zero of entry i of ``fn`` along the dense solution in [a, b] (a sign change)."""
        def f(s):
            return float(fn(sol.sol(s)[:nz].tolist(), s, c, u, p)[i])
        fa, fb = f(a), f(b)
        if fa == 0:
            return a
        if fb == 0 or fa * fb > 0:
            return b
        return brentq(f, a, b, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)

    def _grazes(self, fns, rhs, s_e, w_e, h, i, c, u, p) -> bool:
        """Whether guard i, continued from its zero without the event, is back above zero within h."""
        nz = len(fns.phase.states)
        sol = solve_ivp(rhs, (s_e, s_e + h), w_e, method=self.method, rtol=self.rtol, atol=self.atol,
                        max_step=h / GRID_SHARE, dense_output=True)
        ts = np.linspace(s_e, sol.t[-1], 4 * SAMPLES_PER_STEP + 1)[1:]
        g = fns.guards.many(list(sol.sol(ts)[:nz]), ts, c, u, p)[i]
        return bool((g > self.event_tol).any())

    @staticmethod
    def _tracked(fns: _PhaseFunctions, Z: np.ndarray, times: np.ndarray, c, u, p) -> np.ndarray:
        """Each tracked output's max or min over the states Z (nz, n) at ``times``."""
        ph = fns.phase
        if not fns.track.size:
            return np.zeros(0)
        V = fns.track.many(list(Z), times, c, u, p).reshape(len(ph.path_outputs), -1)
        return np.array([V[k].max() if kind == "max" else V[k].min() for k, (_, kind, _) in enumerate(ph.path_outputs)])


@dataclass
class _EventState:
    """What a phase's event search carries from one stretch of integration to the next."""

    positive: np.ndarray      #: each guard has been above event_tol since the phase began or its last zero
    pending: np.ndarray       #: guards at zero when the previous event fired (they fire next)
    fired: np.ndarray         #: events declared ``once`` that have fired


def _combine(ph: Phase, values: list[np.ndarray]) -> np.ndarray:
    V = np.array(values).reshape(len(values), len(ph.path_outputs))
    return np.array([V[:, k].max() if kind == "max" else V[:, k].min() for k, (_, kind, _) in enumerate(ph.path_outputs)])


def _gap(declared: np.ndarray, continuous: np.ndarray) -> float:
    if not len(declared):
        return 0.0
    return float(np.max(np.abs(continuous - declared) / np.maximum(np.abs(continuous), 1e-300)))


__all__ = ["ReferenceSimulator", "SimulatedStep"]
