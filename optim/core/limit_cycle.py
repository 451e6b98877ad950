"""Period-one limit cycles of the step map, their Floquet multipliers and families of them.

A fixed point solves x* = F(x*, u*, p) (thesis eqs 2.14, 3.12, 4.2, 5.2, 6.2).  Two kinds:

* state free, controls fixed: passive walkers (Newton on F(x) - x with the exact Jacobian);
* controls free, state fixed: the hopper, whose apex state is chosen and theta is found with
  Pb = Pt = 0 (Gauss-Newton on F(x*, u) - x*; the hopper conserves energy, so the two residuals
  are consistent and one free control suffices).

Two formulations (``docs/design-notes.md`` compares them):

* ``"single"``: Newton on the whole step map, its Jacobian by automatic differentiation through
  the event-located integration;
* ``"multiple"``: the step's multiple-shooting transcription (:mod:`.shooting`: segments at the
  events, free durations, interior nodes tied by defects) and the periodicity condition as one
  square root-finding problem, solved by CasADi's Newton ``rootfinder``; its answer is then
  re-simulated on the exact map (the residual reported is that one).

Floquet multipliers are the eigenvalues of dF/dx at the fixed point (controls held), sorted by
modulus, largest first; ``stable`` says whether all of them lie inside the unit circle.
:func:`continuation` follows a family of cycles in a parameter or a control.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import numpy as np

from ...errors import InputError
from ...failures import Failure
from ...result import Result
from ...status import Status
from ..infra import registry
from .model import generated_model
from .step_map import StepMap, step_map

FORMULATIONS = ("single", "multiple")


@dataclass(frozen=True)
class LimitCycle(Result):
    """A solved (or failed) fixed point x* = F(x*, u*, p) of the step map (eqs 2.14, 4.2).

    ``ok`` is True only for ``Status.SOLVED``; ``max_multiplier`` is the largest Floquet modulus.

    Attributes
    ----------
    model : str
        The model's name.
    state, controls, parameters : dict of str to float
        The section state x*, the controls u* and the parameters p at the answer (the last
        iterate when the solve failed), by name.
    multipliers : ndarray, shape (nx,)
        Floquet multipliers, the eigenvalues of dF/dx at the answer (controls held), complex,
        largest modulus first; NaN when the step fails there.
    jacobian : ndarray, shape (nx, nx)
        dF/dx at the answer (NaN when the step fails there).
    residual : float
        ``max |F(x*, u*) - x*|`` re-evaluated on the exact step map (NaN when the step fails).
    period : float
        Duration of the step, the sum of its phase durations, in the model's time unit (NaN
        when the step fails).
    outputs : dict of str to float
        The step's outputs (the model's declared quadratures, e.g. work) at the answer.
    iterations : int
        Newton (or rootfinder) iterations taken.
    status : Status
        How the solve ended: ``SOLVED``, ``SINGULAR`` (singular Newton matrix), ``STEP_FAILED``
        (with ``failure``), ``MAX_ITERATIONS`` or ``FAILED``.
    stable : bool
        Every multiplier has modulus below one (a unit multiplier, as in a conservative map, is
        not asymptotically stable).
    failure : Failure
        The step's failure code when the step map fails at the answer, else ``Failure.NONE``
        (``null`` in JSON).
    formulation : {"single", "multiple"}
        The formulation that solved it (see :func:`fixed_point`).
    message : str
        Details of a failure (empty on success).
    seconds : float
        Wall-clock time of the solve (NaN when not measured).

    See Also
    --------
    fixed_point : returns it.
    continuation : returns a family of them.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> cycle = so.fixed_point("compass_gait")
    >>> cycle.ok, cycle.stable, round(cycle.period, 4)
    (True, True, 0.7345)
    >>> sorted(cycle.as_json())[:4]
    ['controls', 'failure', 'formulation', 'iterations']
    """

    model: str
    state: dict[str, float]
    controls: dict[str, float]
    parameters: dict[str, float]
    multipliers: np.ndarray = field(repr=False)
    jacobian: np.ndarray = field(repr=False)
    residual: float
    period: float
    outputs: dict[str, float] = field(repr=False)
    iterations: int
    stable: bool
    failure: Failure = Failure.NONE
    formulation: str = "single"

    json_omit = ("jacobian",)
    json_extra = ("max_multiplier",)

    @property
    def max_multiplier(self) -> float:
        """Largest ``|multiplier|`` (NaN when the step fails at the answer)."""
        return float(np.abs(self.multipliers).max())

    def nontrivial_multipliers(self, tol: float = 1e-6) -> np.ndarray:
        """Multipliers other than the unit one of a conservative map (e.g. the passive hopper)."""
        m = self.multipliers
        keep = np.abs(m - 1.0) > tol
        return m[keep] if keep.any() else m

    def as_json(self) -> dict:
        """The fields (:meth:`Result.as_json`), the multipliers as moduli beside their complex values."""
        return super().as_json() | {"multipliers": [float(abs(v)) for v in self.multipliers],
                                    "multipliers_complex": [[float(v.real), float(v.imag)] for v in self.multipliers]}


@dataclass(frozen=True)
class _Problem:
    """What a fixed-point solve is about: the map, the start, and which unknowns are free."""

    F: StepMap
    x: np.ndarray
    u: np.ndarray
    p: np.ndarray
    free: tuple[str, ...]          #: free control names, in the caller's order (empty: the state is free)
    idx: tuple[int, ...]           #: their indices in the model's control vector
    tol: float
    max_iter: int
    mesh: object = None            #: the multiple-shooting mesh (None: chosen from the exact map's steps)

    @property
    def solve_state(self) -> bool:
        return not self.free


def default_free(model) -> tuple[str, ...]:
    """The controls a fixed point of ``model`` frees by default: the model's declared
    ``defaults.free_controls`` (none: the section state is solved)."""
    return tuple(model.defaults.free_controls)


def fixed_point(model: StepMap | str, state=None, controls=None, parameters=None, *,
                free: Sequence[str] | None = None, formulation: str = "single", tol: float = 1e-11,
                max_iter: int = 40, settle: int = 25, mesh=None) -> LimitCycle:
    """Solve x* = F(x*, u*) (eq 2.14 and its analogues 3.12, 4.2, 5.2, 6.2).

    Parameters
    ----------
    model : StepMap or str
        The step map (or a built-in model name).
    state, controls, parameters : mapping or vector, optional
        Starting guess of the state (default: the model's guess), the controls (default: the
        model's defaults) and the parameters (default: the model's).
    free : sequence of str, optional
        What is solved for: ``("state",)`` or an empty tuple solves the section state with the
        controls fixed (``state`` is then the starting guess, first iterated ``settle`` steps so
        that Newton starts near a stable cycle if there is one); control names, in any order,
        solve those controls with ``state`` held fixed.  ``None`` takes the model's declared
        default (:func:`default_free`).
    formulation : {"single", "multiple"}
        Newton on the whole step map, or root finding on the multiple-shooting transcription
        (square problems only: the state, or as many free controls as states).
    tol : float
        Periodicity tolerance, ``max |F(x, u) - x|``.
    max_iter : int
        Newton iterations.
    settle : int
        When the state is solved: steps of the map iterated from ``state`` before Newton (a
        failing step stops the iteration); if Newton from the settled state fails, it is
        retried from ``state`` itself.  0 starts Newton at ``state``.  Unused when controls are
        free.
    mesh : shooting.Mesh, optional
        The multiple-shooting mesh (default: as many RK8 steps per segment as the exact map takes).

    Returns
    -------
    LimitCycle
        With ``status`` (``Status.SINGULAR`` for a singular Newton matrix, ``STEP_FAILED`` with a
        ``failure`` code, ``MAX_ITERATIONS``, ``FAILED``), the multipliers and ``stable``.

    Raises
    ------
    ValueError
        An unknown ``formulation``; ``free`` not ``"state"`` or distinct control names;
        ``formulation="multiple"`` with a non-square problem; vectors of the wrong length or
        unknown names.

    See Also
    --------
    floquet_multipliers : the multipliers at a given state.
    continuation : a family of cycles along a parameter.
    LimitCycle : what it returns.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> cycle = so.fixed_point("hopper", {"xdot": 5.0, "y": 1.3}, {"theta": 0.35}, free=("theta",))
    >>> cycle.status, round(cycle.controls["theta"], 4), round(cycle.max_multiplier, 2)
    (<Status.SOLVED: 'solved'>, 0.3465, 1.33)

    The compass gait's passive walk, the state solved with the controls held:

    >>> walk = so.fixed_point("compass_gait")
    >>> walk.ok, walk.stable
    (True, True)
    """
    F = step_map(model)
    m = F.model
    if formulation not in FORMULATIONS:
        raise InputError(f"formulation must be one of {FORMULATIONS}, got {formulation!r}")
    x = m.state_guess.copy() if state is None else (m.state_vector(state) if isinstance(state, Mapping)
                                                    else m.as_vector("state", state, m.nx))
    u = m.control_vector(controls) if (controls is None or isinstance(controls, Mapping)) \
        else m.as_vector("controls", controls, m.nu)
    p = m.parameter_vector(parameters) if (parameters is None or isinstance(parameters, Mapping)) \
        else m.as_vector("parameters", parameters, m.np)
    names = default_free(m) if free is None else tuple(free)
    if names == ("state",):
        names = ()
    unknown = [n for n in names if n not in m.control_names]
    if unknown or len(set(names)) != len(names):
        raise InputError(f"{m.name}: free must be 'state' or distinct control names {m.control_names}, got {list(names)}")
    prob = _Problem(F, x, u.copy(), p, names, tuple(m.control_names.index(n) for n in names), tol, max_iter, mesh)
    solve = _newton if formulation == "single" else _multiple_shooting
    t0 = time.perf_counter()
    if prob.solve_state and settle > 0:
        settled = _settle(F, x, u, p, settle)
        if not np.array_equal(settled, x):
            first = solve(replace(prob, x=settled))
            if first.ok:
                return replace(first, seconds=time.perf_counter() - t0)
    elif not prob.solve_state:
        prob = replace(prob, u=_start_controls(prob))
    return replace(solve(prob), seconds=time.perf_counter() - t0)


#: settling stops once the step's residual |F(x) - x| is this small (a residual, not a tolerance of
#: the answer: Newton converges from there)
SETTLED = 1e-6


def _settle(F: StepMap, x, u, p, n: int) -> np.ndarray:
    """Iterate the map up to n steps towards a stable cycle: stops before a failing step, or
    once the residual |F(x) - x| is below :data:`SETTLED` (Newton converges from there)."""
    for _ in range(n):
        r = F(x, u, p)
        if not r.ok:
            break
        settled = float(np.max(np.abs(r.next_vector - x))) < SETTLED
        x = r.next_vector
        if settled:
            break
    return x


def _start_controls(prob: _Problem, points: int = 41) -> np.ndarray:
    """The controls to start from: the given ones, unless their step fails and one control is
    free; then the point of a scan of that control's declared range with the least residual."""
    F, x, u, p = prob.F, prob.x, prob.u, prob.p
    if F(x, u, p).ok or len(prob.idx) != 1:
        return u
    q = F.model.controls[prob.idx[0]]
    lo, hi = (q.lower, q.upper) if math.isfinite(q.lower) and math.isfinite(q.upper) else (u[prob.idx[0]] - 1, u[prob.idx[0]] + 1)
    U = np.repeat(u[None, :], points, axis=0)
    U[:, prob.idx[0]] = np.linspace(lo, hi, points)
    b = F.batch(np.repeat(x[None, :], points, axis=0), U, p)
    res = np.where(b.ok, np.abs(b.next_state - x).max(axis=1), np.inf)
    return U[int(np.argmin(res))] if np.isfinite(res).any() else u


def _newton(prob: _Problem) -> LimitCycle:
    """Damped Newton (state free) or Gauss-Newton (controls free) on F(x, u) - x."""
    F, x, u, p = prob.F, prob.x.copy(), prob.u.copy(), prob.p
    m = F.model
    status, failure, message, it, J = Status.MAX_ITERATIONS, Failure.NONE, "", 0, None
    for it in range(1, prob.max_iter + 1):
        J = F.jacobian(x, u, p) if prob.solve_state else F.jacobian(x, u, p, controls=prob.free, states=False)
        if not J.result.ok:
            status, failure = Status.STEP_FAILED, J.result.failure
            break
        g = J.result.next_vector - x
        if np.abs(g).max() < prob.tol:
            status = Status.SOLVED
            break
        try:
            if prob.solve_state:
                delta = np.linalg.solve(J.dx_dx - np.eye(m.nx), -g)
            else:   # dx_du has one column per free control, in prob.free's order
                A = J.dx_du
                if np.linalg.matrix_rank(A) < A.shape[1]:
                    raise np.linalg.LinAlgError("dF/du of the free controls is rank deficient")
                delta = np.linalg.lstsq(A, -g, rcond=None)[0]
        except np.linalg.LinAlgError as exc:
            status, message = Status.SINGULAR, f"Newton matrix singular at iteration {it}: {exc}"
            break
        if not np.all(np.isfinite(delta)):
            status, message = Status.SINGULAR, f"Newton step not finite at iteration {it}"
            break
        moved = _damped(prob, x, u, delta, float(np.abs(g).max()))
        if moved is None:
            status, message = Status.FAILED, "no descent: every damped Newton step fails or increases the residual"
            break
        x, u = moved
        J = None
    return _cycle(F, x, u, p, it, status, failure, message, "single", J)


def _damped(prob: _Problem, x, u, delta, res0):
    """Backtracking on the residual: the longest of 1, 1/2, ... that reduces it (None if none)."""
    step = 1.0
    for _ in range(16):
        xt, ut = x.copy(), u.copy()
        if prob.solve_state:
            xt = x + step * delta
        else:
            ut[list(prob.idx)] = u[list(prob.idx)] + step * delta
        r = prob.F(xt, ut, prob.p)
        if r.ok and np.abs(r.next_vector - xt).max() < res0:
            return xt, ut
        step /= 2
    return None


def _multiple_shooting(prob: _Problem) -> LimitCycle:
    """The periodicity condition on the step's multiple-shooting transcription, solved by
    CasADi's Newton rootfinder, then re-simulated on the exact map."""
    from .shooting import periodic_orbit

    F, m = prob.F, prob.F.model
    if not prob.solve_state and len(prob.free) != m.nx:
        raise InputError(f"{m.name}: formulation='multiple' needs a square problem: free the state or "
                         f"{m.nx} controls, got free={list(prob.free)}")
    sol = periodic_orbit(m, prob.x, prob.u, prob.p, prob.free, tol=prob.tol, max_iter=prob.max_iter, mesh=prob.mesh)
    if sol.failure != Failure.NONE:
        return _cycle(F, prob.x, prob.u, prob.p, 0, Status.STEP_FAILED, sol.failure,
                      "the exact step from the guess fails, so it gives no event schedule", "multiple")
    lc = _cycle(F, sol.x, sol.u, prob.p, sol.iterations, sol.status, Failure.NONE, sol.message, "multiple")
    if lc.ok and not lc.residual < max(1e3 * prob.tol, 1e-8):
        return replace(lc, status=Status.FAILED, message=f"the transcription's cycle is not periodic on the exact "
                                                         f"map (residual {lc.residual:.1e}): refine the mesh")
    return lc


def _cycle(F: StepMap, x, u, p, it, status: Status, failure: Failure, message: str, formulation: str,
           J=None) -> LimitCycle:
    m = F.model
    J = F.jacobian(x, u, p, controls=()) if J is None or J.dx_dx.shape != (m.nx, m.nx) else J
    r = J.result
    if r.ok:
        res = float(np.abs(r.next_vector - x).max())
        mult = np.linalg.eigvals(J.dx_dx)
        mult = mult[np.argsort(-np.abs(mult))]
        jac = J.dx_dx
    else:
        res = float("nan")
        mult = np.full(m.nx, np.nan + 0j)
        jac = np.full((m.nx, m.nx), np.nan)
        if status is Status.SOLVED or failure == Failure.NONE:
            status, failure = Status.STEP_FAILED, r.failure
    steps = F(x, u, p)
    period = float(sum(steps.durations.values())) if steps.ok else float("nan")
    stable = bool(r.ok and np.abs(mult).max() < 1.0)
    return LimitCycle(model=m.name, state=m.named("state", x), controls=m.named("control", u),
                      parameters=m.named("parameter", p), multipliers=mult, jacobian=jac, residual=res,
                      period=period, outputs=steps.outputs, iterations=it, status=status, stable=stable,
                      failure=failure, formulation=formulation,
                      message=message or (f"step failed: {failure.name}" if failure != Failure.NONE else ""))


def floquet_multipliers(model: StepMap | str, state, controls=None, parameters=None) -> np.ndarray:
    """Floquet multipliers: the eigenvalues of dF/dx at (state, controls), largest modulus first.

    Parameters
    ----------
    model : StepMap or str
        The step map (or a built-in model name).
    state : mapping or vector
        The section state, by name or in the model's order (usually a fixed point).
    controls, parameters : mapping or vector, optional
        The controls (held fixed) and the parameters; default the model's.

    Returns
    -------
    ndarray, shape (nx,)
        Complex multipliers sorted by modulus, largest first.

    Raises
    ------
    ValueError
        When the step from ``state`` fails (the message names the failure).

    See Also
    --------
    fixed_point : finds the cycle and reports its multipliers too.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> import numpy as np
    >>> cycle = so.fixed_point("compass_gait")
    >>> mult = so.floquet_multipliers("compass_gait", cycle.state, cycle.controls)
    >>> bool(np.allclose(np.abs(mult), np.abs(cycle.multipliers)))
    True
    """
    F = step_map(model)
    J = F.jacobian(state, controls, parameters)
    if not J.result.ok:
        raise InputError(f"{F.model.name}: the step from {state} fails ({J.result.failure.name})")
    mult = np.linalg.eigvals(J.dx_dx)
    return mult[np.argsort(-np.abs(mult))]


# -- families of cycles ---------------------------------------------------------------------------
def _pairs(values) -> tuple[tuple[str, float], ...]:
    return tuple(sorted((str(k), float(v)) for k, v in dict(values or {}).items()))


@dataclass(frozen=True)
class CycleFamily:
    """The limit cycles through chosen section states: the state held, the controls ``free``
    solved, the other controls held at ``controls`` (the hopper's: through every apex state,
    theta free, Pb = Pt = 0, eq 5.2).  Frozen, hashable and picklable: a cycle library and a policy
    over fixed points keep one, and :meth:`through` solves each state once per process.

    Parameters
    ----------
    model : str
        The model's :attr:`~stepmap.optim.core.model.GeneratedModel.reference` (a built-in name
        or a generated file); :meth:`of` takes any model.
    free : tuple of str
        The controls solved, at least one.
    controls : tuple of (str, float)
        The held controls by name (the others at the model's defaults).
    parameters : tuple of (str, float)
        Parameters by name (the others at the model's defaults).

    See Also
    --------
    fixed_point : one cycle, with the controls it frees.
    CycleLibrary, train_cycle_policy : keep one to solve their cycles.

    Examples
    --------
    >>> from stepmap.optim import CycleFamily
    >>> fam = CycleFamily.of("hopper")                        # theta free, the model's declaration
    >>> round(fam.through([5.0, 1.3]).controls["theta"], 4)
    0.3465
    """

    model: str
    free: tuple[str, ...]
    controls: tuple[tuple[str, float], ...] = ()
    parameters: tuple[tuple[str, float], ...] = ()

    @classmethod
    def of(cls, model, free: Sequence[str] | None = None, controls: Mapping[str, float] | None = None,
           parameters: Mapping[str, float] | None = None) -> "CycleFamily":
        """The family of ``model`` (any model :func:`step_map` takes); ``free`` defaults to the
        model's declared free controls; names are checked.

        Parameters
        ----------
        model : str, GeneratedModel or StepMap
            The model.
        free : sequence of str, optional
            The controls solved (default: the model's ``defaults.free_controls``).
        controls, parameters : mapping, optional
            Held controls and parameters by name.

        Returns
        -------
        CycleFamily

        Raises
        ------
        InputError
            No free control (declared or given), unknown names.
        """
        m = step_map(model).model
        names = tuple(default_free(m) if free is None else free)
        if not names or names == ("state",):
            raise InputError(f"free: the cycles through chosen states of {m.name} need free controls "
                             f"(one of {m.control_names}); the model declares none (defaults free_controls)")
        unknown = sorted(set(names) - set(m.control_names))
        if unknown:
            raise InputError(f"free: unknown control(s) {unknown}; controls: {m.control_names}")
        m.control_vector(dict(controls or {}))
        m.parameter_vector(dict(parameters or {}))
        return cls(m.reference, names, _pairs(controls), _pairs(parameters))

    def through(self, state) -> LimitCycle:
        """The cycle through section state ``state`` (solved once per process; ``ok`` False when
        there is none).

        Parameters
        ----------
        state : sequence of float
            The section state held.

        Returns
        -------
        LimitCycle
        """
        key = (self, tuple(float(v) for v in np.ravel(state)))
        return registry.get("cycle_through", generated_model(self.model), key,
                            lambda: fixed_point(self.model, list(key[1]), dict(self.controls), dict(self.parameters),
                                                free=self.free))


@dataclass(frozen=True)
class Continuation(Result):
    """A family of cycles followed in one parameter or control (see :func:`continuation`).

    ``stable`` and ``max_multipliers`` give, per cycle, :attr:`LimitCycle.stable` and
    :attr:`LimitCycle.max_multiplier`.

    Attributes
    ----------
    name : str
        The parameter or control that was varied.
    values : ndarray, shape (n,)
        The values reached, in order (empty when the first solve failed).
    cycles : tuple of LimitCycle
        The cycle at each value.
    status : Status
        ``SOLVED`` when every requested value was reached, else why the family stopped: the
        failed solve's status, or ``FAILED`` at a fold or after a halved step.
    message : str
        Why the family stopped (a fold, where a real multiplier crosses +1 and the family turns
        back, or a failed solve); empty on success.

    See Also
    --------
    continuation : returns it.
    LimitCycle : one cycle of the family.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> family = so.continuation("compass_gait", "gamma", [0.0525, 0.056])
    >>> family.ok, len(family.cycles), family.values.tolist()
    (True, 2, [0.0525, 0.056])
    """

    name: str
    values: np.ndarray
    cycles: tuple[LimitCycle, ...] = field(repr=False)

    @property
    def stable(self) -> np.ndarray:
        return np.array([c.stable for c in self.cycles])

    @property
    def max_multipliers(self) -> np.ndarray:
        return np.array([c.max_multiplier for c in self.cycles])


def continuation(model: StepMap | str, name: str, values: Sequence[float], state=None, controls=None,
                 parameters=None, *, free: Sequence[str] | None = None, halvings: int = 3,
                 **options) -> Continuation:
    """Follow a family of cycles as the parameter or control ``name`` runs through ``values``.

    Natural-parameter continuation with a secant predictor: each cycle's start is the linear
    extrapolation of the previous two (the previous one at the second value).  A failed solve is
    retried at half the distance up to ``halvings`` times.  The family stops, with the status of
    the failure, when a solve still fails, and at a fold: when det(I - dF/dx) changes sign
    between two cycles (a real multiplier crossed +1, where the family of period-one cycles
    turns back or branches).

    Parameters
    ----------
    model : StepMap or str
        The step map (or a built-in model name).
    name : str
        A parameter or control of the model (a control must not be among ``free``).
    values : sequence of float
        The values to visit, in order (the first is solved from ``state``/``controls``).
    state, controls, parameters, free
        As for :func:`fixed_point`; ``state`` is the guess at the first value.
    halvings : int
        How many times a failed solve is retried at half the distance from the last value
        reached.
    **options
        Passed to :func:`fixed_point` (``formulation``, ``tol``, ``max_iter``, ``mesh``).

    Returns
    -------
    Continuation

    Raises
    ------
    ValueError
        ``name`` is neither a parameter nor a control of the model, or is a free control;
        ``values`` is empty.

    See Also
    --------
    fixed_point : one cycle.
    Continuation : what it returns.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> family = so.continuation("compass_gait", "gamma", [0.0525, 0.056])
    >>> family.status, [round(c.state["theta_dot"], 4) for c in family.cycles]
    (<Status.SOLVED: 'solved'>, [-1.0929, -1.1043])
    """
    F = step_map(model)
    m = F.model
    vals = [float(v) for v in values]
    if name in m.parameter_names:
        kind = "parameter"
    elif name in m.control_names:
        kind = "control"
        if name in (default_free(m) if free is None else tuple(free)):
            raise InputError(f"name: the control {name!r} is free in the fixed point; continue in another one")
    else:
        raise InputError(f"name must be a parameter {m.parameter_names} or a control {m.control_names} of "
                         f"{m.name}, got {name!r}")
    if not vals:
        raise InputError("values must hold at least one value")
    base_p = dict(m.named("parameter", m.parameter_vector(parameters) if parameters is None or
                          isinstance(parameters, Mapping) else m.as_vector("parameters", parameters, m.np)))
    base_u = dict(m.named("control", m.control_vector(controls) if controls is None or isinstance(controls, Mapping)
                          else m.as_vector("controls", controls, m.nu)))

    def solve(value, guess_x, guess_u):
        p = dict(base_p, **({name: value} if kind == "parameter" else {}))
        u = dict(guess_u, **({name: value} if kind == "control" else {}))
        return fixed_point(F, guess_x, u, p, free=free, settle=0, **options)

    def unknowns(c: LimitCycle):
        return np.array(list(c.state.values())), dict(c.controls)

    first = fixed_point(F, state, dict(base_u, **({name: vals[0]} if kind == "control" else {})),
                        dict(base_p, **({name: vals[0]} if kind == "parameter" else {})), free=free, **options)
    reached, cycles = [vals[0]], [first]
    if not first.ok:
        return Continuation(name, np.array([]), (), status=first.status,
                            message=f"no cycle at {name} = {vals[0]}: {first.message}")
    for target in vals[1:]:
        cyc, value = None, target
        for _ in range(halvings + 1):
            xs, us = _predict(reached, [unknowns(c) for c in cycles], value)
            cyc = solve(value, xs, us)
            if cyc.ok:
                break
            value = reached[-1] + (value - reached[-1]) / 2
        if not cyc.ok:
            return Continuation(name, np.array(reached), tuple(cycles), status=cyc.status,
                                message=f"solve failed near {name} = {value:g} after {halvings} halvings: {cyc.message}")
        fold = _fold_between(cycles[-1], cyc)
        reached.append(value)
        cycles.append(cyc)
        if fold:
            return Continuation(name, np.array(reached), tuple(cycles), status=Status.FAILED,
                                message=f"fold between {name} = {reached[-2]:g} and {reached[-1]:g}: a real multiplier "
                                f"crossed +1 ({fold})")
        if value != target:
            return Continuation(name, np.array(reached), tuple(cycles), status=Status.FAILED,
                                message=f"stopped at {name} = {value:g}: the step to {target:g} needed halving")
    return Continuation(name, np.array(reached), tuple(cycles), status=Status.SOLVED)


def _predict(values, solutions, target):
    """Secant predictor of the state and the free controls at ``target``."""
    x1, u1 = solutions[-1]
    if len(values) < 2 or values[-1] == values[-2]:
        return x1, u1
    x0, u0 = solutions[-2]
    s = (target - values[-1]) / (values[-1] - values[-2])
    return x1 + s * (x1 - x0), {k: u1[k] + s * (u1[k] - u0[k]) for k in u1}


def _fold_between(a: LimitCycle, b: LimitCycle) -> str:
    """A description if det(I - J) changes sign from cycle a to b (a real multiplier crossing +1)."""
    da, db = (float(np.real(np.prod(1.0 - c.multipliers))) for c in (a, b))
    if np.sign(da) != np.sign(db) and da != 0 and db != 0:
        return f"det(I - dF/dx) went from {da:.3g} to {db:.3g}"
    return ""


__all__ = ["Continuation", "CycleFamily", "FORMULATIONS", "LimitCycle", "continuation", "default_free", "fixed_point",
           "floquet_multipliers"]
