"""The NLP of eq 7.3 for a fixed number of steps N: its transcription by multiple shooting and the
Hessian of its Lagrangian (thesis 7.3.4).

From a section state z_0 at position x_0 over a distance d:

    min_{u_i}  sum_i cost_i / (cost_scale d) + sum_i C_terrain(x_ci)
    s.t.  z_i = F(z_{i-1}, u_i)  (exact map or surrogate),  u_min <= u_i <= u_max,
          sum_i L_i = d  (x_N = x_0 + d, within the planner's terminal tolerance),
          L_min <= L_i <= L_max,  z_min <= z_i <= z_max,
          lo_j <= y_ij <= hi_j  (the declared per-step constraints; the hopper's take-off speed),
          success log-odds >= threshold  (with a success classifier)

with L_i the declared progress, cost_i the declared cost and x_ci the foothold of step i: x_{i-1}
plus the declared foothold output, from the closed form known at the section when the model has
one (the hopper's: x_ci = x_{i-1} + xdot_{i-1} sqrt(2 (y_{i-1} - cos theta_i)) + sin theta_i,
exact for either planning model), or else a decision variable F_i of its stage with the
constraint y_foothold,i = F_i (a walker's step length), so that the Lagrangian stays linear in the
steps' outputs (:meth:`PlanNLP.hessian`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ...errors import InputError
from ...result import Result
from ...status import Status
from . import clock
from .planning_model import PlanningModel
from .terrain import TerrainCost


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
class PlanBounds:
    """The bounds of eq 7.3 a planner keeps: the planned controls' and the section states' boxes
    (lower, upper arrays in the planning problem's order), the step lengths, the declared
    per-step constraints (lower, upper arrays by name, open sides infinite) and the tolerance on
    the planned distance (0: x_N = x_0 + d exactly)."""

    controls: tuple[np.ndarray, np.ndarray]
    states: tuple[np.ndarray, np.ndarray]
    progress_range: tuple[float, float]
    constraints: tuple[np.ndarray, np.ndarray]
    terminal: float = 0.0


@dataclass(frozen=True)
class InnerSolve(Result):
    """One solve of a :class:`PlanNLP`: the (scaled) decision vector, the iterations and the
    multipliers [lam_x, lam_g]; its ``status``, the solver's own ``message`` and the ``seconds``
    it took as every :class:`~stepmap.result.Result`."""

    w: np.ndarray
    iterations: int
    multipliers: np.ndarray | None

    json_omit = ("w", "multipliers")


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
    """The NLP of eq 7.3 for a fixed N (module docstring), in stage order (the layout of an
    optimal control problem, which structure-exploiting QP solvers such as HPIPM read: variables
    [x_0 u_0 x_1 u_1 ... x_N], constraints [gap_0 lincon_0 gap_1 lincon_1 ... lincon_N]).

    Stage i (0 <= i < N) holds the planned controls u_{i+1} of step i + 1 and, after them, the
    state reached by that step: the section state z_{i+1}, the position X_{i+1} relative to x_0
    and, when the foothold comes from the step's outputs (:attr:`lifted`), the foothold F_{i+1}
    relative to X_i (multiple-shooting variables, so that the Hessian is block-diagonal by
    stage); the state before the first step, (z_0, 0), is the parameter.  Decision vector [u_1
    z_1 X_1 (F_1) u_2 z_2 X_2 (F_2) ...], divided by ``scale``; parameters [z_0, x_0, d] and the
    terrain's bump edges (:meth:`parameters`,
    :meth:`~stepmap.optim.planning.terrain.TerrainCost.parameters`: the NLP, and its compiled C,
    serve every terrain with as many gap slots).  The constraints of stage i: the gap (F(z_i,
    u_{i+1}) - z_{i+1}, X_i + L_{i+1} - X_{i+1}, and y_foothold - F_{i+1} when lifted), then the
    step length L_{i+1}, the declared constraints and the model's margin, all functions of stage
    i alone; the end-gap row X_N - d last (kind ``"end_gap"``).  ``rows`` names the constraint rows of each kind (the
    declared constraints by their outputs' names).

    Parameters
    ----------
    model : PlanningModel
        The step the plan predicts with.
    cost : TerrainCost
        The terrain cost of the footholds.
    bounds : PlanBounds
        The controls', states', step lengths' and constraints' bounds.
    N : int
        The number of steps.
    tol, max_iter : float, int
        IPOPT's tolerance (also on constraint violation) and iteration limit.
    ipopt : dict, optional
        Extra IPOPT options (names without ``ipopt.``).
    """

    KINDS = ("dynamics", "positions", "footholds", "end_gap", "progress", "margin")

    def __init__(self, model: PlanningModel, cost: TerrainCost, bounds: PlanBounds, N: int, tol: float = 1e-8,
                 max_iter: int = 200, ipopt: dict | None = None):
        problem = model.problem
        clash = set(problem.constraint_names) & set(self.KINDS)
        if clash:
            raise InputError(f"model {problem.name!r}: constrained outputs {sorted(clash)} have the names of the "
                             f"NLP's own rows {self.KINDS}")
        S = model.symbolic
        self.N, self.model, self.cost, self.bounds, self.problem = N, model, cost, bounds, problem
        self.tol, self.max_iter, self.ipopt = tol, max_iter, dict(ipopt or {})
        nz, nu = problem.nz, problem.nu
        #: whether the foothold is a decision variable of each stage (it comes from the step's outputs)
        self.lifted = problem.foothold_row is not None
        self.stage = nu + nz + 1 + self.lifted    #: variables per stage: controls, z, X (and F)
        # decision variables scaled to O(1): the controls by their upper bounds
        ul, uu = bounds.controls
        self.scale = np.tile(np.concatenate([np.maximum(np.abs(uu), 1.0), np.ones(nz + 1 + self.lifted)]), N)
        w, p = S.sym("w", self.stage * N), S.sym("p", nz + 2 + 2 * cost.gap_slots)
        if model.batch is None:
            f, g, gaps, energy, feet, X, _, kinds = self._transcribe(w, p, model.steps)
        else:                                     # three calls: inputs, the batch of steps, the rest
            inputs, rest, kinds = self._staged()
            f, g, gaps, energy, feet, X = rest(w, p, model.batch(N)(inputs(w, p)))
            feet = [feet]                         # the footholds as one column, as info stacks them
        #: the rows of g of each kind of constraint (index arrays: the kinds interleave by stage)
        self.rows = {name: np.flatnonzero(kinds == name) for name in self.KINDS + problem.constraint_names}
        self.w, self.p, self.f, self.g = w, p, f, g
        self.info = ca.Function("info", [w, p], [f, gaps, energy, ca.vertcat(*feet), p[nz] + X])
        self._g = ca.Function("g", [w, p], [g])
        k = 1 if model.has_margin else 0
        n = len(kinds)
        self.stage_rows = nz + 2 + self.lifted + len(problem.constraint_names) + k   #: rows per stage
        self.lbg, self.ubg = np.zeros(n), np.zeros(n)           # dynamics, positions, terminal: equalities
        rows = self.rows
        self.lbg[rows["progress"]], self.ubg[rows["progress"]] = bounds.progress_range
        if bounds.terminal:
            self.lbg[rows["end_gap"]], self.ubg[rows["end_gap"]] = -bounds.terminal, bounds.terminal
        for j, name in enumerate(problem.constraint_names):
            self.lbg[rows[name]], self.ubg[rows[name]] = bounds.constraints[0][j], bounds.constraints[1][j]
        self.ubg[rows["margin"]] = np.inf
        zl, zu = bounds.states
        free = [-np.inf] * (1 + self.lifted)
        self.lbx = np.tile(np.concatenate([ul, zl, free]), N) / self.scale
        self.ubx = np.tile(np.concatenate([uu, zu, -np.array(free)]), N) / self.scale
        self._solver = None
        self._hessians: dict[tuple, ca.Function] = {}

    def parameters(self, z0, x0: float, distance: float) -> np.ndarray:
        """The NLP's parameter vector for section state ``z0`` at ``x0`` over ``distance`` on its terrain."""
        z0 = np.asarray(z0, dtype=float).ravel()
        return np.concatenate([z0, [float(x0), float(distance)], self.cost.parameters()])

    def _transcribe(self, w, p, steps):
        """f, g and their parts for decision vector ``w`` and parameters ``p`` (SX or MX), with
        ``steps(zs, us) -> [(z_next, y, margin), ...]`` the model's outputs for the steps from
        the section states ``zs`` with controls ``us`` (multiple shooting: every step's inputs
        are known before any is taken).  Returns (f, g, gaps, cost, feet, X, v, kinds): v the
        steps' inputs (z_{i-1}, u_i)."""
        N, problem = self.N, self.problem
        nz, nu, nc = problem.nz, problem.nu, len(problem.constraint_names)
        k = 1 if self.model.has_margin else 0
        wp = ca.reshape(w * ca.DM(self.scale), self.stage, N)
        U, Z, X = wp[:nu, :], wp[nu:nu + nz, :], wp[nu + nz, :].T
        F = wp[nu + nz + 1, :].T if self.lifted else None
        z0, x0, d = p[:nz], p[nz], p[nz + 1]
        zs, us = [z0] + [Z[:, i] for i in range(N - 1)], [U[:, i] for i in range(N)]
        outputs = steps(zs, us)
        foothold, row = problem.foothold_function, problem.foothold_row
        z_prev, X_prev = z0, 0
        energy, gaps, g, feet, v, kinds = 0, 0, [], [], [], []
        for i in range(N):
            zn, y, mg = outputs[i]
            v.append(ca.vertcat(z_prev, U[:, i]))
            xc = x0 + X_prev + (foothold(z_prev, U[:, i]) if F is None else F[i])
            feet.append(xc)
            gaps = gaps + self.cost.casadi(xc, p[nz + 2:])
            energy = energy + y[0]
            g += ([zn - Z[:, i], X_prev + y[1] - X[i]] + ([y[row] - F[i]] if F is not None else []) + [y[1]]
                  + [y[2 + j] for j in range(nc)] + ([mg] if k else []))
            kinds += (["dynamics"] * nz + ["positions"] + ["footholds"] * (F is not None) + ["progress"]
                      + list(problem.constraint_names) + ["margin"] * k)
            X_prev, z_prev = X[i], Z[:, i]
        g.append(X[N - 1] - d)
        kinds.append("end_gap")
        scale = problem.interface.cost_scale
        return (energy / (d if scale == 1 else scale * d) + gaps, ca.vertcat(*g), gaps, energy, feet, X, v,
                np.array(kinds))

    def _stepless(self):
        """The transcription in SX with the steps' outputs as symbols: (w, p, Y, its
        :meth:`_transcribe` outputs), Y (nz + ny, N) the outputs (z_next, y) of step i in column i."""
        nz = self.problem.nz
        w = ca.SX.sym("w", self.stage * self.N)
        p = ca.SX.sym("p", nz + 2 + 2 * self.cost.gap_slots)
        Y = ca.SX.sym("Y", self.model.n_outputs, self.N)
        margin = self.model.margin
        out = self._transcribe(w, p, lambda zs, us: [
            (Y[:nz, i], Y[nz:, i], margin(z, u) if self.model.has_margin else 1)
            for i, (z, u) in enumerate(zip(zs, us))])
        return w, p, Y, out

    def _staged(self) -> tuple[ca.Function, ca.Function, np.ndarray]:
        """For a model whose steps come in one batch (the exact map's compiled callback): the NLP
        as (w, p) -> V, the steps' inputs (nv, N), and (w, p, Y) -> (f, g, gaps, cost, feet, X),
        both SX functions, so that the NLP's MX graph is three calls (inputs, the batch, the
        rest) instead of the terrain cost's and constraints' MX operations, which CasADi's
        virtual machine interpreted one by one: the hopper's NLP values at N = 6 took 0.33 ms
        instead of 0.39-0.68."""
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

        The Lagrangian lam_f f + lam_g' g is linear in each step's outputs Y_i = (z_next, y) with
        coefficients c_i = dL/dY_i that depend on the multipliers and d alone, so its Hessian is
        the Hessian of everything else (terrain cost, footholds known at the section, margin: by
        AD of SX) plus sum_i A_i' W_i A_i, with W_i = d2(c_i'Y_i)/dv_i2 the model's
        ``output_hessians`` and v_i = A_i w + b the inputs of step i.  (A foothold from the
        steps' outputs enters the terrain cost through its lifted variable F_i, so that the
        Lagrangian stays linear in Y_i.)"""
        output_hessians = self.model.output_hessians
        if output_hessians is None:
            return None
        key = ("triu" if triangular else "full", reuse)
        if key not in self._hessians:
            N, ny = self.N, self.model.n_outputs
            nv = self.problem.nz + self.problem.nu
            w, p, Y, (f, g, *_, v, _) = self._stepless()
            lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", g.numel())
            lagrangian = lam_f * f + ca.dot(lam_g, g)
            H = ca.hessian(lagrangian, w)[0]
            W = [ca.SX.sym(f"W{i}", nv, nv) for i in range(N)]
            c = [ca.jacobian(lagrangian, Y[:, i]).T for i in range(N)]      # free of Y: L is linear in it
            assert all(ci.numel() == ny for ci in c)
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
        nz, nu = self.problem.nz, self.problem.nu
        state = nz + 1 + self.lifted
        other = self.stage_rows - state
        return {"N": self.N, "nx": [0] + [state] * self.N, "nu": [nu] * self.N + [0], "ng": [other] * self.N + [1]}

    def lower_g(self, min_step: float | None = None) -> np.ndarray:
        """Lower constraint bounds, the steps' lower length bound replaced by ``min_step`` if given."""
        if min_step is None:
            return self.lbg
        lbg = self.lbg.copy()
        lbg[self.rows["progress"]] = min_step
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
        nx, ng = self.stage * steps, rows * steps + 1

        def shifted(block: np.ndarray, width: int) -> np.ndarray:
            stages = block.reshape(-1, width)
            stages = stages[1:] if len(stages) > 1 else stages
            if len(stages) < self.N:
                stages = np.vstack([stages, np.repeat(stages[-1:], self.N - len(stages), 0)])
            return stages[:self.N].ravel()

        lam_x, lam_g = multipliers[:nx], multipliers[nx:nx + ng]
        return {"lam_x0": shifted(lam_x, self.stage), "lam_g0": np.append(shifted(lam_g[:-1], rows), lam_g[-1])}

    def pack(self, U: np.ndarray, Z: np.ndarray, X: np.ndarray, F: np.ndarray | None = None) -> np.ndarray:
        """Decision vector (scaled) from controls (N, nu), section states (N, nz), positions (N,)
        and, when :attr:`lifted`, the footholds relative to the position before each step (N,;
        None: the progress X_i - X_{i-1}, a walker's foothold when its section is at mid-stance)."""
        nz, nu = self.problem.nz, self.problem.nu
        X = np.asarray(X, float).ravel()
        cols = [np.asarray(U, float).reshape(-1, nu), np.asarray(Z, float).reshape(-1, nz), X]
        if self.lifted:
            cols.append(np.diff(X, prepend=0.0) if F is None else np.asarray(F, float).ravel())
        return np.column_stack(cols).ravel() / self.scale

    def unpack(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(controls (N, nu), section states (N, nz), positions (N,)) of a decision vector."""
        nz, nu = self.problem.nz, self.problem.nu
        stages = (np.asarray(w, float) * self.scale).reshape(self.N, self.stage)
        return stages[:, :nu], stages[:, nu:nu + nz], stages[:, nu + nz]

    def solver(self):
        """IPOPT on this NLP (built once)."""
        if self._solver is None:
            opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.tol": self.tol,
                    "ipopt.max_iter": self.max_iter, "ipopt.constr_viol_tol": self.tol, "show_eval_warnings": False,
                    "calc_lam_p": False, **{f"ipopt.{k}": v for k, v in self.ipopt.items()}}
            if not self.model.exact_hessian:
                opts["ipopt.hessian_approximation"] = "limited-memory"
            elif self.hessian(triangular=True) is not None:
                opts["hess_lag"] = self.hessian(triangular=True)
            self._solver = ca.nlpsol(f"plan{self.N}", "ipopt", {"x": self.w, "p": self.p, "f": self.f, "g": self.g},
                                     opts)
        return self._solver

    def solve(self, w0: np.ndarray, p: np.ndarray, min_step: float | None = None) -> InnerSolve:
        """One inner solve from ``w0``; ``min_step`` overrides the steps' lower length bound."""
        s = self.solver()
        lbg = self.lower_g(min_step)
        t0 = clock.now()
        try:
            sol = s(x0=w0, p=p, lbx=self.lbx, ubx=self.ubx, lbg=lbg, ubg=self.ubg)
            st = s.stats()
            w = np.asarray(sol["x"], dtype=float).ravel()
            lam = np.concatenate([np.asarray(sol["lam_x"], float).ravel(), np.asarray(sol["lam_g"], float).ravel()])
            return InnerSolve(w, int(st["iter_count"]), lam, status=solver_status(st),
                              message=str(st["return_status"]), seconds=clock.now() - t0)
        except RuntimeError as exc:                     # evaluation errors at the initial point
            return InnerSolve(w0, 0, None, status=Status.FAILED, message=f"error: {exc}".splitlines()[0][:120],
                              seconds=clock.now() - t0)


__all__ = ["PlanNLP", "PlanBounds", "InnerSolve", "AssembledHessian", "solver_status"]
