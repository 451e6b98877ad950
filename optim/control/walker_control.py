"""Once-per-step control of the mid-stance walkers (thesis ch. 2-3): nominal cycles and controllers.

The walkers' section is mid-stance (theta = 0); the stance leg's rate there, theta_dot_k, is the
only state the outer loop regulates (2.4.1).  Each step's controls are the swing angle at
foot-strike phi^- (foot placement, realised by the inner-loop hip torque of
``symbolic/models/swing_control.py``) and, for the Kuo walker, the push-off impulse P.

Controllers map measured section states (rows) to the step's controls:

* :class:`OCLFController`: the orbital control Lyapunov function V = (theta_dot - theta_dot_0)^2
  with V_{k+1} = (1 - c) V_k (eqs 2.15-2.18, 3.13-3.19); c = 1 is one-step dead-beat.  The
  controller's model of the step is the energy map of eqs 2.12-2.13 (3.10-3.11), generated from
  the model (step constant ``theta_dot_next_sq_energy``), solved for the chosen control on the
  branch of the nominal cycle.  Of the two roots Delta_{k+1} = +-sqrt(1 - c) Delta_k the
  positive one (monotone decay, 2.4.5) is used.
* :class:`EigenvalueController`: pole placement on the linearisation about the nominal cycle,
  Delta u = -K Delta theta_dot with A - B K = sqrt(1 - c) (eqs 2.21-2.23); A and B by automatic
  differentiation (see that class for the two A's).
* :class:`PassiveController`: no control (hip torque off), for contrast.

Every controller also gives the plant parameters it needs (:meth:`WalkerController.parameters`:
``actuated`` = 1, ``phi_ref``/``phi_dot_ref`` from the nominal cycle's mid-stance swing state).
Torque, spring and hip work are in units of m g l (the thesis writes M g l, but only m g l keeps
a finite hip torque in the limit m/M -> 0); push-off and its work in units of M sqrt(g l), M g l.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from ..core.limit_cycle import fixed_point
from ..core.lyapunov import check_alpha
from ..core.model import GeneratedModel
from ..core.step_map import StepMap, step_map
from ..infra import registry
from ...errors import InputError
from ...result import Result
from ...status import Status

RATE = "theta_dot"
FOOT = "phi_minus"
PUSH = "P"
ENERGY_CONSTANT = "theta_dot_next_sq_energy"
#: foot placement is searched on [FOOT_LIMIT, 0] (the model allows -1.5; beyond ~1 rad the
#: stance leg meets the ground long before the swing leg does)
FOOT_LIMIT = -1.2
#: push-off is searched on [0, PUSH_LIMIT] (units of M sqrt(g l); the Kuo cycle needs ~0.2)
PUSH_LIMIT = 5.0


def walker_model(model: StepMap | str) -> StepMap:
    """The step map of a mid-stance walker; ValueError if ``model`` is not one."""
    F = step_map(model)
    m = F.model
    if RATE not in m.state_names or FOOT not in m.control_names or ENERGY_CONSTANT not in m.meta.constants:
        raise InputError(f"model {m.name!r} is not a mid-stance walker (needs state {RATE!r}, control {FOOT!r} "
                         f"and the energy-map constant {ENERGY_CONSTANT!r})")
    return F


# -- nominal cycles ------------------------------------------------------------------------
@dataclass(frozen=True)
class NominalCycle(Result):
    """A period-one passive-swing cycle (hip torque off): the controllers' reference.

    ``controls`` holds the cycle's swing angle at foot-strike as ``phi_minus`` (phi_0^-, computed
    by the step, not a guess) and its push-off ``P`` (Kuo walker)."""

    model: str
    state: dict[str, float]
    controls: dict[str, float]
    parameters: dict[str, float]
    outputs: dict[str, float]
    multipliers: np.ndarray = field(repr=False)
    residual: float

    def controlled_parameters(self, **overrides: float) -> dict[str, float]:
        """Plant parameters with the inner loop on: actuated = 1 and the second swing trajectory
        ending at the cycle's mid-stance swing state."""
        return {**self.parameters, "actuated": 1.0, "phi_ref": self.state["phi"],
                "phi_dot_ref": self.state["phi_dot"], **overrides}

    def as_json(self) -> dict:
        """The fields (:meth:`~stepmap.result.Result.as_json`), the multipliers as moduli."""
        return super().as_json() | {"multipliers": [float(abs(v)) for v in self.multipliers]}


def passive_cycle(model: StepMap | str = "simplest_walker", parameters: Mapping[str, float] | None = None,
                  push: float = 0.0, guess=None) -> NominalCycle:
    """The passive-swing fixed point (eq 2.14 with tau = 0; thesis 2.5: gamma = 0.009).

    Parameters
    ----------
    model : StepMap or str
        A mid-stance walker (``simplest_walker``, ``kuo_walker``).
    parameters : mapping, optional
        Parameter overrides (e.g. ``{"gamma": 0.01}``); the inner loop is switched off.
    push : float
        The push-off P for a model that has one (Kuo walker).
    guess : mapping or sequence, optional
        The starting mid-stance state (default: the model's declared guess).

    Returns
    -------
    NominalCycle
        State, phi_0^- (``controls["phi_minus"]``), multipliers, ``status`` and ``ok``.

    See Also
    --------
    kuo_nominal_cycle : the Kuo walker's nominal cycle.
    OCLFController, EigenvalueController : controllers around it.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> cycle = so.passive_cycle()
    >>> cycle.status, round(cycle.controls["phi_minus"], 4), round(float(abs(cycle.multipliers).max()), 4)
    (<Status.SOLVED: 'solved'>, -0.4006, 0.5891)
    """
    F = walker_model(model)
    m = F.model
    params = dict(parameters or {}, actuated=0.0)
    u = m.control_vector({PUSH: push} if PUSH in m.control_names else {})
    lc = fixed_point(F, guess, u, m.parameter_vector(params))
    return _cycle(F, lc.state, u, m.parameter_vector(params), lc.multipliers, lc.residual, lc.status, lc.message)


def _cycle(F: StepMap, state: Mapping[str, float], u: np.ndarray, p: np.ndarray, multipliers, residual,
           status: Status, message: str = "") -> NominalCycle:
    m = F.model
    x = m.state_vector(dict(state))
    r = F(x, u, p)
    if not r.ok and status.ok:
        status, message = Status.STEP_FAILED, f"step failed: {r.failure.name}"
    controls = m.named("control", u)
    controls[FOOT] = r.outputs["phi_at_strike"]
    return NominalCycle(m.name, m.named("state", x), controls, m.named("parameter", p), r.outputs,
                        np.asarray(multipliers), float(residual), status=status, message=message)


#: where the Kuo cycle search starts (a walking state; from the model's generic guess the
#: passive map settles on the trivial standing "cycle" theta_dot = 0)
KUO_GUESS = {"theta_dot": -0.35, "phi": 0.0, "phi_dot": -1.2}


def kuo_nominal_cycle(speed: float = 0.41, k: float = 2.11, push_guess: float = 0.2, tol: float = 1e-11,
                      max_iter: int = 40, guess: Mapping[str, float] | None = None) -> NominalCycle:
    """The Kuo walker's passive-swing cycle with the given mid-stance-to-mid-stance speed (3.5.1):
    Newton on (theta_dot, phi, phi_dot, P) for F(x, P) = x and speed(x, P) = ``speed``, from the
    passive fixed point at push-off ``push_guess`` (found from the state ``guess``).

    Parameters
    ----------
    speed : float
        Step length / step time of the cycle, > 0 (3.5.1: 0.41).
    k : float
        The hip spring constant (3.5.1: 2.11).
    push_guess : float
        The push-off of the starting passive cycle.
    tol : float
        Newton's tolerance on the residual (periodicity and speed).
    max_iter : int
        Newton iterations before ``Status.MAX_ITERATIONS``.
    guess : mapping, optional
        The starting state of the passive cycle (default :data:`KUO_GUESS`).

    Returns
    -------
    NominalCycle
        The cycle with its push-off ``controls["P"]``; ``status`` SINGULAR, STEP_FAILED,
        FAILED or MAX_ITERATIONS when Newton stops without it.

    See Also
    --------
    passive_cycle : the passive cycle at a given push-off.
    OCLFController : stabilises it by foot placement or push-off.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> cycle = so.kuo_nominal_cycle(0.41, k=2.11)
    >>> cycle.status, round(cycle.outputs["speed"], 6), round(cycle.controls["P"], 4)
    (<Status.SOLVED: 'solved'>, 0.41, 0.2196)
    """
    if not (np.isfinite(speed) and speed > 0):
        raise InputError(f"speed must be positive, got {speed}")
    F = walker_model("kuo_walker")
    m = F.model
    p = m.parameter_vector(k=k, actuated=0.0)
    start = passive_cycle(F, {"k": k}, push=push_guess, guess=dict(guess or KUO_GUESS))
    if not start.ok:
        return start
    x = m.state_vector(start.state)
    u = m.control_vector({PUSH: push_guess})
    iP, iv = m.control_names.index(PUSH), m.output_names.index("speed")

    def residual(x, u):
        r = F(x, u, p)
        return (np.r_[r.next_vector - x, r.outputs["speed"] - speed] if r.ok else None), r

    status, message, res = Status.MAX_ITERATIONS, f"no convergence in {max_iter} Newton steps", np.inf
    for _ in range(max_iter):
        J = F.jacobian(x, u, p, controls=(PUSH,))
        if not J.result.ok:
            status, message = Status.STEP_FAILED, f"step failed: {J.result.failure.name}"
            break
        g = np.r_[J.result.next_vector - x, J.result.outputs["speed"] - speed]
        res = float(np.abs(g).max())
        if res < tol:
            status, message = Status.SOLVED, ""
            break
        Jm = np.block([[J.dx_dx - np.eye(m.nx), J.dx_du[:, :1]], [J.dy_dx[iv][None, :], J.dy_du[iv, :1][None, :]]])
        try:
            delta = np.linalg.solve(Jm, -g)
        except np.linalg.LinAlgError:
            status, message = Status.SINGULAR, "singular Newton matrix (a fold of the family in speed?)"
            break
        for step in 0.5 ** np.arange(16):
            xt, ut = x + step * delta[:m.nx], u.copy()
            ut[iP] += step * delta[m.nx]
            gt, _ = residual(xt, ut)
            if gt is not None and np.abs(gt).max() < res:
                x, u = xt, ut
                break
        else:
            status, message = Status.FAILED, "no descent: every damped Newton step fails or increases the residual"
            break
    mult = np.linalg.eigvals(F.jacobian(x, u, p, controls=()).dx_dx)
    return _cycle(F, m.named("state", x), u, p, mult[np.argsort(-np.abs(mult))], res, status, message)


# -- the controller's model of the step ----------------------------------------------------
def kuo_cycle_family(nominal: NominalCycle, speeds: Sequence[float], speed: float, k: float = 2.11,
                     substep: float = 0.004) -> dict[float, NominalCycle]:
    """The branch of Kuo passive-swing cycles through ``nominal`` at ``speeds``: natural-parameter
    continuation in speed (F(x, P) = x has one free parameter, 3.5.1), each member solved by
    :func:`kuo_nominal_cycle` from its neighbour, in substeps of at most ``substep`` in speed
    (near a crossing of two branches a longer step may converge to the other branch).

    Parameters
    ----------
    nominal : NominalCycle
        A solved cycle of the branch, at ``speed``.
    speeds : sequence of float
        The speeds wanted; those above ``speed`` are followed upwards from ``nominal``, those
        below downwards, each side up to its first speed that does not solve.
    speed : float
        The speed ``nominal`` was solved at.
    k : float
        The hip spring constant (3.5.1: 2.11), as ``nominal``'s.
    substep : float
        The longest continuation step in speed, > 0.

    Returns
    -------
    dict of float to NominalCycle
        The members reached, by speed (``nominal`` at ``speed``), in increasing speed.

    See Also
    --------
    kuo_nominal_cycle : the cycle the family continues from.
    continuation : the generic continuation of cycles in a control.

    Examples
    --------
    >>> from stepmap.optim import kuo_cycle_family, kuo_nominal_cycle
    >>> nominal = kuo_nominal_cycle(0.41)
    >>> family = kuo_cycle_family(nominal, [0.40, 0.42], speed=0.41)
    >>> sorted(family) == [0.40, 0.41, 0.42] and all(c.ok for c in family.values())
    True
    """
    if not nominal.ok:
        raise InputError(f"nominal: a solved cycle is needed to continue from, got status {nominal.status}")
    if not (np.isfinite(substep) and substep > 0):
        raise InputError(f"substep must be positive, got {substep}")
    speeds = np.asarray(speeds, dtype=float)
    family = {}
    for side in (speeds[speeds > speed], speeds[speeds < speed][::-1]):
        prev, v_prev = nominal, speed
        for v in side:
            for w in np.linspace(v_prev, v, 1 + max(1, int(np.ceil(abs(v - v_prev) / substep))))[1:]:
                c = kuo_nominal_cycle(float(w), k, push_guess=prev.controls[PUSH], guess=prev.state)
                if not c.ok:
                    break
                prev = c
            if not c.ok:
                break
            family[float(v)] = c
            v_prev = v
    family[float(speed)] = nominal
    return dict(sorted(family.items()))


class EnergyMap:
    """theta_dot_{k+1}^2 predicted by eqs 2.12-2.13 (3.10-3.11), h = 0, with derivatives, for
    rows of (theta_dot_k, controls); from the model's generated step constants.  Evaluated in
    compiled chunks of ``CHUNK`` rows (a controller calls it a few dozen times per step)."""

    CHUNK = 16

    def __init__(self, model: GeneratedModel, parameters: np.ndarray):
        self.model = model
        self.parameters = np.asarray(parameters, dtype=float)
        self._rate = model.state_names.index(RATE)
        self._f = _energy_functions(model)

    def evaluate(self, theta_dot: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, ...]:
        """(E, dE/du (n, nu), dE/dtheta_dot (n,), d2E/du2 (n, nu, nu)) for n rows."""
        m, k = self.model, self.CHUNK
        theta_dot = np.atleast_1d(np.asarray(theta_dot, dtype=float))
        U = np.asarray(U, dtype=float).reshape(theta_dot.size, m.nu)
        n = theta_dot.size
        n_pad = -(-n // k) * k
        X = np.zeros((m.nx, n_pad))
        X[self._rate, :n] = theta_dot
        X[self._rate, n:] = theta_dot[-1] if n else -0.1
        Up = np.vstack([U, np.repeat(U[-1:], n_pad - n, axis=0)]).T if n else np.zeros((m.nu, n_pad))
        P = np.repeat(self.parameters[:, None], k, axis=1)
        parts = [self._f(X[:, i:i + k], Up[:, i:i + k], P) for i in range(0, n_pad, k)]
        E, dU, dX, H = (np.concatenate([p[j] for p in parts]) for j in range(4))
        nu = m.nu
        return (E[:n], dU.reshape(n_pad, nu)[:n], dX.reshape(n_pad, m.nx)[:n, self._rate],
                H.reshape(n_pad, nu, nu)[:n])

    def theta_dot_next(self, theta_dot, U) -> np.ndarray:
        """The predicted next mid-stance rate (negative; NaN where the walker does not get there)."""
        E = self.evaluate(theta_dot, U)[0]
        return np.where(E > 0, -np.sqrt(np.abs(E)), np.nan)


def _energy_functions(model: GeneratedModel):
    """The energy map and its derivatives over CHUNK rows (built once per model and process):
    compiled through ctypes when a compiler is available, else the CasADi virtual machine;
    returns flat column-major arrays."""
    return registry.get("energy_map", model, (), lambda: _build_energy_functions(model))


def _build_energy_functions(model: GeneratedModel):
    from ..core.compile import native

    idx = model.meta.constants.index(ENERGY_CONSTANT)
    x, u, p = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("p", model.np)
    e = model.functions["constants"](x, u, p)[idx]
    du = ca.jacobian(e, u)
    outs = [ca.densify(v) for v in (e, du, ca.jacobian(e, x), ca.jacobian(du, u))]
    f = ca.Function("energy_map", [x, u, p], outs)
    fm = f.map(EnergyMap.CHUNK, "serial")
    fast = native([fm], f"{model.module}_energy_map") if os.environ.get("STEPMAP_JIT", "1") != "0" else None
    if fast is not None:
        return fast[fm.name()]
    return lambda *a: [np.asarray(r).ravel(order="F") for r in fm(*a)]


def _bracketed_newton(fun, lo, hi, iterations: int = 60, tol: float = 1e-14):
    """Roots of fun on [lo, hi] per row (fun(lo), fun(hi) of opposite signs): Newton, falling back
    to bisection whenever a step leaves the bracket.  fun(u) -> (value, derivative)."""
    lo, hi = lo.astype(float).copy(), hi.astype(float).copy()
    f_lo = fun(lo)[0]
    x = 0.5 * (lo + hi)
    for _ in range(iterations):
        f, d = fun(x)
        left = np.sign(f) == np.sign(f_lo)
        lo, f_lo = np.where(left, x, lo), np.where(left, f, f_lo)
        hi = np.where(left, hi, x)
        with np.errstate(divide="ignore", invalid="ignore"):
            xn = x - f / d
        bad = ~np.isfinite(xn) | (xn <= np.minimum(lo, hi)) | (xn >= np.maximum(lo, hi))
        xn = np.where(bad, 0.5 * (lo + hi), xn)
        done = np.abs(xn - x) < tol
        x = xn
        if done.all():
            break
    return x


@dataclass(frozen=True)
class ControlSolution:
    """Controls for each measured row; ``exact`` is False where the condition could not be met
    and the control was saturated at the nearest achievable value (or NaN if not allowed)."""

    controls: np.ndarray          # (n, nu)
    target: np.ndarray            # (n,) the theta_dot_{k+1} aimed at
    predicted: np.ndarray         # (n,) the energy map's theta_dot_{k+1} with these controls
    exact: np.ndarray             # (n,) bool


class WalkerController:
    """Base: a nominal cycle, the control modulated, and the plant parameters to use."""

    def __init__(self, cycle: NominalCycle, control: str = FOOT, belief: Mapping[str, float] | None = None):
        self.F = walker_model(cycle.model)
        m = self.F.model
        if control not in (FOOT, PUSH) or control not in m.control_names:
            allowed = [c for c in (FOOT, PUSH) if c in m.control_names]
            raise InputError(f"control must be one of {allowed} for {m.name}, got {control!r}")
        if not cycle.ok:
            raise InputError(f"cycle: the nominal cycle did not converge ({cycle.status})")
        self.cycle = cycle
        self.control = control
        self.index = m.control_names.index(control)
        self.nominal = m.control_vector(cycle.controls)
        self.theta_dot_0 = cycle.state[RATE]
        self.belief = dict(belief or {})
        self.energy = EnergyMap(m, m.parameter_vector(self.cycle.controlled_parameters(**self.belief)))

    @property
    def model(self) -> GeneratedModel:
        return self.F.model

    def parameters(self, **overrides: float) -> np.ndarray:
        """Plant parameters for this controller's steps (the true model, not the belief)."""
        return self.model.parameter_vector(self.cycle.controlled_parameters(**overrides))

    def _rates(self, measured) -> np.ndarray:
        X = np.atleast_2d(np.asarray(measured, dtype=float))
        if X.ndim != 2 or X.shape[1] != self.model.nx:
            raise InputError(f"measured must have {self.model.nx} columns {self.model.state_names}, "
                             f"got shape {np.shape(measured)}")
        return X[:, self.model.state_names.index(RATE)]

    def solve(self, measured) -> ControlSolution:
        raise NotImplementedError

    def __call__(self, measured) -> np.ndarray:
        """(n, nx) measured section states -> (n, nu) controls (the rollout interface)."""
        return self.solve(measured).controls


class PassiveController(WalkerController):
    """No control: the hip torque is off and the swing leg is passive."""

    def __init__(self, cycle: NominalCycle):
        super().__init__(cycle, FOOT)

    def parameters(self, **overrides: float) -> np.ndarray:
        return self.model.parameter_vector({**self.cycle.parameters, "actuated": 0.0, **overrides})

    def solve(self, measured) -> ControlSolution:
        thd = self._rates(measured)
        U = np.repeat(self.nominal[None, :], thd.size, axis=0)
        return ControlSolution(U, np.full(thd.size, np.nan), np.full(thd.size, np.nan), np.ones(thd.size, bool))


class OCLFController(WalkerController):
    """Eq 2.18 (foot placement; 3.17 with push-off fixed at P_0) or eq 3.19 (push-off, foot
    placement fixed at phi_0^-): the control that gives theta_dot_{k+1} - theta_dot_0 =
    sqrt(1 - c) (theta_dot_k - theta_dot_0) under the energy map; c = 1 is one-step dead-beat.

    ``belief`` overrides the parameters of the controller's model (e.g. gamma = 0.01 for the
    model-error study, Fig. 6).  Where the condition cannot be met (too slow to be sped up that
    much, or a push-off that would have to pull), ``infeasible="saturate"`` takes the achievable
    control nearest to it and ``"fail"`` returns NaN (the rollout then fails with SOLVER_FAILED).

    Parameters
    ----------
    cycle : NominalCycle
        The reference cycle (:func:`passive_cycle`, :func:`kuo_nominal_cycle`).
    c : float
        The decay: V shrinks by (1 - c) per step, in (0, 1].
    control : {"phi_minus", "P"}
        Foot placement or push-off.
    belief : mapping, optional
        Parameters the controller believes (its model), overriding the cycle's.
    infeasible : {"saturate", "fail"}
        What to do where the condition cannot be met.

    See Also
    --------
    EigenvalueController : the linear controller it is compared with.
    rollout : runs it on the exact step map.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> import numpy as np
    >>> cycle = so.passive_cycle()
    >>> ctl = so.OCLFController(cycle, c=1.0)
    >>> x0 = np.array([[-0.5, cycle.state["phi"], cycle.state["phi_dot"]]])
    >>> run = so.rollout(ctl.F, ctl, x0, 2, parameters=ctl.parameters())
    >>> bool(abs(run.states[0, 1, 0] - cycle.state["theta_dot"]) < 1e-8)
    True
    """

    def __init__(self, cycle: NominalCycle, c: float, control: str = FOOT,
                 belief: Mapping[str, float] | None = None, infeasible: str = "saturate"):
        super().__init__(cycle, control, belief)
        self.c = check_alpha(c, "c")
        if infeasible not in ("saturate", "fail"):
            raise InputError(f"infeasible must be 'saturate' or 'fail', got {infeasible!r}")
        self.infeasible = infeasible
        self.rate = float(np.sqrt(1.0 - self.c))

    def _fun(self, thd, U):
        j = self.index

        def fun(v):
            Ut = U.copy()
            Ut[:, j] = v
            E, dU, _, H = self.energy.evaluate(thd, Ut)
            return E, dU[:, j], H[:, j, j]
        return fun

    def solve(self, measured) -> ControlSolution:
        thd = self._rates(measured)
        n = thd.size
        target = self.theta_dot_0 + self.rate * (thd - self.theta_dot_0)
        want = np.where(target < 0, target**2, np.nan)
        U = np.repeat(self.nominal[None, :], n, axis=0)
        fun = self._fun(thd, U)
        if self.control == FOOT:
            # E(phi^-) rises from phi^- = 0 (the slope's gain) to a peak, then falls (collision
            # loss); the nominal cycle is on the falling branch: solve there
            lo, hi = np.full(n, FOOT_LIMIT), np.full(n, -1e-9)
            d_lo, d_hi = fun(lo)[1], fun(hi)[1]
            has_peak = np.sign(d_lo) != np.sign(d_hi)
            peak = np.where(has_peak, _bracketed_newton(lambda v: fun(v)[1:], lo, hi), hi)
            top, bottom = fun(peak)[0], fun(lo)[0]
            a, b = lo, peak
        else:
            # push-off only adds speed (eq 3.5 with phi^- < 0): E rises with P >= 0
            a, b = np.zeros(n), np.full(n, PUSH_LIMIT)
            bottom, top = fun(a)[0], fun(b)[0]
        inside = (want >= bottom) & (want <= top)
        root = _bracketed_newton(lambda v: (lambda r: (r[0] - want, r[1]))(fun(v)), a, b) if inside.any() else a
        if self.control == FOOT:
            nearest = np.where(want > top, peak, lo)
        else:
            nearest = np.where(want < bottom, a, b)
        value = np.where(inside, root, nearest if self.infeasible == "saturate" else np.nan)
        U[:, self.index] = value
        pred = self.energy.theta_dot_next(thd, np.nan_to_num(U))
        return ControlSolution(U, target, np.where(np.isfinite(value), pred, np.nan), inside)


A_VARIANTS = ("energy", "passive")


class EigenvalueController(WalkerController):
    """Pole placement (eqs 2.21-2.23): u = u_0 - K (theta_dot_k - theta_dot_0), K = (A - sqrt(1 - c)) / B.

    B = d theta_dot_{k+1} / d u of the energy map at the nominal cycle (thesis: B = -0.4026 for
    foot placement at gamma = 0.009).  Two A's, both by automatic differentiation:

    * ``A="energy"``: d theta_dot_{k+1} / d theta_dot_k of the same energy map (0.8479).  With the
      inner loop on, the controlled step map's theta_dot is this map (the stance dynamics do not
      see the swing leg and the swing trajectory restarts from the measured state), so this K
      places the linearised closed-loop eigenvalue of the actual controlled walker at sqrt(1 - c).
    * ``A="passive"``: the (0, 0) entry of the full passive step map's Jacobian (the swing angle
      free, thesis A = 0.3711), which mixes in the passive swing leg's response.  Used with the
      energy map's B as printed in the thesis it gives a much smaller ``|K|``, and the controlled
      walker's eigenvalue is then A_energy - B K (0.79 for c = 0.9), not sqrt(1 - c).

    Parameters
    ----------
    cycle : NominalCycle
        The reference cycle.
    c : float
        The target decay: the closed-loop eigenvalue is sqrt(1 - c), c in (0, 1].
    control : {"phi_minus", "P"}
        Foot placement or push-off.
    A : {"energy", "passive"}
        Which A the gain uses (above).

    See Also
    --------
    OCLFController : the nonlinear controller of the same energy map.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> import numpy as np
    >>> cycle = so.passive_cycle()
    >>> ctl = so.EigenvalueController(cycle, c=0.5)
    >>> x0 = np.array([[-0.07, cycle.state["phi"], cycle.state["phi_dot"]]])
    >>> so.rollout(ctl.F, ctl, x0, 3, parameters=ctl.parameters()).survived.tolist()
    [True]
    """

    def __init__(self, cycle: NominalCycle, c: float, control: str = FOOT, A: str = "energy"):
        super().__init__(cycle, control)
        self.c = check_alpha(c, "c")
        if A not in A_VARIANTS:
            raise InputError(f"A must be one of {A_VARIANTS}, got {A!r}")
        E, dU, dX, _ = self.energy.evaluate(np.array([self.theta_dot_0]), self.nominal[None, :])
        F0 = -np.sqrt(E[0])
        self.B = float(dU[0, self.index] / (2 * F0))
        self.A_energy = float(dX[0] / (2 * F0))
        m = self.model
        J = self.F.jacobian(m.state_vector(cycle.state), self.nominal, m.parameter_vector(cycle.parameters),
                            controls=())
        self.A_passive = float(J.dx_dx[m.state_names.index(RATE), m.state_names.index(RATE)])
        self.A = self.A_energy if A == "energy" else self.A_passive
        self.K = (self.A - np.sqrt(1.0 - self.c)) / self.B

    def solve(self, measured) -> ControlSolution:
        thd = self._rates(measured)
        U = np.repeat(self.nominal[None, :], thd.size, axis=0)
        U[:, self.index] = self.nominal[self.index] - self.K * (thd - self.theta_dot_0)
        target = self.theta_dot_0 + (self.A - self.B * self.K) * (thd - self.theta_dot_0)
        return ControlSolution(U, target, self.energy.theta_dot_next(thd, U), np.ones(thd.size, bool))


def closed_loop_multipliers(controller: WalkerController, eps: float = 1e-6) -> np.ndarray:
    """Eigenvalues of the controlled step map at the nominal cycle (largest modulus first):
    dx'/dx + dx'/du du/dx with the step map's Jacobians by AD and du/dx by central differences
    of the controller (it may solve a root problem)."""
    F, m = controller.F, controller.model
    x0 = m.state_vector(controller.cycle.state)
    u0 = controller(x0[None, :])[0]
    J = F.jacobian(x0, u0, controller.parameters())
    if not J.result.ok:
        raise InputError(f"the controlled step at the nominal cycle fails ({J.result.failure.name})")
    dudx = np.empty((m.nu, m.nx))
    for i in range(m.nx):
        e = np.zeros(m.nx)
        e[i] = eps
        dudx[:, i] = (controller((x0 + e)[None, :])[0] - controller((x0 - e)[None, :])[0]) / (2 * eps)
    mult = np.linalg.eigvals(J.dx_dx + J.dx_du @ dudx)
    return mult[np.argsort(-np.abs(mult))]


def belief_shortfall(cycle, believed_gamma: float) -> float:
    """theta_dot_1 - theta_dot_0 after one dead-beat step from the fixed point when the controller's
    energy map uses ``believed_gamma`` (the plant keeps the cycle's slope)."""
    ctl = OCLFController(cycle, 1.0, belief={"gamma": believed_gamma})
    x0 = np.array([[cycle.state["theta_dot"], cycle.state["phi"], cycle.state["phi_dot"]]])
    step = ctl.F.batch(x0, ctl(x0), ctl.parameters())
    return float(step.next_state[0, 0] - x0[0, 0])


__all__ = ["belief_shortfall", "NominalCycle", "passive_cycle", "kuo_nominal_cycle", "kuo_cycle_family", "EnergyMap", "ControlSolution",
           "WalkerController", "PassiveController", "OCLFController", "EigenvalueController",
           "closed_loop_multipliers", "walker_model"]
