"""A model's planning interface: what a stepping-stone planner needs to know of a step (thesis 7.3).

Declared with :meth:`stepmap.symbolic.ModelBuilder.planning` and written into the generated META
(``META["planning"]``), where the generic planners of ``stepmap.optim.planning`` read it; a model
without one cannot be planned for.  Every quantity is named by the model's own outputs, controls,
section states and parameters:

* ``progress``: the output that is the body's horizontal progress over a step (section to
  section), with ``progress_range``, the step lengths a plan may use;
* ``foothold``: the output that says where the new foot lands, in the world frame relative to the
  body's horizontal position at the section the step starts from;
* ``placement``: the control that moves that foothold (monotonically, at a given section state);
  a planner moves a foot onto a stone with it;
* ``cost``: the per-step cost output, which a plan's objective sums and divides by
  ``cost_scale`` times the distance planned (eq 7.3: E_i / (m g d), ``cost_scale`` = m g);
* ``controls``: the controls a plan chooses and their ranges (the others stay at their declared
  defaults); ``states``: the box of section states where plans stay (every section state);
* ``constraints``: per-step bounds on outputs (e.g. the hopper's take-off speed margin);
* ``duration``: the output that is a step's duration, and ``time_unit``, the seconds per unit of
  the model's time (for real-time budgets);
* ``parameters``: the model's parameters as it walks when planned for (plans and executed steps);
  ``smoothing``: parameters that only the planner's model of the step uses (e.g. a smoothed
  ``|a|`` that makes the step differentiable; executed steps keep ``parameters``);
* ``start``: the section state a run starts from by default; ``guesses``: values of the planned
  controls other than ``placement`` that a planner's default start tries.

The failure conditions the model declares (``fails_if_negative``) are its feasibility: a step that
fails is no plan.  The declaration is plain data (no SymPy); its checks against a model are
:func:`planning_declaration_problems`, run by :meth:`~stepmap.symbolic.ModelBuilder.freeze`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

Pair = tuple[str, tuple[float, float]]


@dataclass(frozen=True)
class Planning:
    """A model's declared planning interface (module docstring); mappings are kept as tuples of
    (name, value) pairs in the order declared, so that the declaration hashes and prints the
    same every time (META sorts them by name; the planners take controls and states in the
    model's order)."""

    progress: str
    progress_range: tuple[float, float]
    foothold: str
    placement: str
    cost: str
    cost_scale: float
    controls: tuple[Pair, ...]
    states: tuple[Pair, ...]
    constraints: tuple[tuple[str, tuple[float | None, float | None]], ...]
    duration: str
    time_unit: float
    parameters: tuple[tuple[str, float], ...] = ()
    smoothing: tuple[tuple[str, float], ...] = ()
    start: tuple[tuple[str, float], ...] = ()
    guesses: tuple[tuple[tuple[str, float], ...], ...] = ()


def _pairs(mapping: Mapping | None) -> tuple:
    return tuple((str(k), v) for k, v in (mapping or {}).items())


def _interval(value, allow_open: bool = False) -> tuple:
    """(lo, hi) as floats (None kept where ``allow_open``); a malformed value is returned as it
    is, for :func:`planning_declaration_problems` to name."""
    try:
        lo, hi = value
        def number(v):
            return None if v is None and allow_open else float(v)
        return number(lo), number(hi)
    except (TypeError, ValueError):
        return tuple(value) if isinstance(value, (tuple, list)) else (value,)


def planning_declaration(*, progress: str, progress_range: Sequence[float], foothold: str, placement: str, cost: str,
             controls: Mapping[str, Sequence[float]], states: Mapping[str, Sequence[float]], duration: str,
             time_unit: float, cost_scale: float = 1.0,
             constraints: Mapping[str, Sequence[float | None]] | None = None,
             parameters: Mapping[str, float] | None = None, smoothing: Mapping[str, float] | None = None,
             start: Mapping[str, float] | None = None,
             guesses: Sequence[Mapping[str, float]] = ()) -> Planning:
    """The :class:`Planning` of the keyword arguments of :meth:`ModelBuilder.planning`, numbers
    converted (not yet checked against the model: :func:`planning_declaration_problems`)."""
    return Planning(
        progress=str(progress), progress_range=_interval(progress_range), foothold=str(foothold),
        placement=str(placement), cost=str(cost), cost_scale=float(cost_scale),
        controls=tuple((k, _interval(v)) for k, v in _pairs(controls)),
        states=tuple((k, _interval(v)) for k, v in _pairs(states)),
        constraints=tuple((k, _interval(v, allow_open=True)) for k, v in _pairs(constraints)),
        duration=str(duration), time_unit=float(time_unit),
        parameters=tuple((k, float(v)) for k, v in _pairs(parameters)),
        smoothing=tuple((k, float(v)) for k, v in _pairs(smoothing)),
        start=tuple((k, float(v)) for k, v in _pairs(start)),
        guesses=tuple(tuple((k, float(v)) for k, v in _pairs(g)) for g in guesses))


def _finite_interval(v) -> bool:
    return len(v) == 2 and all(isinstance(a, float) and math.isfinite(a) for a in v) and v[0] <= v[1]


def _within(v, bounds) -> bool:
    lo, hi = bounds
    return (lo is None or v[0] >= lo) and (hi is None or v[1] <= hi)


def planning_declaration_problems(p: Planning, model) -> list[str]:
    """Every mistake of the declaration ``p`` against ``model`` (a frozen
    :class:`~stepmap.symbolic.model.Model`: its names and bounds), one line each."""
    found: list[str] = []
    add = found.append
    outputs, controls = model.output_names, {q.name: q for q in model.controls}
    section, parameters = {q.name: q for q in model.section}, {q.name: q for q in model.parameters}
    for what, name in (("progress", p.progress), ("foothold", p.foothold), ("cost", p.cost),
                       ("duration", p.duration)):
        if name not in outputs:
            add(f"planning {what} {name!r} is not an output; outputs: {list(outputs)}")
    if not (_finite_interval(p.progress_range) and p.progress_range[0] > 0 and p.progress_range[0] < p.progress_range[1]):
        add(f"planning progress_range must be (lo, hi) with 0 < lo < hi, got {p.progress_range}")
    if not (math.isfinite(p.cost_scale) and p.cost_scale > 0):
        add(f"planning cost_scale must be > 0, got {p.cost_scale}")
    if not (math.isfinite(p.time_unit) and p.time_unit > 0):
        add(f"planning time_unit must be > 0 seconds, got {p.time_unit}")
    if not p.controls:
        add("planning controls must name at least one control with its range")
    for name, v in p.controls:
        if name not in controls:
            add(f"planning controls names {name!r}; controls: {list(controls)}")
        elif not _finite_interval(v):
            add(f"planning controls {name} = {v} must be a finite (lo, hi) with lo <= hi")
        elif not _within(v, controls[name].bounds):
            add(f"planning controls {name} = {v} lies outside its bounds {controls[name].bounds}")
    planned = [n for n, _ in p.controls]
    if p.placement not in planned:
        add(f"planning placement {p.placement!r} must be one of the planned controls {planned}")
    box = dict(p.states)
    if set(box) != set(section):
        add(f"planning states must give a (lo, hi) for every section state {list(section)}, got {list(box)}")
    for name, v in p.states:
        if name in section and not _finite_interval(v):
            add(f"planning states {name} = {v} must be a finite (lo, hi) with lo <= hi")
        elif name in section and not _within(v, section[name].bounds):
            add(f"planning states {name} = {v} lies outside its bounds {section[name].bounds}")
    for name, v in p.constraints:
        if name not in outputs:
            add(f"planning constraints names {name!r}, not an output; outputs: {list(outputs)}")
        elif len(v) != 2 or v == (None, None) or any(a is not None and not math.isfinite(a) for a in v) or (
                None not in v and v[0] > v[1]):
            add(f"planning constraints {name} = {v} must be (lo, hi) with lo <= hi, None for an open side")
    for what, values in (("parameters", p.parameters), ("smoothing", p.smoothing)):
        for name, v in values:
            if name not in parameters:
                add(f"planning {what} names {name!r}; parameters: {list(parameters)}")
            elif not _within((v, v), parameters[name].bounds):
                add(f"planning {what} {name} = {v} lies outside its bounds {parameters[name].bounds}")
    if p.start:
        start = dict(p.start)
        if set(start) != set(section):
            add(f"planning start must give every section state {list(section)}, got {list(start)}")
        elif not all(_finite_interval(box.get(n, ())) and box[n][0] <= v <= box[n][1] for n, v in start.items()):
            add(f"planning start {start} lies outside the planning states {box}")
    ranges = dict(p.controls)
    for g in p.guesses:
        for name, v in g:
            if name not in ranges or name == p.placement:
                add(f"planning guesses name {name!r}; allowed: the planned controls other than the placement "
                    f"{[n for n in planned if n != p.placement]}")
            elif _finite_interval(ranges[name]) and not ranges[name][0] <= v <= ranges[name][1]:
                add(f"planning guesses {name} = {v} lies outside its range {ranges[name]}")
    return found
