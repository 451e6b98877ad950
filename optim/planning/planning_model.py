"""The one-step models a stepping-stone planner optimises through (thesis 7.3.4: F or its
approximation), for any model that declares a planning interface
(:class:`~stepmap.optim.planning.problem.PlanningProblem`).

A :class:`PlanningModel` is a CasADi function (z[nz], u[nu]) -> (z_next[nz], y, margin) of the
section state z and the planned controls u, with y the problem's step outputs in its order
(:attr:`~stepmap.optim.planning.problem.PlanningProblem.outputs`: the declared cost, the
progress, the constrained outputs, the foothold unless known at the section); margin >= 0 where
the model trusts the step (a :class:`~stepmap.optim.learning.feasibility.SuccessClassifier`'s
log-odds above its threshold; without one margin is 1):

* :func:`surrogate_model`: a fitted polynomial surrogate (eq 7.2) as SX expressions (exact
  Hessians), optionally with a success classifier;
* :func:`exact_model`: the model's exact step map (for the hopper eqs 7.4-7.5): its values and
  forward-mode AD Jacobian through the located events as the step map's compiled C
  (:class:`CompiledStep`, all the steps of a plan in one call: :class:`CompiledSteps`), the
  second derivatives of a weighted sum of its outputs by forward differences of its compiled
  adjoint, from which the planner's NLP assembles the Hessian of its Lagrangian (or,
  ``compiled=False``, the MX graph of the event-located RK8 fold, differentiated twice by CasADi
  in its virtual machine: 5-10x slower), at the declared ``smoothing`` (the hopper's work
  integrals use the smoothed ``|a| = sqrt(a^2 + eps^2)``, eps = 1e-3, so that they are
  differentiable at touchdown and take-off, where the spring force is zero).  A failed step
  returns NaN, which IPOPT treats as an evaluation error (it shortens the step).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable, Mapping

import casadi as ca
import numpy as np

from ..learning.feasibility import SuccessClassifier
from ..core.compile import native
from ..core.step_map import SMALL_CHUNK, StepMap, step_map, thread_pool
from ..learning.surrogate import StepSurrogate
from ...errors import InputError
from .problem import PlanningProblem, StepPrediction


@dataclass(frozen=True)
class PlanningModel:
    """``step(z, u) -> (z_next, y, margin)`` (module docstring) for ``problem``; ``symbolic``
    is the CasADi type to build NLPs in (SX inlines a surrogate); ``exact_hessian`` says whether
    second derivatives exist; ``output_hessians``: (V, C) -> (n, nv, nv), the second derivatives
    d2(c'Y)/dv2 of the step's outputs Y = (z_next, y) weighted by c at n steps, v = (z, u) =
    V[:, i] and c = C[:, i] (a keyword ``reuse``: the radius within which lagged ones may be
    reused, :meth:`CompiledStep.output_hessians`), from which the NLP assembles the Hessian of
    its Lagrangian (:meth:`~stepmap.optim.planning.nlp.PlanNLP.hessian`) instead of
    differentiating ``step`` twice (None: by AD); ``margin``: the margin as an SX function of
    (z, u) for that assembly."""

    name: str
    problem: PlanningProblem
    step: ca.Function
    symbolic: type
    exact_hessian: bool
    has_margin: bool = False
    output_hessians: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
    margin: ca.Function | None = None
    #: the Python objects ``step`` calls back into (a CasADi callback dies with its last Python
    #: reference, and ``step`` does not hold one), kept alive as long as the model
    callbacks: tuple = field(default=(), repr=False, compare=False)

    #: N -> a CasADi function of the N steps' inputs (nv, N) -> outputs (nz + ny, N) = (z_next,
    #: y) per column, for an NLP to take every step in one call (the exact map's: their
    #: Jacobians in parallel threads); None: ``step`` per step
    batch: Callable[[int], ca.Function] | None = field(default=None, repr=False, compare=False)

    @property
    def n_outputs(self) -> int:
        """Rows of a step's outputs (z_next, y)."""
        return self.problem.nz + len(self.problem.outputs)

    def steps(self, zs, us) -> list[tuple]:
        """The outputs (z_next, y, margin) of the steps from section states ``zs[i]`` with
        controls ``us[i]`` (CasADi expressions): ``step`` per step, or one call of ``batch``
        (the margin from ``margin`` per step)."""
        if self.batch is None:
            return [self.step(z, u) for z, u in zip(zs, us)]
        nz = self.problem.nz
        Y = self.batch(len(zs))(ca.horzcat(*[ca.vertcat(z, u) for z, u in zip(zs, us)]))
        return [(Y[:nz, i], Y[nz:, i], self.margin(z, u) if self.has_margin else 1)
                for i, (z, u) in enumerate(zip(zs, us))]

    def __call__(self, z, u) -> StepPrediction:
        """One step from numbers (the planners' starts and plans): through :attr:`native` when
        the step compiles, else through CasADi."""
        native = self.native
        z, u = np.asarray(z, float), np.asarray(u, float)
        out = native(z, u) if native is not None else self.step(z, u)
        return self.problem.prediction(*(np.asarray(v, dtype=float) for v in out))

    @cached_property
    def native(self):
        """``step`` as compiled C called through ctypes (:func:`~stepmap.optim.core.compile.native`),
        for a step of SX expressions (a surrogate's); None otherwise or without a compiler.
        A CasADi call from Python converts its arguments and results (about 0.1 ms for the
        surrogate's step, 29 of them in a real-time plan that tries seven starts: 3 of its 30 ms);
        through ctypes it takes a few microseconds."""
        if self.symbolic is not ca.SX:
            return None
        fns = native([self.step], tag=f"planning_{self.name}")
        return None if fns is None else fns[self.step.name()]


def _step_function(name: str, z, u, z_next, y, margin) -> ca.Function:
    return ca.Function(name, [z, u], [z_next, y, margin], ["z", "u"], ["z_next", "outputs", "margin"])


def surrogate_model(surrogate: StepSurrogate, classifier: SuccessClassifier | None = None,
                    name: str = "surrogate", model=None) -> PlanningModel:
    """The planning model of 7.4.2: a model's step by its polynomial surrogates.

    Parameters
    ----------
    surrogate : StepSurrogate
        Fitted step polynomials of the model's next section state, with the problem's step
        outputs (the declared cost, progress, constrained outputs and, unless known at the
        section, the foothold) among its auxiliary outputs.
    classifier : SuccessClassifier, optional
        Adds the margin constraint s(x, u) >= threshold (the step is predicted to succeed).
    name : str
        The model's name in plans and reports.
    model : optional
        The model the surrogate was fitted to (anything
        :meth:`~stepmap.optim.planning.problem.PlanningProblem.of` takes; default the one its
        metadata names).

    Returns
    -------
    PlanningModel
        The step as one CasADi function z, u -> z_next, y, margin.

    Raises
    ------
    InputError
        A surrogate without one of the problem's step outputs, or of another model's size.

    See Also
    --------
    exact_model : the exact map for the same planners.
    fit_planning_surrogate : the fit.

    Examples
    --------
    >>> from stepmap.optim import dataset_grid, fit_planning_surrogate, step_dataset, surrogate_model
    >>> grid = dataset_grid("hopper_nondim", {"xdot": (0.5, 2), "y": (1.01, 1.5), "theta": (0.035, 0.7854),
    ...                                       "Pb": (0, 7), "Pt": (0, 7)}, 4)
    >>> data = step_dataset("hopper_nondim", grid.points())                # doctest: +SKIP
    >>> planning = surrogate_model(fit_planning_surrogate(data).surrogate)   # doctest: +SKIP
    """
    model = model if model is not None else surrogate.metadata.get("model")
    if model is None:
        raise InputError("surrogate_model: the surrogate's metadata names no model; pass model=...")
    problem = PlanningProblem.of(model)
    aux = surrogate.aux_names
    missing = [n for n in problem.outputs if n not in aux]
    if missing:
        raise InputError(f"surrogate_model: the surrogate has no {missing} polynomials, which the planning "
                         f"interface of {problem.name!r} needs (has {list(aux)})")
    z, u = ca.SX.sym("z", problem.nz), ca.SX.sym("u", problem.nu)
    zn, a = surrogate.function(z, problem.full_controls_symbolic(u))
    if zn.numel() != problem.nz:
        raise InputError(f"surrogate_model: the surrogate predicts {zn.numel()} states, model {problem.name!r} "
                         f"has {problem.nz}")
    y = ca.vertcat(*[a[aux.index(n)] for n in problem.outputs])
    f = _step_function("surrogate_step", z, u, zn, y, _margin(classifier, z, u, ca.SX, problem))
    return PlanningModel(name, problem, f, ca.SX, True, classifier is not None)


def exact_model(model, classifier: SuccessClassifier | None = None, name: str = "exact", compiled: bool = True,
                smoothing: Mapping[str, float] | None = None, derivatives: str = "ad") -> PlanningModel:
    """A model's exact step map as a planning model (module docstring): compiled values, AD
    Jacobians and adjoints through the located events, second derivatives from the adjoints.

    Parameters
    ----------
    model
        The model (a name, a generated model or its :class:`StepMap`) with a declared planning
        interface.
    classifier : SuccessClassifier, optional
        The same margin constraint as a surrogate's (the same feasible set).
    name : str
        The model's name in plans and reports.
    compiled : bool
        Evaluate the step and its Jacobian as the step map's compiled C (:class:`CompiledStep`)
        and give the NLPs the Hessian of their Lagrangian assembled from forward differences of
        its compiled adjoint (``output_hessians``), when the step map is compiled; otherwise (or
        False) the step is its MX graph, differentiated twice by CasADi in its virtual machine.
    smoothing : mapping, optional
        Parameter values of the planner's model of the step instead of the declared smoothing
        (e.g. ``{"eps": 1e-2}`` for the hopper's ``|a|``).
    derivatives : {"ad", "differences"}
        With ``compiled``: the Jacobian by the step map's compiled forward-mode AD and the second
        derivatives from its adjoint ("ad"), or both from one stencil of the compiled step's
        values (:meth:`CompiledStep.differences`, "differences"), which is cheaper where AD
        through the located events costs many value evaluations (a walker's swing phase, whose
        integration kernels are not inlined: its Jacobian took 24 and its adjoint 14 values'
        time, the stencil's 31 values in two batched calls 13).

    Returns
    -------
    PlanningModel
        The step as one CasADi function z, u -> z_next, y, margin.

    See Also
    --------
    surrogate_model : a fitted polynomial instead.
    Planner : plans on either.

    Examples
    --------
    >>> from stepmap.optim import exact_model
    >>> planning = exact_model("hopper_nondim")
    >>> planning([1.0, 1.1], [0.3, 1.0, 1.0]).progress > 0
    True
    """
    F = model if isinstance(model, StepMap) else step_map(model)
    problem = PlanningProblem.of(F.model)
    p = problem.plan_parameters if smoothing is None else F.model.parameter_vector(
        {**problem.interface.parameters, **problem.interface.smoothing, **smoothing})
    z, u = ca.MX.sym("z", problem.nz), ca.MX.sym("u", problem.nu)
    if derivatives not in ("ad", "differences"):
        raise InputError(f"exact_model: derivatives must be 'ad' or 'differences', got {derivatives!r}")
    compiled = CompiledStep(F, problem, p, derivatives=derivatives) if compiled and CompiledStep.available(F) else None
    if compiled is not None:
        Y = compiled(ca.vertcat(z, u))
        xn, y = Y[:problem.nz], Y[problem.nz:]
    else:
        xn, _, out = F.function(z, problem.full_controls_symbolic(u), ca.DM(p))[:3]
        y = ca.vertcat(*[out[F.model.output_names.index(n)] for n in problem.outputs])
    f = _step_function("exact_step", z, u, xn, y, _margin(classifier, z, u, ca.MX, problem))
    zs, us = ca.SX.sym("z", problem.nz), ca.SX.sym("u", problem.nu)
    margin = ca.Function("margin", [zs, us], [_margin(classifier, zs, us, ca.SX, problem)])
    return PlanningModel(name, problem, f, ca.MX, True, classifier is not None,
                         compiled.output_hessians if compiled is not None else None, margin,
                         (compiled,) if compiled is not None else (), compiled.batch if compiled is not None else None)


class _DenseCallback(ca.Callback):
    """A CasADi callback of dense inputs of shapes ``shapes_in`` and one dense output of shape
    ``shape_out`` (set before ``construct``)."""

    shapes_in: tuple[tuple[int, int], ...] = ()
    shape_out: tuple[int, int] = (0, 0)

    def get_n_in(self):
        return len(self.shapes_in)

    def get_n_out(self):
        return 1

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(*self.shapes_in[i])

    def get_sparsity_out(self, i):
        return ca.Sparsity.dense(*self.shape_out)

    def jacobian_callback(self, name: str, opts: dict) -> ca.Callback | None:
        """The callback that evaluates this one's Jacobian (None: CasADi's own)."""
        return None

    def has_jacobian(self):
        return type(self).jacobian_callback is not _DenseCallback.jacobian_callback

    def get_jacobian(self, name, inames, onames, opts):
        self._jacobian = self.jacobian_callback(name, opts)     # kept: CasADi does not own callbacks
        return self._jacobian


class CompiledStep(_DenseCallback):
    """The exact step Y(v) = (z_next, y), v = (z, u), of a planning problem (y its step outputs)
    as a CasADi function whose values are the step map's compiled C and whose Jacobian is its
    compiled forward-mode AD through the located events
    (:attr:`~stepmap.optim.core.step_map.StepMap.jacobian_function`); :meth:`output_hessians`
    gives the second derivatives of a weighted sum of the outputs by forward differences of the
    compiled adjoint.  The held controls (those a plan does not choose) enter at their declared
    values.  A failed step is NaN (solvers treat it as an evaluation error).  With ``derivatives``
    = "differences" the Jacobian and the second derivatives come from one stencil of the compiled
    values instead (:meth:`differences`)."""

    MEMO = 1024        #: weighted second derivatives kept for reuse: a converged plan's IPOPT run over
    #: five step counts differentiates several hundred steps, and the next plan reuses those it kept

    #: relative steps of :meth:`differences`: central first differences (truncation ~h^2, the
    #: located events' round-off ~1e-12 / h) and second differences (~h: 2-5e-4 relative on a walker)
    FIRST_STEP, SECOND_STEP = 1e-6, 3e-5

    def __init__(self, F: StepMap, problem: PlanningProblem, parameters: np.ndarray, reuse: float = 1e-3,
                 derivatives: str = "ad"):
        ca.Callback.__init__(self)
        self.F, self.problem, self.p, self.reuse = F, problem, np.asarray(parameters, dtype=float), reuse
        self.derivatives = derivatives
        self._differenced: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}   # the last stencils, by v
        self.nz, self.nv = problem.nz, problem.nz + problem.nu
        self.ny = problem.nz + len(problem.outputs)
        self.shapes_in, self.shape_out = ((self.nv, 1),), (self.ny, 1)
        self._points = np.full((self.MEMO, self.nv + self.ny), np.inf)  # the steps and weights differentiated lately
        self._hessians = np.empty((self.MEMO, self.nv, self.nv))        # (a ring) and their weighted second derivatives
        self._next = 0
        self.rows = [F.model.output_names.index(n) for n in problem.outputs]
        self.planned = list(problem.planned)
        self._jacobian = None
        self._batches: dict[int, CompiledSteps] = {}
        self._recent: dict[bytes, np.ndarray] = {}       # the last Jacobians, by the bytes of v
        self._lock = threading.Lock()
        self.construct("compiled_exact_step", {})

    @staticmethod
    def available(F: StepMap) -> bool:
        """Whether the step, its Jacobian and its adjoint run as compiled C (else the MX graph is
        faster); waits for them when they are being compiled in the background."""
        F.jacobian_function, F.adjoint_function, F.adjoint_batch
        return F.wait_for_compilation()

    def _split(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(z, the model's control vector) of a step input v = (z, u)."""
        return v[:self.nz], self.problem.full_controls(v[self.nz:])

    def values(self, v: np.ndarray) -> np.ndarray:
        xn, fail, y = self.F._fast["single"](*self._split(v), self.p)[:3]
        return np.concatenate([xn, y[self.rows]])

    def values_at(self, V: np.ndarray) -> np.ndarray:
        """Y at the columns of V (nv, n), in batched calls of the compiled step
        (:data:`~stepmap.optim.core.step_map.SMALL_CHUNK` points each); NaN columns where a step fails."""
        nz, size = self.nz, SMALL_CHUNK
        n = V.shape[1]
        m = self.F.model
        out = np.empty((self.ny, n))
        P = np.repeat(self.p[:, None], size, axis=1)
        for start in range(0, n, size):
            part = V[:, start:start + size]
            k = part.shape[1]
            part = np.hstack([part, np.repeat(part[:, -1:], size - k, axis=1)])
            U = np.repeat(self.problem.held[:, None], size, axis=1)
            U[self.planned] = part[nz:]
            xn, fail, y = self.F._fast[size](part[:nz], U, P)[:3]
            xn, y = xn.reshape(size, m.nx).T, y.reshape(size, -1).T
            Y = np.vstack([xn, y[self.rows]])
            Y[:, np.ravel(fail) != 0] = np.nan
            out[:, start:start + k] = Y[:, :k]
        return out

    def differences(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(dY/dv (ny, nv), d2Y/dv2 (ny, nv, nv)) at v from one stencil of the compiled values
        (:meth:`values_at`): central first differences with relative step :attr:`FIRST_STEP`,
        second differences with :attr:`SECOND_STEP` (the diagonal central, the mixed terms
        forward: f(v + h_i + h_j) - f(v + h_i) - f(v + h_j) + f(v)), 1 + 4 nv + nv (nv - 1) / 2
        points; NaN where a point's step fails.  The last few are kept (by the bytes of v)."""
        v = np.asarray(v, dtype=float).ravel()
        key = v.tobytes()
        with self._lock:
            got = self._differenced.get(key)
        if got is not None:
            return got
        nv, scale = self.nv, np.maximum(1.0, np.abs(v))
        h1, h2 = self.FIRST_STEP * scale, self.SECOND_STEP * scale
        pairs = [(i, j) for i in range(nv) for j in range(i + 1, nv)]
        E1, E2 = np.diag(h1), np.diag(h2)
        mixed = np.column_stack([v + E2[i] + E2[j] for i, j in pairs]) if pairs else np.empty((nv, 0))
        V = np.hstack([v[:, None], v[:, None] + E1, v[:, None] - E1, v[:, None] + E2, v[:, None] - E2, mixed])
        Y = self.values_at(V)
        y0, plus1, minus1 = Y[:, 0], Y[:, 1:1 + nv], Y[:, 1 + nv:1 + 2 * nv]
        plus2, minus2, both = Y[:, 1 + 2 * nv:1 + 3 * nv], Y[:, 1 + 3 * nv:1 + 4 * nv], Y[:, 1 + 4 * nv:]
        J = (plus1 - minus1) / (2 * h1)
        H = np.empty((self.ny, nv, nv))
        for i in range(nv):
            H[:, i, i] = (plus2[:, i] - 2 * y0 + minus2[:, i]) / h2[i] ** 2
        for k, (i, j) in enumerate(pairs):
            H[:, i, j] = H[:, j, i] = (both[:, k] - plus2[:, i] - plus2[:, j] + y0) / (h2[i] * h2[j])
        if not np.all(np.isfinite(Y)):
            J, H = np.full_like(J, np.nan), np.full_like(H, np.nan)
        with self._lock:
            if len(self._differenced) >= 64:
                self._differenced.pop(next(iter(self._differenced)))
            self._differenced[key] = (J, H)
        return J, H

    def jacobian(self, v: np.ndarray) -> np.ndarray:
        """dY/dv (ny, nv); NaN where the step fails.  The last few are kept: a solver asks for
        the Jacobian of the same step for the constraints and again for the Hessian."""
        if self.derivatives == "differences":
            return self.differences(v)[0]
        key = np.asarray(v, dtype=float).tobytes()
        with self._lock:
            J = self._recent.get(key)
        if J is None:
            dxx, dxu, dyx, dyu, _, fail, _ = self.F.jacobian_function(*self._split(v), self.p)
            J = (np.full((self.ny, self.nv), np.nan) if float(np.ravel(fail)[0]) != 0
                 else np.vstack([np.hstack([dxx, dxu[:, self.planned]]), np.hstack([dyx, dyu[:, self.planned]])[self.rows]]))
            with self._lock:                             # threads differentiate several steps at once
                if len(self._recent) >= 64:
                    self._recent.pop(next(iter(self._recent)))
                self._recent[key] = J
        return J

    def output_hessian(self, v: np.ndarray, c: np.ndarray, step: float = 1e-6, reuse: float | None = None) -> np.ndarray:
        """d2(c'Y)/dv2 (nv, nv) of one step: :meth:`output_hessians` of one column."""
        return self.output_hessians(np.reshape(v, (self.nv, 1)), np.reshape(c, (self.ny, 1)), step, reuse)[0]

    def output_hessians(self, V: np.ndarray, C: np.ndarray, step: float = 1e-6, reuse: float | None = None) -> np.ndarray:
        """d2(c'Y)/dv2 (n, nv, nv) at the n steps v = V[:, i] with weights c = C[:, i], the
        second derivatives of the outputs Y weighted by c (ny,), by forward differences
        (relative step ``step``) of the compiled adjoint c' dY/dv, symmetrised
        (:meth:`_stencil`).  NaN where the step fails.

        The one of a step whose inputs and weights are within ``reuse`` (max-norm of the inputs
        and of the weights relative to max(1, |c|); None: the radius the step was made with) of
        one of the last :attr:`MEMO` computed is reused (a lagged Hessian): an SQP converges to
        the same KKT point, since its gradients and Jacobians stay exact, and near convergence, or
        on the steps a shifted plan keeps (same inputs, multipliers shifted with them), it then
        differentiates only the steps that moved.  The memo is searched for all n steps at once,
        first in the first input alone, and the steps not found are differentiated in parallel
        threads: searched step by step over all its columns, it held the GIL for 0.17 ms a step,
        a third of the stencil's compiled C, and the threads ran 1.2x as fast as one."""
        nv = self.nv
        V, C = np.asarray(V, dtype=float).reshape(nv, -1), np.asarray(C, dtype=float).reshape(self.ny, -1)
        n = V.shape[1]
        if self.derivatives == "differences":        # the stencil's second derivatives, weighted
            H = list(thread_pool().map(lambda v: self.differences(v)[1], V.T)) if n > 1 else [self.differences(V[:, 0])[1]]
            return np.stack([np.tensordot(C[:, i], H[i], axes=1) for i in range(n)])
        radius = self.reuse if reuse is None else reuse
        points = np.vstack([V, C]).T                                     # (n, nv + ny): v and c of each step
        scale = np.ones_like(points)
        scale[:, nv:] = 1 / np.maximum(1.0, np.max(np.abs(C), axis=0))[:, None]
        out, hit = np.empty((n, nv, nv)), np.zeros(n, dtype=bool)
        with self._lock:                                                 # unused rows (inf) never match
            # the rows near in the first input, then the max-norm over those alone
            steps, rows = np.nonzero(np.abs(self._points[:, 0] - points[:, :1]) <= radius)
            if len(rows):
                distance = np.max(np.abs(self._points[rows] - points[steps]) * scale[steps], axis=1)
                for i in np.unique(steps):
                    mine = steps == i
                    best = int(np.argmin(np.where(mine, distance, np.inf)))
                    if distance[best] <= radius:
                        out[i], hit[i] = self._hessians[rows[best]], True
        miss = np.flatnonzero(~hit)
        computed = (list(thread_pool().map(self._stencil, points[miss], [step] * len(miss))) if len(miss) > 1
                    else [self._stencil(points[i], step) for i in miss])
        with self._lock:
            for i, W in zip(miss, computed):
                out[i] = W
                self._points[self._next], self._hessians[self._next] = points[i], W
                self._next = (self._next + 1) % self.MEMO
        return out

    def _stencil(self, point: np.ndarray, step: float) -> np.ndarray:
        """d2(c'Y)/dv2 at point = (v, c) by forward differences of the compiled adjoint: its nv
        perturbed points in one call of compiled C
        (:attr:`~stepmap.optim.core.step_map.StepMap.adjoint_batch`, whose nx + nu columns the
        unperturbed point fills when controls are held), and at v itself J' c when
        :meth:`jacobian` took J there lately (else one more adjoint), where differencing the
        Jacobian took nv Jacobians of nv forward sweeps each."""
        nz, nv = self.nz, self.nv
        v, c = point[:nv], point[nv:]
        cx, cy = c[:nz], np.zeros(len(self.F.model.output_names))
        cy[self.rows] = c[nz:]
        h = step * np.maximum(1.0, np.abs(v))
        V = v[:, None] + np.diag(h)                      # the stencil's points, one per column
        m = self.F.model
        X, U = V[:nz], np.repeat(self.problem.held[:, None], nv, axis=1)
        U[self.planned] = V[nz:]
        pad = m.nx + m.nu - nv                           # adjoint_batch takes nx + nu points
        if pad:
            X, U = np.hstack([X, np.repeat(v[:nz, None], pad, 1)]), np.hstack([U, np.repeat(U[:, :1], pad, 1)])
        dx, du, fail = self.F.adjoint_batch(X, U, self.p, cx, cy)
        dx, du, fail = dx[:, :nv], du[self.planned, :nv], np.ravel(fail)[:nv]
        with self._lock:                                 # the Jacobian at v, if the constraints' took it lately
            J = self._recent.get(v.tobytes())
        if J is None:
            d0x, d0u, fail0 = self.F.adjoint_function(*self._split(v), self.p, cx, cy)
            g0 = (np.concatenate([np.ravel(d0x), np.ravel(d0u)[self.planned]]) if float(np.ravel(fail0)[0]) == 0
                  else np.full(nv, np.nan))
        else:
            g0 = J.T @ c
        W = (np.vstack([dx, du]) - g0[:, None]) / h
        if np.any(fail != 0):
            W[:] = np.nan
        return (W + W.T) / 2

    def batch(self, N: int) -> "CompiledSteps":
        """N of these steps as one CasADi function (kept: CasADi does not own callbacks)."""
        if N not in self._batches:
            self._batches[N] = CompiledSteps(self, N)
        return self._batches[N]

    def eval(self, arg):
        return [self.values(np.asarray(arg[0], dtype=float).ravel())]

    def jacobian_callback(self, name, opts):
        return _StepJacobian(name, self, opts)


class CompiledSteps(_DenseCallback):
    """N exact steps at once, (nv, N) inputs -> (ny, N) outputs, each column a
    :class:`CompiledStep`'s: an NLP then asks for all the steps' Jacobians in one call, and they
    are computed in parallel threads (the compiled C releases the GIL); the Jacobian is
    block-diagonal."""

    def __init__(self, step: CompiledStep, N: int):
        ca.Callback.__init__(self)
        self.step, self.N = step, N
        self.shapes_in, self.shape_out = ((step.nv, N),), (step.ny, N)
        self._jacobian = None
        self.last = _Last()
        self.construct(f"compiled_exact_steps_{N}", {})

    def eval(self, arg):
        V = np.asarray(arg[0], dtype=float).reshape(self.step.nv, self.N)
        return [self.last(V, lambda: np.column_stack([self.step.values(v) for v in V.T]))]

    def jacobian_callback(self, name, opts):
        return _StepsJacobian(name, self, opts)


class _StepsJacobian(_DenseCallback):
    """(V, Y) -> dY/dV of a :class:`CompiledSteps`: block-diagonal, the blocks in parallel."""

    def __init__(self, name: str, steps: CompiledSteps, opts: dict):
        ca.Callback.__init__(self)
        self.steps = steps
        nv, ny = steps.step.nv, steps.step.ny
        self.shapes_in = ((nv, steps.N), (ny, steps.N))
        self.shape_out = (ny * steps.N, nv * steps.N)
        self.sparsity = ca.diagcat(*[ca.DM.ones(ny, nv)] * steps.N).sparsity()
        self.last = _Last()
        self.construct(name, opts)

    def get_sparsity_out(self, i):
        return self.sparsity

    def eval(self, arg):
        V = np.asarray(arg[0], dtype=float).reshape(self.steps.step.nv, self.steps.N)
        return [self.last(V, lambda: ca.DM(self.sparsity, np.concatenate(
            [J.ravel(order="F") for J in thread_pool().map(self.steps.step.jacobian, V.T)])))]


class _Last:
    """The result of the last call, by the bytes of its input: an SQP asks for the steps'
    values at the point its line search accepted, and then for their Jacobian twice there (for
    the gradient of f and for the Jacobian of g)."""

    def __init__(self):
        self.key, self.value = None, None

    def __call__(self, V: np.ndarray, compute):
        key = V.tobytes()
        if key != self.key:
            self.key, self.value = key, compute()
        return self.value


class _StepJacobian(_DenseCallback):
    """(v, Y) -> dY/dv of a :class:`CompiledStep` (CasADi's Jacobian signature)."""

    def __init__(self, name: str, step: CompiledStep, opts: dict):
        ca.Callback.__init__(self)
        self.step = step
        self.shapes_in, self.shape_out = ((step.nv, 1), (step.ny, 1)), (step.ny, step.nv)
        self.construct(name, opts)

    def eval(self, arg):
        return [self.step.jacobian(np.asarray(arg[0], dtype=float).ravel())]


def _margin(classifier: SuccessClassifier | None, z, u, kind, problem: PlanningProblem):
    """The success classifier's log-odds less its threshold at (z, the model's controls), or 1."""
    if classifier is None:
        return kind(1.0)
    return classifier.logit.casadi(ca.vertcat(z, problem.full_controls_symbolic(u))) - classifier.threshold


__all__ = ["PlanningModel", "surrogate_model", "exact_model", "CompiledStep"]
