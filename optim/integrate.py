"""Event-located integration of one numeric phase, as a CasADi graph.

Fixed-step 8th-order Runge-Kutta (the Dormand-Prince 8(5,3) tableau that scipy's DOP853 uses,
without its error control) over a grid h = time_scale / steps_per_scale, inside a CasADi
``fold`` of a fixed number of iterations.  Each iteration is a short-circuit conditional:
after the phase has ended (or failed) it does nothing.  When a guard crosses zero within a step
(or a kink argument changes sign), the step is replaced by one Henon step: the same RK stages
integrate dz/dg = f(z) / gdot(z) from the last grid state to g = 0, which lands on the event
exactly (Henon 1982).  The event state therefore depends smoothly on the start state, and
automatic differentiation through the graph gives saltation-correct Jacobians.  Internal events
apply their reset (e.g. the compression -> restitution force switch) and integration goes on
from the event state.

Path failure conditions are checked at every grid and event state (as the thesis checks "at each
integration step"); path outputs (maxima/minima) are tracked there too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ..failures import Failure
from .model import Model

ENGINE_VERSION = "integrate/1"
_BIG = 1e300


@lru_cache(maxsize=1)
def tableau() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, b, c) of the 12-stage 8th-order Dormand-Prince method (scipy's DOP853 coefficients)."""
    from scipy.integrate._ivp import dop853_coefficients as dc

    n = dc.N_STAGES
    return np.asarray(dc.A[:n, :n]), np.asarray(dc.B[:n]), np.asarray(dc.C[:n])


def rk_step(f, w, h):
    """One explicit RK8 step of dw/ds = f(w) with step h (SX or MX expressions)."""
    A, b, _ = tableau()
    k = []
    for i in range(len(b)):
        wi = w
        for j in range(i):
            if A[i, j] != 0.0:
                wi = wi + (h * float(A[i, j])) * k[j]
        k.append(f(wi))
    out = w
    for i, bi in enumerate(b):
        if bi != 0.0:
            out = out + (h * float(bi)) * k[i]
    return out


@dataclass(frozen=True)
class PhaseLayout:
    """Sizes and failure codes of one numeric phase's fold carry."""

    nz: int
    nq: int
    n_events: int
    n_track: int
    iterations: int
    steps_per_scale: int
    path_codes: tuple[int, ...]
    timeout_code: int
    track_kinds: tuple[str, ...]

    @property
    def nw(self) -> int:
        return self.nz + self.nq + 1

    @property
    def size(self) -> int:
        return self.nw + 2 + 2 * self.n_events + self.n_track


class PhaseIntegrator:
    """Builds the fold that integrates one numeric phase of ``model``."""

    def __init__(self, model: Model, index: int):
        self.model = model
        self.meta = model.meta["phases"][index]
        if self.meta["kind"] != "numeric":
            raise ValueError(f"phase {self.meta['name']} is not numeric")
        name = self.meta["name"]
        fns = model.functions
        self.flow = fns[f"{name}_flow"]
        self.events = fns[f"{name}_events"]
        self.path = fns[f"{name}_path"]
        self.timescale = fns[f"{name}_timescale"]
        self.resets = {ev["name"]: fns[f"{name}_reset_{ev['name']}"] for ev in self.meta["events"] if ev["has_reset"]}
        nz = len(self.meta["states"])
        nq = len(model.meta["quadratures"])
        ne = len(self.meta["events"])
        # every event and every repeat of a kink costs one iteration; leave room for them
        iters = int(math.ceil(self.meta["max_duration"] * self.meta["steps_per_scale"])) + 4 * ne + 8
        self.layout = PhaseLayout(
            nz=nz, nq=nq, n_events=ne, n_track=len(self.meta["path_outputs"]), iterations=iters,
            steps_per_scale=self.meta["steps_per_scale"],
            path_codes=tuple(model.failure_codes(self.meta["path_failures"])),
            timeout_code=int(Failure[self.meta["timeout_failure"]]),
            track_kinds=tuple(p["kind"] for p in self.meta["path_outputs"]))
        self.nc = self.flow.size1_in(2)
        self.fold = self._build_fold()

    # -- pieces (SX) ---------------------------------------------------------------------
    def _aug_flow(self, c, u, p):
        """w = [z; q; t] -> dw/dt."""
        L = self.layout

        def f(w):
            dz, dq = self.flow(w[:L.nz], w[L.nw - 1], c, u, p)
            return ca.vertcat(dz, dq, 1)
        return f

    def _build_fold(self) -> ca.Function:
        L = self.layout
        ev = self.meta["events"]
        carry = ca.MX.sym("carry", L.size)
        par = ca.MX.sym("par", self.nc + self.model.nu + self.model.np + 1)
        step = ca.Function(f"{self.meta['name']}_iteration", [carry, par], [self._iteration(carry, par, ev)])
        self.iteration = step
        return step.fold(L.iterations)

    def _split(self, carry):
        L = self.layout
        w = carry[:L.nw]
        done = carry[L.nw]
        fail = carry[L.nw + 1]
        fired = carry[L.nw + 2:L.nw + 2 + L.n_events]
        cool = carry[L.nw + 2 + L.n_events:L.nw + 2 + 2 * L.n_events]
        track = carry[L.nw + 2 + 2 * L.n_events:]
        return w, done, fail, fired, cool, track

    def _par(self, par):
        nc, nu = self.nc, self.model.nu
        return par[:nc], par[nc:nc + nu], par[nc + nu:nc + nu + self.model.np], par[-1]

    def _iteration(self, carry, par, ev_meta) -> ca.MX:
        """carry -> carry after one grid step or one event (nothing once done)."""
        L = self.layout
        # SX kernels for this phase
        w_s = ca.SX.sym("w", L.nw)
        c_s, u_s, p_s = ca.SX.sym("c", self.nc), ca.SX.sym("u", self.model.nu), ca.SX.sym("p", self.model.np)
        h_s = ca.SX.sym("h")
        f = self._aug_flow(c_s, u_s, p_s)
        z_s, t_s = w_s[:L.nz], w_s[L.nw - 1]
        w1 = rk_step(f, w_s, h_s)
        g0, _, _ = self.events(z_s, t_s, c_s, u_s, p_s)
        g1, _, en1 = self.events(w1[:L.nz], w1[L.nw - 1], c_s, u_s, p_s)
        fired_s = ca.SX.sym("fired", L.n_events)
        cool_s = ca.SX.sym("cool", L.n_events)   # 1 for the event just located: not again this step
        crossed, frac = [], []
        for i, e in enumerate(ev_meta):
            if e["kind"] == "guard":
                cr = ca.logic_and(ca.logic_and(g0[i] > 0, g1[i] <= 0), en1[i] > 0)
                if e["once"]:
                    cr = ca.logic_and(cr, fired_s[i] < 0.5)
            else:
                cr = ca.logic_or(ca.logic_and(g0[i] > 0, g1[i] < 0), ca.logic_and(g0[i] < 0, g1[i] > 0))
            cr = ca.logic_and(cr, cool_s[i] < 0.5)
            crossed.append(cr)
            frac.append(ca.if_else(cr, g0[i] / (g0[i] - g1[i]), 2.0))
        # the earliest crossing (linear estimate of where in the step each guard crosses)
        first = ca.mmin(ca.vertcat(*frac)) if frac else ca.SX(2.0)
        sel, taken = [], ca.SX(0)
        for i in range(L.n_events):
            s = ca.logic_and(ca.logic_and(crossed[i], frac[i] <= first), taken < 0.5)
            sel.append(s)
            taken = taken + s
        sel_v = ca.vertcat(*sel) if sel else ca.SX(0, 1)
        any_cross = taken > 0.5
        probe = ca.Function("probe", [w_s, c_s, u_s, p_s, h_s, fired_s, cool_s], [w1, sel_v, any_cross])

        # Henon step onto the selected event: integrate dw/dg = f / gdot_sel from g_sel(w) to 0
        sel_s = ca.SX.sym("sel", L.n_events)

        def fg(w):
            _, gd, _ = self.events(w[:L.nz], w[L.nw - 1], c_s, u_s, p_s)
            return f(w) / ca.dot(sel_s, gd)

        g_sel = ca.dot(sel_s, g0) if L.n_events else ca.SX(0)
        w_e = rk_step(fg, w_s, -g_sel)
        z_e = w_e[:L.nz]
        # path outputs also at the event state before its reset (e.g. the leg force just before
        # the compression -> restitution switch)
        track_s = ca.SX.sym("track", L.n_track)
        _, tr_pre = self.path(z_e, w_e[L.nw - 1], c_s, u_s, p_s)
        track_pre = ca.vertcat(*[ca.fmax(track_s[i], tr_pre[i]) if kind == "max" else ca.fmin(track_s[i], tr_pre[i])
                                 for i, kind in enumerate(L.track_kinds)]) if L.n_track else ca.SX(0, 1)
        for i, e in enumerate(ev_meta):
            if e["has_reset"]:
                z_r = self.resets[e["name"]](z_e, w_e[L.nw - 1], c_s, u_s, p_s)
                z_e = ca.if_else(sel_s[i] > 0.5, z_r, z_e)
        w_e = ca.vertcat(z_e, w_e[L.nz:])
        terminal = ca.vertcat(*[float(e["terminal"]) for e in ev_meta]) if ev_meta else ca.SX(0, 1)
        once = ca.vertcat(*[float(e["once"]) for e in ev_meta]) if ev_meta else ca.SX(0, 1)
        ended = ca.dot(sel_s, terminal) > 0.5 if L.n_events else ca.SX(0)
        henon = ca.Function("henon", [w_s, c_s, u_s, p_s, sel_s, fired_s, track_s],
                            [w_e, ended, ca.fmax(fired_s, sel_s * once), track_pre])

        # path checks and tracked extrema at a new state
        pf, tr = self.path(z_s, t_s, c_s, u_s, p_s)
        code, hit = ca.SX(0), ca.SX(0)
        for i, cd in enumerate(L.path_codes):
            bad = ca.logic_and(pf[i] < 0, hit < 0.5)
            code = code + bad * cd
            hit = hit + bad
        tr_new = []
        for i, kind in enumerate(L.track_kinds):
            tr_new.append(ca.fmax(track_s[i], tr[i]) if kind == "max" else ca.fmin(track_s[i], tr[i]))
        self.check = ca.Function("check", [w_s, c_s, u_s, p_s, track_s],
                                 [code, ca.vertcat(*tr_new) if tr_new else ca.SX(0, 1)])

        # the iteration (MX, with short-circuit conditionals; one conditional per decision so that
        # each branch is evaluated once)
        w, done, fail, fired, cool, track = self._split(carry)
        c, u, p, h = self._par(par)
        w1m, selm, anym = probe(w, c, u, p, h, fired, cool)
        we, endedm, firedm, track_e = henon(w, c, u, p, selm, fired, track)
        ne = L.n_events
        moved = ca.if_else(anym, ca.vertcat(we, endedm, firedm, selm, track_e),
                           ca.vertcat(w1m, 0, fired, ca.DM.zeros(ne), track), True)
        w_next, ended_next = moved[:L.nw], moved[L.nw]
        fired_next, cool_next = moved[L.nw + 1:L.nw + 1 + ne], moved[L.nw + 1 + ne:L.nw + 1 + 2 * ne]
        code_m, track_next = self.check(w_next, c, u, p, moved[L.nw + 1 + 2 * ne:])
        done_next = ca.fmax(ended_next, code_m > 0)
        body = ca.vertcat(w_next, done_next, code_m, fired_next, cool_next, track_next)
        return ca.if_else(done > 0.5, carry, body, True)

    # -- use -----------------------------------------------------------------------------
    def _start(self, z0, q0, c, u, p, failed):
        """The fold's first carry and its parameter vector."""
        L = self.layout
        tau = self.timescale(c, u, p)
        h = tau / L.steps_per_scale
        w0 = ca.vertcat(z0, q0, 0)
        init = [(-_BIG if k == "max" else _BIG) for k in L.track_kinds]
        track0 = ca.DM(init) if init else ca.DM(0, 1)
        code0, track0 = self.check(w0, c, u, p, track0)
        failed = ca.if_else(failed > 0, failed, code0)
        carry0 = ca.vertcat(w0, failed > 0, failed, ca.DM.zeros(2 * L.n_events), track0)
        return carry0, ca.vertcat(c, u, p, h)

    def integrate(self, z0, q0, c, u, p, failed):
        """Integrate from z0 (MX).  Returns (z_end, q_end, duration, fail_code, track)."""
        L = self.layout
        carry0, par = self._start(z0, q0, c, u, p, failed)
        out = self.fold(carry0, par)
        w, done, fail, _, _, track = self._split(out)
        code = ca.if_else(failed > 0, failed,
                          ca.if_else(fail > 0, fail, ca.if_else(done > 0.5, 0, L.timeout_code)))
        return w[:L.nz], w[L.nz:L.nz + L.nq], w[L.nw - 1], code, track


@dataclass(frozen=True)
class PhaseTrace:
    """Every grid and event state of one integrated phase (numeric values, in time order)."""

    t: np.ndarray        # (n,) phase time of each recorded state
    z: np.ndarray        # (n, nz) phase state (after the reset at an event)
    event: np.ndarray    # (n,) index of the event located at that state, -1 for a grid step
    fail: int            # failure code (0: reached the terminal event)


class PhaseTracer:
    """Records the event-located integration of a numeric phase (for event schedules and
    initial guesses of transcriptions): the fold's iterations, kept with ``mapaccum``."""

    def __init__(self, integrator: PhaseIntegrator):
        self.integrator = integrator
        L = integrator.layout
        m = integrator.model
        z0, q0 = ca.MX.sym("z0", L.nz), ca.MX.sym("q0", L.nq)
        c, u, p = ca.MX.sym("c", integrator.nc), ca.MX.sym("u", m.nu), ca.MX.sym("p", m.np)
        carry0, par = integrator._start(z0, q0, c, u, p, ca.MX(0))
        carries = integrator.iteration.mapaccum(L.iterations)(carry0, ca.repmat(par, 1, L.iterations))
        self.function = ca.Function(f"{integrator.meta['name']}_trace", [z0, q0, c, u, p],
                                    [ca.horzcat(carry0, carries)], ["z0", "q0", "c", "u", "p"], ["carries"])

    def __call__(self, z0, q0, c, u, p) -> PhaseTrace:
        L = self.integrator.layout
        C = np.asarray(self.function(z0, q0, c, u, p), dtype=float)
        done = C[L.nw]
        fail = C[L.nw + 1]
        cool = C[L.nw + 2 + L.n_events:L.nw + 2 + 2 * L.n_events]
        # keep the states up to (and including) the one where the phase ended
        n = int(np.argmax(done > 0.5)) + 1 if (done > 0.5).any() else C.shape[1]
        event = np.full(n, -1)
        if L.n_events:
            hit = cool[:, :n].max(axis=0) > 0.5
            event[hit] = cool[:, :n].argmax(axis=0)[hit]
        code = int(round(fail[n - 1])) if (done > 0.5).any() else L.timeout_code
        return PhaseTrace(t=C[L.nw - 1, :n], z=C[:L.nz, :n].T.copy(), event=event, fail=code)
