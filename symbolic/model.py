"""Model declaration API: a builder, validation and an immutable (frozen) model.

A step is a fixed schedule of phases between two crossings of the Poincare section:

    section state x_k --entry--> phase 1 --transition--> phase 2 ... phase n --exit--> x_{k+1}

* A *numeric* phase integrates a flow dz/dt = f(z, t, c, u, p) together with the model's
  quadratures (energy integrands) until its terminal event.
* A *closed-form* phase (e.g. ballistic flight) gives its duration and end state directly.
* Events are scalar guards with ONE sign convention: an event fires when its guard goes from
  positive to zero (kind "guard"); a "kink" marks a sign change either way of the argument of an
  absolute value (the integrator steps exactly onto it so quadratures stay accurate). A guard
  event may be internal (``terminal=False``: applies a reset, e.g. a force switch) or end the phase.
* Failure conditions are named inequalities ``expr >= 0``, all declared with one verb,
  ``fails_if_negative(code, expr, doc, at=...)``: on the builder ``at="entry"`` (the section
  state x_k, before the step) or ``at="exit"`` (the next section state), on a phase
  ``at="path"`` (every integration step and event) or ``at="end"`` (the phase's end state, before
  its transition).  A negative value is a failure with the given code name: a built-in
  ``stepmap.failures.Failure`` or one the model declares with :meth:`ModelBuilder.failure_code`
  (numbered from ``stepmap.meta.MODEL_CODES_START`` in declaration order).
* A phase names what it integrates by noun: ``set_flow`` (dz/dt), ``integrands`` (of the
  model's quadratures), ``grid`` (the fixed integration step), ``event``/``kink``, ``track``;
  a closed-form phase gives its ``solution``; every phase ends with ``then`` (its transition).
* :meth:`ModelBuilder.freeze` validates the whole declaration and raises one
  :class:`ModelError` listing every problem found.
* Numerical defaults for the optimisation layer (control ranges, path bounds, the default OCLF
  cost and S, the controls a fixed point frees) are declared with :meth:`ModelBuilder.defaults`;
  generic code reads them from the generated META instead of knowing any model.
* A control switch (:meth:`ModelBuilder.control_switch`): a measure of the section state and the controls
  held at 0 above and below the measure of the fixed point steered to (the hopper's total energy:
  only braking above the cycle's, only thrust below, thesis Fig. 19).
* What a stepping-stone planner needs of a step (its progress, foothold, cost, the controls and
  state box of plans, per-step constraints) is declared with :meth:`ModelBuilder.planning`
  (:mod:`stepmap.symbolic.planning`).

Symbols: section states are ``<name>_k``; phase states, controls, parameters, step constants,
quadratures and durations ``T_<phase>`` use their own names.  ``t`` is the time since the start
of the current phase.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace
from typing import Iterable, Mapping

import sympy as sp

from ..errors import ModelError
from ..meta import EVENT_KINDS, PATH_OUTPUT_KINDS, PHASE_KINDS
from .drawing import Drawing, declare
from .planning import Planning, planning_declaration, planning_declaration_problems
from .printer import SUPPORTED, unsupported

#: time since the start of the current phase
t = sp.Symbol("t", real=True)



@dataclass(frozen=True)
class Quantity:
    """A named scalar: a parameter, control, section state or phase state."""

    name: str
    symbol: sp.Symbol
    default: float | None = None
    units: str = ""
    bounds: tuple[float | None, float | None] = (None, None)
    doc: str = ""


@dataclass(frozen=True)
class FailureCondition:
    """A failure condition: the step fails with ``code`` where ``expr < 0``."""

    code: str
    expr: sp.Expr
    doc: str = ""


@dataclass(frozen=True)
class CycleCondition:
    """What a valid cycle of the model is: a fixed point of its step map is one only where
    ``expr >= 0`` (``expr`` in the step's outputs, the section state, controls and parameters)."""

    expr: sp.Expr
    doc: str


@dataclass(frozen=True)
class Switch:
    """A control switch around a fixed point x* (:meth:`ModelBuilder.control_switch`): where
    ``measure(x) > measure(x*)`` the controls ``off_above`` are 0, where it is below the controls
    ``off_below``, and at the tie both."""

    measure: sp.Expr
    off_above: tuple[str, ...]
    off_below: tuple[str, ...]
    doc: str = ""


@dataclass(frozen=True)
class Event:
    """A scalar event of a numeric phase (fires when ``guard`` goes from > 0 to <= 0)."""

    name: str
    guard: sp.Expr
    kind: str = "guard"
    terminal: bool = False
    once: bool = True
    reset: tuple[tuple[sp.Symbol, sp.Expr], ...] = ()
    enabled: sp.Expr | None = None
    doc: str = ""


@dataclass(frozen=True)
class Phase:
    name: str
    kind: str
    states: tuple[sp.Symbol, ...]
    doc: str = ""
    # numeric phases
    flow: tuple[sp.Expr, ...] = ()
    quadratures: tuple[tuple[sp.Symbol, sp.Expr], ...] = ()
    events: tuple[Event, ...] = ()
    path_failures: tuple[FailureCondition, ...] = ()
    path_outputs: tuple[tuple[sp.Symbol, str, sp.Expr], ...] = ()
    time_scale: sp.Expr | None = None
    max_duration: float | None = None
    steps_per_scale: int | None = None
    timeout_failure: str = "EVENT_NOT_FOUND"
    instant: bool = False
    # closed-form phases
    duration: sp.Expr | None = None
    end_state: tuple[sp.Expr, ...] = ()
    # map from this phase's end state to the next phase's start (or to the section)
    transition: tuple[sp.Expr, ...] = ()
    transition_failures: tuple[FailureCondition, ...] = ()


@dataclass(frozen=True)
class Model:
    """An immutable model: what ``stepmap codegen`` prints and hashes."""

    name: str
    doc: str
    thesis: str
    parameters: tuple[Quantity, ...]
    controls: tuple[Quantity, ...]
    section: tuple[Quantity, ...]
    section_doc: str
    constants: tuple[tuple[sp.Symbol, sp.Expr], ...]
    entry: tuple[sp.Expr, ...]
    entry_failures: tuple[FailureCondition, ...]
    phases: tuple[Phase, ...]
    exit_failures: tuple[FailureCondition, ...]
    quadratures: tuple[sp.Symbol, ...]
    outputs: tuple[tuple[str, sp.Expr, str], ...]
    options: tuple[tuple[str, str], ...] = ()
    #: model-declared failure codes, (name, doc) in declaration order
    failure_codes: tuple[tuple[str, str], ...] = ()
    #: declared numerical defaults, sorted (key, value) with tuple values (see ModelBuilder.defaults)
    defaults: tuple[tuple[str, object], ...] = ()
    #: how the model draws itself (:mod:`stepmap.symbolic.drawing`); not in the formulation hash
    drawing: Drawing | None = None
    #: the control switch (:meth:`ModelBuilder.control_switch`), None without one
    control_switch: Switch | None = None
    #: the planning interface (:meth:`ModelBuilder.planning`), None when the model declares none
    planning: Planning | None = None
    #: what a valid cycle is (:meth:`ModelBuilder.cycle_condition`), empty when anything periodic is
    cycle_conditions: tuple[CycleCondition, ...] = ()

    # -- names ---------------------------------------------------------------------------
    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(q.name for q in self.parameters)

    @property
    def control_names(self) -> tuple[str, ...]:
        return tuple(q.name for q in self.controls)

    @property
    def section_names(self) -> tuple[str, ...]:
        return tuple(q.name for q in self.section)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(name for name, _, _ in self.outputs)

    def phase(self, name: str) -> Phase:
        for ph in self.phases:
            if ph.name == name:
                return ph
        raise KeyError(f"model {self.name!r} has no phase {name!r}")

    def duration_symbol(self, phase: str) -> sp.Symbol:
        return sp.Symbol(f"T_{phase}", real=True)

    def final_states(self) -> list[tuple[Phase, tuple[sp.Symbol, ...]]]:
        """For the outputs: per phase, its states not overwritten by a later phase (a state
        symbol in an output means its value at the end of the last phase that has it)."""
        out = []
        for i, ph in enumerate(self.phases):
            later = {s for p in self.phases[i + 1:] for s in p.states}
            out.append((ph, tuple(s for s in ph.states if s not in later)))
        return out

    def formulation_hash(self) -> str:
        """SHA-256 of a canonical text of everything codegen prints (not of the printout).

        Computed once per frozen model: the text is SymPy's ``srepr`` of every expression,
        seconds for a walker's long equations, and loading a model asks for it three times
        (its cache path, its META, its index entry)."""
        known = self.__dict__.get("_formulation_hash")
        if known is None:
            known = hashlib.sha256(canonical_text(self).encode()).hexdigest()
            object.__setattr__(self, "_formulation_hash", known)      # frozen: a cache, not a field
        return known


def canonical_text(model: Model) -> str:
    """A deterministic text of the whole formulation (sympy ``srepr`` of every expression)."""
    parts: list[str] = [model.name, model.doc, model.thesis, repr(model.options)]
    if model.failure_codes or model.defaults:       # absent from the text of models without them
        parts += [repr(model.failure_codes), repr(model.defaults)]
    if model.control_switch is not None:            # likewise
        sw = model.control_switch
        parts.append(repr((sp.srepr(sw.measure), sw.off_above, sw.off_below, sw.doc)))
    if model.planning is not None:                  # absent from the text of models without one
        parts.append(repr(model.planning))
    if model.cycle_conditions:                      # absent from the text of models without them
        parts += [repr((sp.srepr(c.expr), c.doc)) for c in model.cycle_conditions]

    def q(qs: Iterable[Quantity]) -> None:
        for x in qs:
            parts.append(repr((x.name, sp.srepr(x.symbol), x.default, x.units, x.bounds, x.doc)))

    def f(fs: Iterable[FailureCondition]) -> None:
        for x in fs:
            parts.append(repr((x.code, sp.srepr(x.expr), x.doc)))

    q(model.parameters)
    q(model.controls)
    q(model.section)
    parts.append(model.section_doc)
    parts += [sp.srepr(s) + "=" + sp.srepr(e) for s, e in model.constants]
    parts += [sp.srepr(e) for e in model.entry]
    f(model.entry_failures)
    for ph in model.phases:
        parts.append(repr((ph.name, ph.kind, ph.doc, ph.max_duration, ph.steps_per_scale, ph.timeout_failure)))
        if ph.instant:              # only then: the formulations of every other model stay as they were
            parts.append("instant")
        parts += [sp.srepr(s) for s in ph.states]
        parts += [sp.srepr(e) for e in ph.flow]
        parts += [sp.srepr(s) + "=" + sp.srepr(e) for s, e in ph.quadratures]
        for ev in ph.events:
            parts.append(repr((ev.name, sp.srepr(ev.guard), ev.kind, ev.terminal, ev.once, ev.doc)))
            parts += [sp.srepr(s) + "=" + sp.srepr(e) for s, e in ev.reset]
            parts.append(sp.srepr(ev.enabled) if ev.enabled is not None else "None")
        f(ph.path_failures)
        parts += [repr((sp.srepr(s), k, sp.srepr(e))) for s, k, e in ph.path_outputs]
        parts.append(sp.srepr(ph.time_scale))
        parts.append(sp.srepr(ph.duration) if ph.duration is not None else "None")
        parts += [sp.srepr(e) for e in ph.end_state]
        parts += [sp.srepr(e) for e in ph.transition]
        f(ph.transition_failures)
    f(model.exit_failures)
    parts += [sp.srepr(s) for s in model.quadratures]
    parts += [repr((n, sp.srepr(e), d)) for n, e, d in model.outputs]
    return "\n".join(parts)


def declared_number(value, what: str, problems: list[str], *, optional: bool = False) -> float | None:
    """A number the declaration gives (a default, a bound, a grid size) as a float: SymPy numbers
    (``sp.pi``) are evaluated, an infinite bound is an open one (None, with ``optional``).  Anything
    else (a symbol, text, NaN) is a problem appended to ``problems`` (None returned).

    Parameters
    ----------
    value : number, SymPy number or None
        What was declared.
    what : str
        Names it in the problem.
    problems : list of str
        Where a problem goes.
    optional : bool
        None (and an infinite value) mean "no bound": returned as None.

    Returns
    -------
    float or None
    """
    if value is None and optional:
        return None
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        number = value                  # kept as given (the formulation hash prints it)
    else:
        try:
            number = float(sp.sympify(value))
        except (TypeError, ValueError, sp.SympifyError):
            problems.append(f"{what} must be a number, got {value!r}")
            return None
    if math.isnan(number) or (math.isinf(number) and not optional):
        problems.append(f"{what} must be a finite number, got {value!r}")
        return None
    return None if math.isinf(number) else number


@dataclass
class PhaseBuilder:
    """Collects one phase's declaration; created by :meth:`ModelBuilder.numeric_phase` etc."""

    owner: "ModelBuilder"
    name: str
    kind: str
    states: tuple[sp.Symbol, ...]
    doc: str = ""
    flow: dict[sp.Symbol, sp.Expr] = field(default_factory=dict)
    quadratures: dict[sp.Symbol, sp.Expr] = field(default_factory=dict)
    events: list[Event] = field(default_factory=list)
    path_failures: list[FailureCondition] = field(default_factory=list)
    path_outputs: list[tuple[sp.Symbol, str, sp.Expr]] = field(default_factory=list)
    time_scale: sp.Expr | None = None
    max_duration: float | None = None
    steps_per_scale: int | None = None
    timeout_failure: str = "EVENT_NOT_FOUND"
    duration: sp.Expr | None = None
    end_state: dict[sp.Symbol, sp.Expr] = field(default_factory=dict)
    transition: dict[sp.Symbol, sp.Expr] | None = None
    transition_failures: list[FailureCondition] = field(default_factory=list)
    instant: bool = False

    @property
    def T(self) -> sp.Symbol:
        """This phase's duration symbol ``T_<name>`` (usable in its solution and transition)."""
        return sp.Symbol(f"T_{self.name}", real=True)

    def set_flow(self, derivatives: Mapping[sp.Symbol, sp.Expr]) -> "PhaseBuilder":
        """dz/dt of the phase's states (a state left out is constant, e.g. a flag).

        Parameters
        ----------
        derivatives : mapping of sympy.Symbol to sympy expression
            Phase state -> its time derivative, in the phase's states, ``t``, the step constants,
            controls and parameters.

        Returns
        -------
        PhaseBuilder
            This phase, so that its verbs chain.

        See Also
        --------
        integrands : the integrands of the model's quadratures in this phase.
        grid : the fixed integration step, required with a flow.
        event : what ends the phase.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a ball thrown up from the floor", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> z, zdot = sp.symbols("z zdot", real=True)
        >>> fly = b.numeric_phase("flight", (z, zdot), "ballistic flight")
        >>> fly.set_flow({z: zdot, zdot: -g}) is fly
        True
        """
        self.flow.update({s: sp.sympify(e) for s, e in derivatives.items()})
        return self

    def integrands(self, quadratures: Mapping[sp.Symbol, sp.Expr]) -> "PhaseBuilder":
        """Integrands of the model's quadratures (:meth:`ModelBuilder.quadrature`) in this phase;
        each quadrature is the sum of its integrals over the phases that give it an integrand.

        Parameters
        ----------
        quadratures : mapping of sympy.Symbol to sympy expression
            Quadrature symbol -> its integrand in this phase (e.g. a power, for an energy).

        Returns
        -------
        PhaseBuilder
            This phase.

        See Also
        --------
        ModelBuilder.quadrature : declares the quadrature.
        ModelBuilder.output : an output may use the integrated value.
        kink : a zero of an absolute value inside an integrand.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a ball thrown up from the floor", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> z, zdot = sp.symbols("z zdot", real=True)
        >>> fly = b.numeric_phase("flight", (z, zdot), "ballistic flight")
        >>> work = b.quadrature("work")
        >>> fly.set_flow({z: zdot, zdot: -g}).integrands({work: sp.Abs(g * zdot)}) is fly
        True
        """
        self.quadratures.update({s: sp.sympify(e) for s, e in quadratures.items()})
        return self

    def event(self, name: str, guard: sp.Expr, *, terminal: bool = False, once: bool = True,
              reset: Mapping[sp.Symbol, sp.Expr] | None = None, enabled: sp.Expr | None = None,
              doc: str = "") -> "PhaseBuilder":
        """A guard event: fires where ``guard`` goes from positive to zero (one sign convention).

        Parameters
        ----------
        name : str
            The event's name (unique in the phase).
        guard : sympy expression
            The scalar guard, in the phase's states, ``t``, constants, controls and parameters.
        terminal : bool
            True: the event ends the phase (a numeric phase has exactly one terminal event); False:
            an internal event that applies ``reset`` and lets the phase go on.
        once : bool
            An internal event fires at most once per phase.
        reset : mapping of sympy.Symbol to sympy expression, optional
            The states an internal event sets, e.g. a force switch.
        enabled : sympy expression, optional
            The event fires only where this is positive (e.g. only while falling).
        doc : str
            What the event means.

        Returns
        -------
        PhaseBuilder
            This phase.

        See Also
        --------
        kink : a sign change either way of an absolute value's argument.
        then : the transition after the terminal event.
        fails_if_negative : a failure condition along the phase.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a ball thrown up from the floor", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> z, zdot = sp.symbols("z zdot", real=True)
        >>> fly = b.numeric_phase("flight", (z, zdot), "ballistic flight")
        >>> fly.event("landing", z, terminal=True, enabled=-zdot, doc="the ball lands, falling") is fly
        True
        """
        self.events.append(Event(name, sp.sympify(guard), "guard", terminal, once,
                                 tuple((s, sp.sympify(e)) for s, e in (reset or {}).items()),
                                 None if enabled is None else sp.sympify(enabled), doc))
        return self

    def kink(self, name: str, argument: sp.Expr, doc: str = "") -> "PhaseBuilder":
        """A zero of the argument of an absolute value in a quadrature or the flow: the integrator
        steps exactly onto it, so the integrals stay accurate across the kink.

        Parameters
        ----------
        name : str
            The kink's name.
        argument : sympy expression
            The argument of the absolute value.
        doc : str
            What it marks.

        Returns
        -------
        PhaseBuilder
            This phase.

        See Also
        --------
        integrands : the integrands that hold the absolute value.
        event : a guard that fires one way and may end the phase.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a ball thrown up from the floor", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> z, zdot = sp.symbols("z zdot", real=True)
        >>> fly = b.numeric_phase("flight", (z, zdot), "ballistic flight")
        >>> fly.kink("apex", zdot, doc="the ball turns at the top") is fly
        True
        """
        self.events.append(Event(name, sp.sympify(argument), "kink", False, False, (), None, doc))
        return self

    def fails_if_negative(self, code: str, expr: sp.Expr, doc: str = "", *, at: str) -> "PhaseBuilder":
        """The step fails with ``code`` where ``expr`` < 0, checked along this phase.

        Parameters
        ----------
        code : str
            A failure code: a built-in ``stepmap.failures.Failure`` name or one declared with
            :meth:`ModelBuilder.failure_code`.
        expr : sympy expression
            The condition, in the phase's states, controls, parameters and step constants.
        doc : str
            What the failure means.
        at : {"path", "end"}
            ``"path"``: at every integration step and event of the phase; ``"end"``: on the
            phase's end state, before its transition.

        Returns
        -------
        PhaseBuilder
            This phase.

        See Also
        --------
        ModelBuilder.fails_if_negative : the same on the section state (``at="entry"``/``"exit"``).
        ModelBuilder.failure_code : a failure code of the model's own.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a ball thrown up from the floor", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> z, zdot = sp.symbols("z zdot", real=True)
        >>> fly = b.numeric_phase("flight", (z, zdot), "ballistic flight")
        >>> fly.fails_if_negative("BELOW_GROUND", z + 1e-9, "the ball went through the floor", at="path") is fly
        True
        """
        failure = FailureCondition(code, sp.sympify(expr), doc)
        if at == "path":
            self.path_failures.append(failure)
        elif at == "end":
            self.transition_failures.append(failure)
        else:
            self.owner._problems.append(f"phase {self.name!r}: failure {code} at={at!r}; a phase checks "
                                        "failures at 'path' or 'end'")
        return self

    def track(self, symbol: sp.Symbol, kind: str, expr: sp.Expr) -> "PhaseBuilder":
        """A path output: the largest or smallest value of ``expr`` over the phase (at its integration
        steps and events), e.g. the peak leg force bounded by ``ModelBuilder.defaults(path_bounds=...)``.

        Parameters
        ----------
        symbol : sympy.Symbol
            The output's symbol; use it in :meth:`ModelBuilder.output`.
        kind : {"max", "min"}
            Which extreme is tracked.
        expr : sympy expression
            The tracked expression, in the phase's states, constants, controls and parameters.

        Returns
        -------
        PhaseBuilder
            This phase.

        See Also
        --------
        ModelBuilder.output : makes the tracked value an output of the step.
        ModelBuilder.defaults : ``path_bounds`` bound a tracked maximum in the optimisers.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a ball thrown up from the floor", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> z, zdot = sp.symbols("z zdot", real=True)
        >>> fly = b.numeric_phase("flight", (z, zdot), "ballistic flight")
        >>> height = sp.Symbol("height", real=True)
        >>> fly.track(height, "max", z) is fly
        True
        >>> _ = b.output("apex_height", height, "the highest point of the flight (m)")
        """
        self.path_outputs.append((symbol, kind, sp.sympify(expr)))
        return self

    def grid(self, time_scale: sp.Expr, max_duration: float, steps_per_scale: int,
             timeout_failure: str = "EVENT_NOT_FOUND") -> "PhaseBuilder":
        """The phase's integration grid: a fixed step h = ``time_scale`` / ``steps_per_scale``.

        Required for every numeric phase (:meth:`ModelBuilder.freeze` refuses a phase without it):
        the step count sets the integration error, so it is never silently defaulted.

        Parameters
        ----------
        time_scale : sympy expression
            The phase's natural time scale, in parameters, controls and step constants (e.g.
            sqrt(l / g) for a pendulum).
        max_duration : float
            The phase fails with ``timeout_failure`` after this many time scales without its
            terminal event.
        steps_per_scale : int
            Integration steps per time scale.
        timeout_failure : str
            The failure code of a phase that times out.

        Returns
        -------
        PhaseBuilder
            This phase.

        See Also
        --------
        set_flow : the flow integrated on the grid.
        event : the terminal event the grid runs to.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a ball thrown up from the floor", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> z, zdot = sp.symbols("z zdot", real=True)
        >>> fly = b.numeric_phase("flight", (z, zdot), "ballistic flight")
        >>> fly.grid(sp.sqrt(1 / g), max_duration=10.0, steps_per_scale=8) is fly
        True
        """
        problems = self.owner._problems
        self.time_scale = sp.sympify(time_scale)
        duration = declared_number(max_duration, f"phase {self.name!r}: grid max_duration", problems)
        self.max_duration = None if duration is None else float(duration)
        steps = declared_number(steps_per_scale, f"phase {self.name!r}: grid steps_per_scale", problems)
        if steps is not None and steps != int(steps):
            problems.append(f"phase {self.name!r}: grid steps_per_scale must be a whole number, got {steps_per_scale!r}")
        self.steps_per_scale = None if steps is None else int(steps)
        if self.max_duration is None or self.steps_per_scale is None:     # reported; not "missing" too
            self.max_duration, self.steps_per_scale = 1.0, 1
        self.timeout_failure = timeout_failure
        return self

    def solution(self, duration: sp.Expr, end_state: Mapping[sp.Symbol, sp.Expr]) -> "PhaseBuilder":
        """A closed-form phase's duration and end state, in terms of its start state.

        Parameters
        ----------
        duration : sympy expression
            The phase's duration.
        end_state : mapping of sympy.Symbol to sympy expression
            Phase state -> its value at the end (a state left out keeps its start value).

        Returns
        -------
        PhaseBuilder
            This phase.

        See Also
        --------
        ModelBuilder.closed_form_phase : declares the phase.
        then : the transition after it.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a ball thrown up from the floor", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> z, zdot = sp.symbols("z zdot", real=True)
        >>> fly = b.closed_form_phase("flight", (z, zdot), "ballistic flight, solved")
        >>> fly.solution(2 * zdot / g, {zdot: -zdot}) is fly
        True
        """
        self.duration = sp.sympify(duration)
        self.end_state.update({s: sp.sympify(e) for s, e in end_state.items()})
        return self

    def then(self, transition: Mapping[sp.Symbol, sp.Expr]) -> "PhaseBuilder":
        """The transition after the phase: the next phase's start states, or after the last phase
        the next section state, in this phase's end state.

        Parameters
        ----------
        transition : mapping of sympy.Symbol to sympy expression
            Every state of the next phase (or every section state ``<name>_k``) -> its value; an
            impact map or a relabelling of the legs goes here.

        Returns
        -------
        PhaseBuilder
            This phase.

        See Also
        --------
        ModelBuilder.enter : the map from the section state to the first phase.
        ModelBuilder.freeze : checks that every transition gives every state it must.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a ball thrown up from the floor", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> z, zdot = sp.symbols("z zdot", real=True)
        >>> fly = b.numeric_phase("flight", (z, zdot), "ballistic flight")
        >>> v_k = b.section_state("v", "m/s", (0, None), "upward speed just after a bounce", guess=2.0)
        >>> fly.then({v_k: -0.8 * zdot}) is fly
        True
        """
        self.transition = {s: sp.sympify(e) for s, e in transition.items()}
        return self


class ModelBuilder:
    """Declare a model, then :meth:`freeze` it (the whole declaration is validated there).

    A step is a fixed schedule of phases between two crossings of the Poincaré section (see the
    module docstring); the verbs below declare its quantities, its schedule, its outputs, the
    optimisers' defaults and its drawing.

    Parameters
    ----------
    name : str
        The model's name (an identifier): the generated module's name and the name in messages.
    doc : str
        One line on what the model is.
    thesis : str
        Where its equations come from (a thesis section, a paper); may be empty.

    See Also
    --------
    freeze : validate and return the immutable :class:`Model`.
    stepmap.load_model : a frozen model, or a file whose ``build()`` returns one, to the numerics.
    PhaseBuilder : the verbs of one phase.

    Examples
    --------
    A ball thrown up from a floor that kicks it at every bounce, v' = e v + P:

    >>> import sympy as sp
    >>> from stepmap.symbolic import ModelBuilder
    >>> b = ModelBuilder("ball", doc="a ball bouncing on a floor that kicks it", thesis="")
    >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
    >>> e = b.parameter("e", 0.6, "", (0, 1), "restitution")
    >>> P = b.control("P", 1.0, "m/s", (0, None), "the floor's kick")
    >>> v_k = b.section_state("v", "m/s", (0, 10), "upward speed just after a bounce", guess=2.0)
    >>> b.section("just after a bounce")
    >>> z, zdot = sp.symbols("z zdot", real=True)
    >>> b.enter({z: 0, zdot: v_k})
    >>> fly = b.numeric_phase("flight", (z, zdot), "ballistic flight")
    >>> _ = fly.set_flow({z: zdot, zdot: -g}).event("landing", z, terminal=True, enabled=-zdot)
    >>> scale = b.constant("t_scale", v_k / g + 0.01)
    >>> _ = fly.grid(scale, max_duration=10.0, steps_per_scale=4).then({v_k: -e * zdot + P})
    >>> _ = b.output("flight_time", sp.Symbol("T_flight", real=True), "time between bounces (s)")
    >>> model = b.freeze()
    >>> model.name, model.section_names, model.control_names
    ('ball', ('v',), ('P',))
    """

    def __init__(self, name: str, doc: str, thesis: str):
        self.name, self.doc, self.thesis = name, doc, thesis
        self._parameters: list[Quantity] = []
        self._controls: list[Quantity] = []
        self._section: list[Quantity] = []
        self._section_doc = ""
        self._constants: list[tuple[sp.Symbol, sp.Expr]] = []
        self._entry: dict[sp.Symbol, sp.Expr] = {}
        self._entry_failures: list[FailureCondition] = []
        self._phases: list[PhaseBuilder] = []
        self._exit_failures: list[FailureCondition] = []
        self._quadratures: list[sp.Symbol] = []
        self._outputs: list[tuple[str, sp.Expr, str]] = []
        self._options: dict[str, str] = {}
        self._failure_codes: dict[str, str] = {}
        self._defaults: dict[str, object] = {}
        self._drawing: dict | None = None
        self._switch: Switch | None = None
        self._planning: Planning | None = None
        self._cycle_conditions: list[CycleCondition] = []
        self._problems: list[str] = []        # declaration mistakes found before freeze

    # -- quantities ----------------------------------------------------------------------
    def parameter(self, name: str, default: float, units: str = "", bounds=(None, None),
                  doc: str = "") -> sp.Symbol:
        """A parameter of the model: constant over a step, changeable per call (``--param``).

        Parameters
        ----------
        name : str
            Its name (also its SymPy symbol's).
        default : float
            Its default value (a number; SymPy numbers such as ``sp.pi`` are evaluated).
        units : str
            Its units, e.g. ``"m/s^2"`` (shown in messages, tables and figures).
        bounds : (float or None, float or None)
            The values allowed (None or an infinity: unbounded; SymPy numbers evaluated); a value
            outside them is refused as bad input.
        doc : str
            What it is.

        Returns
        -------
        sympy.Symbol
            The parameter's symbol, for the model's expressions.

        See Also
        --------
        control : a quantity chosen once per step.
        section_state : a coordinate of the Poincaré section.

        Examples
        --------
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a bouncing ball", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> g, g.is_real
        (g, True)
        """
        s = sp.Symbol(name, real=True)
        self._parameters.append(self._quantity("parameter", name, s, default, units, bounds, doc))
        return s

    def control(self, name: str, default: float, units: str = "", bounds=(None, None),
                doc: str = "") -> sp.Symbol:
        """A control: chosen once per step and held over it (the optimisers' variables).

        Parameters
        ----------
        name : str
            Its name (also its SymPy symbol's).
        default : float
            Its value when a call gives none.
        units : str
            Its units.
        bounds : (float or None, float or None)
            Its physical range (None: unbounded); every route that steps the model refuses a
            control outside it, and the optimisers search ``defaults(control_ranges=...)`` within it.
        doc : str
            What it is.

        Returns
        -------
        sympy.Symbol
            The control's symbol.

        See Also
        --------
        parameter : a quantity constant over a step.
        defaults : the control ranges the optimisers search by default.

        Examples
        --------
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a bouncing ball", thesis="")
        >>> P = b.control("P", 0.0, "m/s", (0, None), "the floor's kick at each bounce")
        >>> P
        P
        """
        s = sp.Symbol(name, real=True)
        self._controls.append(self._quantity("control", name, s, default, units, bounds, doc))
        return s

    def section_state(self, name: str, units: str = "", bounds=(None, None), doc: str = "",
                      guess: float | None = None) -> sp.Symbol:
        """A coordinate of the Poincaré section; its symbol is ``<name>_k``.

        Parameters
        ----------
        name : str
            The coordinate's name (the symbol is ``<name>_k``).
        units : str
            Its units.
        bounds : (float or None, float or None)
            The section's extent in it: a start state outside fails the step with
            ``OUTSIDE_SECTION``.
        doc : str
            What it is.
        guess : float, optional
            A starting point for fixed-point searches (never a result).

        Returns
        -------
        sympy.Symbol
            The symbol ``<name>_k``: x_k in :meth:`enter` and the failures at entry, x_k+1 in the
            last phase's :meth:`PhaseBuilder.then`.

        See Also
        --------
        section : says where the section lies.
        enter : maps the section state to the first phase's states.

        Examples
        --------
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a bouncing ball", thesis="")
        >>> b.section_state("v", "m/s", (0, 10), "upward speed just after a bounce", guess=2.0)
        v_k
        """
        s = sp.Symbol(f"{name}_k", real=True)
        self._section.append(self._quantity("section state", name, s, guess, units, bounds, doc, optional=True))
        return s

    def _quantity(self, kind: str, name: str, symbol: sp.Symbol, default, units: str, bounds, doc: str,
                  optional: bool = False) -> Quantity:
        """A Quantity with its numbers evaluated (:func:`declared_number`); problems go to freeze."""
        problems = self._problems
        value = declared_number(default, f"{kind} {name}: default" if not optional else f"{kind} {name}: guess",
                                problems, optional=optional)
        value = None if value is None else float(value)
        try:
            lo, hi = bounds
        except (TypeError, ValueError):
            problems.append(f"{kind} {name}: bounds must be a pair (low, high), None for an open side; got {bounds!r}")
            lo = hi = None
        lo = declared_number(lo, f"{kind} {name}: lower bound", problems, optional=True)
        hi = declared_number(hi, f"{kind} {name}: upper bound", problems, optional=True)
        if lo is not None and hi is not None and not lo <= hi:
            problems.append(f"{kind} {name}: bounds ({lo}, {hi}) are empty (low above high)")
        return Quantity(name, symbol, value, units, (lo, hi), doc)

    def section(self, doc: str) -> None:
        """Say where the Poincaré section lies (e.g. "apex of flight, ydot = 0").

        Parameters
        ----------
        doc : str
            The section, in words (shown in the model's description and reports).

        See Also
        --------
        section_state : the section's coordinates.

        Examples
        --------
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a bouncing ball", thesis="")
        >>> b.section("just after a bounce")
        """
        self._section_doc = str(doc)

    def quadrature(self, name: str) -> sp.Symbol:
        """A step quadrature (e.g. an energy), integrated over the phases that give it
        :meth:`PhaseBuilder.integrands`; usable in the outputs.

        Parameters
        ----------
        name : str
            Its name (also its symbol's).

        Returns
        -------
        sympy.Symbol
            Its symbol: a phase's integrand is keyed by it, an output may use its total.

        See Also
        --------
        PhaseBuilder.integrands : its integrand in a phase.
        output : an output of the step that uses it.

        Examples
        --------
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a bouncing ball", thesis="")
        >>> work = b.quadrature("work")
        >>> _ = b.output("work_done", work, "work of the actuator over the step (J)")
        """
        s = sp.Symbol(name, real=True)
        self._quadratures.append(s)
        return s

    def constant(self, name: str, expr: sp.Expr) -> sp.Symbol:
        """A step constant: computed once from (x_k, u, p) at the start of the step, usable in
        every expression after it.

        Parameters
        ----------
        name : str
            Its name (also its symbol's).
        expr : sympy expression
            Its value, in the section states, controls, parameters and earlier constants.

        Returns
        -------
        sympy.Symbol
            Its symbol.

        See Also
        --------
        enter : the first phase's start state, which may use constants.
        PhaseBuilder.grid : a time scale is often a constant.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a bouncing ball", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> v_k = b.section_state("v", "m/s", (0, 10), "upward speed just after a bounce")
        >>> b.constant("t_up", v_k / g)
        t_up
        """
        s = sp.Symbol(name, real=True)
        self._constants.append((s, sp.sympify(expr)))
        return s

    def option(self, name: str, value: str) -> None:
        """A build-time option of the model, recorded in the generated module (a built-in model's
        variants, e.g. the hopper's ``switch="ldot"``, are chosen by such options).

        Parameters
        ----------
        name : str
            The option's name.
        value : str
            Its value.

        See Also
        --------
        stepmap.load_model : passes options to a model's build function.

        Examples
        --------
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a bouncing ball", thesis="")
        >>> b.option("floor", "rigid")
        """
        self._options[name] = str(value)

    def failure_code(self, name: str, doc: str = "") -> str:
        """Declare a failure code of this model (beside the built-in ``stepmap.failures.Failure``).

        Parameters
        ----------
        name : str
            An upper-case identifier, e.g. ``"ROLLED_BACK"``, not a built-in code's name.
        doc : str
            What the failure means.

        Returns
        -------
        str
            ``name``, to pass to ``fails_if_negative``.

        See Also
        --------
        fails_if_negative : uses the code in a failure condition.
        stepmap.failures.Failure : the built-in codes.

        Examples
        --------
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a bouncing ball", thesis="")
        >>> b.failure_code("NO_LIFT", "the ball leaves the floor too slowly to count as a bounce")
        'NO_LIFT'
        """
        from ..failures import FAILURE_NAMES

        if not name.isidentifier() or name.upper() != name or name in FAILURE_NAMES:
            self._problems.append(f"failure code {name!r} must be a new upper-case identifier "
                                  f"(built-in codes: {FAILURE_NAMES})")
        else:
            self._failure_codes[name] = doc
        return name

    def defaults(self, *, control_ranges: Mapping[str, tuple[float, float]] | None = None,
                 path_bounds: Mapping[str, float] | None = None, cost: str | None = None,
                 S: Mapping[str, float] | None = None, free_controls: Iterable[str] | None = None,
                 state_ranges: Mapping[str, tuple[float, float]] | None = None) -> None:
        """Numerical defaults of the optimisation layer, written into the generated META.

        Parameters
        ----------
        control_ranges : mapping, optional
            Control name -> (low, high) searched by optimisers (OCLF, policies), narrower than the
            control's physical bounds.
        path_bounds : mapping, optional
            Output name -> upper bound along the step (e.g. the hopper's leg force ``F_max``; the
            output must be a tracked path maximum).
        cost : str, optional
            The output an OCLF step minimises by default (thesis eqs 4.6, 5.4).
        S : mapping, optional
            Section state name -> diagonal entry of the default Lyapunov weight S (eq 4.7).
        free_controls : iterable of str, optional
            The controls a fixed point solves for by default (the state held), e.g. the hopper's
            touchdown angle (5.4.1); empty or absent: the state is solved, controls held.
        state_ranges : mapping, optional
            Section state name -> (low, high): the region generic code samples by default (the
            dataset grid of thesis 7.4.2.1, ``stepmap.optim.learning.dataset.dataset_grid``),
            within the states' bounds; the bounds where not given.

        See Also
        --------
        stepmap.optim.OCLF : reads ``cost``, ``S`` and ``control_ranges`` when not given.
        stepmap.optim.fixed_point : frees ``free_controls`` by default.
        stepmap.optim.learning.dataset.dataset_grid : samples ``state_ranges``.

        Examples
        --------
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a bouncing ball", thesis="")
        >>> P = b.control("P", 1.0, "m/s", (0, None), "the floor's kick")
        >>> v_k = b.section_state("v", "m/s", (0, 10), "upward speed just after a bounce")
        >>> _ = b.output("kick_energy", P**2 / 2, "kinetic energy of the kick per mass (J/kg)")
        >>> b.defaults(control_ranges={"P": (0.0, 3.0)}, cost="kick_energy", S={"v": 1.0},
        ...            state_ranges={"v": (1.0, 5.0)})
        """
        problems = self._problems

        def number(v, what):
            return declared_number(v, f"defaults {what}", problems)

        def pairs(what, ranges):
            def pair(k, v):
                if not (isinstance(v, (tuple, list)) and len(v) == 2):
                    problems.append(f"defaults {what} {k}: expected (low, high), got {v!r}")
                    return None
                return number(v[0], f"{what} {k} low"), number(v[1], f"{what} {k} high")
            return None if ranges is None else tuple(sorted((k, pair(k, v)) for k, v in ranges.items()))

        given = {"control_ranges": pairs("control_ranges", control_ranges),
                 "state_ranges": pairs("state_ranges", state_ranges),
                 "path_bounds": None if path_bounds is None else
                 tuple(sorted((k, number(v, f"path_bounds {k}")) for k, v in path_bounds.items())),
                 "cost": cost, "S": None if S is None else tuple((k, number(v, f"S {k}")) for k, v in S.items()),
                 "free_controls": None if free_controls is None else tuple(free_controls)}
        self._defaults.update({k: v for k, v in given.items() if v is not None})

    def control_switch(self, measure: sp.Expr, *, off_above: Iterable[str] = (), off_below: Iterable[str] = (),
               doc: str = "") -> None:
        """A control switch around the fixed point an optimiser steers to (thesis 4.4.3, Fig. 19).

        Where the start state's ``measure`` is above the fixed point's the controls ``off_above``
        are held at 0, where it is below the controls ``off_below``, and at the tie both.  Generic
        code reads it from META (an OCLF problem with ``control_switch=True``, the policies fitted to its
        tabulation, the cycle library's funnels).

        Parameters
        ----------
        measure : sympy expression
            A function of the section states ``<name>_k`` and the parameters (the hopper: the apex
            total energy m xdot^2 / 2 + m g y).
        off_above, off_below : iterable of str
            Controls held at 0 above and below the fixed point's measure (the hopper: the thrust
            ``Pt`` above, the braking force ``Pb`` below); disjoint, 0 within their bounds.
        doc : str
            What the measure is and why the switch holds.

        See Also
        --------
        stepmap.optim.ControlSwitch : the declared switch around one fixed point.
        stepmap.optim.OCLF : ``control_switch=True`` uses it.

        Examples
        --------
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a ball kicked up or braked at each bounce", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> kick = b.control("kick", 0.0, "m/s", (0, None), "the floor's kick")
        >>> brake = b.control("brake", 0.0, "m/s", (0, None), "the floor's brake")
        >>> v_k = b.section_state("v", "m/s", (0, 10), "upward speed just after a bounce")
        >>> b.control_switch(v_k**2 / 2, off_above=("kick",), off_below=("brake",),
        ...                  doc="kinetic energy after the bounce: brake above the cycle's, kick below")
        """
        if self._switch is not None:
            self._problems.append("control switch declared twice (one per model)")
        self._switch = Switch(sp.sympify(measure), tuple(off_above), tuple(off_below), doc)
    def planning(self, *, progress: str, progress_range: tuple[float, float], foothold: str, placement: str,
                 cost: str, controls: Mapping[str, tuple[float, float]], states: Mapping[str, tuple[float, float]],
                 duration: str, time_unit: float, cost_scale: float = 1.0,
                 constraints: Mapping[str, tuple[float | None, float | None]] | None = None,
                 parameters: Mapping[str, float] | None = None, smoothing: Mapping[str, float] | None = None,
                 start: Mapping[str, float] | None = None, guesses: Iterable[Mapping[str, float]] = ()) -> None:
        """Declare what a stepping-stone planner needs of a step (thesis 7.3, eq 7.3), written
        into the generated META and read by ``stepmap.optim.planning``
        (:mod:`stepmap.symbolic.planning`).

        Parameters
        ----------
        progress : str
            The output that is the body's horizontal progress over a step.
        progress_range : (float, float)
            The step lengths (``progress``) a plan may use, 0 < lo < hi.
        foothold : str
            The output that is where the new foot lands, relative to the body's horizontal
            position at the section the step starts from.
        placement : str
            The planned control that moves the foothold monotonically at a given section state.
        cost : str
            The per-step cost output the plan's objective sums (E_i of eq 7.3).
        controls : mapping
            Control name -> (lo, hi): the controls a plan chooses (the others stay at their
            declared defaults), within their bounds.
        states : mapping
            Section state name -> (lo, hi), every section state: the box where plans stay.
        duration : str
            The output that is the step's duration, in the model's time unit.
        time_unit : float
            Seconds per unit of the model's time (for real-time budgets), > 0.
        cost_scale : float
            The objective is sum_i cost_i / (cost_scale d) over the distance d planned (eq 7.3:
            m g), > 0.
        constraints : mapping, optional
            Output name -> (lo, hi) that every planned step keeps, None for an open side.
        parameters : mapping, optional
            Parameter values of the model as it is planned for and as its steps are executed
            (e.g. a walker's actuated swing); the others keep their defaults.
        smoothing : mapping, optional
            Parameter values that only the planner's model of the step uses (e.g. a smoothed
            ``|a|``); executed steps keep ``parameters``.
        start : mapping, optional
            The section state a run starts from by default (inside ``states``); default the
            section states' guesses.
        guesses : iterable of mapping, optional
            Values of planned controls other than ``placement`` that the default start of a plan
            tries, each with every placement it tries.

        See Also
        --------
        output : the outputs the declaration names (progress, foothold, cost, duration).
        stepmap.optim.Planner : plans on a model that declares it.

        Examples
        --------
        A ball that hops forward at speed u: its progress and foothold are u times the flight.

        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("hop", doc="a ball hopping forward", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> u = b.control("u", 1.0, "m/s", (0, None), "forward speed in the flight")
        >>> P = b.control("P", 2.0, "m/s", (0, None), "the floor's kick")
        >>> v_k = b.section_state("v", "m/s", (0, 10), "upward speed just after a bounce", guess=2.0)
        >>> z, zdot = sp.symbols("z zdot", real=True)
        >>> b.enter({z: 0, zdot: v_k})
        >>> fly = b.numeric_phase("flight", (z, zdot), "ballistic flight")
        >>> _ = fly.set_flow({z: zdot, zdot: -g}).event("landing", z, terminal=True, enabled=-zdot)
        >>> _ = fly.grid(b.constant("t_scale", v_k / g + 0.01), 10.0, 4).then({v_k: P})
        >>> T = sp.Symbol("T_flight", real=True)
        >>> for name, expr in (("distance", u * T), ("flight_time", T), ("kick_energy", P**2 / 2)):
        ...     _ = b.output(name, expr, name)
        >>> b.planning(progress="distance", progress_range=(0.1, 2.0), foothold="distance", placement="u",
        ...            cost="kick_energy", controls={"u": (0.0, 2.0), "P": (0.5, 3.0)}, states={"v": (0.5, 5.0)},
        ...            duration="flight_time", time_unit=1.0)
        >>> b.freeze().planning.placement
        'u'
        """
        self._planning = planning_declaration(
            progress=progress, progress_range=progress_range, foothold=foothold, placement=placement, cost=cost,
            controls=controls, states=states, duration=duration, time_unit=time_unit, cost_scale=cost_scale,
            constraints=constraints, parameters=parameters, smoothing=smoothing, start=start, guesses=list(guesses))

    # -- schedule ------------------------------------------------------------------------
    def enter(self, start: Mapping[sp.Symbol, sp.Expr]) -> None:
        """Map the section state to the first phase's start state.

        Parameters
        ----------
        start : mapping of sympy.Symbol to sympy expression
            Every state of the first phase -> its value, in the section states ``<name>_k``,
            controls, parameters and constants.

        See Also
        --------
        section_state : the symbols ``<name>_k`` used here.
        PhaseBuilder.then : the map back to the section after the last phase.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a bouncing ball", thesis="")
        >>> v_k = b.section_state("v", "m/s", (0, 10), "upward speed just after a bounce")
        >>> z, zdot = sp.symbols("z zdot", real=True)
        >>> b.enter({z: 0, zdot: v_k})
        """
        self._entry = {s: sp.sympify(e) for s, e in start.items()}

    def fails_if_negative(self, code: str, expr: sp.Expr, doc: str = "", *, at: str) -> None:
        """The step fails with ``code`` where ``expr`` < 0, checked on a section state.

        Parameters
        ----------
        code : str
            A failure code: a built-in ``stepmap.failures.Failure`` name or one declared with
            :meth:`failure_code`.
        expr : sympy expression
            The condition, in the section states ``<name>_k``, controls, parameters and step
            constants.
        doc : str
            What the failure means.
        at : {"entry", "exit"}
            ``"entry"``: on x_k, before the step; ``"exit"``: on the next section state (the
            symbols ``<name>_k`` mean x_{k+1} there).

        See Also
        --------
        PhaseBuilder.fails_if_negative : the same along a phase (``at="path"``/``"end"``).
        failure_code : a failure code of the model's own.

        Examples
        --------
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a bouncing ball", thesis="")
        >>> v_k = b.section_state("v", "m/s", (0, 10), "upward speed just after a bounce")
        >>> code = b.failure_code("NO_LIFT", "the ball leaves the floor too slowly")
        >>> b.fails_if_negative(code, v_k - 0.1, "slower than 0.1 m/s", at="entry")
        """
        failure = FailureCondition(code, sp.sympify(expr), doc)
        if at == "entry":
            self._entry_failures.append(failure)
        elif at == "exit":
            self._exit_failures.append(failure)
        else:
            self._problems.append(f"failure {code} at={at!r}; the model checks failures at 'entry' or 'exit' "
                                  "(a phase's at 'path' or 'end')")

    def numeric_phase(self, name: str, states: Iterable[sp.Symbol], doc: str = "", *,
                      instant: bool = False) -> PhaseBuilder:
        """A phase integrated numerically (its flow, events and ``grid`` follow).

        Parameters
        ----------
        name : str
            The phase's name (its duration symbol is ``T_<name>``).
        states : iterable of sympy.Symbol
            The phase's states, in order.
        doc : str
            What happens in the phase.
        instant : bool
            The phase may end where it starts: a terminal guard at zero and not rising at the
            phase's start fires at once (e.g. a knee that may stay locked through a step).  By
            default such a start fails the step with ``ZERO_DURATION``: a guard fires where it goes
            from positive to zero, and a phase that ends at once usually means a sign is wrong.

        Returns
        -------
        PhaseBuilder
            The phase, for its verbs (:meth:`PhaseBuilder.set_flow`, ``event``, ``grid``, ``then``).

        See Also
        --------
        closed_form_phase : a phase whose duration and end state are known in closed form.
        PhaseBuilder.grid : the integration grid every numeric phase declares.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a ball thrown up from the floor", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> z, zdot = sp.symbols("z zdot", real=True)
        >>> fly = b.numeric_phase("flight", (z, zdot), "ballistic flight")
        >>> fly.name, fly.kind, fly.T
        ('flight', 'numeric', T_flight)
        """
        ph = PhaseBuilder(self, name, "numeric", tuple(states), doc, instant=instant)
        self._phases.append(ph)
        return ph

    def closed_form_phase(self, name: str, states: Iterable[sp.Symbol], doc: str = "") -> PhaseBuilder:
        """A phase given in closed form: its duration and end state in terms of its start state.

        Parameters
        ----------
        name : str
            The phase's name (its duration symbol is ``T_<name>``).
        states : iterable of sympy.Symbol
            The phase's states, in order.
        doc : str
            What happens in the phase.

        Returns
        -------
        PhaseBuilder
            The phase, for :meth:`PhaseBuilder.solution` and :meth:`PhaseBuilder.then`.

        See Also
        --------
        numeric_phase : a phase that is integrated.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a ball thrown up from the floor", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> z, zdot = sp.symbols("z zdot", real=True)
        >>> fly = b.closed_form_phase("flight", (z, zdot), "ballistic flight, solved")
        >>> fly.kind
        'closed_form'
        """
        ph = PhaseBuilder(self, name, "closed_form", tuple(states), doc)
        self._phases.append(ph)
        return ph

    def output(self, name: str, expr: sp.Expr, doc: str = "") -> sp.Symbol:
        """An output of the step: a value the step map returns beside the next state.

        Parameters
        ----------
        name : str
            The output's name (``StepResult.outputs[name]``).
        expr : sympy expression
            Its value, in the section states, controls, parameters, constants, the phases' durations
            ``T_<phase>``, quadratures, tracked path outputs and the end states.
        doc : str
            What it is, with its units.

        Returns
        -------
        sympy.Symbol
            The output's symbol.

        See Also
        --------
        defaults : ``cost`` names the output an OCLF minimises.
        PhaseBuilder.track : a path maximum or minimum to output.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a bouncing ball", thesis="")
        >>> P = b.control("P", 0.0, "m/s", (0, None), "the floor's kick")
        >>> b.output("kick_energy", P**2 / 2, "kinetic energy of the kick per mass (J/kg)")
        kick_energy
        """
        self._outputs.append((name, sp.sympify(expr), doc))
        return sp.Symbol(name, real=True)

    def cycle_condition(self, expr: sp.Expr, doc: str) -> None:
        """What a valid cycle of this model is: a fixed point of the step map counts as a cycle
        only where ``expr >= 0``; ``fixed_point`` reports one that violates it as
        ``Status.DEGENERATE`` (e.g. a walker standing still: its step length below a minimum).

        Parameters
        ----------
        expr : sympy expression
            In the step's outputs (the symbols :meth:`output` returns), the section states
            ``<name>_k`` (the cycle's state), the controls and the parameters.
        doc : str
            What a valid cycle is, for the message of a degenerate one.

        See Also
        --------
        fails_if_negative : a failure of a step (not of a cycle).
        stepmap.optim.fixed_point : the solve that reports a violated condition as DEGENERATE.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("walker", doc="a walker that must move", thesis="")
        >>> length = b.output("step_length", sp.Symbol("s", real=True), "step length (m)")
        >>> b.cycle_condition(length - 0.01, "a step of at least 1 cm: a walker standing still is no gait")
        >>> len(b._cycle_conditions)
        1
        """
        self._cycle_conditions.append(CycleCondition(sp.sympify(expr), str(doc)))

    def draw(self, points: Mapping[str, tuple], *, phases: Mapping[str, Mapping[str, tuple]] | None = None,
             links: Iterable = (), springs: Iterable = (), ground: tuple[str, str] | None = None,
             masses: Iterable[str] = (), anchor: str | None = None, units: Mapping[str, str] | None = None) -> None:
        """Declare how the model draws itself (for ``stepmap animate`` and
        :func:`stepmap.optim.trajectory`'s points); see :func:`stepmap.symbolic.drawing.declare`.

        Parameters
        ----------
        points : mapping of str to (sympy expression, sympy expression)
            Point name -> (x, y) in the phases' states (and ``t``, constants, controls, parameters),
            in the model's own frame.
        phases : mapping of str to mapping, optional
            Phase name -> the points that differ in that phase.
        links, springs : iterable of (str, str)
            Pairs of point names drawn as bars or as zig-zag springs.
        ground : (str, str), optional
            Two points on the ground line, drawn as a whole line through them.
        masses : iterable of str
            Points drawn as discs.
        anchor : str, optional
            A point that moves continuously in the world (the hip, the body): animations shift each
            phase and step so that it does not jump where the frame changes.
        units : mapping, optional
            ``{"length": ..., "time": ...}``: the units of the points' coordinates and of time
            (default ``"m"`` and ``"s"``); a nondimensional model gives its own, e.g.
            ``{"length": "l", "time": "√(l/g)"}``.  Animations label their axes and clock with them.

        See Also
        --------
        stepmap.symbolic.drawing.declare : checks the names and resolves the points per phase.
        stepmap.tools.animate.animate_trajectory : draws the declared points over a trajectory.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a ball thrown up from the floor", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> z, zdot = sp.symbols("z zdot", real=True)
        >>> fly = b.numeric_phase("flight", (z, zdot), "ballistic flight")
        >>> b.draw({"ball": (0, z), "floor_a": (-1, 0), "floor_b": (1, 0)}, masses=["ball"],
        ...        ground=("floor_a", "floor_b"), anchor="ball", units={"length": "m", "time": "s"})
        """
        self._drawing = {"points": dict(points), "phases": phases, "links": tuple(links),
                         "springs": tuple(springs), "ground": ground, "masses": tuple(masses), "anchor": anchor,
                         "units": units}

    # -- freeze --------------------------------------------------------------------------
    def freeze(self) -> Model:
        """Validate the declaration and return the immutable model.

        Every check runs (names, shapes, the scope of every expression, failure codes, defaults, the
        drawing), so one error lists every problem of the declaration, not just the first.

        Returns
        -------
        Model
            The frozen model: what ``stepmap codegen`` prints and :func:`stepmap.load_model` loads.

        Raises
        ------
        ModelError
            One error listing every problem of the declaration, one line each.

        See Also
        --------
        stepmap.load_model : loads a frozen model (or a file whose ``build()`` returns one).
        ModelBuilder : the verbs that declare the model.

        Examples
        --------
        >>> import sympy as sp
        >>> from stepmap.symbolic import ModelBuilder
        >>> b = ModelBuilder("ball", doc="a ball bouncing on a floor that kicks it", thesis="")
        >>> g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
        >>> e = b.parameter("e", 0.6, "", (0, 1), "restitution")
        >>> P = b.control("P", 1.0, "m/s", (0, None), "the floor's kick")
        >>> v_k = b.section_state("v", "m/s", (0, 10), "upward speed just after a bounce", guess=2.0)
        >>> b.section("just after a bounce")
        >>> z, zdot = sp.symbols("z zdot", real=True)
        >>> b.enter({z: 0, zdot: v_k})
        >>> fly = b.numeric_phase("flight", (z, zdot), "ballistic flight")
        >>> _ = fly.set_flow({z: zdot, zdot: -g}).event("landing", z, terminal=True, enabled=-zdot)
        >>> scale = b.constant("t_scale", v_k / g + 0.01)
        >>> _ = fly.grid(scale, max_duration=10.0, steps_per_scale=4).then({v_k: -e * zdot + P})
        >>> _ = b.output("flight_time", sp.Symbol("T_flight", real=True), "time between bounces (s)")
        >>> model = b.freeze()
        >>> model.formulation_hash()[:8] == b.freeze().formulation_hash()[:8]
        True

        A declaration with mistakes is refused with all of them at once:

        >>> bad = ModelBuilder("bad", doc="", thesis="")
        >>> _ = bad.numeric_phase("swing", (z,), "no flow, grid, event or transition")
        >>> bad.freeze()
        Traceback (most recent call last):
        ...
        stepmap.errors.ModelError: ...
        """
        problems = list(self._problems)
        phases = []
        for ph in self._phases:
            flow = tuple(ph.flow.get(s, sp.Integer(0)) for s in ph.states) if ph.kind == "numeric" else ()
            end = tuple(ph.end_state.get(s, s) for s in ph.states) if ph.kind == "closed_form" else ()
            quads = tuple((q, ph.quadratures[q]) for q in self._quadratures if q in ph.quadratures)
            phases.append(Phase(
                name=ph.name, kind=ph.kind, states=ph.states, doc=ph.doc, flow=flow, quadratures=quads,
                events=tuple(ph.events), path_failures=tuple(ph.path_failures),
                path_outputs=tuple(ph.path_outputs), time_scale=ph.time_scale,
                max_duration=ph.max_duration, steps_per_scale=ph.steps_per_scale,
                timeout_failure=ph.timeout_failure, instant=ph.instant, duration=ph.duration, end_state=end,
                transition=self._ordered_transition(ph, len(phases), problems),
                transition_failures=tuple(ph.transition_failures)))
        model = Model(
            name=self.name, doc=self.doc, thesis=self.thesis, parameters=tuple(self._parameters),
            controls=tuple(self._controls), section=tuple(self._section), section_doc=self._section_doc,
            constants=tuple(self._constants),
            entry=tuple(self._entry[s] for s in self._phases[0].states) if self._phases and
            all(s in self._entry for s in self._phases[0].states) else (),
            entry_failures=tuple(self._entry_failures), phases=tuple(phases),
            exit_failures=tuple(self._exit_failures), quadratures=tuple(self._quadratures),
            outputs=tuple(self._outputs), options=tuple(sorted(self._options.items())),
            failure_codes=tuple(self._failure_codes.items()), defaults=tuple(sorted(self._defaults.items())),
            control_switch=self._switch, planning=self._planning,
            cycle_conditions=tuple(self._cycle_conditions))
        model = self._with_drawing(model, problems)
        validate(model, self, problems)
        return model

    def _with_drawing(self, model: Model, problems: list[str]) -> Model:
        """``model`` with its drawing declared (its naming problems appended to ``problems``; the
        scope of its points is checked with the rest, in :func:`validate`)."""
        if self._drawing is None:
            return model
        d = dict(self._drawing)
        return replace(model, drawing=declare([ph.name for ph in model.phases], d.pop("points"), problems=problems, **d))

    def _ordered_transition(self, ph: PhaseBuilder, phases_so_far: int, problems: list[str]) -> tuple[sp.Expr, ...]:
        if ph.transition is None:
            problems.append(f"phase {ph.name!r} has no transition (call .then(...))")
            return ()
        last = phases_so_far == len(self._phases) - 1
        targets = [q.symbol for q in self._section] if last else list(self._phases[phases_so_far + 1].states)
        missing = [str(s) for s in targets if s not in ph.transition]
        if missing:
            where = "the section" if last else f"phase {self._phases[phases_so_far + 1].name!r}"
            problems.append(f"transition after {ph.name!r} misses {missing} of {where}")
            return ()
        return tuple(ph.transition[s] for s in targets)


def _free(expr: sp.Expr) -> set[sp.Symbol]:
    return set(sp.sympify(expr).free_symbols)


def validate(model: Model, builder: ModelBuilder | None = None, problems: list[str] | None = None) -> None:
    """Check names, shapes and that every expression uses only symbols in scope.

    Every check runs; the problems found (with those of ``problems``, found while freezing) are
    raised together as one :class:`ModelError`, one line each."""
    from ..failures import FAILURE_NAMES

    found: list[str] = list(problems or ())
    add = found.append

    def scope(what: str, expr: sp.Expr, allowed: set[sp.Symbol]) -> None:
        extra = _free(expr) - allowed
        if extra:
            add(f"{what} uses {sorted(map(str, extra))}, not in scope")
        bad = unsupported(expr)
        if bad:
            add(f"{what} uses {', '.join(sorted(bad))}, which stepmap cannot print as CasADi; supported: "
                f"{', '.join(SUPPORTED)}")

    if not (isinstance(model.name, str) and model.name.isascii() and model.name.isidentifier()):
        add(f"model name {model.name!r} must be an ASCII identifier (letters, digits and _, not starting "
            "with a digit): it names the generated module and its CasADi functions")
    names = [q.name for q in model.parameters + model.controls + model.section]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        add(f"duplicate names {sorted(dup)}")
    if not model.phases:
        add("no phases")
    elif builder is not None and len(model.entry) != len(model.phases[0].states):
        add(f"entry map must give every state of phase {model.phases[0].name!r}")
    for kind, qs in (("parameter", model.parameters), ("control", model.controls), ("guess of section state",
                                                                                      model.section)):
        for q in qs:
            lo, hi = q.bounds
            if q.default is not None and ((lo is not None and q.default < lo) or (hi is not None and q.default > hi)):
                add(f"{'default of ' if kind != 'guess of section state' else ''}{kind} {q.name} = {q.default} "
                    f"outside {q.bounds}")

    base = {q.symbol for q in model.parameters + model.controls}
    section = {q.symbol for q in model.section}
    consts: set[sp.Symbol] = set()
    for s, e in model.constants:
        scope(f"constant {s}", e, base | section | consts)
        consts.add(s)
    scope0 = base | section | consts
    for e in model.entry:
        scope("entry map", e, scope0)
    for fl in model.entry_failures + model.exit_failures:
        scope(f"failure {fl.code}", fl.expr, scope0)
    failures = list(model.entry_failures + model.exit_failures)
    durations = set()
    for ph in model.phases:
        if ph.kind not in PHASE_KINDS:
            add(f"phase {ph.name} has unknown kind {ph.kind}")
        sc = base | consts | set(ph.states) | {t}
        if ph.kind == "numeric":
            if sum(e.terminal for e in ph.events) != 1:
                add(f"numeric phase {ph.name!r} needs exactly one terminal event, has "
                    f"{sum(e.terminal for e in ph.events)}")
            for e in ph.flow:
                scope(f"flow of {ph.name}", e, sc)
            for q, e in ph.quadratures:
                scope(f"quadrature {q} in {ph.name}", e, sc)
            for ev in ph.events:
                if ev.kind not in EVENT_KINDS:
                    add(f"event {ev.name} has unknown kind {ev.kind}")
                scope(f"event {ev.name}", ev.guard, sc)
                for s, e in ev.reset:
                    if s not in ph.states:
                        add(f"event {ev.name} resets {s}, not a state of {ph.name}")
                    scope(f"reset of {ev.name}", e, sc)
                if ev.enabled is not None:
                    scope(f"enabled of {ev.name}", ev.enabled, sc)
            for fl in ph.path_failures:
                scope(f"path failure {fl.code}", fl.expr, sc)
            for s, kind, e in ph.path_outputs:
                if kind not in PATH_OUTPUT_KINDS:
                    add(f"path output {s} kind {kind!r} not in {PATH_OUTPUT_KINDS}")
                scope(f"path output {s}", e, sc)
            if ph.time_scale is None or ph.max_duration is None or ph.steps_per_scale is None:
                add(f"numeric phase {ph.name!r} needs .grid(time_scale, max_duration, steps_per_scale): "
                    "its step count sets the integration error")
            else:
                scope(f"time scale of {ph.name}", ph.time_scale, base | consts)
                if ph.max_duration <= 0 or ph.steps_per_scale < 1:
                    add(f"phase {ph.name} needs max_duration > 0, steps_per_scale >= 1")
            failures += list(ph.path_failures)
            failures.append(FailureCondition(ph.timeout_failure, sp.Integer(0)))
        elif ph.kind == "closed_form":
            if ph.duration is None:
                add(f"closed-form phase {ph.name!r} needs .solution(...)")
            else:
                scope(f"duration of {ph.name}", ph.duration, sc - {t})
            tsym = model.duration_symbol(ph.name)
            for e in ph.end_state:
                scope(f"end state of {ph.name}", e, (sc - {t}) | {tsym})
        for e in ph.transition:
            scope(f"transition after {ph.name}", e, sc | {model.duration_symbol(ph.name)})
        for fl in ph.transition_failures:
            scope(f"failure {fl.code} at the end of {ph.name}", fl.expr, sc)
        failures += list(ph.transition_failures)
        durations.add(model.duration_symbol(ph.name))
    known = FAILURE_NAMES + tuple(name for name, _ in model.failure_codes)
    unknown = {fl.code for fl in failures} - set(known)
    if unknown:
        add(f"unknown failure codes {sorted(unknown)}; known: {known} "
            "(declare a model's own with ModelBuilder.failure_code)")
    ends = {s for ph in model.phases for s in ph.states}
    path = {s for ph in model.phases for s, _, _ in ph.path_outputs}
    out_scope = scope0 | ends | durations | set(model.quadratures) | path
    for name, e, _ in model.outputs:
        scope(f"output {name}", e, out_scope)
    outputs = {sp.Symbol(name, real=True) for name in model.output_names}
    for cond in model.cycle_conditions:
        scope(f"cycle condition {cond.doc!r}", cond.expr, base | section | outputs)
        clash = sorted(str(s) for s in _free(cond.expr) & outputs & (base | section))
        if clash:
            add(f"cycle condition {cond.doc!r}: {clash} name both an output and a parameter or control")
    _validate_defaults(model, {str(s) for s in path}, add)
    for what, expr, allowed in _drawing_scopes(model):
        scope(what, expr, allowed)
    _validate_switch(model, add)
    if model.planning is not None:
        for problem in planning_declaration_problems(model.planning, model):
            add(problem)
    found = list(dict.fromkeys(found))        # one line per problem, however many expressions show it
    if len(found) == 1:
        raise ModelError(f"{model.name}: {found[0]}")
    if found:
        raise ModelError(f"{model.name}: {len(found)} problems in the declaration:\n" +
                         "\n".join(f"  - {p}" for p in found))


def _validate_defaults(model: Model, path_outputs: set[str], add) -> None:
    """Declared defaults name existing controls, outputs and states, with sensible values
    (each problem passed to ``add``)."""
    d = dict(model.defaults)

    def names(what, given, allowed):
        bad = sorted(set(given) - set(allowed))
        if bad:
            add(f"defaults {what} names {bad}; allowed: {sorted(allowed)}")

    for what in ("control_ranges", "state_ranges"):
        for name, pair in d.get(what, ()):
            if pair is not None and None not in pair and not pair[0] <= pair[1]:
                add(f"defaults {what} {name} = {pair} is empty")
    names("control_ranges", [k for k, _ in d.get("control_ranges", ())], model.control_names)
    names("state_ranges", [k for k, _ in d.get("state_ranges", ())], model.section_names)
    bounded = [k for k, _ in d.get("path_bounds", ())]
    names("path_bounds", bounded, [n for n, e, _ in model.outputs if set(map(str, _free(e))) <= path_outputs
                                   and _free(e)])
    if "cost" in d:
        names("cost", [d["cost"]], model.output_names)
    if "S" in d:
        S = dict(d["S"])
        if set(S) != set(model.section_names) or not all(v is not None and v > 0 for v in S.values()):
            add(f"defaults S needs one positive entry per section state {model.section_names}, got {S}")
    names("free_controls", d.get("free_controls", ()), model.control_names)


def _validate_switch(model: Model, add) -> None:
    """The switch's measure depends on the section state (and parameters only); its controls
    exist, are disjoint and may be 0 (each problem passed to ``add``)."""
    sw = model.control_switch
    if sw is None:
        return
    section = {q.symbol for q in model.section}
    extra = _free(sw.measure) - section - {q.symbol for q in model.parameters}
    if extra:
        add(f"control switch measure uses {sorted(map(str, extra))}; it may use the section states "
            f"{[str(q.symbol) for q in model.section]} and parameters only")
    if not _free(sw.measure) & section:
        add("control switch measure must depend on the section state")
    named = sw.off_above + sw.off_below
    bad = sorted(set(named) - set(model.control_names))
    if bad:
        add(f"control switch names {bad}; controls: {list(model.control_names)}")
    if not named:
        add("control switch holds no control at 0 (give off_above and/or off_below)")
    both = sorted(set(sw.off_above) & set(sw.off_below))
    if both:
        add(f"control switch holds {both} at 0 both above and below (use the control's bounds instead)")
    for q in model.controls:
        lo, hi = q.bounds
        if q.name in named and ((lo is not None and lo > 0) or (hi is not None and hi < 0)):
            add(f"control switch holds {q.name} at 0, outside its bounds {q.bounds}")


def _drawing_scopes(model: Model) -> list[tuple[str, sp.Expr, set]]:
    """(what, expression, symbols it may use) of every drawing point: the scope rule of a drawing
    is that a phase's points use only that phase's states, ``t``, the step constants, the controls
    and the parameters (not the section states ``<name>_k``: a drawing shows the motion inside a
    phase)."""
    if model.drawing is None:
        return []
    base = {q.symbol for q in model.parameters + model.controls} | {s for s, _ in model.constants}
    return [(f"drawing point {name!r} in {ph.name}", e, base | set(ph.states) | {t})
            for ph in model.phases for name, xy in zip(model.drawing.points, model.drawing.of_phase(ph.name))
            for e in xy]
