"""What the planners know of a model: its declared planning interface resolved into vectors.

:class:`PlanningProblem` is built from a model's :class:`~stepmap.optim.planning.interface.PlanningInterface`
(``ModelBuilder.planning``) and is shared by the planning models of the step (the exact map or a
fitted surrogate), the NLP of eq 7.3, the planners and the closed-loop runs:

* the planning state z (every section state) and the planned controls u (the declared ones, in
  the model's order; the other controls held at their declared defaults);
* the step outputs a planning model gives after z_next, in this order: the cost, the progress,
  the constrained outputs (by name), and the foothold unless the model knows it at the section
  (:attr:`PlanningProblem.foothold_known`: a closed form of (z, u) that codegen found, e.g. the
  hopper's ballistic flight) or it is one of those already (a walker's foothold is its step
  length, its progress too);
* the parameter vectors of executed steps (the declared ``parameters``) and of the planner's own
  model of the step (with the declared ``smoothing``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from ...errors import InputError
from ..core.compile import native
from ..core.model import GeneratedModel, generated_model
from ..core.step_map import StepMap, StepResult, step_map
from .interface import PlanningInterface


@dataclass(frozen=True)
class StepPrediction:
    """One step as a planning model predicts it: the next section state, the declared cost and
    progress, the constrained outputs (in :attr:`PlanningProblem.constraint_names` order), the
    foothold relative to the body at the section (None when the model knows it at the section:
    :meth:`PlanningProblem.foothold`) and the margin (>= 0 where the model trusts the step)."""

    z_next: np.ndarray
    cost: float
    progress: float
    constraints: np.ndarray
    foothold: float | None
    margin: float

    @property
    def ok(self) -> bool:
        """Whether the step has finite predictions (a failed exact step is NaN)."""
        return bool(np.all(np.isfinite(self.z_next)) and np.isfinite(self.progress))


@dataclass(frozen=True)
class PlanningProblem:
    """A model's planning interface as vectors (module docstring); built by :meth:`of`.

    Parameters
    ----------
    interface : PlanningInterface
        The declaration as read from META.
    model : GeneratedModel
        The model.
    state_names, control_names : tuple of str
        The planning state (every section state) and the planned controls, in the model's order.
    planned : tuple of int
        The planned controls' indices in the model's control vector.
    held : ndarray
        The model's control vector with the declared defaults (a plan overwrites the planned
        entries).
    outputs : tuple of str
        The step outputs a planning model gives after z_next: cost, progress, the constrained
        outputs, and the foothold unless it is known at the section or one of those.
    foothold_known : bool
        Whether the foothold is a closed form of (z, u) known at the section (codegen's
        ``section_outputs``).
    parameters, plan_parameters : ndarray
        The parameter vectors of executed steps (the declared ``parameters``) and of the
        planner's model of the step (with the declared ``smoothing``).

    See Also
    --------
    stepmap.symbolic.ModelBuilder.planning : the declaration this resolves.
    exact_model, surrogate_model : the planning models built on a problem.

    Examples
    --------
    >>> from stepmap.optim import PlanningProblem
    >>> problem = PlanningProblem.of("kuo_walker")
    >>> problem.control_names, problem.outputs, problem.foothold_known
    (('phi_minus', 'P'), ('actuator_work', 'step_length'), False)
    """

    interface: PlanningInterface
    model: GeneratedModel = field(repr=False, compare=False)
    state_names: tuple[str, ...]
    control_names: tuple[str, ...]
    planned: tuple[int, ...]
    held: np.ndarray = field(repr=False, compare=False)
    outputs: tuple[str, ...]
    foothold_known: bool
    parameters: np.ndarray = field(repr=False, compare=False)
    plan_parameters: np.ndarray = field(repr=False, compare=False)

    @classmethod
    def of(cls, model) -> "PlanningProblem":
        """The planning problem of ``model`` (a name, a generated model, a step map, a planning
        model: anything with the model as ``.model`` or ``.problem``).

        Raises
        ------
        InputError
            The model declares no planning interface.
        """
        if isinstance(model, PlanningProblem):
            return model
        if hasattr(model, "problem"):
            return model.problem
        gm = generated_model(getattr(model, "model", model))
        return _problems(gm)

    # -- sizes and names -----------------------------------------------------------------
    @property
    def name(self) -> str:
        return self.model.name

    @property
    def nz(self) -> int:
        return len(self.state_names)

    @property
    def nu(self) -> int:
        return len(self.control_names)

    @property
    def constraint_names(self) -> tuple[str, ...]:
        return tuple(self.interface.constraints)

    @property
    def placement(self) -> int:
        """The index of the placement control in u."""
        return self.control_names.index(self.interface.placement)

    @property
    def foothold_row(self) -> int | None:
        """The foothold's index in :attr:`outputs`, None when it is known at the section."""
        return None if self.foothold_known else self.outputs.index(self.interface.foothold)

    @property
    def constraint_rows(self) -> slice:
        """The constrained outputs' rows of :attr:`outputs`."""
        return slice(2, 2 + len(self.constraint_names))

    @property
    def time_unit(self) -> float:
        return self.interface.time_unit

    @cached_property
    def start(self) -> np.ndarray:
        """The section state a run starts from by default (declared)."""
        return self.model.state_vector(self.interface.start)

    @cached_property
    def step_map(self) -> StepMap:
        """The model's exact step map (its steps executed with :attr:`parameters`)."""
        return step_map(self.model)

    # -- controls ------------------------------------------------------------------------
    def full_controls(self, u) -> np.ndarray:
        """The model's control vector with the planned controls ``u`` and the held ones."""
        out = self.held.copy()
        out[list(self.planned)] = np.asarray(u, dtype=float).ravel()
        return out

    def full_controls_symbolic(self, u):
        """:meth:`full_controls` of a CasADi vector (``u`` itself when every control is planned)."""
        if len(self.planned) == self.model.nu:
            return u
        parts, k = [], 0
        for i in range(self.model.nu):
            if i in self.planned:
                parts.append(u[k])
                k += 1
            else:
                parts.append(float(self.held[i]))
        return ca.vertcat(*parts)

    # -- the foothold known at the section ----------------------------------------------
    @cached_property
    def foothold_function(self) -> ca.Function | None:
        """(z, u) -> the foothold relative to the body at the section, as SX (None unless
        :attr:`foothold_known`), at the planner's parameters."""
        if not self.foothold_known:
            return None
        early = self.model.functions["section_outputs"]
        z, u = ca.SX.sym("z", self.nz), ca.SX.sym("u", self.nu)
        y = early(z, self.full_controls_symbolic(u), ca.DM(self.plan_parameters))
        row = self.model.meta.section_outputs.index(self.interface.foothold)
        return ca.Function("section_foothold", [z, u], [y[row]], ["z", "u"], ["x_foot"])

    @cached_property
    def _foothold_native(self):
        f = self.foothold_function
        fns = native([f], tag=f"planning_foothold_{self.model.module}")
        return None if fns is None else fns[f.name()]

    def foothold(self, z, u) -> float:
        """The foothold of a step from ``z`` with planned controls ``u``, relative to the body at
        the section, from the closed form known there (:attr:`foothold_known`)."""
        f = self._foothold_native
        if f is not None:
            return float(f(np.asarray(z, float), np.asarray(u, float))[0][0])
        return float(self.foothold_function(np.asarray(z, float), np.asarray(u, float)))

    #: how many footholds :meth:`footholds` evaluates in one call of compiled C
    BATCH = 255

    @cached_property
    def _footholds_native(self):
        f = self.foothold_function.map(self.BATCH)
        fns = native([f], tag=f"planning_footholds_{self.model.module}")
        return (lambda Z, U: fns[f.name()](Z, U)[0]) if fns is not None else \
            (lambda Z, U: np.asarray(f(Z, U), dtype=float).ravel())

    def footholds(self, z, U: np.ndarray) -> np.ndarray:
        """:meth:`foothold` of the steps from ``z`` with the controls in the rows of ``U`` (at
        most :attr:`BATCH`), in one call."""
        U = np.atleast_2d(np.asarray(U, dtype=float))
        n = len(U)
        if n > self.BATCH:
            raise InputError(f"footholds: at most {self.BATCH} rows at once, got {n}")
        Up = np.vstack([U, np.repeat(U[-1:], self.BATCH - n, axis=0)]).T
        Z = np.repeat(np.asarray(z, dtype=float).reshape(-1, 1), self.BATCH, axis=1)
        return np.asarray(self._footholds_native(Z, Up), dtype=float)[:n]

    # -- executed steps ------------------------------------------------------------------
    def execute(self, F: StepMap, z, u) -> StepResult:
        """The exact step from ``z`` with planned controls ``u`` (the held ones added), with the
        parameters of executed steps."""
        return F(np.asarray(z, float), self.full_controls(u), self.parameters)

    def executed_foothold(self, z, u, result: StepResult) -> float:
        """Where the executed step ``result`` put its foot, relative to the body at the section:
        the closed form when the model knows it there (also for a step that failed after
        touching down), else the step's own output (NaN when it failed)."""
        if self.foothold_known:
            y = np.asarray(self.model.functions["section_outputs"](np.asarray(z, float), self.full_controls(u),
                                                                   self.parameters), float).ravel()
            return float(y[self.model.meta.section_outputs.index(self.interface.foothold)])
        return float(result.outputs[self.interface.foothold]) if result.ok else float("nan")

    def prediction(self, z_next, y, margin) -> StepPrediction:
        """A :class:`StepPrediction` from a planning model's (z_next, y, margin)."""
        y = np.asarray(y, dtype=float).ravel()
        row = self.foothold_row
        return StepPrediction(np.asarray(z_next, dtype=float).ravel(), float(y[0]), float(y[1]),
                              y[self.constraint_rows], None if row is None else float(y[row]), float(np.ravel(margin)[0]))


def _problems(gm: GeneratedModel) -> PlanningProblem:
    """The problem of a generated model, kept on it as a cached property would be (its native
    foothold is then compiled once per model)."""
    if "_planning_problem" in gm.__dict__:
        return gm.__dict__["_planning_problem"]
    i = PlanningInterface.of(gm)
    early = gm.meta.section_outputs
    known = i.foothold in early and "section_outputs" in gm.functions
    outputs = [i.cost, i.progress, *i.constraints]
    if not known and i.foothold not in outputs:
        outputs.append(i.foothold)
    bad = [n for n in outputs if n not in gm.output_names]
    if bad:
        raise InputError(f"model {gm.name!r}: its planning interface names outputs {bad} it does not have")
    held = gm.control_vector()
    p = gm.parameter_vector(i.parameters)
    problem = PlanningProblem(
        interface=i, model=gm, state_names=gm.state_names, control_names=tuple(i.controls),
        planned=tuple(gm.control_names.index(n) for n in i.controls), held=held, outputs=tuple(outputs),
        foothold_known=known, parameters=p, plan_parameters=gm.parameter_vector({**i.parameters, **i.smoothing}))
    gm.__dict__["_planning_problem"] = problem
    return problem


__all__ = ["PlanningProblem", "StepPrediction"]
