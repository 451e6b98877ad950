"""Event-located integration of one numeric phase, as a CasADi graph.

Fixed-step 8th-order Runge-Kutta (the Dormand-Prince 8(5,3) tableau that scipy's DOP853 uses,
without its error control) over a grid h = time_scale / steps_per_scale, inside a CasADi
``fold`` of a fixed number of iterations.  Each iteration is a short-circuit conditional:
after the phase has ended (or failed) it does nothing.  When a guard crosses zero within a step,
the step is replaced by an ordinary RK step to the root of the cubic Hermite interpolant of the
guard over the step, followed by one Henon step: the same RK stages integrate dz/dg = f(z) / gdot(z)
from there to g = 0, which lands on the event exactly (Henon 1982).  The event state
therefore depends smoothly on the start state, and automatic differentiation through the graph
gives saltation-correct Jacobians.  Internal events apply their reset (e.g. the compression ->
restitution force switch) and integration goes on from the event state.

Where the argument of an absolute value in a quadrature changes sign (a kink), the step goes to
the Hermite root and, where that is a small move, Henon-corrects onto the exact zero; otherwise it
stops at the Hermite root (the quadrature is still split to ~h^4 in time) so that the state stays
an ordinary RK solution where the kink argument's rate is near zero or involves stiff feedback
gains (a long Henon step in such an argument loses accuracy).

The earliest crossing is chosen by a linear estimate, which cannot order events that (nearly)
coincide, e.g. a walker's foot-strike and the end of its swing trajectory (equal by design on
level ground).  So a landing is accepted only if it lies in the step (no backward or runaway
Henon step) and no other guard has gone below zero on the way; otherwise that event is set aside
for this step and the crossings are probed again.  A guard within ``EVENT_TOL`` of zero has not
fired yet, so an event that coincides with the one just located is still found.

A guard fires where it goes from positive to zero: it is *armed* once it has been above
``EVENT_TOL`` in its phase (at a state, or at the peak of its interpolant where a step was cut),
and only an armed guard's crossing counts.  A guard at zero where its phase starts that rises and
falls back within one step (a stance shorter than a step) has that step cut at its peak; a
terminal guard at zero and not rising where its phase starts would end the phase at once: that is
``Failure.ZERO_DURATION`` unless the phase is declared ``instant`` (docs/design-notes.md, "Guards
at zero").

The graph is built for small derivative code: each iteration's kernels (probe, crossing
selection, Henon landing) are MX functions whose RK steps call one RK-step function per phase
(its stages call the model's flow function), the Hermite root, peak and dip are one SX function
each (:func:`hermite_kernel`), and each kernel's derivative takes one direction per call
(``KERNEL_OPTIONS``).  Forward-mode AD of the whole step therefore differentiates the flow once,
not once per stage of every RK step copy.  A phase whose kernels are small even with their RK steps,
flow and event functions inlined (the hopper's stance, :data:`INLINE_MAX_INSTRUCTIONS`) has them as
SX functions instead: straight-line C without a call per stage, its Jacobian and adjoint about
twice as fast (:func:`inline`).

Path failure conditions are checked at every grid and event state (as the thesis checks "at each
integration step"); path outputs (maxima/minima) are tracked there too, at an event both before
and after its reset (e.g. a force or torque that switches there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import casadi as ca
import numpy as np

from ...failures import Failure
from . import dop853
from .model import GeneratedModel

ENGINE_VERSION = "integrate/7"
_BIG = 1e300
#: a guard in (-EVENT_TOL, 0] at the start of a step has not fired yet; below -EVENT_TOL it has
EVENT_TOL = 1e-12
#: a Henon landing may lie this share of a step before the grid state (a guard just below zero)
BACKWARD_SHARE = 1e-6
#: a guard's zero where its enabling condition is below ENABLE_TOL is no event: it coincides
#: with the switch-on (the compass gait's legs passing, where foot height and "foot ahead" both
#: vanish), so the guard was never above zero while enabled
ENABLE_TOL = 1e-9
#: options of the phase's MX kernels: their forward derivatives take one direction at a time (a
#: step Jacobian's three to six directions call them once each), so that each kernel's derivative
#: C holds one copy of the kernel's tangent code, not one per direction
KERNEL_OPTIONS = {"max_num_dir": 1}
#: a phase's kernels are inlined as SX (:func:`inline`) when, so expanded, they
#: hold at most this many SX instructions together: the hoppers' stance is, the walkers' phases
#: are not (inlined, their Jacobian C outgrows
#: :data:`~stepmap.optim.core.step_map.JACOBIAN_MAX_C_BYTES`; the measurements are in
#: docs/design-notes.md, "Measurements behind the constants")
INLINE_MAX_INSTRUCTIONS = 8000


@lru_cache(maxsize=1)
def tableau() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, b, c) of the 12-stage 8th-order Dormand-Prince method (scipy's DOP853 coefficients,
    :mod:`~stepmap.optim.core.dop853`: kept here, not imported from scipy.integrate)."""
    n = len(dop853.B)
    A = np.zeros((n, n))
    for i, row in enumerate(dop853.A):
        A[i, :i] = row
    return A, np.array(dop853.B), np.array(dop853.C)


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


def branch(name: str, cond, when_true, when_false, args: list):
    """``when_true(*args)`` if cond else ``when_false(*args)`` (MX), evaluating only the branch taken.
    Unlike ``if_else(..., short_circuit=True)``, which rebuilds each branch from the symbolic
    primitives (recomputing everything the branch depends on), the branches get ``args`` as inputs."""
    syms = [ca.MX.sym(f"a{i}", a.sparsity()) for i, a in enumerate(args)]
    f_true = ca.Function(f"{name}_true", syms, [when_true(*syms)])
    f_false = ca.Function(f"{name}_false", syms, [when_false(*syms)])
    return ca.Function.if_else(name, f_true, f_false)(cond, *args)


#: a phase's fold runs its iterations in blocks of this many, each skipped as a whole once the
#: phase is done: an iteration after the phase's end still cost a conditional and two copies of
#: the carry, and with room for max_duration (12 time scales) most iterations of a step come after
#: its phase ended.  Hopper 140k -> 111k instructions per step (callgrind, with the Hermite
#: kernels' products), hopper_nondim 61k -> 27k, simplest walker 834k -> 715k, compass gait
#: 343k -> 304k, results bit-identical; blocks of 5 or 16 measured within 2 % of 10
BLOCK_ITERATIONS = 10


def skipping_fold(step: ca.Function, n: int, done_at: int, block: int = 0) -> ca.Function:
    """``step`` (carry, par) -> carry folded ``n`` times, in blocks of ``block`` iterations
    (:data:`BLOCK_ITERATIONS`) of which those that start with ``carry[done_at] > 0.5`` are skipped
    whole: the same result as ``step.fold(n)`` when ``step`` leaves a done carry unchanged."""
    block = block or BLOCK_ITERATIONS
    carry, par = (ca.MX.sym(step.name_in(i), step.sparsity_in(i)) for i in range(2))
    out = carry
    for count, size in ((n // block, block), (1, n % block)):
        if not count or not size:
            continue
        inner = step.fold(size)
        skip = branch(f"{step.name()}_block{size}", carry[done_at] > 0.5, lambda c, p: c,
                      lambda c, p: inner(c, p), [carry, par])
        out = ca.Function(f"{step.name()}_blocks{size}", [carry, par], [skip]).fold(count)(out, par)
    return ca.Function(f"fold_{step.name()}", [carry, par], [out])


def _hermite(s, g0, d0, g1, d1):
    """Value and slope at s of the cubic with values g0, g1 and slopes d0, d1 at 0 and 1."""
    s2 = s * s
    s3 = s2 * s          # products, not powers: pow() is a libm call in the generated C
    value = (2 * s3 - 3 * s2 + 1) * g0 + (s3 - 2 * s2 + s) * d0 + (-2 * s3 + 3 * s2) * g1 + (s3 - s2) * d1
    slope = (6 * s2 - 6 * s) * (g0 - g1) + (3 * s2 - 4 * s + 1) * d0 + (3 * s2 - 2 * s) * d1
    return value, slope


def hermite_root(g0, d0, g1, d1, iterations: int = 12):
    """A root in [0, 1] of the cubic with values g0, g1 and slopes d0, d1 (per unit step) at
    0 and 1: safeguarded Newton (rtsafe, Numerical Recipes 9.4) from the root of the quadratic
    with g0, d0 and g1, bisecting the sign-change bracket when Newton would leave it or is slow;
    0 if g0, g1 have one sign.  The quadratic's root (the secant's where it has none in [0, 1])
    is the start because a guard that is flat at one end (a ball landing 1e-5 of a step after
    its apex, where the step was cut) has its root far from the secant's: from there twelve
    iterations, halving the bracket, left it 0.4 % off."""
    S = type(g0)
    lo, hi = S(0), S(1)
    secant = g0 / (g0 - g1)
    # q(s) = g0 + d0 s + c s^2 with q(1) = g1: its root in (0, 1) in the form that stays finite
    # as c -> 0 (g0 and g1 of opposite signs)
    c = g1 - g0 - d0
    den = -d0 + ca.sign(g0) * ca.sqrt(ca.fmax(d0 * d0 - 4 * c * g0, 0))
    quad = 2 * g0 / ca.if_else(den == 0, 1, den)
    s = ca.if_else(ca.logic_and(ca.logic_and(quad >= 0, quad <= 1), den != 0), quad, secant)
    dx = dx_old = S(1)
    scale = 1e-15 * (ca.fabs(g0) + ca.fabs(g1) + ca.fabs(d0) + ca.fabs(d1))
    for _ in range(iterations):
        p, dp = _hermite(s, g0, d0, g1, d1)
        left = p * g0 > 0                       # still on g0's side: the root is to the right
        lo, hi = ca.if_else(left, s, lo), ca.if_else(left, hi, s)
        leaves = ((s - hi) * dp - p) * ((s - lo) * dp - p) > 0
        slow = ca.fabs(2 * p) > ca.fabs(dx_old * dp)
        bisect = ca.logic_or(ca.logic_or(leaves, slow), dp == 0)
        dx_old = dx
        dx = ca.if_else(bisect, (hi - lo) / 2, p / ca.if_else(dp == 0, 1, dp))
        s = ca.if_else(ca.fabs(p) <= scale, s, ca.if_else(bisect, lo + dx, s - dx))    # converged: stay
    # no sign change (a guard within EVENT_TOL below zero at the start): it is reached at once
    return ca.if_else(g0 * g1 < 0, s, 0)


def hermite_peak(g0, d0, g1, d1):
    """(s, value) of the interior maximum in (0, 1) of the cubic with values g0, g1 and slopes
    d0, d1 at 0 and 1 (s = 2 where it has none: d0 <= 0 or d1 >= 0)."""
    a = 6 * (g0 - g1) + 3 * (d0 + d1)
    b = -6 * (g0 - g1) - 4 * d0 - 2 * d1
    disc = ca.fmax(b * b - 4 * a * d0, 0)
    # p' = a s^2 + b s + d0 goes from + (s = 0) to - (s = 1): its one root in (0, 1), in the form
    # that stays finite as a -> 0
    den = -b + ca.sqrt(disc)
    s = ca.fmin(ca.fmax(2 * d0 / ca.if_else(den > 0, den, 1), 0), 1)
    value = _hermite(s, g0, d0, g1, d1)[0]
    has = ca.logic_and(d0 > 0, d1 < 0)
    return ca.if_else(has, s, 2.0), ca.if_else(has, value, -ca.inf)


def hermite_dip(g0, d0, g1, d1):
    """(s, value) of the interior minimum in (0, 1) of the cubic with values g0, g1 and slopes
    d0, d1 at 0 and 1 (s = 2 where it has none: d0 >= 0 or d1 <= 0)."""
    s, value = hermite_peak(-g0, -d0, -g1, -d1)
    return s, -value


@lru_cache(maxsize=None)
def hermite_kernel(name: str) -> ca.Function:
    """:func:`hermite_root`, :func:`hermite_peak` or :func:`hermite_dip` as one SX function:
    called from the phase's MX kernels, its code and its derivatives' code are one compact copy
    of scalar statements (as MX, the root's twelve safeguarded Newton iterations were hundreds
    of graph nodes, each with its own loop in C, for every derivative direction)."""
    fn = {"hermite_root": hermite_root, "hermite_peak": hermite_peak, "hermite_dip": hermite_dip}[name]
    args = [ca.SX.sym(a) for a in ("g0", "d0", "g1", "d1")]
    out = fn(*args)
    return ca.Function(name, args, list(out) if isinstance(out, tuple) else [out])


@dataclass(frozen=True)
class PhaseLayout:
    """Sizes and failure codes of one numeric phase's fold carry (:class:`Carry`)."""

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
        return self.nw + 2 + 3 * self.n_events + self.n_track + 1


@dataclass(frozen=True)
class Carry:
    """The fold's carry by part: the integrated w = [z; q; t], whether the phase is done, its
    failure code, per event whether it fired (``once`` events), whether it was just located
    (``cool``: not again until the next grid step) and whether it is *armed* (a guard fires only
    once it has been above zero in this phase, at a state or at its interpolant's peak), the
    tracked path outputs and the count of grazes.  MX parts, or rows of a numeric array."""

    w: object
    done: object
    fail: object
    fired: object
    cool: object
    armed: object
    track: object
    grazes: object

    @classmethod
    def split(cls, carry, layout: PhaseLayout) -> "Carry":
        """The parts of a packed carry (a vector, or an array with one carry per column)."""
        L, ne = layout, layout.n_events
        e0 = L.nw + 2
        return cls(w=carry[:L.nw], done=carry[L.nw], fail=carry[L.nw + 1], fired=carry[e0:e0 + ne],
                   cool=carry[e0 + ne:e0 + 2 * ne], armed=carry[e0 + 2 * ne:e0 + 3 * ne],
                   track=carry[e0 + 3 * ne:L.size - 1], grazes=carry[L.size - 1])

    def pack(self):
        return ca.vertcat(self.w, self.done, self.fail, self.fired, self.cool, self.armed, self.track, self.grazes)


@dataclass(frozen=True)
class KernelSymbols:
    """The MX symbols the phase's kernels take: the state w at the step's start and w1 at its
    (possibly cut) end, the step constants, controls and parameters, the step h, the per-event
    flags (``fired``, ``cool``, ``armed``; ``dipped``: the step was cut at that guard's dip;
    ``sel``: the located event) and the tracked path outputs."""

    w: ca.MX
    w1: ca.MX
    c: ca.MX
    u: ca.MX
    p: ca.MX
    h: ca.MX
    fired: ca.MX
    cool: ca.MX
    armed: ca.MX
    dipped: ca.MX
    sel: ca.MX
    track: ca.MX

    @classmethod
    def of(cls, layout: PhaseLayout, nc: int, nu: int, np_: int) -> "KernelSymbols":
        S, ne = ca.MX, layout.n_events
        return cls(w=S.sym("w", layout.nw), w1=S.sym("w1", layout.nw), c=S.sym("c", nc), u=S.sym("u", nu),
                   p=S.sym("p", np_), h=S.sym("h"), fired=S.sym("fired", ne), cool=S.sym("cool", ne),
                   armed=S.sym("armed", ne), dipped=S.sym("dipped", ne), sel=S.sym("sel", ne),
                   track=S.sym("track", layout.n_track))


@dataclass(frozen=True)
class PhaseKernels:
    """The functions one iteration of the phase's fold is made of (see :meth:`PhaseIntegrator.iteration_of`).

    Attributes
    ----------
    rk : casadi.Function
        (w, c, u, p, h) -> w after one RK8 step of length h.
    probe : casadi.Function
        (w, c, u, p, h, fired, cool, armed) -> (w1, cut, dipped, armed_now, peaked): the full
        RK step, where to cut it (its share, 2 for none), the guards cut at their dip, the guards
        armed at w, and the guards whose rise from zero the cut ends at.
    select : casadi.Function
        (w, w1, c, u, p, fired, cool, armed, dipped) -> (sel, any, grazed): the earliest
        crossing between w and w1, whether there is one, and whether it is a graze.
    henon : casadi.Function
        (w, w1, c, u, p, h, sel, fired, cool, armed) -> (w_e, ended, fired, valid, cool, w_pre):
        the event state (after its reset), whether it ends the phase, the flags after it,
        whether the landing is accepted (:meth:`PhaseIntegrator._landing_ok`) and the event
        state before its reset.
    check : casadi.Function
        (w, c, u, p, track) -> (code, track): the path failure code and the tracked outputs at w.
    """

    rk: ca.Function
    probe: ca.Function
    select: ca.Function
    henon: ca.Function
    check: ca.Function


@dataclass(frozen=True)
class Inlining:
    """Kernels as the fold calls them: expanded to SX (``inlined``) when together they hold at
    most :data:`INLINE_MAX_INSTRUCTIONS` SX instructions (``instructions``), else as MX."""

    kernels: PhaseKernels
    instructions: int
    inlined: bool


def inline(kernels: PhaseKernels) -> Inlining:
    """``kernels`` (but ``check``) expanded to SX functions (the RK steps, flow and event
    functions they call inlined: straight-line C, and derivatives without a call per stage) when
    together they then hold at most :data:`INLINE_MAX_INSTRUCTIONS` SX instructions, else as
    they are (each flow evaluation one call, so that a large flow's C is not copied into every
    stage)."""
    names = ("rk", "probe", "select", "henon")
    expanded = {n: getattr(kernels, n).expand(getattr(kernels, n).name(), KERNEL_OPTIONS) for n in names}
    instructions = sum(k.n_instructions() for k in expanded.values())
    inlined = instructions <= INLINE_MAX_INSTRUCTIONS
    return Inlining(replace(kernels, **expanded) if inlined else kernels, instructions, inlined)


class PhaseIntegrator:
    """Builds the fold that integrates one numeric phase of ``model``.

    Attributes
    ----------
    layout : PhaseLayout
        The fold carry's sizes and codes.
    kernels : PhaseKernels
        The iteration's functions as the fold calls them (``inlined`` says whether as SX).
    iteration : casadi.Function
        (carry, par) -> carry: one grid step or one event.
    fold : casadi.Function
        (carry, par) -> carry after every iteration (:func:`skipping_fold`).
    """

    def __init__(self, model: GeneratedModel, index: int):
        self.model = model
        self.phase = model.meta.phases[index]
        if not self.phase.is_numeric:
            raise ValueError(f"phase {self.phase.name} is not numeric")
        name = self.phase.name
        fns = model.functions
        self.flow = fns[f"{name}_flow"]
        self.events = fns[f"{name}_events"]
        self.path = fns[f"{name}_path"]
        self.timescale = fns[f"{name}_timescale"]
        self.resets = {ev.name: fns[f"{name}_reset_{ev.name}"] for ev in self.phase.events if ev.has_reset}
        nz = len(self.phase.states)
        nq = len(model.meta.quadratures)
        ne = len(self.phase.events)
        # every event and every repeat of a kink costs one iteration; leave room for them
        iters = int(math.ceil(self.phase.max_duration * self.phase.steps_per_scale)) + 4 * ne + 8
        self.layout = PhaseLayout(
            nz=nz, nq=nq, n_events=ne, n_track=len(self.phase.path_outputs), iterations=iters,
            steps_per_scale=self.phase.steps_per_scale,
            path_codes=tuple(model.failure_codes(self.phase.path_failures)),
            timeout_code=model.failure_codes([self.phase.timeout_failure])[0],
            track_kinds=tuple(p.kind for p in self.phase.path_outputs))
        self.nc = self.flow.size1_in(2)
        sym = KernelSymbols.of(self.layout, self.nc, model.nu, model.np)
        inlining = inline(self.kernels_of(sym))
        self.kernels, self.inlined, self.inline_instructions = inlining.kernels, inlining.inlined, inlining.instructions
        self.iteration = self.iteration_of(self.kernels)
        self.fold = skipping_fold(self.iteration, self.layout.iterations, self.layout.nw)

    # -- the kernels (MX functions of KernelSymbols) ---------------------------------------------
    # The kernels of this phase are MX functions whose RK steps call one RK-step function, and whose
    # stages call the model's flow and event functions: the step's C and its derivatives' C hold one
    # copy of each, however many RK steps the iteration takes (inlined as SX, the flow's mass-matrix
    # solve was copied into every stage of every RK step, and the derivative's C grew to megabytes
    # for a three-link walker).  Small kernels are inlined all the same (:func:`inline`): one copy
    # per kernel, not per RK step of the fold.
    def kernels_of(self, s: KernelSymbols) -> PhaseKernels:
        """The phase's kernels, as MX functions."""
        rk = self._rk_kernel(s)
        return PhaseKernels(rk=rk, probe=self._probe_kernel(s, rk), select=self._select_kernel(s),
                            henon=self._henon_kernel(s, rk), check=self._check_kernel(s))

    def _aug_flow(self, c, u, p):
        """w = [z; q; t] -> dw/dt."""
        L = self.layout

        def f(w):
            dz, dq = self.flow(w[:L.nz], w[L.nw - 1], c, u, p)
            return ca.vertcat(dz, dq, 1)
        return f

    def _events_at(self, w, s: KernelSymbols):
        """(guards, rates, enabling conditions) at w."""
        L = self.layout
        return self.events(w[:L.nz], w[L.nw - 1], s.c, s.u, s.p)

    def _armed_now(self, g0, s: KernelSymbols):
        """Per event: armed at w (before, or its guard above ``EVENT_TOL`` there; kinks always)."""
        return ca.vertcat(*[ca.logic_or(s.armed[i] > 0.5, g0[i] > EVENT_TOL) if e.is_guard else ca.MX(1)
                            for i, e in enumerate(self.phase.events)]) if self.phase.events else ca.MX(0, 1)

    def _rk_kernel(self, s: KernelSymbols) -> ca.Function:
        return ca.Function(f"{self.phase.name}_rk_step", [s.w, s.c, s.u, s.p, s.h],
                           [rk_step(self._aug_flow(s.c, s.u, s.p), s.w, s.h)], KERNEL_OPTIONS)

    def _probe_kernel(self, s: KernelSymbols, rk: ca.Function) -> ca.Function:
        """The full step and where to cut it.  No sign change of a guard between two grid states
        goes unseen, as far as the cubic Hermite interpolant of the guard over the step resolves
        it (to h^4 max|g^(4)| / 384):

        * below zero at both ends, its interpolant peaking above zero (a foot that just clears a
          step up): the step stops at the peak, and the next probe finds the downward crossing;
        * above zero at both ends, its interpolant dipping below zero (a swing foot under the
          ground for less than a step: a graze): the step is cut at the bottom of the dip, so
          that the shortened step holds the downward crossing;
        * not yet armed and at zero at the start (a leg at its rest length at touchdown, a ball
          leaving the floor), below zero at the end and its interpolant peaking above zero in
          between (a stance or a flight shorter than one step): the step stops at the peak, where
          the guard is armed, and the next probe finds the downward crossing.  Such a cut may be
          as short as it needs (it happens once per guard); the others are at least 1e-3 of a step.
        """
        S = ca.MX
        w1 = rk(s.w, s.c, s.u, s.p, s.h)
        g0, gd0_p, en0 = self._events_at(s.w, s)
        g1, gd1_p, en1 = self._events_at(w1, s)
        armed = self._armed_now(g0, s)
        regular, rise, dips, rises = S(2.0), S(2.0), [], []
        for i, e in enumerate(self.phase.events):
            if not e.is_guard:
                dips.append(S(2.0))
                rises.append(S(2.0))
                continue
            s_pk, g_pk = hermite_kernel("hermite_peak")(g0[i], gd0_p[i] * s.h, g1[i], gd1_p[i] * s.h)
            peaks = ca.logic_and(g1[i] < 0, ca.logic_and(g_pk > 0, en1[i] > 0))
            up = ca.logic_and(g0[i] < -EVENT_TOL, peaks)
            fresh = ca.logic_and(ca.logic_and(g0[i] >= -EVENT_TOL, armed[i] < 0.5), peaks)
            s_dp, g_dp = hermite_kernel("hermite_dip")(g0[i], gd0_p[i] * s.h, g1[i], gd1_p[i] * s.h)
            down = ca.logic_and(ca.logic_and(g0[i] > -EVENT_TOL, g1[i] > 0),
                                ca.logic_and(g_dp < 0, ca.logic_or(en0[i] > 0, en1[i] > 0)))
            down = ca.logic_and(ca.logic_and(down, s.cool[i] < 0.5), armed[i] > 0.5)
            if e.once:
                up = ca.logic_and(up, s.fired[i] < 0.5)
                fresh = ca.logic_and(fresh, s.fired[i] < 0.5)
                down = ca.logic_and(down, s.fired[i] < 0.5)
            dips.append(ca.if_else(down, s_dp, 2.0))
            rises.append(ca.if_else(fresh, s_pk, 2.0))
            regular = ca.fmin(regular, ca.fmin(ca.if_else(up, s_pk, 2.0), dips[-1]))
            rise = ca.fmin(rise, rises[-1])
        cut = ca.fmin(ca.fmax(regular, 1e-3), rise)
        # the guards cut at their dip (a located crossing of one of them is a graze), and those
        # whose rise from zero the step is cut at (armed once the step gets there)
        at_regular = ca.logic_and(regular < 1.5, ca.fmax(regular, 1e-3) <= rise)
        dipped = ca.vertcat(*[ca.logic_and(d <= regular, at_regular) for d in dips]) if dips else S(0, 1)
        peaked = ca.vertcat(*[ca.logic_and(r <= cut, cut < 1.5) for r in rises]) if rises else S(0, 1)
        return ca.Function("probe", [s.w, s.c, s.u, s.p, s.h, s.fired, s.cool, s.armed],
                           [w1, cut, dipped, armed, peaked], KERNEL_OPTIONS)

    def _select_kernel(self, s: KernelSymbols) -> ca.Function:
        """The crossings of a step from w to w1 (the full step or one cut at an extremum) and the
        earliest of them (linear estimate of where in the step each guard crosses)."""
        S = ca.MX
        g0, _, en0 = self._events_at(s.w, s)
        g1, gd1_p, en1 = self._events_at(s.w1, s)
        crossed, frac, graze = [], [], []
        for i, e in enumerate(self.phase.events):
            if e.is_guard:
                # enabled at either end: the located state is checked again (_landing_ok), since a guard
                # may be enabled where it crosses and no longer at the step's end
                cr = ca.logic_and(ca.logic_and(g0[i] > -EVENT_TOL, g1[i] <= 0),
                                  ca.logic_and(g1[i] < g0[i], ca.logic_or(en0[i] > 0, en1[i] > 0)))
                cr = ca.logic_and(cr, s.armed[i] > 0.5)
                if e.once:
                    cr = ca.logic_and(cr, s.fired[i] < 0.5)
                # a graze: the guard comes back up inside the step that crosses it
                graze.append(ca.logic_or(s.dipped[i] > 0.5, gd1_p[i] > 0))
            else:
                cr = ca.logic_or(ca.logic_and(g0[i] > 0, g1[i] < 0), ca.logic_and(g0[i] < 0, g1[i] > 0))
                graze.append(S(0))
            cr = ca.logic_and(cr, s.cool[i] < 0.5)
            crossed.append(cr)
            frac.append(ca.if_else(cr, g0[i] / (g0[i] - g1[i]), 2.0))
        first = ca.mmin(ca.vertcat(*frac)) if frac else S(2.0)
        sel, taken = [], S(0)
        for i in range(self.layout.n_events):
            chosen = ca.logic_and(ca.logic_and(crossed[i], frac[i] <= first), taken < 0.5)
            sel.append(chosen)
            taken = taken + chosen
        sel_v = ca.vertcat(*sel) if sel else S(0, 1)
        grazed = ca.dot(sel_v, ca.vertcat(*graze)) if graze else S(0)
        return ca.Function("select", [s.w, s.w1, s.c, s.u, s.p, s.fired, s.cool, s.armed, s.dipped],
                           [sel_v, taken > 0.5, grazed], KERNEL_OPTIONS)

    def _henon_kernel(self, s: KernelSymbols, rk: ca.Function) -> ca.Function:
        """An ordinary RK step to the root of the cubic Hermite interpolant of the selected guard
        over the step, then a Henon step from there onto g = 0: it integrates dw/dg = f / gdot_sel
        over the small remaining |g|, so it stays accurate where gdot is small at the grid state (a
        guard crossed just after its extremum).  A kink only needs the quadrature split near it: it
        takes the Henon correction only where that moves less than 1e-3 of a step, and otherwise
        stops at the Hermite root (an ordinary RK solution even where the kink argument's rate
        involves stiff feedback gains).  Then the event's reset."""
        L, ev, S = self.layout, self.phase.events, ca.MX
        f = self._aug_flow(s.c, s.u, s.p)
        g0, gd0, _ = self._events_at(s.w, s)

        def fg(w):
            _, gd, _ = self._events_at(w, s)
            return f(w) / ca.dot(s.sel, gd)

        if L.n_events:
            henon_step = ca.Function(f"{self.phase.name}_henon_step", [s.w, s.c, s.u, s.p, s.sel, s.h],
                                     [rk_step(fg, s.w, s.h)], KERNEL_OPTIONS)
            ga1, gda1, _ = self._events_at(s.w1, s)
            s_root = hermite_kernel("hermite_root")(ca.dot(s.sel, g0), ca.dot(s.sel, gd0) * s.h,
                                                    ca.dot(s.sel, ga1), ca.dot(s.sel, gda1) * s.h)
            w_mid = rk(s.w, s.c, s.u, s.p, s_root * s.h)
            g_mid, gd_mid, _ = self._events_at(w_mid, s)
            kink = ca.vertcat(*[float(e.is_kink) for e in ev])
            at_kink = ca.dot(s.sel, kink) > 0.5
            # a kink gets the Henon correction only where it is a small move (well conditioned)
            small = ca.fabs(ca.dot(s.sel, g_mid)) < 1e-3 * s.h * ca.fabs(ca.dot(s.sel, gd_mid))
            w_e = ca.if_else(ca.logic_and(at_kink, ca.logic_not(small)), w_mid,
                             henon_step(w_mid, s.c, s.u, s.p, s.sel, -ca.dot(s.sel, g_mid)))
            # kinks located since the last grid step or guard stay set aside: two kinks at one
            # instant (e.g. tau and phi_dot at a trajectory's end) must not take turns forever
            cool_next = ca.if_else(at_kink, ca.fmax(s.cool, s.sel), s.sel)
        else:
            w_e, cool_next = s.w, s.sel
        z_e = w_e[:L.nz]
        valid = self._landing_ok(s.w, w_e, g0, s)
        w_pre = w_e                       # the event state before its reset (tracked too)
        for i, e in enumerate(ev):
            if e.has_reset:
                z_r = self.resets[e.name](z_e, w_e[L.nw - 1], s.c, s.u, s.p)
                z_e = ca.if_else(s.sel[i] > 0.5, z_r, z_e)
        w_e = ca.vertcat(z_e, w_e[L.nz:])
        terminal = ca.vertcat(*[float(e.terminal) for e in ev]) if ev else S(0, 1)
        once = ca.vertcat(*[float(e.once) for e in ev]) if ev else S(0, 1)
        ended = ca.dot(s.sel, terminal) > 0.5 if L.n_events else S(0)
        return ca.Function("henon", [s.w, s.w1, s.c, s.u, s.p, s.h, s.sel, s.fired, s.cool, s.armed],
                           [w_e, ended, ca.fmax(s.fired, s.sel * once), valid, cool_next, w_pre], KERNEL_OPTIONS)

    def _check_kernel(self, s: KernelSymbols) -> ca.Function:
        """Path checks and tracked extrema at a new state."""
        L, S = self.layout, ca.MX
        pf, tr = self.path(s.w[:L.nz], s.w[L.nw - 1], s.c, s.u, s.p)
        code, hit = S(0), S(0)
        for i, cd in enumerate(L.path_codes):
            bad = ca.logic_and(pf[i] < 0, hit < 0.5)
            code = code + bad * cd
            hit = hit + bad
        tr_new = [ca.fmax(s.track[i], tr[i]) if kind == "max" else ca.fmin(s.track[i], tr[i])
                  for i, kind in enumerate(L.track_kinds)]
        return ca.Function("check", [s.w, s.c, s.u, s.p, s.track], [code, ca.vertcat(*tr_new) if tr_new else S(0, 1)])

    def _landing_ok(self, w0, w_e, g0, s: KernelSymbols):
        """The Henon landing w_e (from w0) is in the step, finite, a guard is enabled there (a
        guard crossed while disabled, e.g. a swing foot still behind, is no event), and no other
        armed and enabled guard that had not fired went below -EVENT_TOL on the way (it came first)."""
        L = self.layout
        dt = w_e[L.nw - 1] - w0[L.nw - 1]
        ok = ca.logic_and(ca.logic_and(dt >= -BACKWARD_SHARE * s.h, dt <= s.h * (1 + BACKWARD_SHARE)),
                          ca.mmin(w_e == w_e) > 0.5)
        if not L.n_events:
            return ok
        g_e, _, en_e = self._events_at(w_e, s)
        guard = ca.vertcat(*[float(e.is_guard) for e in self.phase.events])
        ok = ca.logic_and(ok, ca.dot(s.sel * guard, en_e <= ENABLE_TOL) < 0.5)
        for j, e in enumerate(self.phase.events):
            if not e.is_guard:
                continue
            came_first = ca.logic_and(ca.logic_and(g0[j] > -EVENT_TOL, g_e[j] < -EVENT_TOL), en_e[j] > 0)
            came_first = ca.logic_and(came_first, ca.logic_and(s.sel[j] < 0.5, s.cool[j] < 0.5))
            came_first = ca.logic_and(came_first, s.armed[j] > 0.5)
            if e.once:
                came_first = ca.logic_and(came_first, s.fired[j] < 0.5)
            ok = ca.logic_and(ok, ca.logic_not(came_first))
        return ok

    # -- the iteration -------------------------------------------------------------------------
    def iteration_of(self, k: PhaseKernels) -> ca.Function:
        """carry -> carry after one grid step or one event (nothing once done), as an MX function
        of the kernels: each decision a conditional over explicit arguments, so that the probe runs
        once and the partial and Henon steps only where they are taken."""
        L, ne = self.layout, self.layout.n_events
        carry = ca.MX.sym("carry", L.size)
        par = ca.MX.sym("par", self.nc + self.model.nu + self.model.np + 1)
        now = Carry.split(carry, L)
        c, u, p, h = self._par(par)
        w, fired, cool = now.w, now.fired, now.cool
        w1m, cutm, dippedm, armedm, peakedm = k.probe(w, c, u, p, h, fired, cool, now.armed)
        cut = cutm < 1.5
        h = ca.if_else(cut, cutm * h, h)      # the step, cut at an extremum
        w1m = branch("to_extremum", cut, lambda w, c, u, p, h, w1: k.rk(w, c, u, p, h),
                     lambda w, c, u, p, h, w1: w1, [w, c, u, p, h, w1m])
        selm, anym, grazedm = k.select(w, w1m, c, u, p, fired, cool, armedm, dippedm)

        def located(w, w1, c, u, p, h, sel, fired, cool, armed, grazed):
            we, endedm, firedm, validm, coolm, wprem = k.henon(w, w1, c, u, p, h, sel, fired, cool, armed)
            # a rejected landing: stay, set the event aside for this step, probe again
            return branch("landing", validm, lambda *a: ca.vertcat(*a[:5], a[9]),
                          lambda *a: ca.vertcat(a[5], 0, a[6], ca.fmax(a[7], a[8]), a[5], 0),
                          [we, endedm, firedm, coolm, wprem, w, fired, cool, sel, grazed])

        moved = branch("event", anym, located,
                       lambda w, w1, c, u, p, h, sel, fired, cool, armed, grazed:
                       ca.vertcat(w1, 0, fired, ca.DM.zeros(ne), w1, 0),
                       [w, w1m, c, u, p, h, selm, fired, cool, armedm, grazedm])
        w_next, ended_next = moved[:L.nw], moved[L.nw]
        fired_next, cool_next = moved[L.nw + 1:L.nw + 1 + ne], moved[L.nw + 1 + ne:L.nw + 1 + 2 * ne]
        # a guard whose rise from zero the step was cut at is armed where the step got there
        armed_next = ca.if_else(anym, armedm, ca.fmax(armedm, peakedm)) if ne else armedm
        _, track_pre = k.check(moved[L.nw + 1 + 2 * ne:2 * L.nw + 1 + 2 * ne], c, u, p, now.track)
        code_m, track_next = k.check(w_next, c, u, p, track_pre)
        done_next = ca.fmax(ended_next, code_m > 0)
        body = Carry(w_next, done_next, code_m, fired_next, cool_next, armed_next, track_next,
                     now.grazes + moved[-1]).pack()
        return ca.Function(f"{self.phase.name}_iteration", [carry, par],
                           [ca.if_else(now.done > 0.5, carry, body, True)])

    def _par(self, par):
        nc, nu = self.nc, self.model.nu
        return par[:nc], par[nc:nc + nu], par[nc + nu:nc + nu + self.model.np], par[-1]

    # -- use -----------------------------------------------------------------------------
    def _start(self, z0, q0, c, u, p, failed):
        """The fold's first carry and its parameter vector.  A phase whose terminal guard is at
        zero and not rising (and enabled) at its start would end where it starts: unless the phase
        is declared ``instant``, it fails with ``Failure.ZERO_DURATION`` before integrating;
        an instant phase has that guard armed (it fires at once)."""
        L = self.layout
        tau = self.timescale(c, u, p)
        h = tau / L.steps_per_scale
        w0 = ca.vertcat(z0, q0, 0)
        init = [(-_BIG if k == "max" else _BIG) for k in L.track_kinds]
        track0 = ca.DM(init) if init else ca.DM(0, 1)
        code0, track0 = self.kernels.check(w0, c, u, p, track0)
        failed = ca.if_else(failed > 0, failed, code0)
        k = self.phase.terminal_event
        g, gd, en = self.events(z0, 0, c, u, p)
        at_once = ca.logic_and(ca.logic_and(ca.fabs(g[k]) <= EVENT_TOL, gd[k] <= 0), en[k] > ENABLE_TOL)
        armed0 = ca.DM.zeros(L.n_events)
        if self.phase.instant:
            armed0 = ca.vertcat(*[at_once if i == k else ca.MX(0) for i in range(L.n_events)])
        else:
            failed = ca.if_else(failed > 0, failed, ca.if_else(at_once, int(Failure.ZERO_DURATION), 0))
        carry0 = Carry(w0, failed > 0, failed, ca.DM.zeros(L.n_events), ca.DM.zeros(L.n_events), armed0,
                       track0, 0).pack()
        return carry0, ca.vertcat(c, u, p, h)

    def integrate(self, z0, q0, c, u, p, failed):
        """Integrate from z0 (MX).  Returns (z_end, q_end, duration, fail_code, track, grazes):
        ``grazes`` counts the located guard crossings that were grazes (the guard came back up
        within the step that crossed it).  A phase that ends where it started fails with
        ``Failure.ZERO_DURATION`` unless it is declared ``instant``."""
        L = self.layout
        carry0, par = self._start(z0, q0, c, u, p, failed)
        end = Carry.split(self.fold(carry0, par), L)
        code = ca.if_else(failed > 0, failed,
                          ca.if_else(end.fail > 0, end.fail, ca.if_else(end.done > 0.5, 0, L.timeout_code)))
        duration = end.w[L.nw - 1]
        if not self.phase.instant:
            code = ca.if_else(ca.logic_and(code == 0, duration <= 0), int(Failure.ZERO_DURATION), code)
        return end.w[:L.nz], end.w[L.nz:L.nz + L.nq], duration, code, end.track, end.grazes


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
        self.function = ca.Function(f"{integrator.phase.name}_trace", [z0, q0, c, u, p],
                                    [ca.horzcat(carry0, carries)], ["z0", "q0", "c", "u", "p"], ["carries"])

    def __call__(self, z0, q0, c, u, p) -> PhaseTrace:
        L = self.integrator.layout
        C = np.asarray(self.function(z0, q0, c, u, p), dtype=float)
        k = Carry.split(C, L)
        done = k.done
        # keep the states up to (and including) the one where the phase ended
        n = int(np.argmax(done > 0.5)) + 1 if (done > 0.5).any() else C.shape[1]
        # an iteration that did not move was a rejected landing (the event waits): not a state;
        # the event located at a state is the flag newly set there (located kinks accumulate)
        moved = np.r_[True, np.any(C[:L.nw, 1:n] != C[:L.nw, :n - 1], axis=0)]
        event = np.full(n, -1)
        if L.n_events:
            new = (k.cool[:, :n] > 0.5) & ~np.c_[np.zeros((L.n_events, 1), bool), k.cool[:, :n - 1] > 0.5]
            hit = new.any(axis=0)
            event[hit] = new.argmax(axis=0)[hit]
        code = int(round(k.fail[n - 1])) if (done > 0.5).any() else L.timeout_code
        keep = moved
        keep[n - 1] = True
        return PhaseTrace(t=C[L.nw - 1, :n][keep], z=C[:L.nz, :n].T[keep].copy(), event=event[keep], fail=code)
