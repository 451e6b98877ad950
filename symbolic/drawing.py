"""How a model draws itself: named points per phase, joined by links and springs, on a ground.

A drawing is a few named 2-D points given as expressions of each phase's states (and ``t``, the
step constants, controls and parameters), joined by *links* (rigid bars), *springs* (zig-zags)
and at most one *ground* segment (drawn as a whole line through its two points), with some points
drawn as *masses*.  The points are in the model's own frame (e.g. the stance foot at the origin);
the *anchor* point is a point that moves continuously in the world (the hip, the hopper's body):
an animation shifts every later phase and step so that the anchor does not jump where the frame
changes (a walker's foot-strike, the hopper's apex where x restarts at 0).  Declared with
:meth:`stepmap.symbolic.ModelBuilder.draw`, for example the hopper::

    b.draw({"body": (x, y), "foot": (x + l0 * sin(theta), y - l0 * cos(theta)),
            "ground_a": (x, 0), "ground_b": (x + 1, 0)},
           phases={"stance": {"foot": (x_c, 0)}},
           springs=[("foot", "body")], masses=["body"], ground=("ground_a", "ground_b"), anchor="body")

``stepmap codegen`` prints the points of every phase as ``<phase>_points`` and their names and
units of length and time in META (:mod:`stepmap.symbolic.codegen`, :class:`stepmap.meta.DeclaredDrawing`).
The drawing is not part of the formulation hash: it changes no number of the step.  This module
only declares a drawing (it knows no model: :meth:`~stepmap.symbolic.ModelBuilder.freeze` checks
the points' symbols).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

import sympy as sp

#: an (x, y) pair of expressions
PointExpr = tuple[sp.Expr, sp.Expr]


@dataclass(frozen=True)
class Drawing:
    """A frozen drawing: the points of every phase, in the order of ``points``."""

    points: tuple[str, ...]
    phase_points: tuple[tuple[str, tuple[PointExpr, ...]], ...]
    links: tuple[tuple[str, str], ...] = ()
    springs: tuple[tuple[str, str], ...] = ()
    ground: tuple[str, str] | None = None
    masses: tuple[str, ...] = ()
    anchor: str | None = None
    #: the units of the points' coordinates and of time, as an animation labels them (a
    #: nondimensional model's own, e.g. "l" and "√(l/g)")
    length_unit: str = "m"
    time_unit: str = "s"

    def of_phase(self, phase: str) -> tuple[PointExpr, ...]:
        return dict(self.phase_points)[phase]


def declare(phase_names: Sequence[str], points: Mapping[str, Sequence], *, problems: list[str],
            phases: Mapping[str, Mapping[str, Sequence]] | None = None, links: Iterable = (),
            springs: Iterable = (), ground: Sequence[str] | None = None, masses: Iterable[str] = (),
            anchor: str | None = None, units: Mapping[str, str] | None = None) -> Drawing:
    """Check the names of a drawing declaration and resolve its points per phase.

    Every problem found is appended to ``problems`` (``freeze`` reports them with the rest of the
    declaration's, in one :class:`~stepmap.errors.ModelError`); ``freeze`` checks the scope of the
    points too (a phase's points use that phase's states, ``t``, the step constants, the controls
    and the parameters).

    Parameters
    ----------
    phase_names
        The model's phases, in order (for the per-phase points).
    points
        Point name -> (x, y) expressions used in every phase.
    problems
        Where each problem goes, one line each.
    phases
        Phase name -> {point name: (x, y)}: the points that differ in that phase.
    links, springs
        Pairs of point names drawn as bars or zig-zag springs.
    ground
        Two point names on the ground line, or None.
    masses
        Point names drawn as discs.
    anchor
        A point that moves continuously in the world; None: the first point.
    units
        ``{"length": ..., "time": ...}``: the units of the coordinates and of time (default
        ``"m"`` and ``"s"``), as animations label their axes and clock.

    Returns
    -------
    Drawing
        As declared (even with problems, so that the scope of its points is checked too).
    """
    def err(msg: str) -> None:
        problems.append(f"draw: {msg}")

    def pair(value, what: str) -> PointExpr:
        if not isinstance(value, (tuple, list)) or len(value) != 2:
            err(f"{what} must be an (x, y) pair, got {value!r}")
            return sp.Integer(0), sp.Integer(0)
        return sp.sympify(value[0]), sp.sympify(value[1])

    names = tuple(points)
    if not names:
        err("points must name at least one point")
    phases = dict(phases or {})
    unknown = sorted(set(phases) - set(phase_names))
    if unknown:
        err(f"phases {unknown} are not phases of the model {list(phase_names)}")
    per_phase = []
    for ph in phase_names:
        over = dict(phases.get(ph, {}))
        extra = sorted(set(over) - set(names))
        if extra:
            err(f"phase {ph!r} gives points {extra} not in points {list(names)}")
        per_phase.append((ph, tuple(pair(over.get(n, points[n]), f"point {n!r}") for n in names)))

    def known(n: str, what: str) -> str:
        if n not in names:
            err(f"{what} names {n!r}, not a point; points are {list(names)}")
        return n

    def pairs(items, what: str) -> tuple[tuple[str, str], ...]:
        out = []
        for item in items:
            if len(item) != 2:
                err(f"{what} must be pairs of point names, got {item!r}")
                continue
            out.append((known(item[0], what), known(item[1], what)))
        return tuple(out)

    units = dict(units or {})
    if set(units) - {"length", "time"} or not all(isinstance(v, str) and v for v in units.values()):
        err(f"units must map 'length' and 'time' to non-empty labels, got {units!r}")
        units = {}
    return Drawing(points=names, phase_points=tuple(per_phase), links=pairs(links, "links"),
                   springs=pairs(springs, "springs"),
                   ground=None if ground is None else (pairs([ground], "ground") or (None,))[0],
                   masses=tuple(known(n, "masses") for n in masses),
                   anchor=known(anchor, "anchor") if anchor is not None else (names[0] if names else None),
                   length_unit=units.get("length", "m"), time_unit=units.get("time", "s"))
