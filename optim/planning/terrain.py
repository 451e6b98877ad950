"""Stepping-stone terrains and the terrain cost as a cubic spline (thesis 7.3.3, Fig. 37).

The stones are the allowed foothold intervals; instead of constraining each foothold to a stone
(a mixed-integer problem) the planner adds a terrain cost that is zero on the stones and high in
the gaps.  The cost here is a C1 piecewise-cubic (Hermite) spline with knots at the stone edges
and the gap centres: on a gap of centre c and half-width r it is
``height * (1 - t)^2 (1 + 2 t)`` with ``t = |x - c| / r`` for t < 1 (``height`` at the centre, value
and slope 0 at the edges), zero elsewhere.  ``margin`` shrinks each stone by a safety margin on
both sides (the cost already rises there), so that an optimiser trading a little terrain cost
against energy still lands on the stone.  It evaluates in numpy and as a CasADi expression.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Sequence

import casadi as ca
import numpy as np

from ...errors import InputError


def distance_to(x: float, a: float, b: float) -> float:
    """How far x is from the interval [a, b] (0 inside it)."""
    return float(max(a - x, x - b, 0.0))


@dataclass(frozen=True)
class Stone:
    """An allowed foothold interval [start, end] (in l0)."""

    start: float
    end: float

    def __post_init__(self):
        if not (np.isfinite(self.start) and np.isfinite(self.end)) or self.end <= self.start:
            raise InputError(f"Stone: need finite start < end, got [{self.start}, {self.end}]")

    @property
    def width(self) -> float:
        return self.end - self.start


@dataclass(frozen=True)
class Terrain:
    """Stones in increasing order (no overlaps) and the goal: the apex position to reach."""

    stones: tuple[Stone, ...]
    goal: float
    name: str = "terrain"

    def __post_init__(self):
        if not self.stones:
            raise InputError("Terrain: stones must not be empty")
        for a, b in zip(self.stones, self.stones[1:]):
            if b.start <= a.end:
                raise InputError(f"Terrain: stones must be ordered and separated by gaps; [{a.start}, {a.end}] "
                                 f"and [{b.start}, {b.end}] touch or overlap")
        if not np.isfinite(self.goal):
            raise InputError(f"Terrain: goal must be finite, got {self.goal}")

    @property
    def gaps(self) -> tuple[tuple[float, float], ...]:
        return tuple((a.end, b.start) for a, b in zip(self.stones, self.stones[1:]))

    def on_stone(self, x, margin: float = 0.0) -> np.ndarray:
        """True where x lies on a stone (shrunk by ``margin`` on each side)."""
        x = np.asarray(x, dtype=float)[..., None]
        starts, ends = self._edges
        return np.any((x >= starts + margin) & (x <= ends - margin), axis=-1)

    @cached_property
    def _edges(self) -> tuple[np.ndarray, np.ndarray]:
        """The stones' starts and ends as arrays."""
        return np.array([s.start for s in self.stones]), np.array([s.end for s in self.stones])

    def distance_to_stone(self, x: float) -> float:
        """How far x is from the nearest stone (0 on a stone)."""
        return min(distance_to(x, s.start, s.end) for s in self.stones)

    def stones_within(self, lo: float, hi: float, margin: float = 0.0) -> list[Stone]:
        """Stones whose (shrunk) part meets [lo, hi]."""
        return [s for s in self.stones if s.start + margin <= hi and s.end - margin >= lo and s.width > 2 * margin]

    def as_json(self) -> dict:
        return {"name": self.name, "goal": self.goal, "stones": [[s.start, s.end] for s in self.stones]}


def random_terrain(seed: int, length: float = 12.0, width: tuple[float, float] = (0.3, 0.7),
                   gap: tuple[float, float] = (0.15, 0.5), start: tuple[float, float] = (-1.0, 0.7),
                   end_platform: float = 1.5, name: str | None = None) -> Terrain:
    """Random stones (uniform widths and gaps) between a start platform and a final platform
    that holds the goal ``length`` (reproducible from ``seed``)."""
    for nm, (lo, hi) in (("width", width), ("gap", gap)):
        if not 0 < lo <= hi:
            raise InputError(f"random_terrain: {nm} must be (lo, hi) with 0 < lo <= hi, got {(lo, hi)}")
    if length <= start[1]:
        raise InputError(f"random_terrain: length must exceed the start platform's end {start[1]}, got {length}")
    rng = np.random.default_rng(seed)
    stones = [Stone(*start)]
    x = start[1]
    while True:
        a = x + rng.uniform(*gap)
        b = a + rng.uniform(*width)
        if b + gap[1] > length - 0.3:                  # room for the last gap before the final platform
            break
        stones.append(Stone(a, b))
        x = b
    stones.append(Stone(x + rng.uniform(*gap), length + end_platform))
    return Terrain(tuple(stones), float(length), name or f"random stones (seed {seed})")


def thesis_terrain(seed: int = 0) -> Terrain:
    """The kind of layout of Figs. 37-38: randomly assigned stones of similar size over about
    three planning horizons, the hopper starting at x = 0 above a start platform.

    Parameters
    ----------
    seed : int
        Seed of the stone widths and gaps (one terrain per seed, reproducible).

    Returns
    -------
    Terrain
        Stones over 12 hopper leg lengths, widths in [0.35, 0.6], gaps in [0.2, 0.45].

    See Also
    --------
    TerrainCost : the terrain as a cost.
    stepmap.optim.planning.terrain.random_terrain : other stones.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> terrain = so.thesis_terrain(0)
    >>> len(terrain.stones) > 5, terrain.goal
    (True, 12.0)
    """
    return random_terrain(seed, length=12.0, width=(0.35, 0.6), gap=(0.2, 0.45), start=(-1.0, 0.75),
                          name=f"thesis-like stones (seed {seed})")


def stride_terrain(seed: int, lengths: tuple[float, float], steps: int = 6,
                   width: tuple[float, float] = (0.12, 0.24), pattern: Sequence[float] | None = None,
                   start: float = -1.0, end_platform: float = 1.5, offset: float = 0.0,
                   name: str | None = None) -> Terrain:
    """Stones that a model whose steps are ``lengths`` = (lo, hi) long can cross from x = 0,
    one stone per step: each foothold a step on from the last (uniform in (lo, hi), or the
    lengths of ``pattern`` in turn), each stone a random width (uniform in ``width``) placed
    at random around its foothold, then a final platform from the foothold after the last stone,
    ``end_platform`` long, the goal in its middle (reproducible from ``seed``).

    Parameters
    ----------
    seed : int
        Seed of the steps, the widths and where each stone lies around its foothold.
    lengths : (float, float)
        The step lengths drawn from (a planner's own range narrowed a little keeps its plans
        off their bounds).
    steps : int
        Stones between the start platform [start, 0.1] and the final platform, >= 1.
    width : (float, float)
        The stones' widths, 0 < lo <= hi < the shortest step less 0.02 (so that stones do not
        touch).
    pattern : sequence of float, optional
        Step lengths repeated in turn instead of random ones (e.g. a short and a long step:
        a terrain that no constant step crosses).
    start : float
        Where the start platform begins (it ends at 0.1 + ``offset``: the run starts at x = 0 on it).
    end_platform : float
        The final platform's length, > 0.
    offset : float
        How far ahead of the body the feet are (a walker whose section is just after foot-strike
        has its stance foot ahead of the hip): the footholds are ``offset`` plus the sums of the
        step lengths, and the start platform ends ``offset`` further on.

    Returns
    -------
    Terrain

    Examples
    --------
    >>> t = stride_terrain(0, (0.7, 0.82), steps=3)
    >>> len(t.stones), bool(t.on_stone(0.0)), bool(t.on_stone(t.goal))
    (5, True, True)
    """
    lo, hi = (float(v) for v in lengths)
    if not 0 < lo <= hi:
        raise InputError(f"stride_terrain: lengths must be (lo, hi) with 0 < lo <= hi, got {lengths}")
    if not 0 < width[0] <= width[1] < lo - 0.02:
        raise InputError(f"stride_terrain: width must be (lo, hi) with 0 < lo <= hi < {lo - 0.02:g}, got {width}")
    if steps < 1 or not end_platform > 0:
        raise InputError(f"stride_terrain: steps must be >= 1 and end_platform > 0, got {steps}, {end_platform}")
    rng = np.random.default_rng(seed)
    strides = (np.resize(np.asarray(pattern, dtype=float), steps + 1) if pattern is not None
               else rng.uniform(lo, hi, steps + 1))
    footholds = offset + np.cumsum(strides)
    out, previous_end = [Stone(float(start), 0.1 + offset)], 0.1 + offset
    for f in footholds[:-1]:
        w = rng.uniform(*width)
        a = max(f - w * rng.uniform(0.25, 0.75), previous_end + 0.01)
        out.append(Stone(float(a), float(max(a + w, f + 0.05))))
        previous_end = out[-1].end
    a = max(footholds[-1] - 0.1, previous_end + 0.01)
    out.append(Stone(float(a), float(a + end_platform)))
    return Terrain(tuple(out), float(a + end_platform / 2), name or f"stride stones (seed {seed})")


@dataclass(frozen=True)
class TerrainCost:
    """C_terrain(x) of 7.3.3: zero on the stones (shrunk by ``margin``), a cubic bump of
    ``height`` in each gap, so that a planner's footholds are pushed onto the stones.

    Parameters
    ----------
    terrain : Terrain
        The stones (e.g. :func:`thesis_terrain`).
    height : float
        The bump's height in the middle of a gap, > 0.
    margin : float
        How far from a stone's edges a foothold costs nothing, >= 0 (smaller than half of
        every stone's width).

    See Also
    --------
    thesis_terrain : a terrain.
    Planner : minimises it.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> terrain = so.thesis_terrain(0)
    >>> cost = so.TerrainCost(terrain)
    >>> s = terrain.stones[1]
    >>> bool(cost((s.start + s.end) / 2) < cost(s.end + 0.1))
    True
    """

    terrain: Terrain
    height: float = 1.0
    margin: float = 0.05

    def __post_init__(self):
        if not (np.isfinite(self.height) and self.height > 0):
            raise InputError(f"TerrainCost: height must be > 0, got {self.height}")
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise InputError(f"TerrainCost: margin must be >= 0, got {self.margin}")
        narrow = [s for s in self.terrain.stones if s.width <= 2 * self.margin]
        if narrow:
            raise InputError(f"TerrainCost: margin {self.margin} leaves no room on stones {narrow}")

    @property
    def edges(self) -> tuple[tuple[float, float], ...]:
        """(lo, hi) of each gap's bump: the gap widened by the margin on both sides."""
        return tuple((a - self.margin, b + self.margin) for a, b in self.terrain.gaps)

    @property
    def bumps(self) -> tuple[tuple[float, float], ...]:
        """(centre, half-width) of each gap's bump."""
        return tuple(((lo + hi) / 2, (hi - lo) / 2) for lo, hi in self.edges)

    @property
    def knots(self) -> np.ndarray:
        """Spline knots: the shrunk stone edges and the gap centres."""
        return np.array(sorted(v for lo, hi in self.edges for v in (lo, (lo + hi) / 2, hi)))

    def __call__(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        out = np.zeros(x.shape)
        for (lo, hi), (c, r) in zip(self.edges, self.bumps):
            t = np.abs(x - c) / r
            out += np.where((x > lo) & (x < hi), (1 - t) ** 2 * (1 + 2 * t), 0.0)
        return self.height * out

    #: gap slots come in blocks of this many (the parameter vector's length changes rarely)
    GAP_BLOCK = 8

    @property
    def gap_slots(self) -> int:
        """How many gaps :meth:`parameters` holds: the terrain's, rounded up to a block."""
        return max(1, math.ceil(len(self.edges) / self.GAP_BLOCK)) * self.GAP_BLOCK

    def parameters(self) -> np.ndarray:
        """The bumps' edges [lo_1, hi_1, lo_2, hi_2, ...] (:attr:`edges`) over :attr:`gap_slots`
        slots, the unused ones unit bumps far behind the start (no foothold lands there), for
        :meth:`casadi` with symbolic edges: an NLP whose terrain is a parameter is built (and
        compiled) once for every terrain with as many slots."""
        out = [v for e in self.edges for v in e]
        for k in range(self.gap_slots - len(self.edges)):
            out += [-1e6 - 2.0 * k, -1e6 - 2.0 * k + 1.0]
        return np.array(out, dtype=float)

    def casadi(self, x, edges=None):
        """The same spline as a CasADi expression (SX or MX) of a scalar x; ``edges``: the
        bumps' edges as a (symbolic) vector laid out as :meth:`parameters` (default: this
        terrain's, as constants)."""
        pairs = self.edges if edges is None else [(edges[2 * k], edges[2 * k + 1]) for k in range(edges.numel() // 2)]
        out = 0
        for lo, hi in pairs:
            c, r = (lo + hi) / 2, (hi - lo) / 2
            t = ca.fabs(x - c) / r
            out = out + ca.if_else(ca.logic_and(x > lo, x < hi), (1 - t) ** 2 * (1 + 2 * t), 0.0)
        return self.height * out


def terrain_from_json(data: dict) -> Terrain:
    return Terrain(tuple(Stone(float(a), float(b)) for a, b in data["stones"]), float(data["goal"]),
                   data.get("name", "terrain"))


def stones(intervals: Sequence[Sequence[float]], goal: float, name: str = "terrain") -> Terrain:
    """A terrain from [start, end] pairs."""
    return Terrain(tuple(Stone(float(a), float(b)) for a, b in intervals), float(goal), name)


def load_stones(path, goal: float, start: float = 0.0) -> Terrain:
    r"""A terrain from a CSV file of stone intervals, one ``start,end`` per line (in any order; a
    header line ``start,end``, blank lines and lines beginning with ``#`` are skipped), with the
    ``goal`` on the terrain and the robot's ``start`` position on a stone.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    goal : float
        The position to reach, between the first stone's start and the last stone's end.
    start : float
        Where the run starts; it must lie on a stone (the robot stands or lands there).

    Returns
    -------
    Terrain
        The stones in increasing order, named after the file.

    Raises
    ------
    InputError
        A missing or unreadable file, a line that is not two numbers, a stone with end <= start,
        stones that touch or overlap, no stone, a goal off the terrain or a start off the stones;
        the message names the file and the line.

    See Also
    --------
    stones : a terrain from stone intervals in Python.
    TerrainCost : the terrain cost of footholds on it.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> from stepmap.optim import load_stones
    >>> f = pathlib.Path(tempfile.mkdtemp()) / "stones.csv"
    >>> _ = f.write_text("start,end\n-1,0.75\n0.95,1.5\n1.7,4\n")
    >>> load_stones(f, goal=3.0).gaps
    ((0.75, 0.95), (1.5, 1.7))
    """
    import csv
    from pathlib import Path

    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(f"stones file {path}: cannot read it ({exc.strerror or exc})") from None
    found = []
    for n, row in enumerate(csv.reader(text.splitlines()), start=1):
        cells = [c.strip() for c in row]
        if not any(cells) or cells[0].startswith("#") or (n == 1 and [c.lower() for c in cells] == ["start", "end"]):
            continue
        try:
            if len(cells) != 2:
                raise ValueError
            a, b = float(cells[0]), float(cells[1])
        except ValueError:
            raise InputError(f"stones file {path}: line {n} {','.join(cells)!r} is not 'start,end' (two numbers)") from None
        if not (np.isfinite(a) and np.isfinite(b) and a < b):
            raise InputError(f"stones file {path}: line {n}: a stone needs finite start < end, got [{a}, {b}]")
        found.append((a, b, n))
    if not found:
        raise InputError(f"stones file {path}: no stone (one 'start,end' per line)")
    found.sort()
    for (a0, b0, n0), (a1, b1, n1) in zip(found, found[1:]):
        if a1 <= b0:
            raise InputError(f"stones file {path}: the stones of lines {n0} [{a0}, {b0}] and {n1} [{a1}, {b1}] "
                             "touch or overlap (a gap must separate stones)")
    if not (np.isfinite(goal) and found[0][0] <= goal <= found[-1][1]):
        raise InputError(f"goal {goal}: off the terrain of {path}, which spans [{found[0][0]}, {found[-1][1]}]")
    terrain = Terrain(tuple(Stone(a, b) for a, b, _ in found), float(goal), path.stem)
    if not terrain.on_stone(start):
        raise InputError(f"stones file {path}: the start x = {start:g} is on no stone (the robot starts there)")
    return terrain


__all__ = ["Stone", "Terrain", "TerrainCost", "distance_to", "load_stones", "random_terrain", "stones",
           "stride_terrain", "terrain_from_json", "thesis_terrain"]
