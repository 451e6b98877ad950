"""Basins of attraction of the mid-stance walkers by forward simulation (thesis 2.5.1, Fig. 3).

At each slope the mid-stance rate is perturbed from the passive cycle's theta_dot_0 (the swing
state at mid-stance kept at the cycle's) and the walker is simulated for ``n_steps`` steps; the
basin is the interval of theta_dot_k from which it completes them all.  Its two ends are found
by bracketing: each round tests ``points`` rates spread over the current bracket on each side
(all slopes, sides and controllers in one lockstep batch) and keeps the last surviving and first
failing one, until the bracket is narrower than ``tol``.  Like the thesis's bisection this
assumes the surviving rates form an interval around theta_dot_0.  Areas (basin width integrated
over the slope, trapezoid rule) give the ratios of Fig. 3's text.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ...errors import InputError
from .robustness import rollout
from ..control.walker_control import RATE, NominalCycle, passive_cycle
from .walker_robustness import ControllerSettings


@dataclass(frozen=True)
class BasinSlice:
    """The basin at one slope: lower <= theta_dot_k <= upper (both negative: forward)."""

    gamma: float
    theta_dot_0: float
    lower: float         # fastest surviving rate (most negative)
    upper: float         # slowest surviving rate
    bracket: float       # width of the bracket each end lies in

    @property
    def width(self) -> float:
        return self.upper - self.lower


@dataclass(frozen=True)
class Basin:
    controller: str
    slices: list[BasinSlice] = field(default_factory=list)

    @property
    def gammas(self) -> np.ndarray:
        return np.array([s.gamma for s in self.slices])

    @property
    def area(self) -> float:
        """Integral of the basin width over the slope (trapezoid rule)."""
        g, w = self.gammas, np.array([s.width for s in self.slices])
        return float(np.sum((w[1:] + w[:-1]) * np.diff(g)) / 2) if g.size > 1 else float(w.sum())


def slope_cycles(gammas: Sequence[float], start: float = 0.009) -> list[NominalCycle]:
    """Passive cycles along the slopes by continuation from ``start`` (the default guess fails on
    shallow slopes); ValueError naming the slope where none converges."""
    g = np.asarray(gammas, dtype=float)
    if g.ndim != 1 or g.size == 0 or not np.isfinite(g).all():
        raise InputError(f"gammas must be a non-empty list of finite slopes, got {gammas}")
    order = np.argsort(np.abs(g - start))
    cycles: dict[int, NominalCycle] = {}
    for i in order:
        done = [j for j in cycles]
        near = min(done, key=lambda j: abs(g[j] - g[i])) if done else None
        guess = cycles[near].state if near is not None else None
        c = passive_cycle(parameters={"gamma": float(g[i])}, guess=guess)
        if not c.ok:
            raise InputError(f"gammas: no passive cycle at gamma = {g[i]} ({c.status})")
        cycles[i] = c
    return [cycles[i] for i in range(g.size)]


def basins(cycles: Sequence[NominalCycle], specs: Sequence[ControllerSettings], n_steps: int = 50, points: int = 8,
           tol: float = 1e-4, max_rounds: int = 12) -> list[Basin]:
    """The basin of every controller at every cycle's slope (2.5.1, Fig. 3; see the module doc).

    Parameters
    ----------
    cycles : sequence of NominalCycle
        Passive cycles, one per slope (:func:`passive_cycle`).
    specs : sequence of ControllerSettings
        The controllers (passive, OCLF with its c, ...), each built at every cycle.
    n_steps : int
        Steps a start must complete to be inside the basin.
    points : int
        Rates tested per side and round of the bracketing.
    tol : float
        Final bracket width in theta_dot, > 0.
    max_rounds : int
        Bracketing rounds at most.

    Returns
    -------
    list of Basin
        One per controller: its slices (lower, upper per slope) and area.

    Raises
    ------
    ValueError
        ``n_steps`` or ``points`` < 1, ``tol`` <= 0.

    See Also
    --------
    OCLFController : a controller whose basin it measures.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> from stepmap.optim.studies.walker_robustness import ControllerSettings
    >>> (basin,) = so.basins([so.passive_cycle()], [ControllerSettings("oclf", c=1.0)], n_steps=5, points=3, tol=0.05, max_rounds=2)
    >>> basin.controller, len(basin.slices), basin.area > 0
    ('oclf-1', 1, True)
    """
    if n_steps < 1 or points < 1 or not tol > 0:
        raise InputError(f"n_steps and points must be >= 1 and tol > 0, got {n_steps}, {points}, {tol}")
    cycles, specs = list(cycles), list(specs)
    controllers = [s.build(c) for c in cycles for s in specs]
    F = controllers[0].F
    m = F.model
    ri = m.state_names.index(RATE)
    n_pairs = len(controllers)
    x_nominal = np.array([m.state_vector(c.state) for c in cycles for _ in specs])
    params = np.array([ctl.parameters() for ctl in controllers])
    thd0 = x_nominal[:, ri]
    flight = -np.sqrt(np.cos([c.parameters["gamma"] for c in cycles for _ in specs]))
    # per (pair, side): inner end survives, outer end fails; side 0 slower (towards 0), 1 faster
    inner = np.stack([thd0, thd0], axis=1)
    outer = np.stack([np.full(n_pairs, -1e-12), flight], axis=1)
    frac = (np.arange(1, points + 1) / (points + 1))
    for _ in range(max_rounds):
        if np.all(np.abs(outer - inner) < tol):
            break
        cand = inner[:, :, None] + (outer - inner)[:, :, None] * frac            # (pairs, 2, points)
        X = np.repeat(x_nominal[:, None, None, :], 2, axis=1).repeat(points, axis=2).copy()
        X[..., ri] = cand
        group = np.broadcast_to(np.arange(n_pairs)[:, None, None], cand.shape).ravel()
        roll = rollout(F, controllers, X.reshape(-1, m.nx), n_steps, parameters=params[group], groups=group)
        ok = roll.survived.reshape(cand.shape)
        # the last candidate of the unbroken surviving run from the inner end, and the next one
        run = np.cumprod(ok, axis=2).sum(axis=2)                                   # (pairs, 2)
        last = np.where(run > 0, np.take_along_axis(cand, np.clip(run - 1, 0, points - 1)[..., None], 2)[..., 0],
                        inner)
        first_fail = np.where(run < points, np.take_along_axis(cand, np.clip(run, 0, points - 1)[..., None], 2)[..., 0],
                              outer)
        inner, outer = last, first_fail
    out = []
    for k, s in enumerate(specs):
        slices = []
        for j, c in enumerate(cycles):
            p = j * len(specs) + k
            slices.append(BasinSlice(float(c.parameters["gamma"]), float(thd0[p]), lower=float(inner[p, 1]),
                                     upper=float(inner[p, 0]), bracket=float(np.abs(outer[p] - inner[p]).max())))
        out.append(Basin(s.label, slices))
    return out


__all__ = ["BasinSlice", "Basin", "slope_cycles", "basins"]
