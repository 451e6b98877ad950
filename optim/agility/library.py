"""A library of limit cycles with their OCLF controllers and ROA estimates (thesis 5.4.1,
5.4.3, Table II; Algorithm 1 step 1).

Each cycle is a fixed point x_i = F(x_i, u_i): a limit cycle the user found (e.g. a
:func:`~stepmap.optim.core.limit_cycle.continuation` over a parameter or control, walking speeds of
a walker) or the cycle through a chosen section state of the library's
:class:`~stepmap.optim.core.limit_cycle.CycleFamily` (the hopper: u_i = {theta_i, 0, 0} through any
apex state, eq 5.2).  Kept per cycle: its largest non-unit Floquet multiplier (5.4.1: one multiplier
of the conservative hopper is always 1), the OCLF cost of one step of the cycle (the hopper: MCOT,
eq 5.4), its step outputs, S_i and, once estimated, its ROA level c_i.  S_i is a fixed diagonal,
a function of the fixed point (the hopper's ellipse touching y = l0 of 5.4.3, given by its report)
or the model's declared S.  Cycles are kept keyed by fixed point and controller; ROA estimates can
also be kept on disk (``cache``), keyed by everything that determines them.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from ..core.limit_cycle import CycleFamily, LimitCycle
from ..core.lyapunov import QuadraticLyapunov
from ..control.oclf import OCLF, OCLFProblem
from ..infra.parallel import Executor
from ...errors import DamagedFileError, InputError
from .roa import LevelCheck, ROAEstimate, ROAProblem, ROASettings, StateSolves, estimate_roas
from ..infra.store import job_key, load_table, save_table
from ..core.step_map import step_map
from ..control.switch import ControlSwitch

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class CycleSummary:
    """One row of a cycle table (the hopper's: Table II)."""

    fixed_point: tuple[float, ...]
    controls: dict[str, float]      # u_i
    max_eigenvalue: float           # the largest non-unit Floquet multiplier's modulus
    S: tuple[float, ...]
    cost: float                     # the OCLF cost of one step of the cycle (the hopper: MCOT)
    c: float | None
    outputs: dict[str, float] = field(repr=False, default_factory=dict)    # the cycle's step outputs

    def as_json(self) -> dict:
        return {"fixed_point": list(self.fixed_point), "controls": dict(self.controls),
                "max_eigenvalue": self.max_eigenvalue, "S": list(self.S), "cost": self.cost, "c": self.c,
                "outputs": dict(self.outputs)}


@dataclass
class Cycle:
    """A limit cycle of the library: its OCLF problem (fixed point, controls and spec), the solved
    fixed point and its ROA estimate; ``solver`` builds (once) its OCLF, optionally with other bounds
    or alpha."""

    problem: ROAProblem
    limit_cycle: LimitCycle = field(repr=False)
    roa: ROAEstimate | None = field(default=None, repr=False)
    _solvers: dict = field(default_factory=dict, repr=False)

    @property
    def fixed_point(self) -> np.ndarray:
        return np.array(self.problem.fixed_point)

    @property
    def controls(self) -> np.ndarray:
        """u_i, the cycle's controls."""
        return np.array(list(self.limit_cycle.controls.values()))

    @property
    def spec(self) -> OCLFProblem:
        return self.problem.spec

    @property
    def lyapunov(self) -> QuadraticLyapunov:
        return self.problem.lyapunov

    @property
    def c(self) -> float | None:
        return None if self.roa is None else self.roa.c

    def V(self, x) -> np.ndarray | float:
        return self.lyapunov(x)

    def contains(self, x) -> bool:
        """x inside the estimated ROA V_i(x) <= c_i (False before the ROA is estimated)."""
        return self.roa is not None and bool(self.V(x) <= self.roa.c)

    def solver(self, path_max: Mapping[str, float] | None = None, alpha: float | None = None) -> OCLF:
        """The cycle's OCLF (path bounds overridden by name, alpha replaced), built once."""
        spec = self.spec
        if path_max:
            spec = replace(spec, path_max={**dict(spec.path_max), **dict(path_max)})
        if alpha is not None:
            spec = replace(spec, alpha=alpha)
        if spec not in self._solvers:
            self._solvers[spec] = OCLF(self.fixed_point, problem=spec, u_star=self.controls)
        return self._solvers[spec]

    def summary(self) -> CycleSummary:
        lc = self.limit_cycle
        S = np.diag(self.spec.S_matrix)
        return CycleSummary(tuple(self.problem.fixed_point), dict(lc.controls),
                            float(np.abs(lc.nontrivial_multipliers()).max()), tuple(float(v) for v in S),
                            float(lc.outputs[self.spec.cost]), self.c, dict(lc.outputs))


class CycleLibrary:
    """Limit cycles of one model sharing one controller configuration (alpha, control box, path
    bounds, control switch, parameters, ROA settings); ``add`` takes a limit cycle or solves one
    through a section state, ``estimate_roas`` fills in the ROAs.

    Parameters
    ----------
    model : str or loaded model
        A built-in name or a model from ``stepmap.load_model`` (a user's file).
    alpha : float
        The OCLF decay rate of every cycle's controller.
    cost : str, optional
        The output every controller minimises (default: the model's declared cost).
    controls, path_max : mapping, optional
        Control-range and path-bound overrides (default: the model's declared ones).
    control_switch : bool, optional
        The model's declared control switch (:mod:`~stepmap.optim.control.switch`; the hopper's
        energy-switched forces of thesis Fig. 19, which the thesis's funnels have); False frees
        every control; None (default): on for a model that declares one.
    S : sequence of float or callable, optional
        The diagonal of S_i: one for every cycle, or a function of the fixed point (e.g. the
        hopper's ellipse touching y = l0, 5.4.3); None: the model's declared S.
    parameters : mapping, optional
        The model's parameters for every step (the others at their defaults).
    family : CycleFamily, optional
        The cycles :meth:`add` solves through a section state (default: the model's declared free
        controls, with ``parameters``; None when the model declares none: then add limit cycles).
    roa : ROASettings, optional
        The ROA estimates' settings.
    cache : path, optional
        The folder of the ROA estimates kept on disk.

    See Also
    --------
    funnel_transition : plans over its ROAs.
    estimate_roas : the ROA estimates.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> from stepmap.optim.agility.roa import ROASettings
    >>> lib = so.CycleLibrary("hopper", roa=ROASettings(levels=1, points=4))
    >>> cycle = lib.add((5.0, 1.3))
    >>> round(cycle.summary().controls["theta"], 4), len(lib)
    (0.3465, 1)
    """

    def __init__(self, model, alpha: float = 0.9, cost: str | None = None,
                 controls: Mapping[str, tuple[float, float]] | None = None,
                 path_max: Mapping[str, float] | None = None, control_switch: bool | None = None,
                 S: Sequence[float] | Callable | None = None, parameters: Mapping[str, float] | None = None,
                 family: CycleFamily | None = None, roa: ROASettings | None = None, cache: Path | None = None):
        m = step_map(model).model
        self.model, self.alpha, self.cost = model, alpha, cost
        self.control_switch = ControlSwitch.supports(m) if control_switch is None else bool(control_switch)
        self.controls = dict(controls or {})
        self.path_max = dict(path_max or {})
        self.S = S if S is None or callable(S) else tuple(float(v) for v in S)
        self.parameters = dict(parameters or {})
        m.parameter_vector(self.parameters)
        if family is None and m.defaults.free_controls:
            family = CycleFamily.of(m, parameters=self.parameters)
        self.family = family
        self.settings = roa or ROASettings()
        self.cache = None if cache is None else Path(cache)
        self._cycles: dict[ROAProblem, Cycle] = {}
        self._generated = m

    def problem(self, fixed_point, S: Sequence[float] | None = None, controls=None) -> ROAProblem:
        """The ROA problem of the cycle at ``fixed_point`` (with its ``controls``, when known)."""
        m = self._generated
        x = tuple(float(v) for v in np.ravel(fixed_point))
        if len(x) != m.nx:
            raise InputError(f"fixed_point: {m.nx} entries {m.state_names} expected, got {fixed_point}")
        S = S if S is not None else self.S
        if callable(S):
            S = S(x)
        if S is None:
            S = m.defaults.require("S", None, m.name)
        spec = OCLFProblem(S=tuple(float(v) for v in S), alpha=self.alpha, cost=self.cost, model=self.model,
                           controls=self.controls, path_max=self.path_max, control_switch=self.control_switch,
                           parameters=self.parameters)
        spec.validate([x])
        return ROAProblem(x, spec, controls)

    def add(self, cycle, S: Sequence[float] | None = None) -> Cycle:
        """Add a cycle: a :class:`~stepmap.optim.core.limit_cycle.LimitCycle` (solved with the
        library's parameters), or a section state whose cycle the library's family solves
        (once).  InputError when the cycle did not converge or there is none."""
        m = self._generated
        if isinstance(cycle, LimitCycle):
            lc = cycle
            if not lc.ok:
                raise InputError(f"cycle: the limit cycle did not converge ({lc.status})")
            p = m.parameter_vector(lc.parameters)
            if not np.array_equal(p, m.parameter_vector(self.parameters)):
                raise InputError(f"cycle: its parameters {lc.parameters} are not the library's {self.parameters}")
            x = list(lc.state.values())
        else:
            if self.family is None:
                raise InputError(f"cycle: {m.name} declares no free controls to solve a cycle through a state; "
                                 "add limit cycles (e.g. a continuation's) or give the library a family")
            x, lc = cycle, None
        key = self.problem(x, S)
        known = next((c for p, c in self._cycles.items() if replace(p, controls=None) == key), None)
        if known is not None:
            return known
        if lc is None:
            lc = self.family.through(key.fixed_point)
            if not lc.ok:
                raise InputError(f"fixed_point: no limit cycle through {key.fixed_point} ({lc.status})")
        prob = replace(key, controls=tuple(lc.controls.values()))
        self._cycles[prob] = Cycle(prob, lc, self._load(prob))
        return self._cycles[prob]

    def extend(self, cycles, S: Sequence[float] | None = None) -> list[Cycle]:
        """:meth:`add` each of ``cycles`` (limit cycles or section states)."""
        return [self.add(c, S) for c in cycles]

    def with_switch(self, control_switch: bool) -> "CycleLibrary":
        """The same cycles and ROA estimates, their OCLF steps with or without the control switch
        (the switched ROA is a valid estimate for free controls: every switched control is one)."""
        out = CycleLibrary(self.model, self.alpha, self.cost, self.controls, self.path_max, control_switch, self.S,
                           self.parameters, self.family, self.settings)
        for cyc in self.cycles:
            out.add(cyc.limit_cycle, np.diag(cyc.spec.S_matrix)).roa = cyc.roa
        return out

    @property
    def cycles(self) -> list[Cycle]:
        """Sorted by fixed point, lexicographically in the state order (the hopper's: by speed,
        Algorithm 1 step 2, then height)."""
        return sorted(self._cycles.values(), key=lambda c: c.problem.fixed_point)

    def __len__(self) -> int:
        return len(self._cycles)

    def index(self, cycle: Cycle) -> int:
        """1-based number of ``cycle`` in the order of :attr:`cycles` (the thesis's limit cycle #i)."""
        return [c.problem for c in self.cycles].index(cycle.problem) + 1

    def estimate_roas(self, executor: Executor | None = None) -> list[Cycle]:
        """Estimate the ROA of every cycle that has none (in parallel, in lockstep)."""
        todo = [c for c in self.cycles if c.roa is None]
        for c, est in zip(todo, estimate_roas([c.problem for c in todo], executor, self.settings) if todo else []):
            c.roa = est
            self._save(est)
        return self.cycles

    def containing(self, x) -> list[Cycle]:
        return [c for c in self.cycles if c.contains(x)]

    def table(self) -> list[CycleSummary]:
        return [c.summary() for c in self.cycles]

    # -- the disk cache of ROA estimates ------------------------------------------------------
    def _key(self, prob: ROAProblem) -> str:
        m = prob.spec.load()
        return job_key({"problem": prob.as_json(), "settings": self.settings.__dict__, "model": m.formulation_hash,
                        "what": "roa"})

    def _save(self, est: ROAEstimate) -> None:
        if self.cache is None:
            return
        lv = est.levels
        m = self._generated
        cols = {"c": np.concatenate([np.full(len(v.solves.status), v.c) for v in lv]),
                "complete": np.concatenate([np.full(len(v.solves.status), v.complete) for v in lv]),
                "status": np.array([s for v in lv for s in v.solves.status]),
                "V_next": np.concatenate([v.solves.V_next for v in lv]),
                "cost": np.concatenate([v.solves.cost for v in lv])}
        # one column per state (by name) and per control (u0, u1, ...)
        for i, name in enumerate(m.state_names):
            cols[name] = np.concatenate([v.solves.states[:, i] for v in lv])
        for j in range(m.nu):
            cols[f"u{j}"] = np.concatenate([v.solves.controls[:, j] for v in lv])
        save_table(self.cache / f"roa_{self._key(est.problem)}", cols,
                   {"what": "ROA estimate (thesis 5.4.3)", "problem": est.problem.as_json(), "c": est.c,
                    "bracket": list(est.bracket), "settings": self.settings.__dict__})

    def _load(self, prob: ROAProblem) -> ROAEstimate | None:
        if self.cache is None:
            return None
        path = self.cache / f"roa_{self._key(prob)}"
        if not path.with_suffix(".npz").exists():
            return None
        try:
            return self._read(prob, path)
        except (DamagedFileError, KeyError, ValueError) as exc:
            log.warning("damaged ROA cache entry %s (%s): recomputing it", path.with_suffix(".npz"), exc)
            return None

    def _read(self, prob: ROAProblem, path: Path) -> ROAEstimate:
        cols, meta = load_table(path)
        m = self._generated
        levels = []
        for c in np.unique(cols["c"]):
            i = np.flatnonzero(cols["c"] == c)
            U = np.column_stack([cols[f"u{j}"][i] for j in range(m.nu)]) if m.nu else np.zeros((len(i), 0))
            X = np.column_stack([cols[name][i] for name in m.state_names])
            solves = StateSolves(X, tuple(str(s) for s in cols["status"][i]), U, cols["V_next"][i], cols["cost"][i])
            levels.append(LevelCheck(float(c), solves, bool(cols["complete"][i].all())))
        hi = meta["bracket"][1]
        return ROAEstimate(prob, float(meta["c"]), (float(meta["bracket"][0]), None if hi is None else float(hi)),
                           tuple(levels), self.settings)


__all__ = ["CycleLibrary", "Cycle", "CycleSummary"]
