"""Multiple-shooting transcription of one step, from the generated functions of any model.

Thesis 4.3.2.2 and 6.5.1 solve the OCLF problem (eqs 4.6-4.8, 6.5-6.7) by single shooting; this
module writes one step as a multiple-shooting NLP instead (DESIGN.md, ``shooting.py``):

* closed-form phases (the hopper's fall and rise) are explicit expressions;
* each numeric phase is cut into *segments* at its events, in the order given by a
  :class:`Schedule` read off an exact simulation (:func:`trace_step`): internal events with a
  reset (the hopper's compression -> restitution switch, reset applied between segments), kinks
  of the absolute values in the quadratures (so that |.| is integrated piecewise smoothly), and the
  terminal event (take-off);
* a segment has a free duration (a decision variable, in units of the phase's time scale) and
  ``intervals`` shooting intervals of ``substeps`` fixed RK8 steps (the DOP853 tableau); the
  interior interval starts are decision variables tied by continuity (defect) constraints;
* guards as end-of-segment constraints: the ending event's function is zero there; the other
  event functions keep their sign at the nodes in between (no crossing before its turn), except
  events gated by an ``enabled`` condition (they may cross while disabled, e.g. a swing foot
  scuffing at mid-stance), whose condition must hold where they end a segment;
* path failure conditions (e.g. body above the ground) are ``>= 0`` at every node, transition,
  entry and exit failure conditions ``>= 0``; path outputs (e.g. the leg force) are available at
  every node.

The initial guess comes from the exact step map's event times: the transcription's own
discretisation is integrated forward over those segment durations and sampled at the nodes.
Everything is CasADi SX, symbolic in the section state ``x``, the controls ``u`` and the
parameters ``p``, so one transcription serves every start state of an NLP.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from typing import Sequence

import casadi as ca
import numpy as np

from ...errors import InputError
from ...failures import Failure
from ...meta import DeclaredPhase
from ...result import Result
from ...status import Status
from ..infra import registry
from ..infra.deprecation import renamed_keywords
from .integrate import PhaseIntegrator, PhaseTracer, rk_step
from .model import GeneratedModel, ModelFailure, generated_model


# -- schedules: the order of events in each numeric phase ---------------------------------------
@dataclass(frozen=True)
class PhaseSchedule:
    """Events of one numeric phase in the order they occur (the last one ends the phase), and the
    sign of each kink argument before its first zero."""

    phase: str
    events: tuple[str, ...]
    kink_signs: tuple[tuple[str, int], ...] = ()


@dataclass(frozen=True)
class Schedule:
    """One :class:`PhaseSchedule` per numeric phase of the model, in phase order."""

    phases: tuple[PhaseSchedule, ...]

    @property
    def segments(self) -> tuple[tuple[str, str], ...]:
        """(phase, ending event) of every segment, in time order."""
        return tuple((ph.phase, e) for ph in self.phases for e in ph.events)

    def swapped(self, segment: int) -> "Schedule | None":
        """The schedule with the events that start and end ``segment`` exchanged (the neighbour
        across that segment's zero duration), or None if there is no such pair in one phase."""
        k = 0
        for i, ph in enumerate(self.phases):
            n = len(ph.events)
            if k <= segment < k + n:
                j = segment - k
                if j == 0 or j == n - 1:
                    return None    # first segment (starts at the phase start) or ends the phase
                ev = list(ph.events)
                ev[j - 1], ev[j] = ev[j], ev[j - 1]
                new = PhaseSchedule(ph.phase, tuple(ev), ph.kink_signs)
                return Schedule(self.phases[:i] + (new,) + self.phases[i + 1:])
            k += n
        raise InputError(f"segment must be in [0, {k}), got {segment}")

    def without(self, events: set[str]) -> "Schedule":
        """The schedule with ``events`` (e.g. the kinks) no longer cutting segments."""
        return Schedule(tuple(PhaseSchedule(ph.phase, tuple(e for e in ph.events if e not in events),
                                            tuple(k for k in ph.kink_signs if k[0] not in events))
                              for ph in self.phases))

    def describe(self) -> str:
        return "; ".join(f"{ph.phase}: {' -> '.join(ph.events)}" for ph in self.phases)


@dataclass(frozen=True)
class Mesh:
    """Shooting intervals per segment and RK8 steps per interval."""

    intervals: int = 3
    substeps: int = 2

    def __post_init__(self):
        for name in ("intervals", "substeps"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or v < 1:
                raise InputError(f"Mesh.{name} must be an integer >= 1, got {v!r}")


@dataclass(frozen=True)
class StepTrace:
    """An exact simulation's event schedule and segment durations (s), or its failure."""

    failure: Failure | ModelFailure
    schedule: Schedule | None
    durations: np.ndarray

    @property
    def ok(self) -> bool:
        return self.failure == Failure.NONE

    def without(self, events: set[str]) -> "StepTrace":
        """The same step with ``events`` no longer cutting segments (their durations merged into
        the following segment)."""
        if self.schedule is None:
            return self
        d, acc = [], 0.0
        for (_, ev), dur in zip(self.schedule.segments, self.durations):
            acc += dur
            if ev not in events:
                d.append(acc)
                acc = 0.0
        return StepTrace(self.failure, self.schedule.without(events), np.array(d))


class _Tracer:
    """Exact simulation of one step (the same event-located RK8 as the step map) that records
    the order and times of the events of every numeric phase."""

    def __init__(self, model: GeneratedModel):
        self.model = model
        self.tracers = {ph.name: PhaseTracer(PhaseIntegrator(model, i))
                        for i, ph in enumerate(model.meta.phases) if ph.is_numeric}

    def __call__(self, x, u, p) -> StepTrace:
        m, fns = self.model, self.model.functions
        none = np.zeros(0)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u)) and np.all(np.isfinite(p))):
            return StepTrace(Failure.NON_FINITE_INPUT, None, none)
        c = fns["constants"](x, u, p)
        z, fail = fns["entry"](x, u, p, c)
        code = _first_negative(m, fail, m.meta.entry_failures)
        if code:
            return StepTrace(code, None, none)
        q = np.zeros(len(m.meta.quadratures))
        phases, durations = [], []
        for ph in m.meta.phases:
            name = ph.name
            if ph.is_numeric:
                tr = self.tracers[name](z, q, c, u, p)
                if tr.fail:
                    return StepTrace(m.failure(tr.fail), None, none)
                phases.append(self._phase_schedule(ph, tr, c, u, p))
                durations += list(np.diff(np.r_[0.0, tr.t[tr.event >= 0]]))
                z_end, dur = tr.z[-1], tr.t[-1]
            else:
                dur, z_end = fns[f"{name}_solution"](z, c, u, p)
            z, fail = fns[f"{name}_transition"](z_end, dur, c, u, p)
            code = _first_negative(m, fail, ph.transition_failures)
            if code:
                return StepTrace(code, None, none)
        code = _first_negative(m, fns["exit_failures"](z, u, p, c), m.meta.exit_failures)
        if code:
            return StepTrace(code, None, none)
        return StepTrace(Failure.NONE, Schedule(tuple(phases)), np.array(durations))

    def _phase_schedule(self, ph: DeclaredPhase, tr, c, u, p) -> PhaseSchedule:
        names = [e.name for e in ph.events]
        order = tuple(names[i] for i in tr.event[tr.event >= 0])
        events = self.model.functions[f"{ph.name}_events"]
        signs = []
        for i, e in enumerate(ph.events):
            if e.is_kink:
                hits = np.flatnonzero(tr.event == i)
                # the last recorded state before the kink's first zero (the phase end if none)
                j = hits[0] - 1 if hits.size else len(tr.t) - 1
                g = float(np.asarray(events(tr.z[j], tr.t[j], c, u, p)[0]).ravel()[i])
                signs.append((e.name, int(np.sign(g))))
        return PhaseSchedule(ph.name, order, tuple(signs))


def _first_negative(model: GeneratedModel, values, names) -> Failure | ModelFailure:
    """The failure named first in ``names`` whose condition in ``values`` is negative (built-in
    or model-declared, decoded by the model), else ``Failure.NONE``."""
    v = np.asarray(values, dtype=float).ravel()
    for i, code in enumerate(model.failure_codes(names)):
        if not v[i] >= 0:
            return model.failure(code)
    return Failure.NONE


def _tracer(model: GeneratedModel) -> _Tracer:
    return registry.get("step_tracer", model, (), lambda: _Tracer(model))


@renamed_keywords(p="parameters")
def trace_step(model: GeneratedModel | str, x, u, parameters=None) -> StepTrace:
    """Simulate one step exactly and return its event schedule and segment durations
    (``parameters``: a vector, or None for the model's defaults)."""
    m = generated_model(model)
    xv = m.as_vector("state", x, m.nx)
    uv = m.as_vector("controls", u, m.nu)
    pv = m.parameter_vector() if parameters is None else m.as_vector("parameters", parameters, m.np)
    return _tracer(m)(xv, uv, pv)


# -- the transcription ---------------------------------------------------------------------------
@dataclass(frozen=True)
class StepTranscription:
    """One step as NLP pieces, symbolic (SX) in the section state ``x``, controls ``u`` and
    parameters ``p``.

    Decision variables ``w`` (segment durations in units of the phase time scale, then interior
    node states) with bounds ``lbw <= w <= ubw``; constraints ``lbg <= g <= ubg``; the next
    section state ``x_next``, the outputs ``y`` (ordered as ``model.output_names``), the phase
    durations ``T``, the quadratures ``q``, and each path output at every node (``path``).
    """

    model: GeneratedModel = field(repr=False)
    schedule: Schedule
    mesh: Mesh
    x: ca.SX = field(repr=False)
    u: ca.SX = field(repr=False)
    p: ca.SX = field(repr=False)
    w: ca.SX = field(repr=False)
    lbw: np.ndarray = field(repr=False)
    ubw: np.ndarray = field(repr=False)
    w_names: tuple[str, ...] = field(repr=False)
    g: ca.SX = field(repr=False)
    lbg: np.ndarray = field(repr=False)
    ubg: np.ndarray = field(repr=False)
    g_names: tuple[str, ...] = field(repr=False)
    x_next: ca.SX = field(repr=False)
    y: ca.SX = field(repr=False)
    T: ca.SX = field(repr=False)
    q: ca.SX = field(repr=False)
    path: dict = field(repr=False)
    duration_index: tuple[int, ...] = field(repr=False)
    segment_durations: ca.SX = field(repr=False)
    guess_function: ca.Function = field(repr=False)

    def output(self, name: str) -> ca.SX:
        names = self.model.output_names
        if name not in names:
            raise InputError(f"{self.model.name}: unknown output {name!r}; outputs: {names}")
        return self.y[names.index(name)]

    @property
    def cut_free(self) -> set[str]:
        """Events of the model that do not cut segments here (kinks, when not split); a kink
        that does not occur in the step keeps its sign and is not one of them."""
        present = {e for _, e in self.schedule.segments} | {k for ph in self.schedule.phases for k, _ in ph.kink_signs}
        return {e.name for ph in self.model.meta.phases if ph.is_numeric
                for e in ph.events if e.name not in present}

    def seconds(self, u, p, w) -> np.ndarray:
        """Segment durations (s) of decision variables ``w``."""
        f = ca.Function("segment_seconds", [self.u, self.p, self.w], [self.segment_durations])
        return np.asarray(f(u, p, w), dtype=float).ravel()

    def guess(self, x, u, p, durations) -> np.ndarray:
        """Decision variables from segment durations (s): the discretisation integrated forward."""
        return np.asarray(self.guess_function(x, u, p, durations), dtype=float).ravel()

    def initial_guess(self, x, u, p) -> np.ndarray | None:
        """``w`` sampled from the exact step at (x, u, p); None if that step fails or follows
        another schedule."""
        tr = trace_step(self.model, x, u, p).without(self.cut_free)
        if not tr.ok or tr.schedule != self.schedule:
            return None
        return self.guess(x, u, p, tr.durations)

    def functions(self) -> ca.Function:
        """(x, u, p, w) -> (g, x_next, y, T, q): evaluate the transcription numerically."""
        return ca.Function("transcription", [self.x, self.u, self.p, self.w],
                           [self.g, self.x_next, self.y, self.T, self.q],
                           ["x", "u", "p", "w"], ["g", "x_next", "y", "T", "q"])


class _Builder:
    """Writes the transcription; with ``forward=True`` every node variable is replaced by its
    prediction, which gives the initial guess as a function of the segment durations."""

    def __init__(self, model: GeneratedModel, schedule: Schedule, mesh: Mesh, forward: bool):
        self.m, self.fns, self.schedule, self.mesh, self.forward = model, model.functions, schedule, mesh, forward
        self.x = ca.SX.sym("x", model.nx)
        self.u = ca.SX.sym("u", model.nu)
        self.p = ca.SX.sym("p", model.np)
        self.d = ca.SX.sym("d", len(schedule.segments))      # forward mode: durations (s)
        self.w, self.lbw, self.ubw, self.w_names, self.values = [], [], [], [], []
        self.g, self.lbg, self.ubg, self.g_names = [], [], [], []
        self.path_values: dict[str, list] = {}
        self.duration_index: list[int] = []
        self.seconds: list = []

    # -- variables and constraints --------------------------------------------------------------
    def var(self, name: str, value: ca.SX, lb, ub) -> ca.SX:
        n = value.numel()
        sym = ca.SX.sym(name, n)
        self.w.append(sym)
        self.values.append(value)
        self.lbw += list(np.broadcast_to(lb, n))
        self.ubw += list(np.broadcast_to(ub, n))
        self.w_names += [f"{name}[{i}]" for i in range(n)] if n > 1 else [name]
        return value if self.forward else sym

    def constrain(self, name: str, expr, lb, ub) -> None:
        if self.forward:
            return
        expr = ca.vec(ca.SX(expr))
        n = expr.numel()
        if n == 0:
            return
        self.g.append(expr)
        self.lbg += list(np.broadcast_to(lb, n))
        self.ubg += list(np.broadcast_to(ub, n))
        self.g_names += [f"{name}[{i}]" for i in range(n)] if n > 1 else [name]

    def nonnegative(self, name: str, expr) -> None:
        self.constrain(name, expr, 0.0, np.inf)

    # -- the step -------------------------------------------------------------------------------
    def build(self):
        m, fns = self.m, self.fns
        x, u, p = self.x, self.u, self.p
        c = fns["constants"](x, u, p)
        z, fail = fns["entry"](x, u, p, c)
        self.nonnegative("entry_failures", fail)
        q = ca.SX.zeros(len(m.meta.quadratures))
        numeric = iter(self.schedule.phases)
        seg0 = 0
        ends, durations, tracks = [], [], []
        for i, ph in enumerate(m.meta.phases):
            name = ph.name
            if ph.is_numeric:
                sched = next(numeric, None)
                if sched is None or sched.phase != name:
                    raise InputError(f"schedule: expected a PhaseSchedule for phase {name!r}, got "
                                     f"{None if sched is None else sched.phase!r}")
                z_end, q, dur, track, seg0 = self.numeric_phase(i, ph, sched, z, q, c, seg0)
                tracks.append(track)
            else:
                dur, z_end = fns[f"{name}_solution"](z, c, u, p)
            z, fail = fns[f"{name}_transition"](z_end, dur, c, u, p)
            self.nonnegative(f"{name}.transition_failures", fail)
            ends.append(ca.vertcat(*[z_end[j] for j in ph.final_states]) if ph.final_states else ca.SX(0, 1))
            durations.append(dur)
        if next(numeric, None) is not None:
            raise InputError("schedule: more PhaseSchedules than numeric phases")
        x_next = z
        self.nonnegative("exit_failures", fns["exit_failures"](x_next, u, p, c))
        T = ca.vertcat(*durations)
        track = ca.vertcat(*tracks) if tracks else ca.SX(0, 1)
        y = fns["outputs"](x, u, p, c, *ends, T, q, track)
        return x_next, y, T, q

    def numeric_phase(self, index, ph, sched: PhaseSchedule, z, q, c, seg0):
        fns, u, p, mesh = self.fns, self.u, self.p, self.mesh
        name = ph.name
        ev_meta = ph.events
        ev_names = [e.name for e in ev_meta]
        for e in sched.events:
            if e not in ev_names:
                raise InputError(f"schedule: phase {name} has no event {e!r}; events: {ev_names}")
        terminal = [ev_meta[ev_names.index(e)].terminal for e in sched.events]
        if not sched.events or not terminal[-1] or any(terminal[:-1]):
            raise InputError(f"schedule: phase {name} must end with its terminal event and only there, "
                             f"got {sched.events}")
        flow, events = fns[f"{name}_flow"], fns[f"{name}_events"]
        tau = fns[f"{name}_timescale"](c, u, p)
        nz = len(ph.states)
        # an event gated by an 'enabled' condition (e.g. a foot strike that counts only ahead of
        # the stance foot) may cross zero while disabled (scuffing): no sign constraints on it at
        # the nodes, and where it ends a segment its condition must hold (enabled >= 0)
        gated = set(_gated_events(events, ev_names, nz, c.numel(), self.m))
        dyn = _moving_states(flow, nz, c.numel(), self.m)
        interval = _interval_function(flow, nz, c.numel(), self.m, mesh.substeps)
        henon = [_henon_function(flow, events, i, nz, c.numel(), self.m, mesh.substeps) for i in range(len(ev_meta))]
        sign = {e.name: (1 if e.is_guard else 0) for e in ev_meta}
        sign.update(dict(sched.kink_signs))
        for e in ev_meta:     # a kink that does not cut segments may lie anywhere in one
            if (e.is_kink and e.name not in sched.events) or e.name in gated:
                sign[e.name] = 0
        track_kinds = [o.kind for o in ph.path_outputs]
        tracked = [[] for _ in track_kinds]

        def at_node(label, zn, tn, check_events, skip=()):
            pf, tr = fns[f"{name}_path"](zn, tn, c, u, p)
            self.nonnegative(f"{label}.path_failures", pf)
            for k in range(len(track_kinds)):
                tracked[k].append(tr[k])
            if check_events:
                g = events(zn, tn, c, u, p)[0]
                keep = [sign[e] * g[j] for j, e in enumerate(ev_names) if sign[e] != 0 and e not in skip]
                if keep:
                    self.nonnegative(f"{label}.event_signs", ca.vertcat(*keep))

        t = ca.SX(0)
        at_node(f"{name}.start", z, t, False)
        for k, ev in enumerate(sched.events):
            s = seg0 + k
            label = f"{name}.{k}:{ev}"
            d = self.var(f"{label}.duration", self.d[s] / tau, 0.0, float(ph.max_duration))
            self.duration_index.append(sum(v.numel() for v in self.w) - 1)
            self.seconds.append(tau * d)
            h = tau * d / mesh.intervals
            # no sign constraints on the events that start and end this segment (and at its end,
            # on the next one): the landing step and d >= 0 imply them, and with them a segment
            # shrinking to zero length would make the active constraints linearly dependent
            local = (ev,) + sched.events[k - 1:k] if k else (ev,)
            zj = z
            for j in range(mesh.intervals - 1):
                z_pred, dq = interval(zj, t, c, u, p, h)
                q = q + dq
                t = t + h
                v = self.var(f"{label}.node{j + 1}", z_pred[dyn], -np.inf, np.inf)
                self.constrain(f"{label}.defect{j + 1}", v - z_pred[dyn], 0.0, 0.0)
                zj = _replace(z_pred, dyn, v)
                at_node(f"{label}.node{j + 1}", zj, t, True, skip=local)
            # the last interval lands on the event (a Henon step in the event function's value),
            # so the segment ends exactly where its event function is zero; its time span is
            # tied to the mesh step instead
            i_ev = ev_names.index(ev)
            zj, dq, dt = henon[i_ev](zj, t, c, u, p)
            q = q + dq
            t = t + dt
            self.constrain(f"{label}.mesh", dt - h, 0.0, 0.0)
            if ev in gated:
                self.nonnegative(f"{label}.enabled", events(zj, t, c, u, p)[2][i_ev])
            at_node(f"{label}.end", zj, t, True, skip=local + sched.events[k + 1:k + 2])
            e_meta = ev_meta[i_ev]
            if e_meta.is_kink:
                sign[ev] = -sign[ev]
            elif e_meta.once:
                sign[ev] = 0
            else:
                sign[ev] = 0     # a repeating guard is negative right after its zero: no sign known
            if e_meta.has_reset:
                zj = fns[f"{name}_reset_{ev}"](zj, t, c, u, p)
                _, tr = fns[f"{name}_path"](zj, t, c, u, p)
                for kk in range(len(track_kinds)):
                    tracked[kk].append(tr[kk])
            z = zj
        for (o, kind), vals in zip(zip(ph.path_outputs, track_kinds), tracked):
            self.path_values.setdefault(o.name, []).extend(vals)
        track = ca.vertcat(*[(ca.mmax if kind == "max" else ca.mmin)(ca.vertcat(*vals))
                             for kind, vals in zip(track_kinds, tracked)]) if tracked else ca.SX(0, 1)
        return z, q, t, track, seg0 + len(sched.events)


def _gated_events(events: ca.Function, names: list[str], nz: int, nc: int, m: GeneratedModel) -> list[str]:
    """Events whose 'enabled' output is not identically 1."""
    _, _, en = events(ca.SX.sym("z", nz), ca.SX.sym("t"), ca.SX.sym("c", nc), ca.SX.sym("u", m.nu), ca.SX.sym("p", m.np))
    return [n for i, n in enumerate(names) if not ca.SX(en[i]).is_one()]


def _moving_states(flow: ca.Function, nz: int, nc: int, m: GeneratedModel) -> list[int]:
    """Indices of the phase states whose flow is not identically zero (the rest stay constant
    within a segment and are carried as expressions, not decision variables)."""
    dz, _ = flow(ca.SX.sym("z", nz), ca.SX.sym("t"), ca.SX.sym("c", nc), ca.SX.sym("u", m.nu), ca.SX.sym("p", m.np))
    return [i for i in range(nz) if not ca.SX(dz[i]).is_zero()]


def _interval_function(flow: ca.Function, nz: int, nc: int, m: GeneratedModel, substeps: int) -> ca.Function:
    """(z, t, c, u, p, h) -> (z after ``substeps`` RK8 steps of h/substeps, quadrature increment)."""
    z, t, c = ca.SX.sym("z", nz), ca.SX.sym("t"), ca.SX.sym("c", nc)
    u, p, h = ca.SX.sym("u", m.nu), ca.SX.sym("p", m.np), ca.SX.sym("h")
    nq = flow.size1_out(1)

    def f(w):
        dz, dq = flow(w[:nz], w[nz + nq], c, u, p)
        return ca.vertcat(dz, dq, 1)

    w = ca.vertcat(z, ca.SX.zeros(nq), t)
    for _ in range(substeps):
        w = rk_step(f, w, h / substeps)
    return ca.Function("interval", [z, t, c, u, p, h], [w[:nz], w[nz:nz + nq]])


def _henon_function(flow: ca.Function, events: ca.Function, index: int, nz: int, nc: int, m: GeneratedModel,
                    substeps: int) -> ca.Function:
    """(z, t, c, u, p) -> (z, quadrature increment, time span) at the zero of event ``index``:
    ``substeps`` RK8 steps of dw/dg = f(w) / gdot(w) from g(z) to 0 (Henon 1982), as the
    step map's integrator lands on its events."""
    z, t, c = ca.SX.sym("z", nz), ca.SX.sym("t"), ca.SX.sym("c", nc)
    u, p = ca.SX.sym("u", m.nu), ca.SX.sym("p", m.np)
    nq = flow.size1_out(1)

    def f(w):
        dz, dq = flow(w[:nz], w[nz + nq], c, u, p)
        _, gdot, _ = events(w[:nz], w[nz + nq], c, u, p)
        return ca.vertcat(dz, dq, 1) / gdot[index]

    g0 = events(z, t, c, u, p)[0][index]
    w = ca.vertcat(z, ca.SX.zeros(nq), t)
    for _ in range(substeps):
        w = rk_step(f, w, -g0 / substeps)
    return ca.Function("henon", [z, t, c, u, p], [w[:nz], w[nz:nz + nq], w[nz + nq] - t])


def _replace(z: ca.SX, idx: list[int], v: ca.SX) -> ca.SX:
    parts = [z[i] for i in range(z.numel())]
    for k, i in enumerate(idx):
        parts[i] = v[k]
    return ca.vertcat(*parts)


def _transcribe(model: GeneratedModel, schedule: Schedule, mesh: Mesh) -> StepTranscription:
    """The transcription of ``schedule`` on ``mesh`` (built once per process; the 64 last used kept)."""
    return registry.get("step_transcription", model, (schedule, mesh),
                        lambda: _build_transcription(model, schedule, mesh), keep=64)


def _build_transcription(model: GeneratedModel, schedule: Schedule, mesh: Mesh) -> StepTranscription:
    b = _Builder(model, schedule, mesh, forward=False)
    x_next, y, T, q = b.build()
    f = _Builder(model, schedule, mesh, forward=True)
    f.build()
    guess = ca.Function("shooting_guess", [f.x, f.u, f.p, f.d], [ca.vertcat(*f.values)], ["x", "u", "p", "durations"], ["w"])
    path = {k: ca.vertcat(*v) for k, v in b.path_values.items()}
    return StepTranscription(
        model=model, schedule=schedule, mesh=mesh, x=b.x, u=b.u, p=b.p, w=ca.vertcat(*b.w),
        lbw=np.array(b.lbw, dtype=float), ubw=np.array(b.ubw, dtype=float), w_names=tuple(b.w_names),
        g=ca.vertcat(*b.g) if b.g else ca.SX(0, 1), lbg=np.array(b.lbg, dtype=float), ubg=np.array(b.ubg, dtype=float),
        g_names=tuple(b.g_names), x_next=x_next, y=y, T=T, q=q, path=path,
        duration_index=tuple(b.duration_index), segment_durations=ca.vertcat(*b.seconds), guess_function=guess)


def transcribe(model: GeneratedModel | str, schedule: Schedule, mesh: Mesh | None = None) -> StepTranscription:
    """The multiple-shooting transcription of one step of ``model`` for ``schedule`` (cached):
    each phase cut into intervals, the events as segment ends with free durations.

    Parameters
    ----------
    model : GeneratedModel or str
        A loaded model or a built-in name.
    schedule : Schedule
        The step's event order (e.g. ``trace_step(...).schedule``).
    mesh : Mesh, optional
        Intervals per segment and RK8 steps per interval.

    Returns
    -------
    StepTranscription
        Decision variables, defect and guard constraints, and the step's outputs as CasADi expressions.

    Raises
    ------
    ValueError
        ``schedule`` is not a :class:`Schedule`.

    See Also
    --------
    fixed_point : ``formulation="multiple"`` uses it.
    MultipleShooting : the OCLF's transcription built on it.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> from stepmap.optim.core.shooting import trace_step
    >>> schedule = trace_step("hopper", [5.0, 1.3], [0.35, 0.0, 0.0]).schedule
    >>> schedule.segments
    (('stance', 'switch'), ('stance', 'max_compression'), ('stance', 'takeoff'))
    >>> step = so.transcribe("hopper", schedule)
    >>> type(step).__name__
    'StepTranscription'
    """
    m = generated_model(model)
    if not isinstance(schedule, Schedule):
        raise InputError(f"schedule must be a Schedule (e.g. trace_step(...).schedule), got {type(schedule).__name__}")
    return _transcribe(m, schedule, mesh or Mesh())


# -- periodic steps on the transcription ----------------------------------------------------------
@dataclass(frozen=True)
class PeriodicOrbit(Result):
    """A periodic step of the transcription: x_next(x, u, w) = x with every equality constraint
    (defects, mesh steps, guards at the segment ends) satisfied (a :class:`~stepmap.result.Result`).
    ``status``: ``SOLVED`` is the rootfinder's verdict on the transcription only (re-simulate on
    the exact map to certify it), ``MAX_ITERATIONS`` at its iteration limit, ``STEP_FAILED`` when
    the exact step from the guess fails (``failure`` says how: there is no event schedule), else
    ``FAILED``; ``message``: the rootfinder's return status."""

    x: np.ndarray
    u: np.ndarray
    w: np.ndarray = field(repr=False)
    iterations: int
    failure: Failure = Failure.NONE
    schedule: Schedule | None = None
    mesh: Mesh | None = None


@renamed_keywords(p="parameters")
def matched_mesh(model: GeneratedModel | str, trace: StepTrace, x, u, parameters, substeps: int = 4) -> Mesh:
    """A mesh as accurate as the exact step map: in every segment at least as many intervals as
    the map takes RK8 steps there (step tau / steps_per_scale of its phase), each of ``substeps``
    RK8 steps.  The substeps matter because the last interval of a segment is one Henon step in
    the event function over a whole interval (the map's spans a fraction of a step only)."""
    m = generated_model(model)
    if not trace.ok:
        raise InputError(f"trace: the step fails ({trace.failure.name}); it has no segments")
    fns, p = m.functions, parameters
    c = fns["constants"](x, u, p)
    phases = {ph.name: ph for ph in m.meta.phases}
    steps = 1
    for (phase, _), dur in zip(trace.schedule.segments, trace.durations):
        h = float(fns[f"{phase}_timescale"](c, u, p)) / phases[phase].steps_per_scale
        steps = max(steps, int(np.ceil(dur / h)))
    return Mesh(intervals=max(2, steps), substeps=substeps)


@renamed_keywords(p="parameters")
def periodic_orbit(model: GeneratedModel | str, x, u, parameters, free_controls: Sequence[str] = (), *,
                   tol: float = 1e-11, max_iter: int = 40, mesh: Mesh | None = None) -> PeriodicOrbit:
    """Solve the periodicity condition on the multiple-shooting transcription of the step.

    The schedule and the initial guess come from the exact step at (x, u, p) (:func:`trace_step`);
    the unknowns are the section state (``free_controls`` empty) or the free controls (as many as
    states), the segment durations and the interior node states; the equations are the
    transcription's equality constraints and x_next = x.  CasADi's Newton ``rootfinder`` solves
    them (sparse LU of the exact Jacobian); the inequality constraints are not imposed (the exact
    map re-checks them).

    Parameters
    ----------
    model : GeneratedModel or str
    x, u, parameters : array_like
        The start (state, controls, parameters).
    free_controls : sequence of str
        Names of the free controls (empty: the state is free).
    tol, max_iter : float, int
        The rootfinder's absolute tolerance and iterations.
    mesh : Mesh, optional
        Default :func:`matched_mesh`.

    Returns
    -------
    PeriodicOrbit
    """
    t0 = time.perf_counter()
    m = generated_model(model)
    x, u, p = (np.asarray(v, dtype=float) for v in (x, u, parameters))
    if not isinstance(free_controls, str) and any(isinstance(n, (int, np.integer)) for n in free_controls):
        warnings.warn("periodic_orbit: free_controls by index is deprecated, pass control names", DeprecationWarning,
                      stacklevel=3)
        free_controls = [m.control_names[n] if isinstance(n, (int, np.integer)) and 0 <= n < m.nu else n
                         for n in free_controls]
    unknown = [n for n in free_controls if n not in m.control_names]
    if unknown or isinstance(free_controls, str):
        raise InputError(f"free_controls: names of controls {m.control_names} expected, got {free_controls!r}")
    tr = trace_step(m, x, u, p)
    if not tr.ok:
        return PeriodicOrbit(x, u, np.zeros(0), 0, tr.failure, status=Status.STEP_FAILED,
                             message=f"the step from the guess fails ({tr.failure.name})",
                             seconds=time.perf_counter() - t0)
    mesh = mesh or matched_mesh(m, tr, x, u, p)
    T = transcribe(m, tr.schedule, mesh)
    w0 = T.guess(x, u, p, tr.durations)
    free = tuple(m.control_names.index(n) for n in free_controls)
    if free and len(free) != m.nx:
        raise InputError(f"free_controls: a square problem needs {m.nx} free controls, got {len(free)}")
    solver = _periodic_solver(m, tr.schedule, mesh, free, float(tol), int(max_iter))
    v0 = np.r_[u[list(free)] if free else x, w0]
    vs = np.asarray(solver(v0, np.r_[x, u, p]), dtype=float).ravel()
    stats = solver.stats()
    xo, uo = x.copy(), u.copy()
    if free:
        uo[list(free)] = vs[:m.nx]
    else:
        xo = vs[:m.nx]
    iterations = int(stats.get("iter_count", 0))
    if bool(stats.get("success", False)) and bool(np.all(np.isfinite(vs))):
        status = Status.SOLVED
    else:
        status = Status.MAX_ITERATIONS if iterations >= max_iter else Status.FAILED
    return PeriodicOrbit(xo, uo, vs[m.nx:], iterations, schedule=tr.schedule, mesh=mesh, status=status,
                         message=str(stats.get("return_status", "")), seconds=time.perf_counter() - t0)


def _periodic_solver(m: GeneratedModel, schedule: Schedule, mesh: Mesh, free: tuple[int, ...], tol: float,
                     max_iter: int) -> ca.Function:
    """The rootfinder (v, par) -> v* of :func:`periodic_orbit`: v = (state or free controls, w),
    par = (x, u, p); built once per process (the 32 last used kept)."""
    return registry.get("periodic_solver", m, (schedule, mesh, free, tol, max_iter),
                        lambda: _build_periodic_solver(m, schedule, mesh, free, tol, max_iter), keep=32)


def _build_periodic_solver(m: GeneratedModel, schedule: Schedule, mesh: Mesh, free: tuple[int, ...], tol: float,
                           max_iter: int) -> ca.Function:
    T = _transcribe(m, schedule, mesh)
    eq = np.flatnonzero(T.lbg == T.ubg)
    step = ca.Function("periodic_residual", [T.x, T.u, T.p, T.w],
                       [ca.vertcat(T.g[eq.tolist()] - T.lbg[eq], T.x_next - T.x)])
    v, par = ca.SX.sym("v", m.nx + T.w.numel()), ca.SX.sym("par", m.nx + m.nu + m.np)
    xs, us, ps = par[:m.nx], ca.SX(par[m.nx:m.nx + m.nu]), par[m.nx + m.nu:]
    if free:
        for j, i in enumerate(free):
            us[i] = v[j]
    else:
        xs = v[:m.nx]
    residual = ca.Function("periodic_orbit", [v, par], [step(xs, us, ps, v[m.nx:])])
    return ca.rootfinder("periodic_orbit_newton", "newton", residual,
                         {"abstol": tol, "max_iter": max_iter, "error_on_fail": False})


__all__ = ["Mesh", "PeriodicOrbit", "matched_mesh", "periodic_orbit", "PhaseSchedule", "Schedule", "StepTrace", "StepTranscription", "trace_step", "transcribe"]
