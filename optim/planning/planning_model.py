"""The one-step models a stepping-stone planner optimises through (thesis 7.3.4: F or its
approximation).

A :class:`PlanningModel` is a CasADi function (z[2], u[3]) -> (z_next[2], energy, step_length,
t_rise, margin); t_rise, the time from take-off to the apex, is the vertical take-off speed in
these units (g = 1), which the planner keeps positive (rule 3 of 7.4.1); margin >= 0 where the
model trusts the step (a :class:`~stepmap.optim.learning.feasibility.SuccessClassifier`'s log-odds above its
threshold; the exact map needs none: margin is 1):

* :func:`surrogate_model`: the polynomial surrogate (eq 7.2) as SX expressions (exact Hessians),
  optionally with a success classifier;
* :func:`exact_model`: the exact step map (eqs 7.4-7.5): its values and forward-mode AD Jacobian
  through the located events as the step map's compiled C (:class:`CompiledStep`, all the steps
  of a plan in one call: :class:`CompiledSteps`), the second derivatives of a weighted sum of its
  outputs by forward differences of its compiled adjoint, from which the planner's NLP assembles
  the Hessian of its Lagrangian (or, ``compiled=False``, the MX graph of the event-located RK8
  fold, differentiated twice by CasADi in its virtual machine: 5-10x slower); the work
  integrals use the smoothed |a| = sqrt(a^2 + eps^2) (eps = 1e-3 by default) so that they are
  differentiable at touchdown and take-off, where the spring force is zero.  A failed step
  returns NaN, which IPOPT treats as an evaluation error (it shortens the step).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from functools import cached_property
from typing import Callable

import casadi as ca
import numpy as np

from ..learning.feasibility import SuccessClassifier
from ..core.compile import native
from ..core.step_map import StepMap, step_map, thread_pool
from ..learning.surrogate import StepSurrogate
from ...errors import InputError


@dataclass(frozen=True)
class PlanningModel:
    """``step(z, u) -> (z_next, energy, step_length, t_rise, margin)``; ``symbolic`` is the CasADi type to build
    NLPs in (SX inlines the surrogate); ``exact_hessian`` says whether second derivatives exist;
    ``output_hessians``: (V, C) -> (n, 5, 5), the second derivatives d2(c'y)/dv2 of the step
    outputs y = (z_next, energy, step_length, t_rise) weighted by c at n steps, v = (z, u) =
    V[:, i] and c = C[:, i] (a keyword ``reuse``: the radius within which lagged ones may be
    reused, :meth:`CompiledStep.output_hessians`), from
    which the NLP assembles the Hessian of its Lagrangian
    (:meth:`~stepmap.optim.planning.mpc.PlanNLP.hessian`) instead of differentiating ``step``
    twice (None: by AD); ``margin``: the margin as an SX function of (z, u) for that assembly."""

    name: str
    step: ca.Function
    symbolic: type
    exact_hessian: bool
    has_margin: bool = False
    output_hessians: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
    margin: ca.Function | None = None
    #: the Python objects ``step`` calls back into (a CasADi callback dies with its last Python
    #: reference, and ``step`` does not hold one), kept alive as long as the model
    callbacks: tuple = field(default=(), repr=False, compare=False)

    #: N -> a CasADi function of the N steps' inputs (5, N) -> outputs (5, N) = (z_next, energy,
    #: step_length, t_rise) per column, for an NLP to take every step in one call (the exact
    #: map's: their Jacobians in parallel threads); None: ``step`` per step
    batch: Callable[[int], ca.Function] | None = field(default=None, repr=False, compare=False)

    def steps(self, zs, us) -> list[tuple]:
        """The outputs (z_next, energy, step_length, t_rise, margin) of the steps from apex
        states ``zs[i]`` with controls ``us[i]`` (CasADi expressions): ``step`` per step, or
        one call of ``batch`` (the margin from ``margin`` per step)."""
        if self.batch is None:
            return [self.step(z, u) for z, u in zip(zs, us)]
        Y = self.batch(len(zs))(ca.horzcat(*[ca.vertcat(z, u) for z, u in zip(zs, us)]))
        return [(Y[:2, i], Y[2, i], Y[3, i], Y[4, i], self.margin(z, u) if self.has_margin else 1)
                for i, (z, u) in enumerate(zip(zs, us))]

    def __call__(self, z, u) -> tuple[np.ndarray, float, float, float, float]:
        """One step from numbers (the planners' starts and plans): through :attr:`native` when
        the step compiles, else through CasADi."""
        native = self.native
        if native is not None:
            zn, e, L, tr, m = native(np.asarray(z, float), np.asarray(u, float))
            return zn, float(e[0]), float(L[0]), float(tr[0]), float(m[0])
        zn, e, L, tr, m = self.step(np.asarray(z, float), np.asarray(u, float))
        return np.asarray(zn, dtype=float).ravel(), float(e), float(L), float(tr), float(m)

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


def surrogate_model(surrogate: StepSurrogate, classifier: SuccessClassifier | None = None,
                    name: str = "surrogate") -> PlanningModel:
    """The planning model of 7.4.2: the hopper's step by its polynomial surrogates.

    Parameters
    ----------
    surrogate : StepSurrogate
        Fitted step polynomials (:func:`fit_planning_surrogate`) with ``energy``,
        ``step_length`` and ``t_rise`` among its auxiliary outputs.
    classifier : SuccessClassifier, optional
        Adds the margin constraint s(x, u) >= threshold (the step is predicted to succeed).
    name : str
        The model's name in plans and reports.

    Returns
    -------
    PlanningModel
        The step as one CasADi function z, u -> z_next, energy, step_length, t_rise, margin.

    Raises
    ------
    ValueError
        A surrogate without one of the three auxiliary outputs.

    See Also
    --------
    exact_model : the exact map for the same planners.
    fit_planning_surrogate : the fit.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> from stepmap.optim.planning.terrain import random_terrain
    >>> terrain = random_terrain(0, length=2.5, start=(-1.0, 0.75))
    >>> from stepmap.optim.learning.dataset import thesis_grid
    >>> data = so.step_dataset(thesis_grid(5).points())
    >>> model = so.surrogate_model(so.fit_planning_surrogate(data).surrogate)
    >>> plan = so.Planner(model, so.TerrainCost(terrain)).plan([1.0, 1.1], 0.0)
    >>> plan.status
    <Status.SOLVED: 'solved'>
    """
    aux = surrogate.aux_names
    for need in ("energy", "step_length", "t_rise"):
        if need not in aux:
            raise InputError(f"surrogate_model: the surrogate has no {need!r} polynomial (has {aux})")
    z, u = ca.SX.sym("z", 2), ca.SX.sym("u", 3)
    zn, a = surrogate.function(z, u)
    f = ca.Function("surrogate_step", [z, u], [zn] + [a[aux.index(n)] for n in ("energy", "step_length", "t_rise")]
                    + [_margin(classifier, z, u, ca.SX)], ["z", "u"], ["z_next", "energy", "step_length", "t_rise", "margin"])
    return PlanningModel(name, f, ca.SX, True, classifier is not None)


def exact_model(F: StepMap | None = None, eps: float = 1e-3, classifier: SuccessClassifier | None = None,
                name: str = "exact", compiled: bool = True) -> PlanningModel:
    """The exact step map of ``hopper_nondim`` (beta = 40) as a planning model (module
    docstring): compiled values, AD Jacobians and adjoints through the located events, second
    derivatives from the adjoints.

    Parameters
    ----------
    F : StepMap, optional
        The hopper's step map (default ``step_map("hopper_nondim")``).
    eps : float
        Smoothing of ``|a|`` in the actuator energy, ``sqrt(a^2 + eps^2)``, > 0.
    classifier : SuccessClassifier, optional
        The same margin constraint as the surrogate's (the same feasible set).
    name : str
        The model's name in plans and reports.
    compiled : bool
        Evaluate the step and its Jacobian as the step map's compiled C (:class:`CompiledStep`)
        and give the NLPs the Hessian of their Lagrangian assembled from forward differences of
        its compiled adjoint (``output_hessians``), when the step map is compiled; otherwise (or
        False) the step is its MX graph, differentiated twice by CasADi in its virtual machine.

    Returns
    -------
    PlanningModel
        The step as one CasADi function z, u -> z_next, energy, step_length, t_rise, margin.

    See Also
    --------
    surrogate_model : a fitted polynomial instead.
    Planner : plans on either.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> from stepmap.optim.planning.terrain import random_terrain
    >>> terrain = random_terrain(0, length=2.5, start=(-1.0, 0.75))
    >>> planner = so.Planner(so.exact_model(), so.TerrainCost(terrain))
    >>> plan = planner.plan([1.0, 1.1], 0.0)
    >>> plan.status, len(plan.footholds) >= 1
    (<Status.SOLVED: 'solved'>, True)
    """
    F = F or step_map("hopper_nondim")
    if not eps > 0:
        raise InputError(f"exact_model: eps must be > 0 (|a| is not differentiable at a = 0), got {eps}")
    z, u = ca.MX.sym("z", 2), ca.MX.sym("u", 3)
    compiled = CompiledStep(F, eps) if compiled and CompiledStep.available(F) else None
    if compiled is not None:
        y = compiled(ca.vertcat(z, u))
        xn, outputs = y[:2], [y[2], y[3], y[4]]
    else:
        xn, _, y = F.function(z, u, ca.DM(F.model.parameter_vector(eps=eps)))[:3]
        outputs = [y[F.model.output_names.index(n)] for n in ("energy", "step_length", "t_rise")]
    f = ca.Function("exact_step", [z, u], [xn] + outputs + [_margin(classifier, z, u, ca.MX)],
                    ["z", "u"], ["z_next", "energy", "step_length", "t_rise", "margin"])
    zs, us = ca.SX.sym("z", 2), ca.SX.sym("u", 3)
    margin = ca.Function("margin", [zs, us], [_margin(classifier, zs, us, ca.SX)])
    return PlanningModel(name, f, ca.MX, True, classifier is not None,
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
    """The exact step y(v) = (z_next, energy, step_length, t_rise), v = (z, u), as a CasADi
    function whose values are the step map's compiled C and whose Jacobian is its compiled
    forward-mode AD through the located events (:attr:`~stepmap.optim.core.step_map.StepMap.jacobian_function`);
    :meth:`output_hessians` gives the second derivatives of a weighted sum of the outputs by
    forward differences of the compiled adjoint.  A failed step is NaN (solvers treat it as an
    evaluation error)."""

    OUTPUTS = ("energy", "step_length", "t_rise")
    MEMO = 1024        #: weighted second derivatives kept for reuse: a converged plan's IPOPT run over
    #: five step counts differentiates several hundred steps, and the next plan reuses those it kept
    shapes_in, shape_out = ((5, 1),), (5, 1)

    def __init__(self, F: StepMap, eps: float, reuse: float = 1e-3):
        ca.Callback.__init__(self)
        self.F, self.p, self.reuse = F, F.model.parameter_vector(eps=eps), reuse
        self._points = np.full((self.MEMO, 10), np.inf)  # the steps and weights differentiated lately (a ring)
        self._hessians = np.empty((self.MEMO, 5, 5))      # and their weighted second derivatives
        self._next = 0
        self.rows = [F.model.output_names.index(n) for n in self.OUTPUTS]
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

    def values(self, v: np.ndarray) -> np.ndarray:
        xn, fail, y = self.F._fast["single"](v[:2], v[2:], self.p)[:3]
        return np.concatenate([xn, y[self.rows]])

    def jacobian(self, v: np.ndarray) -> np.ndarray:
        """dy/dv (5, 5); NaN where the step fails.  The last few are kept: a solver asks for the
        Jacobian of the same step for the constraints and again for the Hessian."""
        key = np.asarray(v, dtype=float).tobytes()
        with self._lock:
            J = self._recent.get(key)
        if J is None:
            dxx, dxu, dyx, dyu, _, fail, _ = self.F.jacobian_function(v[:2], v[2:], self.p)
            J = (np.full((5, 5), np.nan) if float(np.ravel(fail)[0]) != 0
                 else np.vstack([np.hstack([dxx, dxu]), np.hstack([dyx, dyu])[self.rows]]))
            with self._lock:                             # threads differentiate several steps at once
                if len(self._recent) >= 64:
                    self._recent.pop(next(iter(self._recent)))
                self._recent[key] = J
        return J

    def output_hessian(self, v: np.ndarray, c: np.ndarray, step: float = 1e-6, reuse: float | None = None) -> np.ndarray:
        """d2(c'y)/dv2 (5, 5) of one step: :meth:`output_hessians` of one column."""
        return self.output_hessians(np.reshape(v, (5, 1)), np.reshape(c, (5, 1)), step, reuse)[0]

    def output_hessians(self, V: np.ndarray, C: np.ndarray, step: float = 1e-6, reuse: float | None = None) -> np.ndarray:
        """d2(c'y)/dv2 (n, 5, 5) at the n steps v = V[:, i] with weights c = C[:, i], the
        second derivatives of the outputs y weighted by c (5,), by forward differences (relative
        step ``step``) of the compiled adjoint c' dy/dv, symmetrised (:meth:`_stencil`).  NaN
        where the step fails.

        The one of a step whose inputs and weights are within ``reuse`` (max-norm of the inputs
        and of the weights relative to max(1, |c|); None: the radius the step was made with) of
        one of the last :attr:`MEMO` computed is reused (a lagged Hessian): an SQP converges to
        the same KKT point, since its gradients and Jacobians stay exact, and near convergence, or
        on the steps a shifted plan keeps (same inputs, multipliers shifted with them), it then
        differentiates only the steps that moved.  The memo is searched for all n steps at once,
        first in the first input alone, and the steps not found are differentiated in parallel
        threads: searched step by step over all its columns, it held the GIL for 0.17 ms a step,
        a third of the stencil's compiled C, and the threads ran 1.2x as fast as one."""
        V, C = np.asarray(V, dtype=float).reshape(5, -1), np.asarray(C, dtype=float).reshape(5, -1)
        n = V.shape[1]
        radius = self.reuse if reuse is None else reuse
        points = np.vstack([V, C]).T                                     # (n, 10): v and c of each step
        scale = np.ones_like(points)
        scale[:, 5:] = 1 / np.maximum(1.0, np.max(np.abs(C), axis=0))[:, None]
        out, hit = np.empty((n, 5, 5)), np.zeros(n, dtype=bool)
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
        """d2(c'y)/dv2 at point = (v, c) by forward differences of the compiled adjoint: its five
        perturbed points in one call of compiled C
        (:attr:`~stepmap.optim.core.step_map.StepMap.adjoint_batch`), and at v itself J' c when
        :meth:`jacobian` took J there lately (else one more adjoint), where differencing the
        Jacobian took five Jacobians of five forward sweeps each."""
        v, c = point[:5], point[5:]
        cx, cy = c[:2], np.zeros(len(self.F.model.output_names))
        cy[self.rows] = c[2:]
        h = step * np.maximum(1.0, np.abs(v))
        V = v[:, None] + np.diag(h)                      # the stencil's points, one per column
        dx, du, fail = self.F.adjoint_batch(V[:2], V[2:], self.p, cx, cy)
        with self._lock:                                 # the Jacobian at v, if the constraints' took it lately
            J = self._recent.get(v.tobytes())
        if J is None:
            d0x, d0u, fail0 = self.F.adjoint_function(v[:2], v[2:], self.p, cx, cy)
            g0 = np.concatenate([np.ravel(d0x), np.ravel(d0u)]) if float(np.ravel(fail0)[0]) == 0 else np.full(5, np.nan)
        else:
            g0 = J.T @ c
        W = (np.vstack([dx, du]) - g0[:, None]) / h
        if np.any(np.ravel(fail) != 0):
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
    """N exact steps at once, (5, N) inputs -> (5, N) outputs, each column a
    :class:`CompiledStep`'s: an NLP then asks for all the steps' Jacobians in one call, and they
    are computed in parallel threads (the compiled C releases the GIL); the Jacobian is
    block-diagonal."""

    def __init__(self, step: CompiledStep, N: int):
        ca.Callback.__init__(self)
        self.step, self.N = step, N
        self.shapes_in, self.shape_out = ((5, N),), (5, N)
        self._jacobian = None
        self.last = _Last()
        self.construct(f"compiled_exact_steps_{N}", {})

    def eval(self, arg):
        V = np.asarray(arg[0], dtype=float).reshape(5, self.N)
        return [self.last(V, lambda: np.column_stack([self.step.values(v) for v in V.T]))]

    def jacobian_callback(self, name, opts):
        return _StepsJacobian(name, self, opts)


class _StepsJacobian(_DenseCallback):
    """(V, Y) -> dY/dV of a :class:`CompiledSteps`: block-diagonal, the blocks in parallel."""

    def __init__(self, name: str, steps: CompiledSteps, opts: dict):
        ca.Callback.__init__(self)
        self.steps = steps
        self.shapes_in = ((5, steps.N), (5, steps.N))
        self.sparsity = ca.diagcat(*[ca.DM.ones(5, 5)] * steps.N).sparsity()
        self.last = _Last()
        self.construct(name, opts)

    def get_sparsity_out(self, i):
        return self.sparsity

    def eval(self, arg):
        V = np.asarray(arg[0], dtype=float).reshape(5, self.steps.N)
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
    """(v, y) -> dy/dv of a :class:`CompiledStep` (CasADi's Jacobian signature)."""

    shapes_in, shape_out = ((5, 1), (5, 1)), (5, 5)

    def __init__(self, name: str, step: CompiledStep, opts: dict):
        ca.Callback.__init__(self)
        self.step = step
        self.construct(name, opts)

    def eval(self, arg):
        return [self.step.jacobian(np.asarray(arg[0], dtype=float).ravel())]


def _margin(classifier: SuccessClassifier | None, z, u, kind):
    if classifier is None:
        return kind(1.0)
    return classifier.logit.casadi(ca.vertcat(z, u)) - classifier.threshold


__all__ = ["PlanningModel", "surrogate_model", "exact_model"]
