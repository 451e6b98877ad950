"""The OCLF solve around one fixed point: multistart, the transcription's attempts, the exact re-check.

For a start state x_k at the section, find the step's controls u that

    minimise  MCOT(x_k, u)                                  (eqs 4.6, 4.12, 5.4, 6.8)
    s.t.      V(F(x_k, u)) <= (1 - alpha) V(x_k)           (eqs 4.8, 5.3, 6.7)
              control ranges; path outputs <= bounds        (the hopper's leg force F_max)

with V(x) = (x - x*)' S (x - x*).  At x_k = x* the condition reads F(x*, u) = x*, which is imposed
as equalities (the inequality is degenerate there: its gradient vanishes on its feasible set), one
per coordinate of the next state that the controls move at the fixed point: a coordinate they do
not move (dF_i/du = 0 at (x*, u*), e.g. a walker's swing angle reset by its inner loop) holds at
the cycle whatever u is, and imposing it too would leave IPOPT more equalities than controls.

The problem is an :class:`~stepmap.optim.control.oclf.problem.OCLFProblem`, its NLP comes from
its transcription (:mod:`~stepmap.optim.control.oclf.transcription`).  A solve tries start
controls in turn (warm, the fixed point's, the best of a coarse grid) and, whatever the
transcription, re-simulates the controls with the exact step map: a solve is
:attr:`~stepmap.status.Status.SOLVED` only if the step succeeds there and the OCLF condition and
all bounds hold there.
"""

from __future__ import annotations

import contextlib
import io
import sys
import time
from functools import cached_property
from typing import Iterator, Mapping

import casadi as ca
import numpy as np

from ....errors import InputError
from ....failures import Failure
from ....status import Status
from ...core.lyapunov import QuadraticLyapunov
from ...core.step_map import step_map
from ..switch import ControlSwitch
from .attempt import Attempt, Verdict
from .problem import OCLFProblem, OCLFSolution
from .transcription import IPOPT_INFEASIBLE, IPOPT_LIMITS, IPOPT_SOLVED, NLP, parameter_layout

#: the OCLF condition as checked on the exact map: V_next <= (1 - alpha) V + FEASIBILITY_TOL
FEASIBILITY_TOL = 1e-9
#: below this V(x_k) the start state is the fixed point and F(x_k, u) = x* is imposed
V_ZERO = 1e-12
#: the solver status of a solve at x* answered by u* itself (:attr:`OCLF.only_u_star`)
AT_U_STAR = "fixed_point_controls"
#: a coordinate of the next state whose sensitivity to the controls at the fixed point is below this
#: (relative to the largest) is not moved by them (a walker's inner loop resets its swing angle to
#: about 1e-10, the integration's accuracy)
MOVED_RTOL = 1e-6


def _quiet_overconstrained(solver: ca.Function, args: dict) -> dict:
    """Call ``solver`` without CasADi's "NLP is overconstrained" warning, which is expected at
    x_k = x* when controls are fixed (a control switch's tie): F(x*, u) = x* has more rows than
    free controls but is consistent (the passive hopper conserves energy).  Other output passes."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(buf):
        res = solver(**args)
    rest = "".join(line for line in buf.getvalue().splitlines(keepends=True) if "overconstrained" not in line)
    if rest:
        sys.stderr.write(rest)
    return res


# -- the solver --------------------------------------------------------------------------------
class OCLF:
    """The OCLF trajectory optimisation of one step around the fixed point ``fixed_point``
    (thesis eqs 4.6-4.8): minimise the step's cost subject to V(F(x_k, u)) <= (1 - alpha) V(x_k)
    and the control and path bounds, by IPOPT on the exact step map; every answer is stepped
    again on the exact map before it is reported ``solved``.

    Parameters
    ----------
    fixed_point : mapping or sequence
        The section state x* the step is steered to.
    problem : OCLFProblem, optional
        The problem; or give its fields as keywords (below), not both.
    u_star : mapping or sequence, optional
        The fixed point's controls; default: the model's declared ``free_controls`` solved by
        :func:`~stepmap.optim.core.limit_cycle.fixed_point` with the state held at
        ``fixed_point``, else the control defaults.
    **fields
        The fields of :class:`~stepmap.optim.control.oclf.problem.OCLFProblem` (``model``
        required; ``S``, ``alpha``, ``cost``, ``parameters``, ``controls``, ``path_max``,
        ``control_switch``, ``transcription``, ``options``, ``ipopt``).  A step map given as ``model`` is
        used as it is.

    See Also
    --------
    OCLFProblem : the problem without its fixed point (what tabulate takes).
    tabulate : OCLF solves from many start states.
    QuadraticLyapunov : V.

    Examples
    --------
    Thesis 5.5.1: from {4.2, 1.48}, on the level set V = 1, one step to V <= 0.1:

    >>> import stepmap.optim as so
    >>> oc = so.OCLF([5.0, 1.3], S=[1.0, 11.1], alpha=0.9, model="hopper")
    >>> sol = oc.solve({"xdot": 4.2, "y": 1.48})
    >>> sol.status, sol.V_next <= 0.1 * sol.V
    (<Status.SOLVED: 'solved'>, True)
    >>> round(sol.V, 3), round(sol.V_next, 3)
    (1.0, 0.1)
    """

    def __init__(self, fixed_point, problem: OCLFProblem | None = None, u_star=None, **fields):
        if problem is not None and fields:
            raise InputError(f"problem: pass an OCLFProblem or its fields, not both (got also {sorted(fields)})")
        if problem is None:
            if fields.get("model") is None:
                raise InputError("model: pass a built-in model name, a model from stepmap.load_model(...) "
                                 "or a step map")
            problem = OCLFProblem(**fields)
            self.F = step_map(fields["model"], **dict(problem.options))
        else:
            self.F = step_map(problem.model, **dict(problem.options))
        self.problem = problem
        m = self.model = self.F.model
        self.p = problem.parameter_vector(m)
        self.x_star = self._state(fixed_point, "fixed_point")
        self.lyapunov = QuadraticLyapunov(self.x_star, problem.S_matrix)
        self.alpha, self.cost, self.transcription = problem.alpha, problem.cost, problem.transcription
        self.ipopt = problem.ipopt
        self.bounds = problem.bounds(m)
        self.lower, self.upper = self.bounds.vectors(m)
        mag = np.maximum(np.where(np.isfinite(self.lower), np.abs(self.lower), 0),
                         np.where(np.isfinite(self.upper), np.abs(self.upper), 0))
        self.u_scale = tuple(float(s) for s in np.maximum(1.0, mag))     # NLP variables u / u_scale
        self.switch = ControlSwitch.for_model(m, self.x_star, self.p) if problem.control_switch else None
        self.u_star = self._u_star(u_star)
        self._layout = parameter_layout(m)

    # -- inputs ----------------------------------------------------------------------------------
    def _state(self, x, what: str) -> np.ndarray:
        return self.model.section_point(x, what)

    def _controls(self, u, what: str) -> np.ndarray:
        m = self.model
        if isinstance(u, OCLFSolution):
            u = u.control_vector
        try:
            v = m.control_vector(u) if isinstance(u, Mapping) else m.as_vector("controls", u, m.nu)
        except ValueError as exc:
            raise InputError(f"{what}: {exc}") from None
        return v

    def _u_star(self, u_star) -> np.ndarray:
        if u_star is not None:
            u = self._controls(u_star, "u_star")
            if not np.all(np.isfinite(u)):
                raise InputError(f"u_star: controls must be finite, got {u}")
            return u
        free = self.model.defaults.free_controls
        if free:
            from ...core.limit_cycle import fixed_point

            lc = fixed_point(self.F, self.x_star, None, self.p, free=free)
            if lc.ok:
                return np.array(list(lc.controls.values()))
        return self.model.control_vector()

    def V(self, x) -> float:
        return float(self.lyapunov(x))

    @cached_property
    def moved(self) -> np.ndarray:
        """(nx,) booleans: the coordinates of the next state the controls move at (x*, u*) (every
        one when the step fails there); the fixed-point equalities at x_k = x* are imposed on them."""
        J = self.F.jacobian(self.x_star, self.u_star, self.p)
        if not J.result.ok:
            return np.ones(self.model.nx, dtype=bool)
        size = np.abs(J.dx_du).max(axis=1) if self.model.nu else np.zeros(self.model.nx)
        return size > MOVED_RTOL * max(1.0, float(size.max(initial=0.0)))

    @cached_property
    def only_u_star(self) -> bool:
        """At x_k = x* the equalities on the :attr:`moved` coordinates determine the controls: more
        of them than controls, dF/du on them of full column rank, so u* is the one solution near
        u* (a walker with push-off and hip torque moving all three coordinates of its section; an
        NLP with more equalities than unknowns is refused by IPOPT)."""
        J = self.F.jacobian(self.x_star, self.u_star, self.p)
        A = J.dx_du[self.moved] if J.result.ok else np.zeros((0, self.model.nu))
        return A.shape[0] > self.model.nu and np.linalg.matrix_rank(A) == self.model.nu

    def control_bounds(self, state) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) controls at start state ``state``: the bounds, with the controls the
        model's switch holds at 0 there fixed at 0 (with ``control_switch``)."""
        if self.switch is None:
            return self.lower, self.upper
        return self.switch.bounds_at(self._state(state, "state"), self.lower, self.upper)

    def wait_for_compilation(self) -> None:
        """Wait for the step map's and the NLP's libraries being compiled in the background (a
        first solve runs interpreted while they compile; later solves switch to them)."""
        self.F.wait_for_compilation()
        for nlp in self.transcription.built(self.F, self.cost, self.ipopt):
            if hasattr(nlp.solver, "wait"):
                nlp.solver.wait()

    # -- solving ---------------------------------------------------------------------------------
    def solve(self, state, warm=None) -> OCLFSolution:
        """Solve the OCLF problem from one start state.

        The starts tried, until one gives a solution: ``warm``, then the fixed point's controls,
        then the best of a coarse grid over the bounds.

        Parameters
        ----------
        state : mapping or sequence
            The section state x_k, by name or in the model's order.
        warm : mapping, sequence or OCLFSolution, optional
            Controls to start from, e.g. the nearest solved neighbour's solution.

        Returns
        -------
        OCLFSolution
            ``status`` (``solved`` only when the exact step map confirms the decrease condition
            and every bound), the controls, the exact next state, V, V_next and the cost.

        See Also
        --------
        solve_many : many start states, each warm-started from its solved neighbour.

        Examples
        --------
        >>> import stepmap.optim as so
        >>> oc = so.OCLF([5.0, 1.3], model="hopper", S=[1.0, 11.1], alpha=0.9)
        >>> first = oc.solve({"xdot": 4.2, "y": 1.48})
        >>> second = oc.solve(first.next_state, warm=first)
        >>> second.ok, second.V_next <= 0.1 * second.V
        (True, True)
        """
        x = self._state(state, "state")
        warm_u = None
        if warm is not None:
            warm_u = self._controls(warm, "warm")
            if not np.all(np.isfinite(warm_u)):
                warm_u = None                       # e.g. a failed neighbour: no controls
        t0 = time.perf_counter()
        Vk = self.V(x)
        box = self.control_bounds(x)
        best, attempts, iters, limited = None, 0, 0, 0
        if Vk < V_ZERO and self.only_u_star:          # judged on the exact map like any solve
            best = self.judge(x, Vk, Attempt(np.clip(self.u_star, *box), np.zeros(0), AT_U_STAR, 0), box)
            attempts = 1
        for u0 in ([] if best is not None and best.status is Status.SOLVED else self._starts(x, warm_u, box)):
            for att in self.transcription.attempts(self, x, Vk, u0, box):
                attempts += 1
                iters += att[0].iterations
                limited += att[1].status is Status.MAX_ITERATIONS
                if att[1].better_than(best):
                    best = att[1]
            if best is not None and best.status is Status.SOLVED:
                break
        seconds = time.perf_counter() - t0
        if best is None:
            failures = self._failures_everywhere(x, warm_u, box)
            seconds = time.perf_counter() - t0
            return self._result(x, Vk, np.full(self.model.nu, np.nan), Status.INFEASIBLE, "not_run", seconds, iters,
                                attempts, _every_control_fails(failures), failure=max(failures, key=failures.get))
        message = best.message
        if best.status is Status.MAX_ITERATIONS:
            message += f" ({limited} of {attempts} attempts stopped at IPOPT's limit)"
        return self._result(x, Vk, best.u, best.status, best.solver_status, seconds, iters, attempts, message)

    def _failures_everywhere(self, x, warm_u, box, points: int = 5) -> dict:
        """Failure -> count over the controls tried when no start gives a step: the starts and a
        grid of ``points`` per control over the bounds (u* +- 50% where a bound is infinite)."""
        m = self.model
        U = [np.clip(u, *box) for u in (warm_u, self.u_star) if u is not None]
        axes = [np.linspace(lo if np.isfinite(lo) else us - max(abs(us), 1.0) * 0.5,
                            hi if np.isfinite(hi) else us + max(abs(us), 1.0) * 0.5, points)
                for lo, hi, us in zip(*box, self.u_star)]
        U = np.vstack(U + [np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, m.nu)])
        codes = self.F.batch(np.repeat(x[None], len(U), axis=0), U, self.p).failure
        out: dict = {}
        for c in codes:
            f = m.failure(c)
            out[f] = out.get(f, 0) + 1
        return out

    def solve_many(self, states, warm=None) -> list[OCLFSolution]:
        """Solve for every row of ``states`` in order, each warm-started from the nearest state
        already solved (in the metric S), the first from ``warm``."""
        X = np.atleast_2d(np.asarray(states, dtype=float))
        out, solved = [], []
        for x in X:
            w = warm
            if solved:
                d = [self.lyapunov(x - s.state_vector + self.x_star) for s in solved]
                w = solved[int(np.argmin(d))]
            sol = self.solve(x, warm=w)
            out.append(sol)
            if sol.ok:
                solved.append(sol)
        return out

    def _starts(self, x, warm_u, box) -> Iterator[np.ndarray]:
        """Start controls, clipped to the bounds ``box``: warm, the fixed point's, then a grid point."""
        seen = []
        for u in (warm_u, self.u_star):
            if u is None:
                continue
            u = np.clip(u, *box)
            if not any(np.array_equal(u, s) for s in seen):
                seen.append(u)
                yield u
        g = self._grid_start(x, box)
        if g is not None:
            yield g

    def _grid_start(self, x, box) -> np.ndarray | None:
        """The controls of a coarse grid over the bounds whose exact step comes closest to the
        OCLF condition (the grid spans u* +- 50% where a bound is infinite)."""
        axes = []
        for lo, hi, us in zip(*box, self.u_star):
            span = max(abs(us), 1.0) * 0.5
            a, b = (lo if np.isfinite(lo) else us - span), (hi if np.isfinite(hi) else us + span)
            axes.append(np.linspace(a, b, 5))
        U = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, self.model.nu)
        r = self.F.batch(np.repeat(x[None], len(U), axis=0), U, self.p)
        if not r.ok.any():
            return None
        V = np.where(r.ok, self.lyapunov(np.where(r.ok[:, None], r.next_state, self.x_star)), np.inf)
        return U[int(np.argmin(V))]

    def run(self, nlp: NLP, x, u0, w0, backoff: float, box) -> Attempt:
        """One NLP solve from controls ``u0`` (and transcription variables ``w0``) at start state
        ``x``, the OCLF row backed off by ``backoff``, the controls within ``box``."""
        nx = self.model.nx
        zero = self.V(x) < V_ZERO
        fixed = self.moved if zero else np.zeros(nx, dtype=bool)
        lbg = [nlp.lbg, [-np.inf], np.where(fixed, 0.0, -np.inf)]
        ubg = [nlp.ubg, [np.inf if zero else -backoff], np.where(fixed, 0.0, np.inf)]
        scales = []          # each path row is divided by its bound (1 when unbounded)
        for name, n in nlp.path_rows.items():
            bound = float(self.bounds.path_max.get(name, np.inf))
            scale = abs(bound) if np.isfinite(bound) and bound != 0 else 1.0
            scales.append(scale)
            lbg.append(np.full(n, -np.inf))
            ubg.append(np.full(n, bound / scale))
        sc = np.asarray(self.u_scale)
        P = self._layout.pack(x_k=x, x_star=self.x_star, S=self.lyapunov.S, alpha=self.alpha, u_scale=sc)
        args = dict(x0=np.r_[u0 / sc, w0], p=np.r_[P, self.p, scales],
                    lbx=np.r_[box[0] / sc, nlp.lbw], ubx=np.r_[box[1] / sc, nlp.ubw],
                    lbg=np.concatenate(lbg), ubg=np.concatenate(ubg))
        if zero and np.count_nonzero(box[0] == box[1]) + np.count_nonzero(fixed) > self.model.nu:
            res = _quiet_overconstrained(nlp.solver, args)
        else:
            res = nlp.solver(**args)
        st = nlp.solver.stats()
        z = np.asarray(res["x"], dtype=float).ravel()
        # IPOPT may end up to its bound relaxation (1e-8 relative) outside the box: its answer is
        # projected onto the box, which lies inside the controls' declared bounds
        u = np.clip(z[:nlp.n_u] * sc, box[0], box[1])
        return Attempt(u, z[nlp.n_u:], st["return_status"], int(st.get("iter_count", 0)))

    # -- the exact re-simulation ------------------------------------------------------------------
    def judge(self, x, Vk, att: Attempt, box) -> Verdict:
        """``att`` re-simulated on the exact step map: SOLVED only if the step succeeds there and
        the OCLF condition (to FEASIBILITY_TOL) and every bound hold there."""
        u = att.u
        if att.solver_status in IPOPT_INFEASIBLE:
            return Verdict(Status.INFEASIBLE, np.inf, u, att.solver_status, "IPOPT: locally infeasible")
        if att.solver_status in IPOPT_LIMITS:
            return Verdict(Status.MAX_ITERATIONS, np.inf, u, att.solver_status, f"IPOPT: {att.solver_status}")
        if att.solver_status not in IPOPT_SOLVED and att.solver_status != AT_U_STAR:
            return Verdict(Status.FAILED, np.inf, u, att.solver_status, f"IPOPT: {att.solver_status}")
        r = self.F(x, u, self.p)
        if not r.ok:
            return Verdict(Status.FAILED, np.inf, u, att.solver_status,
                            f"the exact step fails at the solution ({r.failure.name})")
        excess = self.V(r.next_vector) - (1 - self.alpha) * Vk
        msgs = []
        if not excess <= FEASIBILITY_TOL:
            msgs.append(f"OCLF condition violated on the exact map by {excess:.3g}")
        tol = 1e-9 * np.maximum(1.0, np.maximum(np.abs(self.lower), np.abs(self.upper)))
        if np.any(u < box[0] - tol) or np.any(u > box[1] + tol):
            msgs.append("controls outside their bounds")
        for name, ub in self.bounds.path_max.items():
            if not r.outputs[name] <= ub * (1 + 1e-9):
                msgs.append(f"{name} = {r.outputs[name]:.6g} above its bound {ub:g}")
        if msgs:
            return Verdict(Status.FAILED, np.inf, u, att.solver_status, "; ".join(msgs), max(excess, 0.0))
        return Verdict(Status.SOLVED, r.outputs[self.cost], u, att.solver_status, "")

    def _result(self, x, Vk, u, status, solver_status, seconds, iters, attempts, message,
                failure=Failure.SOLVER_FAILED) -> OCLFSolution:
        """The solution at controls ``u`` (re-simulated on the exact map; ``failure`` where there
        are none)."""
        m = self.model
        if np.all(np.isfinite(u)):
            r = self.F(x, u, self.p)
            xn, outputs, failure = r.next_vector, r.outputs, r.failure
        else:
            xn, outputs = np.full(m.nx, np.nan), {n: float("nan") for n in m.output_names}
        V_next = self.V(xn) if np.all(np.isfinite(xn)) else float("nan")
        return OCLFSolution(status=status, solver_status=solver_status, state=m.named("state", x),
                            controls=m.named("control", u), next_state=m.named("state", xn), V=Vk, V_next=V_next,
                            cost=float(outputs.get(self.cost, np.nan)), cost_name=self.cost, outputs=dict(outputs),
                            failure=failure, iterations=iters, attempts=attempts, seconds=seconds, message=message)


def _every_control_fails(failures: dict) -> str:
    """The message of a start state where no control tried gives a step."""
    n = sum(failures.values())
    if len(failures) == 1:
        return f"every control tried ends in {next(iter(failures)).name} ({n}: the starts and a grid over the bounds)"
    counts = ", ".join(f"{f.name} ({k})" for f, k in sorted(failures.items(), key=lambda fk: -fk[1]))
    return f"every control tried fails its step ({n}: the starts and a grid over the bounds): {counts}"


def oclf_solve(fixed_point, state, warm=None, u_star=None, **fields) -> OCLFSolution:
    """One OCLF solve from ``state`` (the NLP is cached; building :class:`OCLF` solves the fixed
    point); ``fields``: those of :class:`~stepmap.optim.control.oclf.problem.OCLFProblem`."""
    return OCLF(fixed_point, u_star=u_star, **fields).solve(state, warm=warm)


__all__ = ["OCLF", "oclf_solve", "FEASIBILITY_TOL", "V_ZERO", "AT_U_STAR", "MOVED_RTOL"]
