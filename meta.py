"""The generated module's ``META``: the typed, versioned contract between ``stepmap codegen`` and
the numerics.

``stepmap.symbolic.codegen`` builds a :class:`ModelMeta` from a frozen declaration and prints
``ModelMeta.to_dict()`` into the generated module as ``META`` (a plain dict literal, for
readers); ``stepmap.optim.core.model.GeneratedModel`` parses it back once, at load, with
:meth:`ModelMeta.from_dict`, which checks every field's type, the required fields and the cross
references (a failure code, a control, a drawing's point), and refuses a module written for
another :data:`SCHEMA_VERSION` with an :class:`~stepmap.errors.InputError` that says how to
regenerate it.  Numerics read attributes (``model.meta.phases[0].events``), never ``["..."]``.

What META holds: the model's header (name, doc, thesis, formulation hash, options), its
quantities (:class:`DeclaredQuantity`: parameters, controls, section states), step constants,
quadratures and outputs, the failures checked at entry and exit, the phase schedule
(:class:`DeclaredPhase`: states, events and kinks, path failures and tracked path outputs, the
integration grid, transition failures), the failure codes a model declares
(:class:`DeclaredFailureCode`), its numerical defaults (:class:`DeclaredDefaults`), its drawing
(:class:`DeclaredDrawing`), the outputs known at the section, its planning interface
(:class:`DeclaredPlanning`), its control switch (:class:`DeclaredSwitch`) and what a valid cycle
is (``cycle_conditions``).

**Extending the schema.**  Every part is a frozen dataclass deriving from :class:`MetaSection`;
the field annotations are the schema (``str``, ``int``, ``float``, ``bool``, ``X | None``,
``tuple[X, ...]``, ``tuple[X, Y]``, ``dict[str, X]`` and other sections), read by the generic
``from_dict``/``to_dict`` below, so a new field is one line:

* a field without a default is required;
* a field with a default is optional: it is left out of META while it has its default, so
  adding one changes no generated module of a model that does not use it and needs no new
  schema version.  An optional *section* is its own ``MetaSection`` with a default (``None`` or
  an empty instance), e.g. ``planning: PlanningMeta | None = None`` on :class:`ModelMeta`;
* cross references go in the section's :meth:`MetaSection.problems` (given the whole META);
* renaming or removing a field, changing its meaning or adding a required one bumps
  :data:`SCHEMA_VERSION` (and ``stepmap codegen`` rewrites ``generated/``).

This module imports only the standard library and the package's dependency-free modules, so
that both the symbolic layer (which writes META) and optim (which reads it) import it.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from dataclasses import dataclass, field

from .errors import InputError
from .failures import FAILURE_NAMES

#: the version of the META layout a generated module must carry (``META["schema_version"]``)
SCHEMA_VERSION = 1
#: the first code of model-declared failures (the built-in ``Failure`` codes stay below it)
MODEL_CODES_START = 100
PHASE_KINDS = ("numeric", "closed_form")
EVENT_KINDS = ("guard", "kink")
PATH_OUTPUT_KINDS = ("max", "min")
#: how a refused module is regenerated (ends every refusal)
REGENERATE = ("regenerate it with `stepmap codegen` (a built-in model) or `stepmap codegen MODEL.py "
              "--out DIR` (a model of your own)")


class _Invalid(Exception):
    """A field that does not fit the schema: ``where`` (e.g. ``.phases[1].kind``) and why."""

    def __init__(self, where: str, why: str):
        super().__init__(f"META{where}: {why}")


# -- the generic reader and writer ---------------------------------------------------------------
def _parse(tp, value, where: str):
    """``value`` (from META) as annotation ``tp`` says; :class:`_Invalid` otherwise."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        (tp,) = [a for a in args if a is not type(None)]
        origin, args = typing.get_origin(tp), typing.get_args(tp)
    if isinstance(tp, type) and issubclass(tp, MetaSection):
        return tp._parse(value, where)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise _Invalid(where, f"expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_parse(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise _Invalid(where, f"expected {len(args)} entries, got {value!r}")
        return tuple(_parse(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict:
        if not isinstance(value, dict):
            raise _Invalid(where, f"expected a dict, got {value!r}")
        key_type, value_type = args
        return {_parse(key_type, k, f"{where} key {k!r}"): _parse(value_type, v, f"{where}[{k!r}]")
                for k, v in value.items()}
    if tp is bool:
        if not isinstance(value, bool):
            raise _Invalid(where, f"expected True or False, got {value!r}")
        return value
    if tp is int or tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or (tp is int and not isinstance(value, int)):
            raise _Invalid(where, f"expected {'an integer' if tp is int else 'a number'}, got {value!r}")
        return tp(value)
    if tp is str:
        if not isinstance(value, str):
            raise _Invalid(where, f"expected a string, got {value!r}")
        return value
    raise TypeError(f"META schema: no reader for the annotation {tp!r} at {where}")     # a schema bug


def _plain(tp, value):
    """``value`` of annotation ``tp`` as literal data: lists, dicts, numbers, strings, None."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if value is None:
        return None
    if origin in (typing.Union, types.UnionType):
        (tp,) = [a for a in args if a is not type(None)]
        origin, args = typing.get_origin(tp), typing.get_args(tp)
    if isinstance(value, MetaSection):
        return value.to_dict()
    if origin is tuple:
        types_ = [args[0]] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        return [_plain(a, v) for a, v in zip(types_, value)]
    if origin is dict:
        return {k: _plain(args[1], v) for k, v in value.items()}
    if tp is float:
        return float(value)
    if tp is int:
        return int(value)
    return value


def _default(f: dataclasses.Field):
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


@functools.cache
def _schema(cls) -> tuple[tuple[str, object, object], ...]:
    """(name, annotation, default or MISSING) of every field of the section class ``cls``, read
    once per class: resolving the string annotations (``typing.get_type_hints``) was most of the
    time of reading and writing a META (a warm command's recipe writes it)."""
    hints = typing.get_type_hints(cls)
    return tuple((f.name, hints[f.name], _default(f)) for f in dataclasses.fields(cls))


@dataclass(frozen=True)
class MetaSection:
    """A part of META: a frozen dataclass read and written by its annotations (module docstring)."""

    @classmethod
    def _parse(cls, data, where: str):
        if not isinstance(data, dict):
            raise _Invalid(where, f"expected a dict of {cls.__name__} fields, got {data!r}")
        schema = _schema(cls)
        fields = [name for name, _, _ in schema]
        unknown = sorted(set(data) - set(fields))
        if unknown:
            raise _Invalid(where, f"unknown field(s) {unknown} of {cls.__name__} (known: {sorted(fields)})")
        values = {}
        for name, hint, default in schema:
            if name in data:
                values[name] = _parse(hint, data[name], f"{where}.{name}")
            elif default is dataclasses.MISSING:
                raise _Invalid(f"{where}.{name}", f"missing (a required field of {cls.__name__})")
        return cls(**values)

    def to_dict(self) -> dict:
        """This section as literal data, optional fields at their default left out.

        Returns
        -------
        dict
        """
        out = {}
        for name, hint, default in _schema(type(self)):
            value = getattr(self, name)
            if default is not dataclasses.MISSING and value == default:
                continue
            out[name] = _plain(hint, value)
        return out

    def problems(self, meta: "ModelMeta") -> list[str]:
        """What does not hold together in this section, given the whole META (none by default).

        Parameters
        ----------
        meta : ModelMeta

        Returns
        -------
        list of str
            One message per problem.
        """
        return []

    def sections(self):
        """This section and every section inside it (depth first)."""
        yield self
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            for v in (value if isinstance(value, tuple) else (value,)):
                if isinstance(v, MetaSection):
                    yield from v.sections()


def _unknown(what: str, names, allowed) -> list[str]:
    bad = sorted(set(names) - set(allowed))
    return [f"{what} names {bad}; allowed: {sorted(allowed)}"] if bad else []


def _duplicates(what: str, names) -> list[str]:
    names = list(names)
    dup = sorted({n for n in names if names.count(n) > 1})
    return [f"duplicate {what} {dup}"] if dup else []


# -- the sections --------------------------------------------------------------------------------
@dataclass(frozen=True)
class DeclaredQuantity(MetaSection):
    """A parameter, control or section state as the model declares it: the numeric twin of
    :class:`stepmap.symbolic.model.Quantity`, without the SymPy symbol.

    Attributes
    ----------
    name, units, doc : str
        As declared.
    default : float or None
        The default (a section state's: the starting guess of fixed-point searches, not a
        result); None when it declares none.
    bounds : (float or None, float or None)
        Its bounds as declared (None: open); :attr:`lower`, :attr:`upper` as numbers.
    """

    name: str
    default: float | None
    units: str
    bounds: tuple[float | None, float | None]
    doc: str

    @property
    def lower(self) -> float:
        """The lower bound, ``-inf`` when open."""
        return -float("inf") if self.bounds[0] is None else self.bounds[0]

    @property
    def upper(self) -> float:
        """The upper bound, ``inf`` when open."""
        return float("inf") if self.bounds[1] is None else self.bounds[1]


@dataclass(frozen=True)
class DeclaredOutput(MetaSection):
    """A step output (a cost, a quadrature, a tracked extremum) by name."""

    name: str
    doc: str


@dataclass(frozen=True)
class DeclaredFailureCode(MetaSection):
    """A failure code the model declares itself (``ModelBuilder.failure_code``), numbered from
    :data:`MODEL_CODES_START`."""

    name: str
    code: int
    doc: str

    def problems(self, meta: "ModelMeta") -> list[str]:
        bad = []
        if self.name in FAILURE_NAMES:
            bad.append(f"failure code {self.name} is a built-in code's name")
        if self.code < MODEL_CODES_START:
            bad.append(f"failure code {self.name} = {self.code} is below {MODEL_CODES_START}")
        return bad


@dataclass(frozen=True)
class DeclaredEvent(MetaSection):
    """An event of a numeric phase: a ``guard`` fires where it goes from positive to zero
    (``terminal`` ends the phase; ``once`` fires at most once; ``has_reset`` applies
    ``<phase>_reset_<name>``); a ``kink`` is a sign change of an absolute value's argument."""

    name: str
    kind: str
    terminal: bool
    once: bool
    has_reset: bool
    doc: str

    @property
    def is_guard(self) -> bool:
        return self.kind == "guard"

    @property
    def is_kink(self) -> bool:
        return self.kind == "kink"

    def problems(self, meta: "ModelMeta") -> list[str]:
        return [] if self.kind in EVENT_KINDS else [f"event {self.name} has kind {self.kind!r}, not one of {EVENT_KINDS}"]


@dataclass(frozen=True)
class DeclaredPathOutput(MetaSection):
    """A quantity tracked along a numeric phase: its ``max`` or ``min`` over the grid and event
    states (``<phase>_path``'s ``track``)."""

    name: str
    kind: str

    def problems(self, meta: "ModelMeta") -> list[str]:
        return [] if self.kind in PATH_OUTPUT_KINDS else \
            [f"path output {self.name} has kind {self.kind!r}, not one of {PATH_OUTPUT_KINDS}"]


@dataclass(frozen=True)
class DeclaredPhase(MetaSection):
    """One phase of the step: its states, which of them are its final states (indices; those
    no later phase overwrites), the failures checked at its end and, for a numeric phase, its
    events, path failures and tracked outputs and its integration grid (``max_duration`` in units
    of its time scale, ``steps_per_scale`` steps per unit; ``timeout_failure`` when no terminal
    event is reached; ``instant``: the phase may end where it starts, else that is the failure
    ``ZERO_DURATION``)."""

    name: str
    kind: str
    doc: str
    states: tuple[str, ...]
    final_states: tuple[int, ...]
    transition_failures: tuple[str, ...]
    # numeric phases
    events: tuple[DeclaredEvent, ...] = ()
    path_failures: tuple[str, ...] = ()
    path_outputs: tuple[DeclaredPathOutput, ...] = ()
    max_duration: float | None = None
    steps_per_scale: int | None = None
    timeout_failure: str | None = None
    instant: bool = False

    @property
    def is_numeric(self) -> bool:
        return self.kind == "numeric"

    @property
    def event_names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.events)

    @property
    def terminal_event(self) -> int:
        """The index of the event that ends the phase."""
        return next(i for i, e in enumerate(self.events) if e.terminal)

    def problems(self, meta: "ModelMeta") -> list[str]:
        bad = [] if self.kind in PHASE_KINDS else [f"phase {self.name} has kind {self.kind!r}, not one of {PHASE_KINDS}"]
        grid = (self.max_duration, self.steps_per_scale, self.timeout_failure)
        if self.is_numeric:
            if None in grid:
                bad.append(f"numeric phase {self.name} needs max_duration, steps_per_scale and timeout_failure")
            if sum(e.terminal for e in self.events) != 1:
                bad.append(f"numeric phase {self.name} needs exactly one terminal event")
        elif self.events or self.path_failures or self.path_outputs or grid != (None, None, None) or self.instant:
            bad.append(f"closed-form phase {self.name} has events, path checks or a grid")
        bad += _duplicates(f"events of phase {self.name}", self.event_names)
        outside = [i for i in self.final_states if not 0 <= i < len(self.states)]
        if outside:
            bad.append(f"phase {self.name}: final_states {outside} are not indices of its {len(self.states)} states")
        return bad


@dataclass(frozen=True)
class DeclaredDefaults(MetaSection):
    """Numerical defaults the model declares for generic code (``ModelBuilder.defaults``).

    Attributes
    ----------
    control_ranges : dict of str to (float, float)
        Control name -> (low, high) searched by optimisers.
    path_bounds : dict of str to float
        Output name -> upper bound along the step (e.g. the hopper's leg force ``F_max``).
    cost : str or None
        The output an OCLF step minimises by default (eqs 4.6, 5.4).
    S : dict of str to float, or None
        Section state name -> diagonal entry of the default Lyapunov weight (eq 4.7).
    free_controls : tuple of str
        The controls a fixed point solves for by default (empty: the state is solved).
    state_ranges : dict of str to (float, float)
        Section state name -> (low, high): the region generic code samples by default (dataset
        grids, thesis 7.4.2.1).
    """

    control_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)
    path_bounds: dict[str, float] = field(default_factory=dict)
    cost: str | None = None
    S: dict[str, float] | None = None
    free_controls: tuple[str, ...] = ()
    state_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)

    def problems(self, meta: "ModelMeta") -> list[str]:
        bad = _unknown("defaults control_ranges", self.control_ranges, meta.control_names)
        bad += [f"defaults control_ranges {k} = {v} is empty" for k, v in self.control_ranges.items() if not v[0] <= v[1]]
        bad += _unknown("defaults path_bounds", self.path_bounds, meta.output_names)
        bad += _unknown("defaults cost", [self.cost] if self.cost is not None else [], meta.output_names)
        if self.S is not None and (set(self.S) != set(meta.state_names) or not all(v > 0 for v in self.S.values())):
            bad.append(f"defaults S needs one positive entry per section state {meta.state_names}, got {self.S}")
        bad += _unknown("defaults state_ranges", self.state_ranges, meta.state_names)
        bad += [f"defaults state_ranges {k} = {v} is empty" for k, v in self.state_ranges.items() if not v[0] <= v[1]]
        return bad + _unknown("defaults free_controls", self.free_controls, meta.control_names)


@dataclass(frozen=True)
class DeclaredDrawing(MetaSection):
    """The names of a model's drawing (:mod:`stepmap.symbolic.drawing`; the points' coordinates
    are the generated ``<phase>_points`` functions, x_1, y_1, x_2, ... in the order of ``points``)
    and the units an animation labels its axes and clock with.

    Attributes
    ----------
    points : tuple of str
        The point names, in the order of ``<phase>_points``' coordinates.
    anchor : str
        The point that moves continuously in the world.
    links, springs : tuple of (str, str)
        Point pairs drawn as bars and as zig-zags.
    ground : (str, str) or None
        The two points the ground line passes through.
    masses : tuple of str
        Points drawn as discs.
    length_unit, time_unit : str
        The units of the points' coordinates and of the model's time (a nondimensional model's
        own, e.g. ``"l"`` and ``"√(l/g)"``; default ``"m"`` and ``"s"``).
    """

    points: tuple[str, ...]
    anchor: str
    links: tuple[tuple[str, str], ...] = ()
    springs: tuple[tuple[str, str], ...] = ()
    ground: tuple[str, str] | None = None
    masses: tuple[str, ...] = ()
    length_unit: str = "m"
    time_unit: str = "s"

    def problems(self, meta: "ModelMeta") -> list[str]:
        used = [self.anchor, *self.masses, *(n for pair in self.links + self.springs for n in pair), *(self.ground or ())]
        return _unknown("drawing", used, self.points)


@dataclass(frozen=True)
class DeclaredPlanning(MetaSection):
    """What a stepping-stone planner needs of a step (``ModelBuilder.planning``; what each entry
    means: :mod:`stepmap.symbolic.planning`), by the model's own names.

    Attributes
    ----------
    progress, foothold, cost, duration : str
        The outputs that are a step's progress, its foothold, its cost and its duration.
    progress_range : (float, float)
        The step lengths a plan may use.
    placement : str
        The planned control that moves the foothold.
    cost_scale : float
        The objective's normaliser (eq 7.3: m g).
    controls, states : dict of str to (float, float)
        The planned controls' ranges and the section-state box of plans.
    time_unit : float
        Seconds per unit of the model's time.
    constraints : dict of str to (float or None, float or None)
        Output name -> bounds every planned step keeps (None: open).
    parameters, smoothing : dict of str to float
        Parameter values for plans and executed steps, and those only the planner's model uses.
    start : dict of str to float
        The section state a run starts from by default (empty: the section states' defaults).
    guesses : tuple of dict of str to float
        Values of the other planned controls a default start tries.
    """

    progress: str
    progress_range: tuple[float, float]
    foothold: str
    placement: str
    cost: str
    cost_scale: float
    controls: dict[str, tuple[float, float]]
    states: dict[str, tuple[float, float]]
    duration: str
    time_unit: float
    constraints: dict[str, tuple[float | None, float | None]] = field(default_factory=dict)
    parameters: dict[str, float] = field(default_factory=dict)
    smoothing: dict[str, float] = field(default_factory=dict)
    start: dict[str, float] = field(default_factory=dict)
    guesses: tuple[dict[str, float], ...] = ()

    def problems(self, meta: "ModelMeta") -> list[str]:
        outputs = [self.progress, self.foothold, self.cost, self.duration, *self.constraints]
        bad = _unknown("planning outputs", outputs, meta.output_names)
        bad += _unknown("planning controls", [*self.controls, self.placement, *(k for g in self.guesses for k in g)],
                        meta.control_names)
        bad += _unknown("planning states", [*self.states, *self.start], meta.state_names)
        return bad + _unknown("planning parameters", [*self.parameters, *self.smoothing], meta.parameter_names)


@dataclass(frozen=True)
class DeclaredSwitch(MetaSection):
    """A model's control switch (``ModelBuilder.control_switch``; thesis 4.4.3.3, Fig. 19): around
    a fixed point x*, where the generated ``switch_measure(x, p)`` is above its value at x* the
    controls ``off_above`` are held at 0, below it the controls ``off_below``, at the tie both
    (:class:`~stepmap.optim.control.switch.ControlSwitch` evaluates it).

    Attributes
    ----------
    off_above, off_below : tuple of str
        Controls held at 0 above and below the fixed point's measure (disjoint).
    doc : str
        What the measure is.
    """

    off_above: tuple[str, ...]
    off_below: tuple[str, ...]
    doc: str = ""

    def problems(self, meta: "ModelMeta") -> list[str]:
        bad = _unknown("control_switch", self.off_above + self.off_below, meta.control_names)
        both = sorted(set(self.off_above) & set(self.off_below))
        return bad + ([f"control_switch holds {both} at 0 both above and below"] if both else [])


@dataclass(frozen=True)
class ModelMeta(MetaSection):
    """The whole META of a generated module (see the module docstring).

    Attributes
    ----------
    name, doc, thesis : str
        The model.
    formulation_hash : str
        SHA-256 of the declaration's canonical text (the key of every cache).
    parameters, controls, section : tuple of DeclaredQuantity
        Its quantities, in vector order; ``section`` the section state's coordinates.
    section_doc : str
        Where the section is.
    constants, quadratures : tuple of str
        Names of the step constants (``constants``' outputs) and of the step quadratures.
    outputs : tuple of DeclaredOutput
        The step outputs, in the order of ``outputs``' ``y``.
    entry_failures, exit_failures : tuple of str
        Failure codes checked on the section state before and after the step.
    phases : tuple of DeclaredPhase
        The phase schedule.
    options : dict of str to str
        The formulation options the module was generated with.
    failure_codes : tuple of DeclaredFailureCode
        The model's own failure codes.
    defaults : DeclaredDefaults
        Its numerical defaults.
    drawing : DeclaredDrawing or None
        Its drawing, if it declares one.
    section_outputs : tuple of str
        The outputs known at the section, before the step is integrated (the generated
        ``section_outputs`` function's ``y_section``, in this order).
    planning : DeclaredPlanning or None
        Its planning interface, if it declares one.
    cycle_conditions : tuple of str
        What a valid cycle is, one doc per condition the model declares (the generated
        ``cycle_conditions`` function's ``c``, in this order, each >= 0 at a valid fixed point).
    control_switch : DeclaredSwitch or None
        Its control switch, if it declares one.
    """

    name: str
    doc: str
    thesis: str
    formulation_hash: str
    parameters: tuple[DeclaredQuantity, ...]
    controls: tuple[DeclaredQuantity, ...]
    section: tuple[DeclaredQuantity, ...]
    section_doc: str
    constants: tuple[str, ...]
    quadratures: tuple[str, ...]
    outputs: tuple[DeclaredOutput, ...]
    entry_failures: tuple[str, ...]
    exit_failures: tuple[str, ...]
    phases: tuple[DeclaredPhase, ...]
    options: dict[str, str] = field(default_factory=dict)
    failure_codes: tuple[DeclaredFailureCode, ...] = ()
    defaults: DeclaredDefaults = field(default_factory=DeclaredDefaults)
    drawing: DeclaredDrawing | None = None
    section_outputs: tuple[str, ...] = ()
    planning: DeclaredPlanning | None = None
    cycle_conditions: tuple[str, ...] = ()
    control_switch: DeclaredSwitch | None = None

    # -- names ---------------------------------------------------------------------------------
    @property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(q.name for q in self.parameters)

    @property
    def control_names(self) -> tuple[str, ...]:
        return tuple(q.name for q in self.controls)

    @property
    def state_names(self) -> tuple[str, ...]:
        """Names of the section coordinates (the step map's state)."""
        return tuple(q.name for q in self.section)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.outputs)

    @property
    def phase_names(self) -> tuple[str, ...]:
        return tuple(ph.name for ph in self.phases)

    @property
    def kink_names(self) -> frozenset[str]:
        """The names of every kink of every numeric phase."""
        return frozenset(e.name for ph in self.phases for e in ph.events if e.is_kink)

    @property
    def failure_names(self) -> tuple[str, ...]:
        """Every failure code name a step may report: the built-in ones, then the model's."""
        return FAILURE_NAMES + tuple(c.name for c in self.failure_codes)

    # -- reading and writing -------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data, source: str = "META") -> "ModelMeta":
        """Parse and check a generated module's ``META``.

        Parameters
        ----------
        data : dict
            The module's ``META``.
        source : str
            The module, for messages.

        Returns
        -------
        ModelMeta

        Raises
        ------
        stepmap.errors.InputError
            Another :data:`SCHEMA_VERSION` (or none), a field of the wrong type, a missing or
            unknown field, or cross references that do not hold; the message names the field
            and how to regenerate the module.
        """
        if not isinstance(data, dict):
            raise InputError(f"{source}: META is not a dict; {REGENERATE}")
        version = data.get("schema_version")
        if version != SCHEMA_VERSION:
            raise InputError(f"{source}: META has schema version {version!r}"
                             f"{' (it predates versions)' if version is None else ''}, this stepmap reads "
                             f"version {SCHEMA_VERSION}; {REGENERATE}")
        try:
            meta = cls._parse({k: v for k, v in data.items() if k != "schema_version"}, "")
        except _Invalid as exc:
            raise InputError(f"{source}: {exc}; {REGENERATE}") from None
        problems = [p for s in meta.sections() for p in s.problems(meta)]
        if problems:
            raise InputError(f"{source}: META does not hold together: {'; '.join(problems)}; {REGENERATE}")
        return meta

    def to_dict(self) -> dict:
        """META as printed into the generated module, with its ``schema_version``.

        Returns
        -------
        dict
        """
        return {"schema_version": SCHEMA_VERSION, **super().to_dict()}

    def problems(self, meta: "ModelMeta") -> list[str]:
        bad = _duplicates("quantity names", self.parameter_names + self.control_names + self.state_names)
        bad += _duplicates("output names", self.output_names) + _duplicates("phase names", self.phase_names)
        bad += _duplicates("failure code names", [c.name for c in self.failure_codes])
        bad += _unknown("section_outputs", self.section_outputs, self.output_names)
        if not self.phases:
            bad.append("no phases")
        used = list(self.entry_failures + self.exit_failures)
        for ph in self.phases:
            used += list(ph.transition_failures + ph.path_failures)
            if ph.timeout_failure is not None:
                used.append(ph.timeout_failure)
        return bad + _unknown("failures", used, self.failure_names)


__all__ = ["SCHEMA_VERSION", "MODEL_CODES_START", "PHASE_KINDS", "EVENT_KINDS", "PATH_OUTPUT_KINDS", "MetaSection",
           "ModelMeta", "DeclaredQuantity", "DeclaredOutput", "DeclaredFailureCode", "DeclaredEvent",
           "DeclaredPathOutput", "DeclaredPhase", "DeclaredDefaults", "DeclaredDrawing", "DeclaredPlanning",
           "DeclaredSwitch"]
