"""The one-step models a stepping-stone planner optimises through (thesis 7.3.4: F or its
approximation).

A :class:`PlanningModel` is a CasADi function (z[2], u[3]) -> (z_next[2], energy, step_length,
t_rise, margin); t_rise, the time from take-off to the apex, is the vertical take-off speed in
these units (g = 1), which the planner keeps positive (rule 3 of 7.4.1); margin >= 0 where the
model trusts the step (a :class:`~stepmap.optim.learning.feasibility.SuccessClassifier`'s log-odds above its
threshold; the exact map needs none: margin is 1):

* :func:`surrogate_model`: the polynomial surrogate (eq 7.2) as SX expressions (exact Hessians),
  optionally with a success classifier;
* :func:`exact_model`: the exact step map (eqs 7.4-7.5) as its CasADi graph (the event-located
  RK8 fold), with first and second derivatives by CasADi's automatic differentiation; the work
  integrals use the smoothed |a| = sqrt(a^2 + eps^2) (eps = 1e-3 by default) so that they are
  differentiable at touchdown and take-off, where the spring force is zero.  A failed step
  returns NaN, which IPOPT treats as an evaluation error (it shortens the step).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..learning.feasibility import SuccessClassifier
from ..core.step_map import StepMap, step_map
from ..learning.surrogate import StepSurrogate
from ...errors import InputError


@dataclass(frozen=True)
class PlanningModel:
    """``step(z, u) -> (z_next, energy, step_length, t_rise, margin)``; ``symbolic`` is the CasADi type to build
    NLPs in (SX inlines the surrogate); ``exact_hessian`` says whether second derivatives exist."""

    name: str
    step: ca.Function
    symbolic: type
    exact_hessian: bool
    has_margin: bool = False

    def __call__(self, z, u) -> tuple[np.ndarray, float, float, float, float]:
        zn, e, L, tr, m = self.step(np.asarray(z, float), np.asarray(u, float))
        return np.asarray(zn, dtype=float).ravel(), float(e), float(L), float(tr), float(m)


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
                name: str = "exact") -> PlanningModel:
    """The exact step map of ``hopper_nondim`` (beta = 40) as a planning model: its CasADi
    graph, differentiated twice by CasADi (exact Hessians through the located events).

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

    Returns
    -------
    PlanningModel
        The step as one CasADi function z, u -> z_next, energy, step_length, t_rise, margin.
    """
    F = F or step_map("hopper_nondim")
    if not eps > 0:
        raise InputError(f"exact_model: eps must be > 0 (|a| is not differentiable at a = 0), got {eps}")
    z, u = ca.MX.sym("z", 2), ca.MX.sym("u", 3)
    xn, _, y = F.function(z, u, ca.DM(F.model.parameter_vector(eps=eps)))[:3]
    rows = [F.model.output_names.index(n) for n in ("energy", "step_length", "t_rise")]
    f = ca.Function("exact_step", [z, u], [xn] + [y[r] for r in rows] + [_margin(classifier, z, u, ca.MX)],
                    ["z", "u"], ["z_next", "energy", "step_length", "t_rise", "margin"])
    return PlanningModel(name, f, ca.MX, True, classifier is not None)


def _margin(classifier: SuccessClassifier | None, z, u, kind):
    if classifier is None:
        return kind(1.0)
    return classifier.logit.casadi(ca.vertcat(z, u)) - classifier.threshold


__all__ = ["PlanningModel", "surrogate_model", "exact_model"]
