"""A library of limit cycles with their OCLF controllers and ROA estimates (thesis 5.4.1,
5.4.3, Table II; Algorithm 1 step 1).

Each cycle is a fixed point x_i = F(x_i, u_i), solved for the controls the model declares free
(the hopper: u_i = {theta_i, 0, 0}, eq 5.2), its largest non-unit Floquet multiplier (5.4.1: one
multiplier of the conservative hopper is always 1), the OCLF cost of one step of the cycle (the
hopper: MCOT, eq 5.4), S_i and, once estimated, its ROA level c_i.  S_i defaults to the ellipse
that touches y = l0 (5.4.3) for a model with an apex section (xdot, y) and a leg length l0, and
to the model's declared S otherwise.  Cycles are added on demand and kept (keyed by fixed point
and controller); ROA estimates can also be kept on disk (``cache``), keyed by everything that
determines them.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ..core import limit_cycle
from ..core.limit_cycle import LimitCycle
from ..core.lyapunov import QuadraticLyapunov
from ..control.oclf import OCLF, OCLFProblem
from ..infra.parallel import Executor
from ...errors import DamagedFileError, InputError
from .roa import LevelCheck, ROAEstimate, ROAProblem, ROASettings, StateSolves, estimate_roas, ground_touching_axes
from ..infra.store import job_key, load_table, save_table
from ..core.step_map import step_map
from ..control.energy_switch import EnergySwitch

log = logging.getLogger(__name__)


#: the limit cycles of thesis Table II (5.5.3, example 3)
TABLE_II = ((2.0, 1.2), (2.7, 1.4), (3.4, 1.6), (4.2, 1.8), (5.0, 2.0))
#: "no actuator bounds" (5.5.3 a): no leg-force bound, and the constant forces in a box wide enough
#: not to be active on the funnels (10 kN, above 12 m g; the reports check that it is not reached)
UNBOUNDED_CONTROLS = {"Pb": (0.0, 1e4), "Pt": (0.0, 1e4)}
UNBOUNDED_PATH = {"F_max": float("inf")}


def leg_force_bound(model="hopper", weights: float = 12.0) -> dict[str, float]:
    """The actuator bound of 5.5.3: the model's declared path bound (the hopper's leg force
    F_max) at ``weights`` times its weight m g.

    Parameters
    ----------
    model : str or loaded model
        A model declaring one path bound and parameters ``m`` and ``g``.
    weights : float
        The bound in body weights (5.5.3: 12).

    Returns
    -------
    dict
        {path bound name: weights m g}, for ``OCLFProblem(path_max=...)``.
    """
    m = step_map(model).model
    names = sorted(m.defaults.path_bounds)
    v = m.named("parameter", m.parameter_vector())
    if len(names) != 1 or not {"m", "g"} <= set(v):
        raise InputError(f"leg_force_bound: model {m.name} must declare one path bound (it declares {names}) "
                         f"and parameters m and g (it has {list(v)})")
    return {names[0]: float(weights * v["m"] * v["g"])}


@dataclass(frozen=True)
class CycleSummary:
    """One row of Table II."""

    fixed_point: tuple[float, ...]
    theta: float                    # the first free control (the hopper's foot placement); NaN if none
    max_eigenvalue: float
    S: tuple[float, ...]
    E_k: float                      # the output E_k (the hopper's spring work, eq 5.4); NaN if none
    mcot: float                     # the OCLF cost of one step of the cycle (the hopper: MCOT)
    c: float | None

    def as_json(self) -> dict:
        return {"fixed_point": list(self.fixed_point), "theta": self.theta, "max_eigenvalue": self.max_eigenvalue,
                "S": list(self.S), "E_k": self.E_k, "mcot": self.mcot, "c": self.c}


@dataclass
class Cycle:
    """A limit cycle of the library: its OCLF problem (fixed point and spec), the solved fixed
    point and its ROA estimate; ``solver`` builds (once) its OCLF, optionally with other bounds or
    alpha."""

    problem: ROAProblem
    limit_cycle: LimitCycle = field(repr=False)
    roa: ROAEstimate | None = field(default=None, repr=False)
    _solvers: dict = field(default_factory=dict, repr=False)

    @property
    def fixed_point(self) -> np.ndarray:
        return np.array(self.problem.fixed_point)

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

    @property
    def E_k(self) -> float:
        return float(self.limit_cycle.outputs.get("E_k", np.nan))

    def solver(self, path_max: Mapping[str, float] | None = None, alpha: float | None = None) -> OCLF:
        """The cycle's OCLF (path bounds overridden by name, alpha replaced), built once."""
        spec = self.spec
        if path_max:
            spec = replace(spec, path_max={**dict(spec.path_max), **dict(path_max)})
        if alpha is not None:
            spec = replace(spec, alpha=alpha)
        if spec not in self._solvers:
            self._solvers[spec] = OCLF(self.fixed_point, problem=spec)
        return self._solvers[spec]

    def summary(self) -> CycleSummary:
        lc = self.limit_cycle
        S = np.diag(self.spec.S_matrix)
        free = self.spec.load().defaults.free_controls
        theta = float(lc.controls[free[0]]) if free else float("nan")
        return CycleSummary(tuple(self.problem.fixed_point), theta, float(np.abs(lc.nontrivial_multipliers()).max()),
                            tuple(float(v) for v in S), self.E_k, float(lc.outputs[self.spec.cost]), self.c)


class CycleLibrary:
    """Limit cycles of one model sharing one controller configuration (alpha, control box, path
    bounds, force structure, ROA settings); ``add`` solves a fixed point, ``estimate_roas`` fills
    in the ROAs.

    Parameters
    ----------
    model : str or loaded model
        A built-in name or a model from ``stepmap.load_model`` (a user's file).
    S : sequence of float, optional
        A fixed diagonal for every cycle; None: the ellipse that touches y = l0 with semi-axis
        ``s1`` in speed (5.4.3) for a model with an apex section (xdot, y) and a parameter l0,
        else the model's declared S.
    s1 : float
        The speed semi-axis of that ground-touching ellipse (5.4.3: 1).
    energy_switch : bool, optional
        The force structure of thesis Fig. 19 (:mod:`~stepmap.optim.control.energy_switch`),
        which the thesis's funnels have; False frees every control; None (default): on for a
        model that has the structure (apex states xdot, y and forces Pb, Pt), off otherwise.
    controls, path_max, alpha, roa, cache
        Control-range and path-bound overrides (default: the model's declared ones), the OCLF
        decay rate, the ROA settings and the folder of the ROA estimates kept on disk.
    """

    def __init__(self, model="hopper", alpha: float = 0.9, controls: Mapping[str, tuple[float, float]] | None = None,
                 path_max: Mapping[str, float] | None = None, energy_switch: bool | None = None,
                 S: Sequence[float] | None = None, s1: float = 1.0, roa: ROASettings | None = None,
                 cache: Path | None = None):
        m = step_map(model).model
        self.model, self.alpha, self.s1 = model, alpha, float(s1)
        self.energy_switch = EnergySwitch.supports(m) if energy_switch is None else bool(energy_switch)
        self.controls = dict(controls or {})
        self.path_max = dict(path_max or {})
        self.S = None if S is None else tuple(float(v) for v in S)
        self.settings = roa or ROASettings()
        self.cache = None if cache is None else Path(cache)
        self._cycles: dict[ROAProblem, Cycle] = {}
        self._generated = m

    def default_S(self, fixed_point: tuple[float, ...]) -> tuple[float, ...]:
        """S_i when none is given: the ground-touching ellipse (5.4.3) for an apex section (xdot,
        y) with a leg length l0, else the model's declared S."""
        m = self._generated
        if m.state_names == ("xdot", "y") and "l0" in m.parameter_names:
            l0 = float(m.named("parameter", m.parameter_vector())["l0"])
            return tuple(1.0 / np.square(ground_touching_axes(fixed_point, l0, self.s1)))
        return tuple(m.defaults.require("S", None, m.name))

    def problem(self, fixed_point, S: Sequence[float] | None = None) -> ROAProblem:
        m = self._generated
        x = tuple(float(v) for v in np.ravel(fixed_point))
        if len(x) != m.nx:
            raise InputError(f"fixed_point: {m.nx} entries {m.state_names} expected, got {fixed_point}")
        S = S if S is not None else self.S
        if S is None:
            S = self.default_S(x)
        spec = OCLFProblem(S=tuple(float(v) for v in S), alpha=self.alpha, model=self.model, controls=self.controls,
                        path_max=self.path_max, energy_switch=self.energy_switch)
        spec.validate([x])
        return ROAProblem(x, spec)

    def add(self, fixed_point, S: Sequence[float] | None = None) -> Cycle:
        """The cycle through apex ``fixed_point`` (solved once; ValueError if no cycle exists)."""
        prob = self.problem(fixed_point, S)
        if prob not in self._cycles:
            lc = limit_cycle.fixed_point(self.model, prob.fixed_point)   # the model's declared free controls
            if not lc.ok:
                raise InputError(f"fixed_point: no limit cycle through {prob.fixed_point} ({lc.status})")
            self._cycles[prob] = Cycle(prob, lc, self._load(prob))
        return self._cycles[prob]

    def extend(self, fixed_points, S: Sequence[float] | None = None) -> list[Cycle]:
        return [self.add(x, S) for x in fixed_points]

    def with_structure(self, energy_switch: bool) -> "CycleLibrary":
        """The same cycles and ROA estimates, their OCLF steps with another force structure (the
        energy-switched ROA is a valid estimate for free forces: every switched control is one)."""
        out = CycleLibrary(self.model, self.alpha, self.controls, self.path_max, energy_switch, self.S, self.s1,
                           self.settings)
        for cyc in self.cycles:
            out.add(cyc.problem.fixed_point, np.diag(cyc.spec.S_matrix)).roa = cyc.roa
        return out

    @property
    def cycles(self) -> list[Cycle]:
        """Sorted by the fixed point's speed (Algorithm 1 step 2), then height."""
        return sorted(self._cycles.values(), key=lambda c: c.problem.fixed_point)

    def __len__(self) -> int:
        return len(self._cycles)

    def index(self, cycle: Cycle) -> int:
        """1-based number of ``cycle`` in speed order (the thesis's limit cycle #i)."""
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
                "mcot": np.concatenate([v.solves.mcot for v in lv])}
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
            solves = StateSolves(X, tuple(str(s) for s in cols["status"][i]), U, cols["V_next"][i], cols["mcot"][i])
            levels.append(LevelCheck(float(c), solves, bool(cols["complete"][i].all())))
        hi = meta["bracket"][1]
        return ROAEstimate(prob, float(meta["c"]), (float(meta["bracket"][0]), None if hi is None else float(hi)),
                           tuple(levels), self.settings)


__all__ = ["CycleLibrary", "Cycle", "CycleSummary", "TABLE_II", "UNBOUNDED_CONTROLS", "UNBOUNDED_PATH", "leg_force_bound"]
