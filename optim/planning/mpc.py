"""Step-level nonlinear MPC across stepping stones (thesis 7.3.4, eq 7.3; 7.4.3).

At an apex (state z_0 = (xdot, y), position x_0) the planner solves eq 7.3 over a distance d:

    min_{N, u_i}  sum_i E_i / (m g d) + sum_i C_terrain(x_ci)
    s.t.  z_i = F(z_{i-1}, u_i)  (exact map or surrogate),  u_min <= u_i <= u_max,
          sum_i L_i = d  (x_N = x_0 + d),  L_min <= L_i <= L_max,  z_min <= z_i <= z_max,
          ydot at take-off >= v_min  (rule 3 of 7.4.1 with a margin),
          success log-odds >= threshold  (surrogate with a success classifier only)

with the step count N in an outer loop (every N that the step-length bounds allow) and the
controls, apex states (multiple shooting) and hence the footholds in the inner NLP.  The foothold
of step i is exact in closed form for either model: the body falls from the apex for
sqrt(2 (y - cos theta)) and the foot lands sin(theta) ahead, x_ci = x_{i-1} + xdot_{i-1}
sqrt(2 (y_{i-1} - cos theta_i)) + sin theta_i.  The inner NLP (:class:`PlanNLP`) goes to IPOPT;
:class:`~stepmap.optim.planning.realtime.RealTimePlanner` solves the same NLPs online.

:func:`run_mpc` plans at each apex over ``horizon`` (or to the goal when it is nearer), applies the
first step with the exact map and repeats to the goal; :func:`run_baseline` plans the whole terrain
at once (x_N = the goal) with the exact map and executes the plan.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import statistics
import time
from dataclasses import dataclass, field
from typing import Iterable, Iterator, Sequence

import casadi as ca
import numpy as np

from ...errors import InputError
from ...failures import Failure
from ...status import Status
from .planning_model import PlanningModel
from ..core.step_map import StepMap, step_map
from .terrain import TerrainCost, distance_to

CONTROL_NAMES = ("theta", "Pb", "Pt")


def _interval(name: str, v) -> tuple[float, float]:
    lo, hi = (float(a) for a in v)
    if not (np.isfinite(lo) and np.isfinite(hi) and lo <= hi):
        raise InputError(f"PlannerSettings.{name} must be finite (lower, upper) with lower <= upper, got {v}")
    return lo, hi


@dataclass(frozen=True)
class PlannerSettings:
    """Bounds of eq 7.3 and solver settings.  Control and state bounds default to the range of
    the 7.4.2.1 data (where the surrogate is valid); the step-length bounds are the planner's
    (the thesis states that there are such bounds, not their values).  ``outer``: the loop over N
    tries every N ("all"), or, once there is a previous plan, N near its N ("local", see
    :meth:`Planner._local_search`).  ``clearance``: an inner solution whose first foothold is closer than
    ``clearance`` times the terrain cost's margin to a stone's edge, or with any foothold off the
    stones (a poor local minimum of the terrain cost), is rejected and the next start tried.  ``goal_tolerance``: an MPC
    run ends at an apex this close to the goal; a last step shorter than step_length[0] is allowed
    to get there.  ``time_unit``: seconds per unit of the model's time, sqrt(l0 / g) with
    l0 = 1 m and g = 9.81 m/s^2 (thesis 4.3.5), for a step's duration in seconds."""

    horizon: float = 4.0
    step_length: tuple[float, float] = (0.5, 2.0)
    takeoff_speed_min: float = 0.15
    max_steps: int = 30
    theta: tuple[float, float] = (0.035, 0.7854)
    Pb: tuple[float, float] = (0.0, 7.0)
    Pt: tuple[float, float] = (0.0, 7.0)
    xdot: tuple[float, float] = (0.5, 2.0)
    y: tuple[float, float] = (1.01, 1.5)
    solver: str = "ipopt"
    outer: str = "local"
    clearance: float = 0.5
    goal_tolerance: float = 0.25
    tol: float = 1e-8
    max_iter: int = 200
    ipopt: dict = field(default_factory=dict)      #: extra IPOPT options (name without "ipopt.")
    time_unit: float = 1 / math.sqrt(9.81)

    def __post_init__(self):
        for nm in ("step_length", "theta", "Pb", "Pt", "xdot", "y"):
            _interval(nm, getattr(self, nm))
        if not (np.isfinite(self.goal_tolerance) and self.goal_tolerance >= 0):
            raise InputError(f"PlannerSettings.goal_tolerance must be >= 0, got {self.goal_tolerance}")
        if not 0 <= self.clearance <= 1:
            raise InputError(f"PlannerSettings.clearance must be in [0, 1], got {self.clearance}")
        if not (np.isfinite(self.horizon) and self.horizon > 0):
            raise InputError(f"PlannerSettings.horizon must be > 0, got {self.horizon}")
        if self.step_length[0] <= 0:
            raise InputError(f"PlannerSettings.step_length lower bound must be > 0, got {self.step_length}")
        if self.outer not in ("all", "local"):
            raise InputError(f"PlannerSettings.outer must be 'all' or 'local', got {self.outer!r}")
        if self.solver != "ipopt":
            raise InputError(f"PlannerSettings.solver must be 'ipopt' (the real-time SQP is RealTimePlanner), "
                             f"got {self.solver!r}")
        if self.max_steps < 1:
            raise InputError(f"PlannerSettings.max_steps must be >= 1, got {self.max_steps}")
        if self.y[0] <= 1.0:
            raise InputError(f"PlannerSettings.y lower bound must exceed 1 (rule 4 of 7.4.1), got {self.y}")

    @classmethod
    def from_model(cls, model, **overrides) -> "PlannerSettings":
        """The configuration for a generated model (``stepmap.optim.core.model.Model``): the control
        ranges (defaults: the 7.4.2.1 data box, or ``overrides``) clipped into the bounds the model
        declares for theta, Pb, Pt.  The one place where the planner's model-specific numbers meet
        the model's declaration.  Raises ValueError when a range lies outside the declared bounds."""
        cfg = cls(**overrides)
        declared = {q.name: (q.lower, q.upper) for q in model.controls}
        missing = [n for n in CONTROL_NAMES if n not in declared]
        if missing:
            raise InputError(f"PlannerSettings.from_model: model {model.name!r} has no controls {missing} "
                             f"(has {list(declared)})")
        ranges = {}
        for n in CONTROL_NAMES:
            lo, hi = getattr(cfg, n)
            dlo, dhi = declared[n]
            clipped = (max(lo, dlo), min(hi, dhi))
            if clipped[0] > clipped[1]:
                raise InputError(f"PlannerSettings.{n} {(lo, hi)} lies outside the bounds {declared[n]} that "
                                 f"model {model.name!r} declares")
            ranges[n] = clipped
        return dataclasses.replace(cfg, **ranges)

    @property
    def u_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([self.theta[0], self.Pb[0], self.Pt[0]]), np.array([self.theta[1], self.Pb[1], self.Pt[1]])

    @property
    def z_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([self.xdot[0], self.y[0]]), np.array([self.xdot[1], self.y[1]])


def foothold(x, z, u):
    """Where the foot lands: x + xdot sqrt(2 (y - cos theta)) + sin theta (numpy or CasADi)."""
    symbolic = any(isinstance(v, (ca.SX, ca.MX)) for v in (x, z, u))
    lib = ca if symbolic else np
    return x + z[0] * lib.sqrt(2 * (z[1] - lib.cos(u[0]))) + lib.sin(u[0])


def solver_status(stats: dict) -> Status:
    """The :class:`Status` of a CasADi nlpsol solve from its ``stats()`` (IPOPT or sqpmethod)."""
    if stats.get("success"):
        return Status.SOLVED
    message = str(stats.get("return_status", ""))
    if "Maximum_Iterations" in message or "Max_Iter" in message:
        return Status.MAX_ITERATIONS
    if "Infeasible" in message:
        return Status.INFEASIBLE
    return Status.FAILED


@dataclass(frozen=True)
class Candidate:
    """One inner solve of the outer loop over N (or one real-time attempt): its status, the
    solver's own message, the cost (inf unless ok), seconds and iterations."""

    steps: int
    status: Status
    message: str
    cost: float
    seconds: float
    iterations: int

    @property
    def ok(self) -> bool:
        return self.status is Status.SOLVED


@dataclass(frozen=True)
class Plan:
    """The chosen solution of eq 7.3 from one apex (``status`` SOLVED, or why not); ``multipliers``:
    the solver's bound and constraint multipliers [lam_x, lam_g] (for warm starts), if any."""

    steps: int
    controls: np.ndarray        # (N, 3) theta, Pb, Pt
    states: np.ndarray          # (N + 1, 2) apex states, z_0 first
    positions: np.ndarray       # (N + 1,) apex positions
    footholds: np.ndarray       # (N,)
    energies: np.ndarray        # (N,)
    cost: float
    terrain_cost: float
    distance: float
    status: Status
    seconds: float              # the whole outer loop
    candidates: tuple[Candidate, ...]
    solver: str
    model: str
    multipliers: np.ndarray | None = None
    preparation: float = 0.0    # seconds spent on it before its apex (a real-time planner's prepare)

    @property
    def ok(self) -> bool:
        return self.status is Status.SOLVED

    @property
    def mcot(self) -> float:
        return float(np.sum(self.energies) / self.distance)


@dataclass(frozen=True)
class InnerSolve:
    """One solve of a :class:`PlanNLP`: the (scaled) decision vector, its status, the solver's
    own message, iterations, seconds and the multipliers [lam_x, lam_g]."""

    w: np.ndarray
    status: Status
    message: str
    iterations: int
    seconds: float
    multipliers: np.ndarray | None

    @property
    def ok(self) -> bool:
        return self.status is Status.SOLVED


class AssembledHessian(ca.Callback):
    """The Hessian of a :class:`PlanNLP`'s Lagrangian as a CasADi function (x, p, lam_f, lam_g)
    -> H for the solvers' ``hess_lag`` option: the steps' weighted second derivatives from the
    model's ``output_hessians`` at the steps' inputs, weighted by the Lagrangian's coefficients
    of their outputs (``inputs``), then ``assemble`` (:meth:`PlanNLP.hessian`)."""

    def __init__(self, name: str, assemble: ca.Function, inputs: ca.Function, output_hessians):
        ca.Callback.__init__(self)
        self.assemble, self.inputs, self.output_hessians = assemble, inputs, output_hessians
        self.construct(name, {})

    def get_n_in(self):
        return 4

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ("x", "p", "lam_f", "lam_g")[i]

    def get_name_out(self, i):
        return "hess_gamma_x_x"

    def get_sparsity_in(self, i):
        return self.assemble.sparsity_in(i)

    def get_sparsity_out(self, i):
        return self.assemble.sparsity_out(0)

    def eval(self, arg):
        V, C = (np.asarray(a, dtype=float) for a in self.inputs(*arg))
        W = np.transpose(self.output_hessians(V, C), (0, 2, 1)).ravel()     # each block column-major
        return [self.assemble(arg[0], arg[1], arg[2], arg[3], W)]


class PlanNLP:
    """The NLP of eq 7.3 for a fixed N, in stage order (the layout of an optimal control problem,
    which structure-exploiting QP solvers such as HPIPM read: variables [x_0 u_0 x_1 u_1 ... x_N],
    constraints [gap_0 lincon_0 gap_1 lincon_1 ... lincon_N]).

    Stage i (0 <= i < N) holds the controls u_{i+1} of step i + 1 and, after them, the state
    reached by that step: the apex state z_{i+1} and the apex position X_{i+1} relative to x_0
    (multiple-shooting variables, so that the Hessian is block-diagonal by stage); the state before
    the first step, (z_0, 0), is the parameter.  Decision vector [u_1 z_1 X_1 u_2 z_2 X_2 ...],
    divided by ``scale``; parameters [xdot_0, y_0, x_0, d] and the terrain's bump edges
    (:meth:`parameters`, :meth:`~stepmap.optim.planning.terrain.TerrainCost.parameters`: the NLP,
    and its compiled C, serve every terrain with as many gap slots).  The constraints of stage i: the gap
    (F(z_i, u_{i+1}) - z_{i+1}, X_i + L_{i+1} - X_{i+1}), then the step length L_{i+1}, the
    take-off speed and the model's margin, all functions of stage i alone; the terminal row
    X_N - d last.  ``rows`` names the constraint rows of each kind."""

    STAGE = 6                                     #: variables per stage: controls (3), z (2), X (1)

    def __init__(self, model: PlanningModel, cost: TerrainCost, cfg: PlannerSettings, N: int):
        S = model.symbolic
        self.N, self.cfg, self.model, self.cost = N, cfg, model, cost
        # decision variables scaled to O(1): the forces by their upper bounds
        ul, uu = cfg.u_bounds
        self.scale = np.tile(np.concatenate([np.maximum(np.abs(uu), 1.0), np.ones(3)]), N)
        w, p = S.sym("w", self.STAGE * N), S.sym("p", 4 + 2 * cost.gap_slots)
        k = 1 if model.has_margin else 0
        if model.batch is None:
            f, g, gaps, energy, feet, X, _, kinds = self._transcribe(w, p, model.steps)
        else:                                     # three calls: inputs, the batch of steps, the rest
            inputs, rest, kinds = self._staged()
            f, g, gaps, energy, feet, X = rest(w, p, model.batch(N)(inputs(w, p)))
            feet = [feet]                         # the footholds as one column, as info stacks them
        #: the rows of g of each kind of constraint (index arrays: the kinds interleave by stage)
        self.rows = {name: np.flatnonzero(kinds == name) for name in
                     ("dynamics", "positions", "terminal", "step_length", "takeoff_speed", "margin")}
        self.w, self.p, self.f, self.g = w, p, f, g
        self.info = ca.Function("info", [w, p], [f, gaps, energy, ca.vertcat(*feet), p[2] + X])
        self._g = ca.Function("g", [w, p], [g])
        n, self.stage_rows = len(kinds), 5 + k             #: constraint rows per stage (the terminal row apart)
        self.lbg, self.ubg = np.zeros(n), np.zeros(n)           # dynamics, positions, terminal: equalities
        rows = self.rows
        self.lbg[rows["step_length"]], self.ubg[rows["step_length"]] = cfg.step_length
        self.lbg[rows["takeoff_speed"]], self.ubg[rows["takeoff_speed"]] = cfg.takeoff_speed_min, np.inf
        self.ubg[rows["margin"]] = np.inf
        zl, zu = cfg.z_bounds
        self.lbx = np.tile(np.concatenate([ul, zl, [-np.inf]]), N) / self.scale
        self.ubx = np.tile(np.concatenate([uu, zu, [np.inf]]), N) / self.scale
        self._solver = None
        self._hessians: dict[tuple, ca.Function] = {}

    def parameters(self, z0, x0: float, distance: float) -> np.ndarray:
        """The NLP's parameter vector for apex ``z0`` at ``x0`` over ``distance`` on its terrain."""
        return np.concatenate([[float(z0[0]), float(z0[1]), float(x0), float(distance)], self.cost.parameters()])

    def _transcribe(self, w, p, steps):
        """f, g and their parts for decision vector ``w`` and parameters ``p`` (SX or MX), with
        ``steps(zs, us) -> [(z_next, energy, step_length, t_rise, margin), ...]`` the model's
        outputs for the steps from the apex states ``zs`` with controls ``us`` (multiple
        shooting: every step's inputs are known before any is taken).  Returns (f, g, gaps,
        energy, feet, X, v, kinds): v the steps' inputs (z_{i-1}, u_i)."""
        N, k = self.N, 1 if self.model.has_margin else 0
        wp = ca.reshape(w * ca.DM(self.scale), self.STAGE, N)
        U, Z, X = wp[:3, :], wp[3:5, :], wp[5, :].T
        zs, us = [p[:2]] + [Z[:, i] for i in range(N - 1)], [U[:, i] for i in range(N)]
        outputs = steps(zs, us)
        z_prev, X_prev, d = p[:2], 0, p[3]
        energy, gaps, g, feet, v, kinds = 0, 0, [], [], [], []
        for i in range(N):
            zn, e, L, tr, mg = outputs[i]
            v.append(ca.vertcat(z_prev, U[:, i]))
            xc = foothold(p[2] + X_prev, z_prev, U[:, i])
            feet.append(xc)
            gaps = gaps + self.cost.casadi(xc, p[4:])
            energy = energy + e
            g += [zn - Z[:, i], X_prev + L - X[i], L, tr] + ([mg] if k else [])
            kinds += ["dynamics", "dynamics", "positions", "step_length", "takeoff_speed"] + ["margin"] * k
            X_prev, z_prev = X[i], Z[:, i]
        g.append(X[N - 1] - d)
        kinds.append("terminal")
        return energy / d + gaps, ca.vertcat(*g), gaps, energy, feet, X, v, np.array(kinds)

    def _stepless(self):
        """The transcription in SX with the steps' outputs as symbols: (w, p, Y, its
        :meth:`_transcribe` outputs), Y (5, N) the outputs (z_next, energy, step_length, t_rise)
        of step i in column i."""
        w, p = ca.SX.sym("w", self.STAGE * self.N), ca.SX.sym("p", 4 + 2 * self.cost.gap_slots)
        Y = ca.SX.sym("Y", 5, self.N)
        margin = self.model.margin
        out = self._transcribe(w, p, lambda zs, us: [
            (Y[:2, i], Y[2, i], Y[3, i], Y[4, i], margin(z, u) if self.model.has_margin else 1)
            for i, (z, u) in enumerate(zip(zs, us))])
        return w, p, Y, out

    def _staged(self) -> tuple[ca.Function, ca.Function, np.ndarray]:
        """For a model whose steps come in one batch (the exact map's compiled callback): the NLP
        as (w, p) -> V, the steps' inputs (5, N), and (w, p, Y) -> (f, g, gaps, energy, feet, X),
        both SX functions, so that the NLP's MX graph is three calls (inputs, the batch, the
        rest) instead of the terrain cost's and constraints' MX operations, which CasADi's
        virtual machine interpreted one by one: the NLP's values at N = 6 took 0.33 ms instead of
        0.39-0.68."""
        w, p, Y, (f, g, gaps, energy, feet, X, v, kinds) = self._stepless()
        inputs = ca.Function("step_inputs", [w, p], [ca.horzcat(*v)])
        rest = ca.Function("stepless", [w, p, Y], [f, g, gaps, energy, ca.vertcat(*feet), X])
        return inputs, rest, kinds

    def hessian(self, triangular: bool = False, reuse: float | None = None) -> ca.Function | None:
        """The Hessian of the Lagrangian, (x, p, lam_f, lam_g) -> H (its upper triangle if
        ``triangular``, as IPOPT takes it), from the model's compiled second derivatives
        (:attr:`~stepmap.optim.planning.planning_model.PlanningModel.output_hessians`, lagged
        ones reused within ``reuse``, None: the model's radius); None when the model has none
        (the solvers then differentiate the NLP twice by AD).

        The Lagrangian lam_f f + lam_g' g is linear in each step's outputs y_i = (z_next,
        energy, step_length, t_rise) with coefficients c_i = dL/dy_i that depend on the
        multipliers and d alone, so its Hessian is the Hessian of everything else (terrain cost,
        footholds, margin: by AD of SX) plus sum_i A_i' W_i A_i, with W_i = d2(c_i'y_i)/dv_i2
        the model's ``output_hessians`` and v_i = A_i w + b the inputs of step i."""
        output_hessians = self.model.output_hessians
        if output_hessians is None:
            return None
        key = ("triu" if triangular else "full", reuse)
        if key not in self._hessians:
            N = self.N
            w, p, Y, (f, g, *_, v, _) = self._stepless()
            lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g.numel())
            lagrangian = lam_f * f + ca.dot(lam_g, g)
            H = ca.hessian(lagrangian, w)[0]
            W = [ca.SX.sym(f"W{i}", 5, 5) for i in range(N)]
            c = [ca.jacobian(lagrangian, Y[:, i]).T for i in range(N)]      # free of Y: L is linear in it
            for i in range(N):
                A = ca.jacobian(v[i], w)
                H = H + A.T @ W[i] @ A
            H = ca.triu(H) if triangular else H
            assemble = ca.Function("assemble", [w, p, lam_f, lam_g, ca.vertcat(*[ca.vec(x) for x in W])], [H])
            inputs = ca.Function("step_inputs", [w, p, lam_f, lam_g], [ca.horzcat(*v), ca.horzcat(*c)])
            if reuse is not None:
                output_hessians = functools.partial(output_hessians, reuse=reuse)
            self._hessians[key] = AssembledHessian(f"hess_lag_{key[0]}", assemble, inputs, output_hessians)
        return self._hessians[key]

    @property
    def stages(self) -> dict:
        """The stage structure of the NLP as HPIPM's options: horizon N, states (none before the
        first step), controls and the other constraints per stage."""
        k = 1 if self.model.has_margin else 0
        return {"N": self.N, "nx": [0] + [3] * self.N, "nu": [3] * self.N + [0], "ng": [2 + k] * self.N + [1]}

    def lower_g(self, min_step: float | None = None) -> np.ndarray:
        """Lower constraint bounds, the steps' lower length bound replaced by ``min_step`` if given."""
        if min_step is None:
            return self.lbg
        lbg = self.lbg.copy()
        lbg[self.rows["step_length"]] = min_step
        return lbg

    def feasible(self, w: np.ndarray, p: np.ndarray, min_step: float | None = None, tol: float = 1e-7) -> bool:
        """Whether ``w`` satisfies the bounds and constraints (to ``tol``)."""
        if np.any(w < self.lbx - tol) or np.any(w > self.ubx + tol):
            return False
        g = np.asarray(self._g(w, p), dtype=float).ravel()
        lbg = self.lower_g(min_step)
        return bool(np.all(np.isfinite(g)) and np.all(g >= lbg - tol) and np.all(g <= self.ubg + tol))

    def shift_multipliers(self, multipliers: np.ndarray, steps: int) -> dict:
        """Warm-start multipliers (``lam_x0``, ``lam_g0``) for this NLP from those of a plan of
        ``steps`` steps one step earlier: its stages drop the first and repeat the last to N
        stages; the terminal row's multiplier is kept."""
        multipliers = np.asarray(multipliers, float)
        rows = self.stage_rows
        nx, ng = self.STAGE * steps, rows * steps + 1

        def shifted(block: np.ndarray, width: int) -> np.ndarray:
            stages = block.reshape(-1, width)
            stages = stages[1:] if len(stages) > 1 else stages
            if len(stages) < self.N:
                stages = np.vstack([stages, np.repeat(stages[-1:], self.N - len(stages), 0)])
            return stages[:self.N].ravel()

        lam_x, lam_g = multipliers[:nx], multipliers[nx:nx + ng]
        return {"lam_x0": shifted(lam_x, self.STAGE), "lam_g0": np.append(shifted(lam_g[:-1], rows), lam_g[-1])}

    def pack(self, U: np.ndarray, Z: np.ndarray, X: np.ndarray) -> np.ndarray:
        """Decision vector (scaled) from controls (N, 3), apex states (N, 2), positions (N,)."""
        w = np.column_stack([np.asarray(U, float).reshape(-1, 3), np.asarray(Z, float).reshape(-1, 2),
                             np.asarray(X, float).ravel()]).ravel()
        return w / self.scale

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        stages = (np.asarray(w, float) * self.scale).reshape(self.N, self.STAGE)
        return stages[:, :3], stages[:, 3:5], stages[:, 5]

    def solver(self):
        if self._solver is None:
            cfg = self.cfg
            if cfg.solver == "ipopt":
                opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.tol": cfg.tol,
                        "ipopt.max_iter": cfg.max_iter, "ipopt.constr_viol_tol": cfg.tol, "show_eval_warnings": False,
                        "calc_lam_p": False, **{f"ipopt.{k}": v for k, v in cfg.ipopt.items()}}
                if not self.model.exact_hessian:
                    opts["ipopt.hessian_approximation"] = "limited-memory"
                elif self.hessian(triangular=True) is not None:
                    opts["hess_lag"] = self.hessian(triangular=True)
                self._solver = ca.nlpsol(f"plan{self.N}", "ipopt", {"x": self.w, "p": self.p, "f": self.f, "g": self.g},
                                         opts)
            else:
                raise InputError(f"PlannerSettings.solver must be 'ipopt', got {cfg.solver!r}")
        return self._solver

    def solve(self, w0: np.ndarray, p: np.ndarray, min_step: float | None = None) -> InnerSolve:
        """One inner solve from ``w0``; ``min_step`` overrides the steps' lower length bound."""
        s = self.solver()
        lbg = self.lower_g(min_step)
        t0 = time.perf_counter()
        try:
            sol = s(x0=w0, p=p, lbx=self.lbx, ubx=self.ubx, lbg=lbg, ubg=self.ubg)
            st = s.stats()
            w = np.asarray(sol["x"], dtype=float).ravel()
            lam = np.concatenate([np.asarray(sol["lam_x"], float).ravel(), np.asarray(sol["lam_g"], float).ravel()])
            return InnerSolve(w, solver_status(st), str(st["return_status"]), int(st["iter_count"]),
                              time.perf_counter() - t0, lam)
        except RuntimeError as exc:                     # evaluation errors at the initial point
            return InnerSolve(w0, Status.FAILED, f"error: {exc}".splitlines()[0][:120], 0, time.perf_counter() - t0,
                              None)


class Planner:
    """The converged stepping-stone planner of eq 7.3: IPOPT on the N-step NLP (built once per N),
    with N chosen from the distance and the step-length bounds (7.3.2).

    Parameters
    ----------
    model : PlanningModel
        The step the plan predicts with (:func:`surrogate_model` or :func:`exact_model`).
    cost : TerrainCost
        The terrain cost of the footholds.
    settings : PlannerSettings, optional
        Horizon, bounds, weights, clearance and IPOPT options (defaults: the thesis's).

    See Also
    --------
    RealTimePlanner : the real-time SQP planner over it.
    run_mpc : runs it across a terrain.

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

    def __init__(self, model: PlanningModel, cost: TerrainCost, settings: PlannerSettings | None = None):
        self.model, self.cost, self.settings = model, cost, settings or PlannerSettings()
        self._nlps: dict[int, PlanNLP] = {}

    def nlp(self, N: int) -> PlanNLP:
        if N not in self._nlps:
            self._nlps[N] = PlanNLP(self.model, self.cost, self.settings, N)
        return self._nlps[N]

    def step_counts(self, distance: float) -> list[int]:
        """Every N with N L_min <= distance <= N L_max (the outer loop of eq 7.3)."""
        Lmin, Lmax = self.settings.step_length
        if not (np.isfinite(distance) and distance > 0):
            raise InputError(f"distance must be a positive number, got {distance}")
        if distance <= Lmin:
            raise InputError(f"horizon {distance:.4g} is shorter than one step (the shortest step is "
                             f"step_length[0] = {Lmin:g}); plan over at least {Lmin:g}")
        # N = distance / L exactly would pin every step at its bound: leave those out
        lo = max(1, math.ceil(distance / Lmax + 1e-6))
        hi = min(self.settings.max_steps, math.floor(distance / Lmin - 1e-6))
        if lo > hi:
            raise InputError(f"distance {distance:.4g} needs between {lo} and {math.floor(distance / Lmin)} steps, "
                             f"more than max_steps = {self.settings.max_steps}")
        return list(range(lo, hi + 1))

    def reach(self, z0, x0: float) -> tuple[float, float]:
        """The interval the next foothold can land in (theta over its bounds; x_c increases with theta)."""
        th = self.settings.theta
        return (float(foothold(x0, z0, [th[0]])), float(foothold(x0, z0, [th[1]])))

    def check_reachable(self, z0, x0: float) -> None:
        lo, hi = self.reach(z0, x0)
        if not self.cost.terrain.stones_within(lo, hi, self.cost.margin):
            raise InputError(f"terrain: no stone within reach of the apex at x = {x0:.4g} (xdot = {z0[0]:.4g}, "
                             f"y = {z0[1]:.4g}): the next foothold lands in [{lo:.4g}, {hi:.4g}] for theta in "
                             f"{self.settings.theta}")

    def _default_guess(self, nlp: PlanNLP, z0, distance: float) -> np.ndarray:
        """Constant controls whose first step has length closest to distance / N; states z_0;
        evenly spaced apex positions."""
        target = distance / nlp.N
        best, best_err = None, math.inf
        ul, uu = self.settings.u_bounds
        for th in np.linspace(ul[0], uu[0], 9):
            for P in (0.5, 2.0):
                u = np.array([th, P, P])
                zn, e, L, _, _ = self.model(z0, u)
                if np.all(np.isfinite(zn)) and abs(L - target) < best_err:
                    best, best_err = u, abs(L - target)
        u = best if best is not None else (ul + uu) / 2
        return nlp.pack(np.tile(u, (nlp.N, 1)), np.tile(np.clip(z0, *self.settings.z_bounds), (nlp.N, 1)),
                        target * np.arange(1, nlp.N + 1))

    @staticmethod
    def resize(U: np.ndarray, Z: np.ndarray, X: np.ndarray, N: int, x0: float, distance: float):
        """A guess of N steps from one of another length with absolute apex positions X: keep the
        first steps where they were, move the last apex to x0 + distance, spread appended apexes
        evenly up to it.  Returns positions relative to x0."""
        U, Z, X = np.atleast_2d(U), np.atleast_2d(Z), np.asarray(X, float).ravel()
        end = x0 + distance
        if len(U) >= N:
            U, Z, X = U[:N], Z[:N], X[:N].copy()
            X[-1] = end
        else:
            k = N - len(U)
            last = X[-1] if len(X) else x0
            U, Z = np.vstack([U, np.repeat(U[-1:], k, 0)]), np.vstack([Z, np.repeat(Z[-1:], k, 0)])
            X = np.concatenate([X, last + (end - last) * np.arange(1, k + 1) / k])
        return U, Z, X - x0

    def plan(self, z0, x0: float, distance: float | None = None, warm: Plan | None = None,
             steps: Sequence[int] | None = None, guesses: Sequence[tuple[np.ndarray, ...]] = (),
             min_step: float | None = None, solve=None) -> Plan:
        """Solve eq 7.3 from apex state ``z0`` at position ``x0`` over ``distance`` (default the
        horizon).  ``warm``: the previous plan (its tail seeds the guesses); ``steps``: the N to try
        (default :meth:`step_counts`); ``guesses``: extra (controls, states, apex positions)
        initial guesses; ``min_step``: a lower step-length bound other than the configured one;
        ``solve(nlp, w0, p, min_step) -> InnerSolve``: the inner solver (default IPOPT,
        :meth:`PlanNLP.solve`)."""
        z0 = np.asarray(z0, dtype=float).ravel()
        if z0.shape != (2,) or not np.all(np.isfinite(z0)):
            raise InputError(f"z0 must be a finite apex state (xdot, y), got {z0}")
        distance = self.settings.horizon if distance is None else float(distance)
        counts = self.step_counts(distance) if steps is None else [int(n) for n in steps]
        if not counts:
            raise InputError("steps must name at least one step count")
        self.check_reachable(z0, x0)
        p = self.nlp(counts[0]).parameters(z0, x0, distance)
        t0 = time.perf_counter()
        cands: list[Candidate] = []
        results: dict[int, tuple[float, np.ndarray, np.ndarray | None]] = {}
        seeds = list(guesses)
        if warm is not None and warm.steps > 1:
            seeds.insert(0, (warm.controls[1:], warm.states[2:], warm.positions[2:]))

        def solve_n(N: int) -> float:
            nlp = self.nlp(N)

            def guesses():                              # made only when the starts before them failed
                for sd in seeds:
                    yield nlp.pack(*self.resize(*sd, N, x0, distance))
                yield self._default_guess(nlp, z0, distance)

            for w0 in self._starts(nlp, guesses(), z0, x0):
                if nlp.feasible(w0, p, min_step) and self.on_stones(nlp, w0, p):
                    f0 = float(nlp.info(w0, p)[0])         # a feasible start is a plan already
                    cands.append(Candidate(N, Status.SOLVED, "feasible start", f0, 0.0, 0))
                    if N not in results or f0 < results[N][0]:
                        results[N] = (f0, w0, None)
                r = nlp.solve(w0, p, min_step) if solve is None else solve(nlp, w0, p, min_step)
                status, message = r.status, r.message
                if r.ok and not self.on_stones(nlp, r.w, p):
                    status, message = Status.FAILED, "off_stones"
                ok = status is Status.SOLVED
                f = float(nlp.info(r.w, p)[0]) if ok else math.inf
                cands.append(Candidate(N, status, message, f, r.seconds, r.iterations))
                if N not in results or f < results[N][0]:
                    results[N] = (f, r.w, r.multipliers)
                if ok or status is Status.INFEASIBLE:   # another start rarely helps
                    break
            return results[N][0]

        if steps is None and warm is not None and self.settings.outer == "local":
            self._local_search(solve_n, counts, warm.steps)
        else:
            for N in counts:
                solve_n(N)
        seconds = time.perf_counter() - t0
        N = min(results, key=lambda k: results[k][0])
        f, w, lam = results[N]
        return self.make_plan(self.nlp(N), w, p, z0, distance, Status.SOLVED if np.isfinite(f) else Status.FAILED,
                          seconds, cands, lam)

    def on_stones(self, nlp: PlanNLP, w, p) -> bool:
        """The first foothold (the one executed next) keeps the clearance from the stone's edges; the
        later ones, replanned before they are reached, lie on stones."""
        feet = np.asarray(nlp.info(w, p)[3], dtype=float).ravel()
        terrain = self.cost.terrain
        return bool(terrain.on_stone(feet[0], self.settings.clearance * self.cost.margin) and np.all(terrain.on_stone(feet)))

    def first_foothold_bounds(self, x0: float, z0, theta: float) -> tuple[float, float] | None:
        """Bounds on the first step's theta that hold its foot, from apex ``z0`` at ``x0``, on
        the stone in reach nearest to where ``theta`` puts it, on the part where the terrain
        cost is zero (the stone shrunk by the cost's margin); None when ``theta`` puts it there
        already or no stone is in reach.  The first foothold is a function of theta alone (the
        apex is given), increasing: a relaxed plan whose theta is at a bound can end with that
        foot at a stone's edge, on the near side of a stone it could cross to."""
        m, th = self.cost.margin, self.settings.theta
        here = float(foothold(x0, z0, [theta]))
        if self.cost.terrain.on_stone(here, m):
            return None
        lo, hi = float(foothold(x0, z0, [th[0]])), float(foothold(x0, z0, [th[1]]))
        parts = [(max(s.start + m, lo), min(s.end - m, hi)) for s in self.cost.terrain.stones_within(lo, hi, m)]
        parts = [(a, b) for a, b in parts if a < b]
        if not parts:
            return None
        a, b = min(parts, key=lambda ab: distance_to(here, *ab))
        return self.theta_for_foothold(x0, z0, a), self.theta_for_foothold(x0, z0, b)

    def theta_for_foothold(self, x: float, z, target: float) -> float:
        """The theta (within its bounds) that puts the foot at ``target`` from apex z at x."""
        a, b = self.settings.theta
        xdot, y = z[0], z[1]
        for _ in range(40):                              # x_c increases with theta: bisection
            mid = (a + b) / 2                            # foothold(x, z, [mid]), its arithmetic inlined
            a, b = (mid, b) if x + xdot * np.sqrt(2 * (y - np.cos(mid))) + np.sin(mid) < target else (a, mid)
        return (a + b) / 2

    def theta_onto_stone(self, x: float, z, theta: float) -> float:
        """theta that puts the foot on the stone nearest to where ``theta`` puts it, at the point
        of that stone nearest to it but at least twice the terrain cost's margin inside its edges
        (mid-stone on a stone narrower than four margins); unchanged when the foot is on a stone
        already or no stone is in reach.  The nearest point, not the middle: on a long stone the
        middle can be a whole step away (the foot placement angle at its bound)."""
        margin, th = self.cost.margin, self.settings.theta
        here = float(foothold(x, z, [theta]))
        if self.cost.terrain.on_stone(here, margin):
            return theta
        lo, hi = float(foothold(x, z, [th[0]])), float(foothold(x, z, [th[1]]))
        stones = self.cost.terrain.stones_within(lo, hi, margin)
        if not stones:
            return theta
        inside = [(s.start + 2 * margin, s.end - 2 * margin) if s.width > 4 * margin else
                  ((s.start + s.end) / 2,) * 2 for s in stones]
        a, b = min(inside, key=lambda ab: distance_to(here, *ab))
        return self.theta_for_foothold(x, z, min(max(min(max(here, a), b), lo), hi))

    def stone_rollout(self, nlp: PlanNLP, w0: np.ndarray, z0, x0: float) -> np.ndarray | None:
        """A start consistent with the model: step the guess's controls from z0, each theta moved
        so that the foot lands on a stone, the apex states and positions those of the rollout."""
        U, _, _ = nlp.unpack(w0.copy())
        zl, zu = self.settings.z_bounds
        Z, X, z, x = [], [], np.asarray(z0, float), float(x0)
        for i in range(nlp.N):
            U[i, 0] = self.theta_onto_stone(x, z, U[i, 0])
            zn, _, L, _, _ = self.model(z, U[i])
            if not (np.all(np.isfinite(zn)) and np.isfinite(L)):
                return None
            z, x = np.clip(zn, zl, zu), x + L
            Z.append(z)
            X.append(x - x0)
        return nlp.pack(U, np.array(Z), np.array(X))

    def _starts(self, nlp: PlanNLP, guesses: Iterable[np.ndarray], z0, x0: float) -> Iterator[np.ndarray]:
        """Each guess rolled out onto the stones, then the guesses as they are (duplicates dropped),
        each made only when asked for: the rollouts and the default guess are model calls
        (through CasADi, about 0.2 ms each for the surrogate), two thirds of a real-time search
        that converged from its first start."""
        made, seen = [], []

        def new(w) -> bool:
            if w is None or any(np.array_equal(w, v) for v in seen):
                return False
            seen.append(w)
            return True

        for g in guesses:
            made.append(g)
            w = self.stone_rollout(nlp, g, z0, x0)
            if new(w):
                yield w
        for g in made:
            if new(g):
                yield g

    @staticmethod
    def _local_search(solve_n, counts: list[int], guess: int) -> None:
        """The outer loop over N near the previous plan's N: solve there and at N +- 1, go on in a
        direction while the cost improves; if nothing converges, every N."""
        allowed = set(counts)
        start = min(max(guess, counts[0]), counts[-1])
        best = solve_n(start)
        for step in (1, -1):
            n, prev = start + step, best
            while n in allowed:
                f = solve_n(n)
                if not f < prev:
                    break
                prev, n = f, n + step
            best = min(best, prev)
        if not np.isfinite(best):
            for n in counts:
                if n != start and abs(n - start) > 1:
                    solve_n(n)

    def make_plan(self, nlp: PlanNLP, w, p, z0, distance, status, seconds, cands, multipliers=None) -> Plan:
        U, Z, _ = nlp.unpack(w)
        f, gaps, energy, feet, xs = (np.asarray(v, dtype=float).ravel() for v in nlp.info(w, p))
        energies = []
        z = z0
        for i in range(nlp.N):
            _, e, _, _, _ = self.model(z, U[i])
            energies.append(e)
            z = Z[i]
        return Plan(nlp.N, U, np.vstack([z0, Z]), np.concatenate([[p[2]], xs]), feet, np.array(energies),
                    float(f[0]), float(gaps[0]), distance, status, seconds, tuple(cands), self.settings.solver,
                    self.model.name, multipliers)


# -- execution ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ExecutedStep:
    """One step applied with the exact map (eps = 0: the energy of eq 7.3 with exact |a|)."""

    state: np.ndarray
    controls: np.ndarray
    next_state: np.ndarray
    x: float                  # apex position before the step
    foothold: float
    energy: float
    step_length: float
    failure: Failure          # Failure.NONE when the step succeeded (or a model's own failure code)
    on_stone: bool
    duration: float = math.nan  # apex to apex (fall, stance, rise), in the model's time units

    @property
    def ok(self) -> bool:
        return self.failure == Failure.NONE


@dataclass(frozen=True)
class Run:
    """A run across the terrain: the executed steps and the plans behind them.  ``status``:
    SOLVED when the run reached the goal, STEP_FAILED when an executed step failed,
    MAX_ITERATIONS at the plan limit, FAILED when the plan to execute failed; ``message`` says
    more.  ``initial_plans``: how many leading plans were made before the run started, with the
    hopper at its initial apex (:func:`run_mpc`: the first plan); their time is reported apart
    from the in-flight plans' (``solve_time_ms``)."""

    name: str
    steps: tuple[ExecutedStep, ...]
    plans: tuple[Plan, ...]
    status: Status
    goal: float
    extra: dict = field(default_factory=dict)
    message: str = ""
    initial_plans: int = 0

    @property
    def ok(self) -> bool:
        return self.status is Status.SOLVED

    @property
    def distance(self) -> float:
        return float(sum(s.step_length for s in self.steps if s.ok))

    @property
    def mcot(self) -> float:
        """Mechanical cost of transport of the run: sum of step energies / distance (m g = 1)."""
        e = sum(s.energy for s in self.steps if s.ok)
        return float(e / self.distance) if self.distance > 0 else math.nan

    @property
    def step_mcot(self) -> np.ndarray:
        return np.array([s.energy / s.step_length for s in self.steps])

    @property
    def footholds_on_stones(self) -> bool:
        return bool(self.steps) and all(s.on_stone for s in self.steps)

    @property
    def solve_times_ms(self) -> np.ndarray:
        """Milliseconds of each in-flight plan (the plans after the ``initial_plans``), from its
        apex to the plan."""
        return np.array([1e3 * p.seconds for p in self.plans[self.initial_plans:]])

    @property
    def preparation_times_ms(self) -> np.ndarray:
        """Milliseconds each in-flight plan was prepared before its apex, during the step to it
        (0: not prepared)."""
        return np.array([1e3 * p.preparation for p in self.plans[self.initial_plans:]])

    @property
    def preparation_budgets_ms(self) -> np.ndarray:
        """Milliseconds each in-flight plan could be prepared in: the step to its apex (its
        duration in seconds, ``extra["time_unit"]`` per unit of the model's time) less the
        time the plan before it took after its own apex (none for the first in-flight plan:
        the plan before it was made at rest)."""
        unit = self.extra.get("time_unit", math.nan)
        return np.array([1e3 * preparation_budget(self.steps[i - 1], self.plans[i - 1], i == self.initial_plans, unit)
                         if i > 0 else math.nan for i in range(self.initial_plans, len(self.plans))])

    def summary(self) -> dict:
        t = self.solve_times_ms
        return {"name": self.name, "status": self.status, "message": self.message, "mcot": self.mcot,
                "steps": len(self.steps),
                "distance": self.distance, "goal": self.goal, "footholds_on_stones": self.footholds_on_stones,
                "plans": len(self.plans), "plans_solved": int(sum(p.ok for p in self.plans)),
                "solve_time_ms": {"median": float(statistics.median(t)) if len(t) else math.nan,
                                  "max": float(t.max()) if len(t) else math.nan,
                                  "total": float(t.sum())},
                "initial_plan_ms": [1e3 * p.seconds for p in self.plans[:self.initial_plans]],
                "preparation_ms": self._preparation(),
                "step_duration_ms": self._durations(),
                **self.extra}

    def _durations(self) -> dict:
        """The executed steps' durations (ms, ``extra["time_unit"]`` seconds per unit of the model's time)."""
        d = 1e3 * np.array([s.duration for s in self.steps if s.ok]) * self.extra.get("time_unit", math.nan)
        return {"median": float(np.median(d)), "min": float(d.min()), "max": float(d.max())} if len(d) else {}

    def _preparation(self) -> dict:
        """Preparation times (ms) of the prepared in-flight plans, and how many fit their budget."""
        ahead, budget = self.preparation_times_ms, self.preparation_budgets_ms
        prepared = ahead > 0
        if not np.any(prepared):
            return {"prepared": 0}
        a, b = ahead[prepared], budget[prepared]
        return {"prepared": int(prepared.sum()), "median": float(statistics.median(a)), "max": float(a.max()),
                "within_step": int(np.sum(a <= b)), "max_fraction_of_step": float(np.max(a / b))}


def preparation_budget(step: ExecutedStep, plan: Plan, at_rest: bool, time_unit: float) -> float:
    """Seconds in which one planner can prepare the plan for the apex ``step`` reaches: the step's
    duration (``time_unit`` seconds per unit of the model's time), less the time ``plan``, the
    plan the step executes, took after its own apex (none when it was made ``at_rest``, before
    the run)."""
    return step.duration * time_unit - (0.0 if at_rest else plan.seconds)


def execute_step(F: StepMap, cost: TerrainCost, z, x: float, u) -> ExecutedStep:
    """Apply one step with the exact map; the foothold is checked against the stones."""
    z, u = np.asarray(z, float), np.asarray(u, float)
    r = F(z, u)
    xc = float(foothold(x, z, u)) if z[1] >= math.cos(u[0]) else math.nan
    ok = r.failure == Failure.NONE
    return ExecutedStep(z, u, r.next_vector, float(x), xc, r.outputs["energy"] if ok else math.nan,
                        r.outputs["step_length"] if ok else math.nan, r.failure,
                        bool(cost.terrain.on_stone(xc)) if np.isfinite(xc) else False,
                        sum(r.outputs[k] for k in ("t_fall", "t_stance", "t_rise")) if ok else math.nan)


def run_mpc(planner: Planner, z0=(1.0, 1.1), x0: float = 0.0, F: StepMap | None = None, name: str = "mpc",
            max_plans: int = 200, observe=None) -> Run:
    """Receding horizon: plan over the horizon (or to the goal), execute the first step with the
    exact map, repeat until the apex is within ``goal_tolerance`` of the goal.

    Parameters
    ----------
    planner : Planner or RealTimePlanner
        What plans each horizon (a real-time planner follows the settings of the planner it wraps).
    z0 : sequence of float
        The initial apex state (xdot, y) of ``hopper_nondim``.
    x0 : float
        The initial horizontal position.
    F : StepMap, optional
        The exact map the steps are executed with (default ``step_map("hopper_nondim")``).
    name : str
        The run's name in reports.
    max_plans : int
        Plans before the run ends with ``Status.MAX_ITERATIONS``.
    observe : callable, optional
        ``observe(k, z, u_prev) -> z_seen``, the apex state the planner sees at apex k
        (the true state z; u_prev the controls applied before it, None at k = 0), e.g. a noisy
        measurement filtered by an estimator; default the true state.

    Returns
    -------
    Run
        Executed steps, plans, ``status`` and ``message``, MCOT, footholds on stones and plan
        times; ``extra["failed_plans"]``: the plans that failed, after which the run followed
        the previous plan (its next step, the foot moved onto a stone).

    The first plan is made before the run starts, with the hopper at rest at its initial apex
    (nothing flies yet, so it is not on the clock of a flight phase): the run reports it as
    ``initial_plans = 1`` apart from the in-flight plans, which each have one flight phase.

    A real-time planner that prepares (``RealTimeSettings.prepare``) plans, while a step is
    executed, for the apex ``F`` predicts from the apex the planner saw and the step's controls
    (:meth:`~stepmap.optim.planning.realtime.RealTimePlanner.prepare`), and the plan at the apex
    reached starts from it; that plan's ``preparation`` is the time spent on it before, its
    ``seconds`` the time from the apex to the plan: the correction, and first the time the
    preparation ran past the apex when it did not finish within the step (one planner: the
    step's duration in seconds, ``PlannerSettings.time_unit`` per unit of the model's time,
    less the time the plan before took after its own apex).

    See Also
    --------
    Planner, RealTimePlanner : the planners.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> from stepmap.optim.planning.terrain import random_terrain
    >>> terrain = random_terrain(0, length=2.5, start=(-1.0, 0.75))
    >>> run = so.run_mpc(so.RealTimePlanner(so.Planner(so.exact_model(), so.TerrainCost(terrain))))
    >>> run.status, run.footholds_on_stones
    (<Status.SOLVED: 'solved'>, True)
    """
    F = F or step_map("hopper_nondim")
    # a RealTimePlanner wraps a converged Planner, whose settings (horizon, bounds) the run follows
    cfg, goal = getattr(planner, "planner", planner).settings, planner.cost.terrain.goal
    if cfg.horizon < cfg.step_length[0]:
        raise InputError(f"horizon {cfg.horizon:g} is shorter than one step (step_length[0] = {cfg.step_length[0]:g})")
    z, x = np.asarray(z0, float), float(x0)
    steps, plans, warm, status, message, failed_plans = [], [], None, Status.SOLVED, "reached", 0
    prepares, prepared, late = bool(getattr(planner, "prepares", False)), None, 0.0

    def horizon(x: float) -> tuple[float, dict]:
        """The distance planned from x and the plan's options: one last short step onto the goal."""
        d = min(cfg.horizon, goal - x)
        return d, ({"steps": [1], "min_step": 0.0} if d <= cfg.step_length[0] else {})

    while True:
        remaining = goal - x
        if remaining < cfg.goal_tolerance:
            break
        d, last = horizon(x)
        seen = z if observe is None else np.asarray(observe(len(steps), z, steps[-1].controls if steps else None), float)
        plan = planner.plan(seen, x, d, warm=warm, **last, **({"prepared": prepared} if prepared is not None else {}))
        if late > 0:                                 # the preparation ran past the apex: the plan waited for it
            plan = dataclasses.replace(plan, seconds=plan.seconds + late)
        if not plan.ok and warm is not None and not last:   # every N from fresh starts before giving up
            retry = planner.plan(seen, x, d)
            plan = dataclasses.replace(retry, seconds=plan.seconds + retry.seconds,
                                       candidates=plan.candidates + retry.candidates, preparation=plan.preparation)
        plans.append(plan)
        u = plan.controls[0].copy()
        if not plan.ok:                              # the solver failed: follow the previous plan,
            if warm is not None and warm.steps > 1:      # its foot moved onto a stone
                u = warm.controls[1].copy()
            u[0] = planner.theta_onto_stone(x, seen, u[0])
            failed_plans += 1
        prepared = None
        if prepares and plan.ok and plan.steps > 1:      # while the step is executed: the next apex's plan
            ahead = F(seen, u)                           # where the step goes from the apex the planner saw
            x_next = x + float(ahead.outputs["step_length"])
            if ahead.failure == Failure.NONE and goal - x_next >= cfg.goal_tolerance:
                d_next, last_next = horizon(x_next)
                prepared = planner.prepare(plan, d_next, apex=(ahead.next_vector, x_next), **last_next)
        step = execute_step(F, planner.cost, z, x, u)
        steps.append(step)
        late = 0.0 if prepared is None else max(0.0, prepared.seconds - preparation_budget(step, plan, len(plans) == 1,
                                                                                           cfg.time_unit))
        if not step.ok:
            status, message = Status.STEP_FAILED, f"step failed: {_name(step.failure)}"
            break
        z, x, warm = step.next_state, x + step.step_length, plan
        if d == remaining and plan.steps == 1:
            break
        if len(plans) >= max_plans:
            status, message = Status.MAX_ITERATIONS, "max_plans"
            break
    return Run(name, tuple(steps), tuple(plans), status, goal, {"goal_error": float(goal - x), "failed_plans": failed_plans,
                                                                "time_unit": cfg.time_unit},
               message, initial_plans=min(1, len(plans)))


def run_baseline(planner: Planner, z0=(1.0, 1.1), x0: float = 0.0, F: StepMap | None = None,
                 steps: Sequence[int] | None = None, seeds: Sequence[Run] = (), name: str = "baseline") -> Run:
    """Plan the whole terrain at once (x_N = the goal, eq 7.3 with d = goal - x0), then execute
    the plan with the exact map.  ``seeds``: runs whose executed steps seed extra initial guesses
    (the NLP is non-convex; the best local optimum over all starts, or a feasible start that is
    better, is kept)."""
    F = F or step_map("hopper_nondim")
    goal = planner.cost.terrain.goal
    guesses = [(np.array([s.controls for s in r.steps]), np.array([s.next_state for s in r.steps]),
                x0 + np.cumsum([s.step_length for s in r.steps])) for r in seeds if r.steps]
    counts = planner.step_counts(goal - x0) if steps is None else list(steps)
    cold = planner.plan(z0, x0, goal - x0, steps=counts)
    plan = cold
    if guesses:
        # from a good start IPOPT should stay near it: small initial barrier parameter and bound push
        warm_cfg = dataclasses.replace(planner.settings, ipopt={**planner.settings.ipopt, "mu_init": 1e-5,
                                                              "bound_push": 1e-8, "bound_frac": 1e-8})
        seeded = Planner(planner.model, planner.cost, warm_cfg).plan(z0, x0, goal - x0, guesses=guesses,
                                                                     steps=sorted({len(g[0]) for g in guesses}))
        if seeded.ok and (not cold.ok or seeded.cost < cold.cost):
            plan = seeded
    z, x, out = np.asarray(z0, float), float(x0), []
    status, message = (Status.SOLVED, "reached") if plan.ok else (Status.FAILED, f"plan {plan.status}")
    for u in plan.controls:
        s = execute_step(F, planner.cost, z, x, u)
        out.append(s)
        if not s.ok:
            status, message = Status.STEP_FAILED, f"step failed: {_name(s.failure)}"
            break
        z, x = s.next_state, x + s.step_length
    extra = {"goal_error": float(goal - x), "time_unit": planner.settings.time_unit,
             "cold_start_cost": cold.cost, "cold_start_status": cold.status,
             "cold_start_steps": cold.steps, "chosen": "cold" if plan is cold else "seeded"}
    plans = (cold,) if plan is cold else (cold, plan)
    return Run(name, tuple(out), plans, status, goal, extra, message)


def _name(failure) -> str:
    return getattr(failure, "name", str(failure))


__all__ = ["PlannerSettings", "Planner", "Plan", "Candidate", "InnerSolve", "ExecutedStep", "Run", "run_mpc", "run_baseline",
           "execute_step", "foothold", "solver_status"]
