"""The OCLF problem (thesis eqs 4.6-4.8, 5.3-5.4, 6.5-6.8) as data, and one solve's result.

:class:`OCLFProblem` says *what* is solved around any fixed point: the model, the Lyapunov weight
S and the decrease rate alpha, the cost, the control ranges and path bounds, the model's control
force structure, and the transcription that turns it into an NLP
(:mod:`~stepmap.optim.control.oclf.transcription`).  It is frozen, hashable and picklable, so one
problem serves a whole tabulation in worker processes; ``OCLF(fixed_point, problem=problem)``
binds it to a fixed point (:class:`~stepmap.optim.control.oclf.solve.OCLF`).  :class:`OCLFSolution` is what one
solve returns, with a :class:`~stepmap.status.Status` and the step's
:class:`~stepmap.failures.Failure`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Mapping

import numpy as np

from ....errors import InputError
from ....failures import Failure
from ....result import Result
from ...core.ipopt import check_ipopt_options
from ...core.lyapunov import QuadraticLyapunov, check_alpha
from ...core.model import GeneratedModel, generated_model
from .transcription import MultipleShooting, SingleShooting, transcription_of


@dataclass(frozen=True)
class OCLFBounds:
    """Control ranges by name and upper bounds on path outputs (for the hopper ``F_max``: the leg
    force, bounded at every node of the step), resolved for one model."""

    controls: Mapping[str, tuple[float, float]]
    path_max: Mapping[str, float] = field(default_factory=dict)

    @classmethod
    def default(cls, model: GeneratedModel, controls: Mapping[str, tuple[float, float]] | None = None,
                path_max: Mapping[str, float] | None = None) -> "OCLFBounds":
        """The model's declared defaults (``model.defaults.control_ranges`` and ``.path_bounds``),
        overridden by name."""
        ctl = dict(model.defaults.control_ranges)
        ctl.update(controls or {})
        pm = dict(model.defaults.path_bounds)
        pm.update(path_max or {})
        return cls(ctl, pm)

    def vectors(self, model: GeneratedModel) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) control vectors; InputError on unknown names, empty ranges, or a path
        bound that is not positive (``inf``: unbounded; NaN is refused)."""
        unknown = sorted(set(self.controls) - set(model.control_names))
        if unknown:
            raise InputError(f"bounds: unknown control(s) {unknown}; controls: {model.control_names}")
        lo, hi = [], []
        for q in model.controls:
            a, b = (float(v) for v in self.controls.get(q.name, (q.lower, q.upper)))
            if not a <= b:
                raise InputError(f"bounds: {q.name} range [{a}, {b}] is empty or NaN")
            if a < q.lower or b > q.upper:
                raise InputError(f"bounds: {q.name} range [{a}, {b}] reaches outside the control's declared bounds "
                                 f"[{q.lower}, {q.upper}]; a range may only narrow them")
            lo.append(a)
            hi.append(b)
        unknown = sorted(set(self.path_max) - set(model.output_names))
        if unknown:
            raise InputError(f"bounds: unknown path output(s) {unknown}; outputs: {model.output_names}")
        for name, ub in self.path_max.items():
            if not float(ub) > 0:
                raise InputError(f"bounds: path_max {name} = {ub} must be positive (inf for no bound)")
        return np.array(lo), np.array(hi)


def _pairs(d: Mapping | None) -> tuple:
    return tuple(sorted((str(k), tuple(float(x) for x in v) if isinstance(v, (tuple, list)) else float(v))
                        for k, v in (d or {}).items()))


def _ipopt_pairs(given) -> tuple:
    """IPOPT options as sorted (name, value) pairs: names without ``"ipopt."``, values numbers or
    strings (InputError otherwise)."""
    items = given.items() if isinstance(given, Mapping) else tuple(given or ())
    out = []
    for item in items:
        if not (isinstance(item, (tuple, list)) and len(item) == 2 and isinstance(item[0], str)):
            raise InputError(f"ipopt: a mapping of IPOPT option names to values expected, got {given!r}")
        name, value = item
        if name.startswith("ipopt."):
            raise InputError(f"ipopt: name the option without 'ipopt.' (as PlannerSettings.ipopt), got {name!r}")
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise InputError(f"ipopt: option {name!r} needs a number or a string, got {value!r}")
        out.append((name, value))
    return tuple(sorted(out))


@dataclass(frozen=True)
class OCLFProblem:
    """Everything of an OCLF problem but its fixed point and start state (frozen, hashable,
    picklable); validated on construction (ValueError naming the field).

    Parameters
    ----------
    model : str or a loaded model or step map
        A built-in name, a model from ``stepmap.load_model`` or a step map (kept as its picklable
        :attr:`~stepmap.optim.core.model.GeneratedModel.reference`).
    S : sequence, optional
        The Lyapunov weight of V(x) = (x - x*)' S (x - x*) (eq 4.7): diagonal entries or a full
        matrix (rows); default: the model's declared S.
    alpha : float
        The decrease rate of eq 4.8, in (0, 1].
    cost : str, optional
        The output minimised (eqs 4.6, 5.4); default: the model's declared cost.
    parameters : mapping or sequence, optional
        Model parameters by name (or a vector in the model's order); unnamed ones keep their
        defaults.
    controls, path_max : mapping, optional
        Control ranges (name -> (low, high)) and path-output bounds (name -> upper bound) by
        name, on top of the model's declared defaults (:meth:`OCLFBounds.default`).
    control_switch : bool
        Impose the model's declared control switch per start state
        (:class:`~stepmap.optim.control.switch.ControlSwitch`; the hopper's: the energy-switched
        forces of thesis Fig. 19).
    transcription : SingleShooting, MultipleShooting or {"single", "multiple"}
        How the step becomes an NLP (:mod:`~stepmap.optim.control.oclf.transcription`).
    options : mapping, optional
        Build options of a built-in model (``stepmap.optim.core.model.builtin_model``).
    ipopt : mapping, optional
        IPOPT options on top of the transcription's
        (:data:`~stepmap.optim.control.oclf.transcription.IPOPT_OPTIONS`), named without
        ``"ipopt."`` as the planner's ``PlannerSettings.ipopt``: e.g. ``{"max_wall_time": 20.0}``
        (a solver per option set; a compiled single-shooting NLP is compiled once per set).  An
        option IPOPT does not take is refused here
        (:func:`~stepmap.optim.core.ipopt.check_ipopt_options`).

    See Also
    --------
    OCLF : solves it around a fixed point.
    tabulate : solves it from many start states.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> problem = so.OCLFProblem(model="hopper", S=(1.0, 11.1), alpha=0.9, control_switch=True)
    >>> problem.alpha, problem.S_matrix.diagonal().tolist()
    (0.9, [1.0, 11.1])
    >>> sol = so.OCLF([5.0, 1.3], problem).solve({"xdot": 4.2, "y": 1.48})
    >>> sol.status, sol.controls["Pb"]
    (<Status.SOLVED: 'solved'>, 0.0)
    """

    model: str
    S: tuple | None = None
    alpha: float = 0.9
    cost: str | None = None
    parameters: tuple = ()
    controls: tuple = ()
    path_max: tuple = ()
    control_switch: bool = False
    transcription: SingleShooting | MultipleShooting = SingleShooting()
    options: tuple = ()
    ipopt: tuple = ()

    def __post_init__(self):
        if not isinstance(self.model, str):      # a loaded model: keep its picklable reference
            object.__setattr__(self, "model", generated_model(self.model).reference)
        if not self.model:
            raise InputError("model: pass a built-in model name, a model from stepmap.load_model(...) or a step map")
        for name in ("options", "controls", "path_max"):
            v = getattr(self, name)
            object.__setattr__(self, name, _pairs(v) if isinstance(v, Mapping) else tuple(v or ()))
        object.__setattr__(self, "options", tuple((str(k), str(v)) for k, v in self.options))
        object.__setattr__(self, "ipopt", _ipopt_pairs(self.ipopt))
        check_ipopt_options(self.ipopt)              # a misspelt option is refused here, not by the first solve
        object.__setattr__(self, "alpha", check_alpha(self.alpha))
        object.__setattr__(self, "transcription", transcription_of(self.transcription))
        m = self.load()
        object.__setattr__(self, "parameters", self._parameter_pairs(m))
        object.__setattr__(self, "cost", m.defaults.require("cost", self.cost, m.name))
        if self.cost not in m.output_names:
            raise InputError(f"cost: unknown output {self.cost!r}; outputs: {m.output_names}")
        S = np.asarray(m.defaults.require("S", self.S, m.name), dtype=float)
        object.__setattr__(self, "S", tuple(S.tolist()) if S.ndim == 1 else tuple(map(tuple, S.tolist())))
        try:
            QuadraticLyapunov(np.zeros(m.nx), self.S_matrix)
        except ValueError as exc:
            raise InputError(f"S: {exc}") from None
        if self.control_switch and m.control_switch is None:
            raise InputError(f"control_switch: model {m.name!r} declares no control switch "
                             "(declare one with ModelBuilder.control_switch, or pass control_switch=False)")
        bounds = self.bounds(m)
        bounds.vectors(m)
        if isinstance(self.transcription, SingleShooting):
            missing = sorted(set(bounds.path_max) - set(m.defaults.path_bounds))
            if missing:
                raise InputError(f"path_max: {missing} is only available with transcription=MultipleShooting()")

    def _parameter_pairs(self, m: GeneratedModel) -> tuple:
        """:attr:`parameters` as sorted (name, value) pairs, checked against the model."""
        given = self.parameters
        if given is None or (not isinstance(given, Mapping) and len(given) == 0):
            return ()
        if isinstance(given, Mapping) or all(isinstance(g, (tuple, list)) and len(g) == 2 and isinstance(g[0], str)
                                             for g in given):
            values = dict(given)
        else:
            values = dict(zip(m.parameter_names, m.as_vector("parameters", given, m.np)))
        m.parameter_vector(values)                   # names, finiteness and bounds checked
        return _pairs(values)

    @property
    def S_matrix(self) -> np.ndarray:
        """S as a matrix (a diagonal given as its entries)."""
        S = np.asarray(self.S, dtype=float)
        return np.diag(S) if S.ndim == 1 else S

    def load(self) -> GeneratedModel:
        """The generated model."""
        return generated_model(self.model, **dict(self.options))

    def parameter_vector(self, model: GeneratedModel | None = None) -> np.ndarray:
        """The model parameters: defaults overridden by :attr:`parameters`."""
        return (model or self.load()).parameter_vector(dict(self.parameters))

    def bounds(self, model: GeneratedModel | None = None) -> OCLFBounds:
        """The control ranges and path bounds: the model's defaults overridden by name."""
        m = model or self.load()
        return OCLFBounds.default(m, controls={k: tuple(v) for k, v in self.controls},
                                  path_max=dict(self.path_max))

    def validate(self, fixed_points=()) -> GeneratedModel:
        """Check the fixed points (inside the model's section domain) without building a solver;
        ValueError naming the argument.  Returns the model."""
        m = self.load()
        for i, fp in enumerate(fixed_points):
            m.section_point(fp, f"fixed_points[{i}]")
        return m

    def as_json(self) -> dict:
        d = asdict(self)
        d["S"] = self.S_matrix.tolist()
        d["transcription"] = self.transcription.as_json()
        return d


@dataclass(frozen=True)
class OCLFSolution(Result):
    """One OCLF solve (a :class:`~stepmap.result.Result`; ``seconds``: the solve's wall time).
    ``status``: :attr:`~stepmap.status.Status.SOLVED` (the exact step map confirms the condition
    and every bound), ``INFEASIBLE`` (IPOPT's local infeasibility, or no control tried gives a step
    at all: ``message`` names the failure every one ends in) or ``FAILED`` (``message`` says why);
    ``solver_status``: IPOPT's return status (of the best attempt; ``"fixed_point_controls"`` at x*
    where the fixed-point equalities leave u* the only solution,
    :attr:`~stepmap.optim.control.oclf.solve.OCLF.only_u_star`); ``failure``: the exact step's
    :class:`~stepmap.failures.Failure` at ``controls`` (where there are none, the failure most
    controls tried end in).  ``next_state``, ``V_next``, ``cost`` (the value of the output
    minimised, named ``cost_name``: the model's declared cost unless another was given) and
    ``outputs`` are the exact step map's at ``controls`` (NaN when that step fails or there are
    none)."""

    solver_status: str
    state: dict[str, float]
    controls: dict[str, float]
    next_state: dict[str, float]
    V: float
    V_next: float
    cost: float
    cost_name: str
    outputs: dict[str, float]
    failure: Failure
    iterations: int
    attempts: int

    @property
    def control_vector(self) -> np.ndarray:
        return np.array(list(self.controls.values()))

    @property
    def state_vector(self) -> np.ndarray:
        return np.array(list(self.state.values()))


__all__ = ["OCLFBounds", "OCLFProblem", "OCLFSolution"]
