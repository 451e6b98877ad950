"""Real-time stepping-stone planning: eq 7.3 by a bounded number of SQP iterations per plan,
warm-started from the previous plan shifted by one step (thesis 7.3.4 run online, in the spirit of
real-time iteration NMPC).

At each section the converged planner (:class:`~stepmap.optim.planning.planner.Planner`) searches the step
count N and solves the NLP of eq 7.3 to convergence from several starts.  :class:`RealTimePlanner`
instead

* keeps N from the previous plan, and changes it only when the terrain forces it: one step fewer
  when the horizon no longer extends a whole shortest step beyond the previous plan's end (the
  goal is near), and N +- 1 when every step of the previous plan is within ``length_slack`` of the
  upper (lower) step-length bound, i.e. from the plan's slack instead of re-solving three NLPs;
* warm-starts from the previous plan shifted by one step (its steps 2..N; a step appended to reach
  the new horizon end is predicted by the model with its foot moved onto a stone,
  :meth:`RealTimePlanner.shifted`), its multipliers shifted the same way (re-predicting every
  step from the new section instead was measured worse: its later steps drift from the previous
  plan's footholds, MCOT 0.210 against 0.152);
* runs CasADi's ``sqpmethod`` on the same NLP (:class:`~stepmap.optim.planning.nlp.PlanNLP`: exact
  gradients, Jacobians and Hessian of the Lagrangian by AD, or for the exact map assembled from
  its compiled derivatives, :meth:`~stepmap.optim.planning.nlp.PlanNLP.hessian`; the Hessian
  convexified by clipping its negative eigenvalues, or limited-memory BFGS; an l1-merit
  backtracking line search) for at
  most ``RealTimeSettings.max_iterations`` iterations, each QP solved by ``RealTimeSettings.qpsol``
  (DAQP by default, the fastest of the plugins per SQP iteration with the same convergence: the
  measurements are in docs/design-notes.md, "Measurements behind the constants"), the NLP's
  functions compiled when it is SX (``RealTimeSettings.compiled``);
* when that does not converge, tries a second start (the controls rolled out onto the stones,
  :meth:`RealTimePlanner.starts`) and a third that skips the previous plan's next foothold (the
  section moved so that it is out of reach), then N - 1 (from the shifted and the skipping start)
  and N + 1 (``RealTimeSettings.neighbours``; on the exact map N +- 1 come first once a run at N
  converged with a foothold off the stones, ``RealTimeSettings.neighbours_first``), each
  run perhaps followed by a retry with its first foothold held on the stone in reach nearest to
  it (``RealTimeSettings.first_foothold_retry``, off by default);
* on the exact map, reuses the lagged second derivatives of steps that moved less than
  ``RealTimeSettings.hessian_reuse`` (its Jacobians stay exact);
* when none of these converges, tries the converged planner's starts with this SQP at N - 1,
  N + 1 and N (``RealTimeSettings.search``) before falling back to the converged planner;
* accepts the plan (:meth:`RealTimePlanner.attempt`) only when the SQP converged (its primal and
  dual tolerances: the status is SOLVED) and the plan, re-checked, is feasible with its footholds
  on the stones with the planner's clearance; otherwise (MAX_ITERATIONS at the iteration bound,
  or FAILED) it falls back to the converged planner, so every accepted plan comes from a
  converged solve.

With ``RealTimeSettings.prepare`` (on by default), the plan for the next section is made while the
step to it is executed, from the section the run's exact map predicts for that step
(:meth:`RealTimePlanner.prepare`: advanced-step NMPC, Zavala and Biegler 2009, the preparation
phase of real-time iteration), and at the section reached the SQP starts from it as it is
(:meth:`RealTimePlanner.correct`) before the starts above; where the section is measured exactly the
correction converges at once (no iteration), and the time from the section to the plan is a
millisecond or a few, the preparation's time counted apart (``Plan.preparation``).

The first plan of a run has no previous plan: it is the converged planner's, made with the robot
at rest at its initial section before the first step (:func:`~stepmap.optim.planning.run.run_mpc`
reports it apart from the in-flight plans).
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import math
import os
import sys
from dataclasses import dataclass, field
from typing import Iterator

import casadi as ca
import numpy as np

from ...errors import InputError
from ...status import Status
from ..core.compile import compiled_nlpsol
from . import clock
from .nlp import InnerSolve, PlanNLP, solver_status
from .planner import Candidate, Plan, Planner


#: the message of an SQP run that converged to a plan off the stones (or, re-checked, infeasible)
OFF_STONES = "off_stones_or_infeasible"
#: quiet options of the CasADi QP plugins the real-time SQP can use
QP_OPTIONS = {
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 20000, "polish": True}},
    "qpoases": {"printLevel": "none", "sparse": False},     # dense: 3x faster than sparse on these QPs
    "daqp": {},
    "proxqp": {"proxqp": {"eps_abs": 1e-9}},
    "hpipm": {},
    "fatrop": {},
}


@contextlib.contextmanager
def c_output_to_stderr():
    """Send what C code prints to the process's stdout (file descriptor 1: qpOASES prints its
    licence banner there whatever its printLevel, FATROP its iterations) to its stderr (2), so
    that stdout stays clean for ``--json``, also while Python's ``sys.stdout`` is redirected."""
    fd = 1
    libc = ctypes.CDLL(None)
    with contextlib.suppress(AttributeError, OSError, ValueError):
        sys.stdout.flush()
    libc.fflush(None)
    saved = os.dup(fd)
    try:
        os.dup2(2, fd)
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved, fd)
        os.close(saved)


@dataclass(frozen=True)
class RealTimeSettings:
    """Settings of the real-time planner.  The defaults are the measured choice: ``stepmap
    reproduce stepping-stones`` compares the QP plugins, and the figures below are the 12
    in-flight planning problems of the converged surrogate run on the thesis-like terrain.

    Parameters
    ----------
    max_iterations : int
        SQP iterations per plan (the bound on the work of one plan), >= 1.
    qpsol : str
        The CasADi QP plugin, a key of :data:`QP_OPTIONS` (DAQP: the fastest per SQP iteration).
    tol, tol_dual : float
        The SQP's primal tolerance (constraint violation; the plan is re-checked against it) and
        dual tolerance (stationarity of the Lagrangian; None: ``tol``).  A plan is SOLVED only
        when both hold.  The dual tolerance changes a plan's cost by about its square: 1e-5 is
        the loosest that keeps the closed loops' MCOT (fewer SQP iterations than 1e-6, the same
        fallbacks; 1e-4 raises the MCOT).
    line_search : int
        Backtracking steps of the l1-merit line search.
    line_search_factor : float
        What each backtracking step shortens the step by (sqpmethod's ``beta``), in (0, 1).  0.5:
        CasADi's 0.8 converged on fewer problems (its line search failed and the iterates cycled
        between two points).
    length_slack : float
        A step within this distance of a step-length bound is at that bound (the N rule of the
        module docstring).
    shift_multipliers : bool
        Warm-start the multipliers too.
    neighbours : bool
        When no start converges at the N of the N rule, try N - 1 and N + 1 (from the shifted
        start) before the converged planner: near the goal the kept N can crowd the steps
        against their lower length bound, where one step fewer plans.
    first_foothold_retry : bool
        When an SQP run does not give a plan and its first foothold (the one executed next) is
        off the stones, run it again from where it ended with that foot held on the stone in
        reach nearest to it (:meth:`~stepmap.optim.planning.planner.Planner.first_foothold_bounds`).
        Off by default: over 25 seeded terrains (5 thesis-like, 20 short) it cut the fallbacks
        to the converged planner from 16 to 9 of 146 in-flight plans, at the same mean MCOT, but
        the plan it rescues is the first that converges, and on the report's terrain that led
        to a worse run (MCOT 0.226 instead of 0.179).
    neighbours_first : bool or None
        When an SQP run at the N of the N rule converges with a foothold off the stones, try N - 1
        and N + 1 before that N's other starts (which are tried after them).  None: for a model
        whose NLP is an MX graph (the exact map, whose SQP runs cost 100-300 ms each), not for an
        SX one (a surrogate's, 2-3 ms).  On the exact map over 7 thesis-like terrains it chose
        the same plans (the same MCOT on every terrain) in fewer runs: the longest plan on the
        report's terrain took 461 ms instead of 764, on another 198 ms instead of 481.  On the
        surrogate it changed the closed loops (worse MCOT on 2 of 8 thesis-like terrains).
    skip_start : bool
        Try the start that skips the previous plan's next foothold (:meth:`RealTimePlanner.starts`)
        at N and N - 1 when the stone of the previous plan's next foothold is out of reach.  Over
        16 seeded terrains (8 thesis-like, 8 short) the fallbacks to the converged planner went
        from 11 to 6 of 108 in-flight plans on the thesis-like terrains (3 of 31 on the short
        ones either way), at a mean MCOT of 0.202 against 0.199.  Tried whenever the first
        starts failed, it rescued more (15 to 4 fallbacks) but skipped stones it need not: the
        report's exact-map run then took MCOT 0.202 instead of 0.151.
    search : bool
        When no start converges, search before the converged planner (:meth:`RealTimePlanner.search`):
        the converged planner's starts with this SQP from cold multipliers, at N - 1, N + 1, then N,
        the first plan that converges.  The plans that fall back to IPOPT took 230-500 ms on
        the surrogate, more than the hopper's flight phase (about 0.3 s), and seconds on the
        exact map.  Over 8 thesis-like terrains with the surrogate it cut the fallbacks to IPOPT
        from 6 to 1 of about 105 in-flight plans and the longest plan from 230-440 ms to 9-46 ms,
        at a mean MCOT of 0.213 against 0.202: the same on the report's terrain and on 5 others,
        worse on 2 (0.196 instead of 0.161, 0.230 instead of 0.178), where IPOPT's plan, the best
        over N, led to a better run; on 8 short terrains 1 fallback instead of 3, at the same mean
        MCOT.  On the exact map over 7 thesis-like terrains: no fallback instead of 2, the same
        MCOT on 6, worse on 1 (0.156 instead of 0.145).  Tried first at N (where :meth:`attempt`
        failed already) it rescued as many but took up to 57 ms; the converged planner's whole
        search over N with this SQP, the best plan over N, took up to 89 ms and led to a mean
        MCOT of 0.219.
    convexify : str
        sqpmethod's ``convexify_strategy`` for the exact Hessian of the Lagrangian.
    convexify_margin : float
        The smallest eigenvalue the convexified Hessian keeps, > 0.  1e-3: with CasADi's 1e-7
        the QPs are nearly singular and DAQP converged on 8 problems in 17 iterations (median)
        instead of 9 in 12.
    hessian : str
        "exact" (convexified) or sqpmethod's "limited-memory" BFGS.
    prepare : bool
        Advanced-step planning (:meth:`RealTimePlanner.prepare`, :func:`~stepmap.optim.planning.run.run_mpc`):
        while a step is executed, plan for the section the step goes to, as the run's exact map
        predicts it from the section the planner saw and the step's controls; at the section reached,
        correct the prepared plan (:meth:`RealTimePlanner.correct`: the SQP from it) before the
        other starts.  A plan's ``seconds`` are then the time from the section to the plan (the
        correction, and the rest when it fails) and its ``preparation`` the time spent before
        the section, during the step.  Where the section is measured exactly the correction only
        checks the prepared plan (no iteration) and the plans are those made after the section.
        On the report's terrain (three runs): surrogate 0.8-0.9 / 0.9-1.9 ms (median / max)
        from the section to the plan instead of 2.4-2.9 / 31-37, exact map 1.4-1.8 / 3-36 ms (the
        max a preparation's overrun past its section) instead of 32-42 / 265-278, the same MCOTs.
        With the noisy section and the UKF (20 thesis-like terrains): 20 runs of 20 with every
        foothold on a stone instead of 16, plan max 40-45 ms instead of 71, MCOT median 0.213
        instead of 0.199.  Predicting the section by the plan's own model instead was measured
        worse for the surrogate: off by the surrogate's error, its corrections took 7-11 SQP
        iterations, 3 of 13 failed, and the run found other local optima (MCOT 0.219 instead
        of 0.179).
    hessian_reuse : float or None
        For a model with compiled second derivatives (the exact map): a step within this
        distance (max-norm of its inputs, and of its weights relative to their size) of one
        differentiated lately reuses its weighted second
        derivatives (:meth:`~stepmap.optim.planning.planning_model.CompiledStep.output_hessians`),
        >= 0; None: the model's own radius (1e-3, as the converged planner).  The gradients and
        Jacobians stay exact, so the KKT points do not change, but a lagged Hessian slows the
        SQP's convergence.  3e-2 took the exact-map plans of the short terrain of ``stepmap
        reproduce stepping-stones --quick`` from 55-59 ms to 31-33 ms (median, the same
        iterations: 1-4 per plan), but on the 14 in-flight problems of the thesis-like terrain it
        took 388 SQP iterations instead of 250 (one plan 135 instead of 26) at about the same
        median time, and one plan converged to another local optimum.
    elastic : bool
        sqpmethod's elastic mode (l1-relaxed QPs when a linearisation is infeasible).
    compiled : bool or None
        The NLP's functions (objective, constraints, their derivatives) as compiled C
        (:func:`~stepmap.optim.core.compile.compiled_nlpsol`, cached), or interpreted.  None
        compiles an NLP of SX expressions (a surrogate's: small C, a third of the time per SQP
        iteration outside the QP) and interprets an MX graph (the exact map's: its second
        derivatives through the event-located integration are too much C to compile).
    qp_options : dict
        Extra options of the QP plugin.
    """

    max_iterations: int = 50
    qpsol: str = "daqp"
    tol: float = 1e-6
    tol_dual: float | None = 1e-5
    line_search: int = 8
    line_search_factor: float = 0.5
    length_slack: float = 0.02
    shift_multipliers: bool = True
    neighbours: bool = True
    neighbours_first: bool | None = None
    convexify: str = "eigen-clip"
    convexify_margin: float = 1e-3
    first_foothold_retry: bool = False
    skip_start: bool = True
    search: bool = True
    hessian: str = "exact"
    prepare: bool = True
    hessian_reuse: float | None = None
    elastic: bool = False
    compiled: bool | None = None
    qp_options: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.max_iterations < 1:
            raise InputError(f"RealTimeSettings.max_iterations must be >= 1, got {self.max_iterations}")
        if self.qpsol not in QP_OPTIONS:
            raise InputError(f"RealTimeSettings.qpsol must be one of {sorted(QP_OPTIONS)}, got {self.qpsol!r}")
        if not (np.isfinite(self.tol) and self.tol > 0):
            raise InputError(f"RealTimeSettings.tol must be > 0, got {self.tol}")
        if not self.length_slack >= 0:
            raise InputError(f"RealTimeSettings.length_slack must be >= 0, got {self.length_slack}")
        if self.convexify not in ("none", "eigen-clip", "eigen-reflect", "regularize"):
            raise InputError(f"RealTimeSettings.convexify must be 'none', 'eigen-clip', 'eigen-reflect' or "
                             f"'regularize', got {self.convexify!r}")
        if self.hessian not in ("exact", "limited-memory"):
            raise InputError(f"RealTimeSettings.hessian must be 'exact' or 'limited-memory', got {self.hessian!r}")
        if self.tol_dual is not None and not (np.isfinite(self.tol_dual) and self.tol_dual > 0):
            raise InputError(f"RealTimeSettings.tol_dual must be > 0 (or None: tol), got {self.tol_dual}")
        if not (np.isfinite(self.convexify_margin) and self.convexify_margin > 0):
            raise InputError(f"RealTimeSettings.convexify_margin must be > 0, got {self.convexify_margin}")
        if not 0 < self.line_search_factor < 1:
            raise InputError(f"RealTimeSettings.line_search_factor must be in (0, 1), got {self.line_search_factor}")
        if self.hessian_reuse is not None and not (np.isfinite(self.hessian_reuse) and self.hessian_reuse >= 0):
            raise InputError(f"RealTimeSettings.hessian_reuse must be >= 0, got {self.hessian_reuse}")
        if self.line_search < 0:
            raise InputError(f"RealTimeSettings.line_search must be >= 0, got {self.line_search}")


class RealTimePlanner:
    """Eq 7.3 by warm-started, bounded SQP on the NLPs of ``planner`` (module docstring), with
    ``planner`` itself as the fallback.  Has the :class:`Planner` interface that
    :func:`~stepmap.optim.planning.run.run_mpc` uses.

    Parameters
    ----------
    planner : Planner
        The converged planner: its NLPs, settings and the fallback.
    settings : RealTimeSettings, optional
        SQP iterations, tolerances, Hessian, QP plugin and warm-start options.

    See Also
    --------
    Planner : the converged planner it wraps.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> from stepmap.optim.planning.terrain import random_terrain
    >>> terrain = random_terrain(0, length=2.5, start=(-1.0, 0.75))
    >>> run = so.run_mpc(so.RealTimePlanner(so.Planner(so.exact_model("hopper_nondim"), so.TerrainCost(terrain))))
    >>> run.status, run.footholds_on_stones
    (<Status.SOLVED: 'solved'>, True)
    """

    def __init__(self, planner: Planner, settings: RealTimeSettings | None = None):
        self.planner = planner
        self.settings = settings or RealTimeSettings()
        self._solvers: dict[int, ca.Function] = {}

    # the Planner interface run_mpc needs
    @property
    def cost(self):
        return self.planner.cost

    @property
    def model(self):
        return self.planner.model

    @property
    def problem(self):
        return self.planner.problem

    def placement_onto_stone(self, x: float, z, u) -> float:
        return self.planner.placement_onto_stone(x, z, u)

    @property
    def name(self) -> str:
        return f"realtime-sqp/{self.settings.qpsol}"

    @property
    def compiled(self) -> bool:
        """Whether the SQP's NLP functions are compiled C (``RealTimeSettings.compiled``)."""
        c = self.settings.compiled
        return self.model.symbolic is ca.SX if c is None else bool(c)

    @property
    def prepares(self) -> bool:
        """Whether :func:`~stepmap.optim.planning.run.run_mpc` prepares each plan during the step
        before its section (``RealTimeSettings.prepare``)."""
        return bool(self.settings.prepare)

    @property
    def neighbours_first(self) -> bool:
        """Whether N +- 1 come before the other starts at N after a run off the stones
        (``RealTimeSettings.neighbours_first``)."""
        n = self.settings.neighbours_first
        return self.model.symbolic is ca.MX if n is None else bool(n)

    def solver(self, N: int) -> ca.Function:
        """CasADi's sqpmethod on the NLP of N steps (built once per N)."""
        if N not in self._solvers:
            nlp, s = self.planner.nlp(N), self.settings
            qp_opts = {**QP_OPTIONS[s.qpsol], **(nlp.stages if s.qpsol == "hpipm" else {}), **s.qp_options,
                       "error_on_fail": False}
            opts = {"qpsol": s.qpsol, "qpsol_options": qp_opts, "max_iter": s.max_iterations, "tol_pr": s.tol,
                    "tol_du": s.tol if s.tol_dual is None else s.tol_dual, "max_iter_ls": s.line_search,
                    "beta": s.line_search_factor,
                    "hessian_approximation": s.hessian, "elastic_mode": s.elastic,
                    **({"convexify_strategy": s.convexify, "convexify_margin": s.convexify_margin}
                       if s.hessian == "exact" else {}),
                    "print_header": False, "print_iteration": False, "print_status": False, "print_time": False,
                    "error_on_fail": False, "calc_lam_p": False, "show_eval_warnings": False}
            if s.hessian == "exact" and nlp.hessian() is not None:
                opts["hess_lag"] = nlp.hessian(reuse=s.hessian_reuse)
            problem = {"x": nlp.w, "p": nlp.p, "f": nlp.f, "g": nlp.g}
            with c_output_to_stderr():
                self._solvers[N] = (compiled_nlpsol(f"realtime{N}", "sqpmethod", problem, opts,
                                                    tag=f"realtime_{self.model.name}_{N}") if self.compiled
                                    else ca.nlpsol(f"realtime{N}", "sqpmethod", problem, opts))
        return self._solvers[N]

    def step_count(self, warm: Plan, x0: float, distance: float) -> int:
        """N for the next plan from the previous plan ``warm`` (module docstring)."""
        counts = self.planner.step_counts(distance)
        Lmin, Lmax = self.planner.bounds.progress_range
        appended = x0 + distance - warm.positions[-1]
        N = warm.steps if appended >= Lmin else warm.steps - 1
        lengths = np.diff(warm.positions)
        if np.all(lengths >= Lmax - self.settings.length_slack):
            N += 1
        elif np.all(lengths <= Lmin + self.settings.length_slack):
            N -= 1
        return min(max(N, counts[0]), counts[-1])

    def step_count_and_neighbours(self, warm: Plan, x0: float, distance: float) -> tuple[int, list[int]]:
        """N of :meth:`step_count` and those of N - 1, N + 1 that the distance allows."""
        N, allowed = self.step_count(warm, x0, distance), self.planner.step_counts(distance)
        return N, [n for n in (N - 1, N + 1) if n in allowed]

    def shifted(self, nlp: PlanNLP, warm: Plan, z0, x0: float, distance: float, skip: int = 1) -> np.ndarray:
        """The previous plan shifted by one step, resized to ``nlp.N`` steps ending at x0 + distance.

        The steps kept from ``warm`` keep its controls, section states and positions.  Each step
        appended beyond them (the horizon moved on by one step) starts from the last kept section:
        its placement puts the foot on the nearest stone
        (:meth:`~stepmap.optim.planning.planner.Planner.placement_onto_stone`) and its section state and
        position are the model's prediction, so that the start's only violated constraints are
        the first step's (the section the plan starts from moved) and the end of the horizon.
        Repeating the last step instead put the appended foothold in a gap in 8 of the 12
        in-flight problems of the thesis-like terrain, and the SQP then converged on 9 of them
        instead of 11 (``stepmap reproduce stepping-stones``).

        ``skip`` = 2 drops the previous plan's next foothold as well: the first step goes from the
        new section to the foothold after it (its placement by
        :meth:`~stepmap.optim.planning.planner.Planner.placement_for_foothold`),
        and the plan goes on with the previous plan's steps from there.  This is the start for
        the case where the section the plan starts from has moved so that the next foothold is no
        longer reachable with the clearance (the placement at its bound puts the foot at
        the stone's edge)."""
        s, k = min(skip, warm.steps - 1), self.planner.placement
        kept = (warm.controls[s:], warm.states[s + 1:], warm.positions[s + 1:])
        U, Z, X = (np.array(a, dtype=float) for a in self.planner.resize(*kept, nlp.N, x0, distance,
                                                                                   nlp.bounds.terminal))
        if s > 1:                                        # the first step reaches the foothold it skips to
            U[0, k] = self.planner.placement_for_foothold(x0, z0, warm.footholds[s], U[0])
        zl, zu = self.planner.bounds.states
        for i in range(min(len(kept[0]), nlp.N), nlp.N):
            z, x = (np.asarray(z0, float), 0.0) if i == 0 else (Z[i - 1], X[i - 1])
            U[i, k] = self.planner.placement_onto_stone(x0 + x, z, U[i])
            step = self.model(z, U[i])
            if not step.ok:
                break
            Z[i] = np.clip(step.z_next, zl, zu)
            X[i] = x + step.progress                     # the last section within the terminal tolerance
            if i == nlp.N - 1:                           # of the horizon's end (at it, when there is none)
                X[i] = np.clip(X[i], distance - nlp.bounds.terminal, distance + nlp.bounds.terminal)
        return nlp.pack(U, Z, X)

    def plan(self, z0, x0: float, distance: float | None = None, warm: Plan | None = None,
             steps=None, min_step: float | None = None, prepared: Plan | None = None) -> Plan:
        """A plan of eq 7.3 from section ``z0`` at ``x0`` over ``distance`` (default the horizon):
        the prepared plan corrected at this section (:meth:`correct`), else the real-time SQP's
        (:meth:`attempt`), else its search's, each when it is SOLVED, else (no previous plan, or
        no SQP run converged to a feasible plan on the stones) the converged planner's.
        ``steps``: one step count to use (otherwise the N rule); ``min_step``: as for
        :meth:`Planner.plan`; ``prepared``: the plan :meth:`prepare` made for this section from
        ``warm`` (its time becomes the plan's ``preparation``)."""
        z0 = np.asarray(z0, dtype=float).ravel()
        distance = self.planner.settings.horizon if distance is None else float(distance)
        ahead = prepared.seconds if prepared is not None else 0.0
        if warm is None or not warm.ok:
            return dataclasses.replace(self._fallback(z0, x0, distance, warm, steps, min_step, None), preparation=ahead)
        first = self.correct(z0, x0, distance, prepared, steps, min_step) if prepared is not None else None
        if first is None or not first.ok:
            first = _after(first, self.attempt(z0, x0, distance, warm, steps, min_step))
        if not first.ok and self.settings.search:
            first = self.search(z0, x0, distance, warm, steps, min_step, first)
        if not first.ok:
            first = self._fallback(z0, x0, distance, warm, steps, min_step, first)
        return dataclasses.replace(first, preparation=ahead)

    def prepare(self, plan: Plan, distance: float, steps=None, min_step: float | None = None,
                section: tuple | None = None) -> Plan | None:
        """The plan for the next section, made while the step to it is executed (advanced-step NMPC:
        Zavala and Biegler 2009; the preparation phase of real-time iteration): :meth:`plan` from
        ``section`` = (state, position), the section predicted for the step ``plan`` starts with (default
        the plan's own prediction, its second section state and position), over ``distance``, with
        ``plan`` as the previous plan.  At the section reached, :meth:`correct` starts from it.  None
        when ``plan`` failed or has one step (the run's last)."""
        if not plan.ok or plan.steps < 2:
            return None
        z1, x1 = (plan.states[1], float(plan.positions[1])) if section is None else section
        return self.plan(z1, float(x1), distance, warm=plan, steps=steps, min_step=min_step)

    def correct(self, z0, x0: float, distance: float, prepared: Plan, steps=None,
                min_step: float | None = None) -> Plan | None:
        """The prepared plan (:meth:`prepare`) at the section the step reached, ``z0`` at ``x0``:
        the real-time SQP from it as it is (the same N, its section states, its footholds, its last
        section moved to within the terminal tolerance of the end of this horizon, and its
        multipliers).  Where the step went as
        predicted it is already a KKT point: the SQP only checks it.  None when the prepared
        plan failed or its N is not allowed here (``steps``)."""
        N = prepared.steps
        if not prepared.ok or (steps is not None and N not in [int(n) for n in steps]):
            return None
        self.solver(N)                                   # built once per N: not part of the plan's time
        t0 = clock.now()
        z0 = np.asarray(z0, dtype=float).ravel()
        nlp = self.planner.nlp(N)
        p = nlp.parameters(z0, x0, distance)
        X = np.asarray(prepared.positions[1:], float) - x0
        X[-1] = np.clip(X[-1], distance - nlp.bounds.terminal, distance + nlp.bounds.terminal)
        w0 = nlp.pack(prepared.controls, prepared.states[1:], X, prepared.footholds - prepared.positions[:-1])
        bounds = dict(p=p, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lower_g(min_step), ubg=nlp.ubg)
        if self.settings.shift_multipliers and prepared.multipliers is not None:
            bounds.update(lam_x0=prepared.multipliers[:len(w0)], lam_g0=prepared.multipliers[len(w0):])
        cands: list[Candidate] = []
        w, multipliers, status = self._solve(N, w0, bounds, nlp, p, min_step, cands)
        plan = self.planner.make_plan(nlp, w, p, z0, distance, status, clock.now() - t0, cands, multipliers)
        return dataclasses.replace(plan, solver=f"{self.name} (prepared)")

    def search(self, z0, x0: float, distance: float, warm: Plan, steps=None, min_step: float | None = None,
               first: Plan | None = None) -> Plan:
        """For when :meth:`attempt` failed: the converged planner's starts (the previous plan's
        tail and its default guess, each rolled out onto the stones and as it is:
        :meth:`~stepmap.optim.planning.planner.Planner.plan` at one N) with the real-time SQP from
        cold multipliers as the inner solver (:meth:`inner_solve`), at N - 1, N + 1 and then N of
        :meth:`step_count` (``steps``: those given), the first N whose plan converges on the
        stones; its time and candidates include ``first``'s."""
        if steps is None:
            N, neighbours = self.step_count_and_neighbours(warm, x0, distance)
            counts = neighbours + [N]
        else:
            counts = [int(n) for n in steps]
        for n in counts:
            self.solver(n)                               # built once per N: not part of the plan's time
        seconds, cands = (first.seconds, first.candidates) if first is not None else (0.0, ())
        for n in counts:
            plan = self.planner.plan(z0, x0, distance, warm=warm, steps=[n], min_step=min_step, solve=self.inner_solve)
            seconds, cands = seconds + plan.seconds, cands + plan.candidates
            if plan.ok:
                break
        return dataclasses.replace(plan, seconds=seconds, candidates=cands, solver=f"{self.name} (search)")

    def inner_solve(self, nlp: PlanNLP, w0: np.ndarray, p: np.ndarray, min_step: float | None = None) -> InnerSolve:
        """One real-time SQP run on ``nlp`` from ``w0`` with cold multipliers, as the converged
        planner's inner solve (:meth:`~stepmap.optim.planning.nlp.PlanNLP.solve`'s result)."""
        cands: list[Candidate] = []
        bounds = dict(p=p, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lower_g(min_step), ubg=nlp.ubg)
        w, multipliers, status = self._solve(nlp.N, w0, bounds, nlp, p, min_step, cands)
        c = cands[-1]
        return InnerSolve(w, c.iterations, multipliers, status=status, message=c.message, seconds=c.seconds)

    def starts(self, nlp: PlanNLP, warm: Plan, z0, x0: float, distance: float) -> Iterator[np.ndarray]:
        """The warm starts the SQP tries in turn, each made only when asked for: the previous
        plan shifted (:meth:`shifted`), then the same controls stepped through the model from the
        new section with every foot moved onto a stone
        (:meth:`~stepmap.optim.planning.planner.Planner.stone_rollout`; skipped when it is the
        same), then (``RealTimeSettings.skip_start``), when the stone of the previous plan's next
        foothold is out of reach (:meth:`next_foothold_out_of_reach`), the previous plan shifted by
        two steps, that foothold skipped (:meth:`shifted` with ``skip=2``).  The second start reaches other
        stones than the first when the section the plan starts from moved a foothold into a gap; as
        the only start it was measured worse (module docstring)."""
        first = self.shifted(nlp, warm, z0, x0, distance)
        yield first
        second = self.planner.stone_rollout(nlp, first, z0, x0)
        if second is not None and not np.array_equal(second, first):
            yield second
        if self.settings.skip_start and self.next_foothold_out_of_reach(warm, z0, x0):
            yield self.shifted(nlp, warm, z0, x0, distance, skip=2)

    def next_foothold_out_of_reach(self, warm: Plan, z0, x0: float) -> bool:
        """Whether the stone of the previous plan's next foothold (its second) is out of reach
        of the foot from section ``z0`` at ``x0`` with the planner's clearance (the placement over
        its range), so that the plan must skip it; False for a plan of fewer than three steps."""
        if warm.steps < 3:
            return False
        terrain = self.planner.cost.terrain
        stone = next((s for s in terrain.stones if s.start <= warm.footholds[1] <= s.end), None)
        clearance = self.planner.settings.clearance * self.planner.cost.margin
        return stone is not None and stone not in terrain.stones_within(*self.planner.reach(z0, x0), clearance)

    def attempt(self, z0, x0: float, distance: float, warm: Plan, steps=None, min_step: float | None = None) -> Plan:
        """The real-time SQP alone: from each of :meth:`starts` in turn at the N of
        :meth:`step_count`, then (``RealTimeSettings.neighbours``) from the shifted start (and the
        one skipping the next foothold) at N - 1 and from the shifted start at N + 1, until one
        converges; with :attr:`neighbours_first`, a run at N that converges off the stones sends
        the search to N - 1 and N + 1 before N's other starts.

        A Plan with one candidate per SQP run; its status is SOLVED only when sqpmethod converged
        (``tol``, ``tol_dual``) within ``max_iterations`` and the plan, re-checked, is feasible
        with its footholds on the stones; otherwise the plan holds the last iterate with the
        failed status.  ``steps``: the one step count to use (no neighbours).  ``seconds`` covers
        every run and excludes building the solvers (once per N)."""
        z0 = np.asarray(z0, dtype=float).ravel()
        if steps is not None and len(steps) == 1:
            counts = [int(steps[0])]
        else:
            N, neighbours = self.step_count_and_neighbours(warm, x0, distance)
            counts = [N] + (neighbours if self.settings.neighbours else [])
        for n in counts:
            self.solver(n)                               # built once per N: not part of the plan's time
        t0 = clock.now()
        p = self.planner.nlp(counts[0]).parameters(z0, x0, distance)
        cands, order, deferred, status = [], list(counts), {}, None
        while order:
            n = order.pop(0)
            nlp = self.planner.nlp(n)
            bounds = dict(p=p, lbx=nlp.lbx, ubx=nlp.ubx, lbg=nlp.lower_g(min_step), ubg=nlp.ubg)
            if self.settings.shift_multipliers and warm.multipliers is not None:
                bounds.update(nlp.shift_multipliers(warm.multipliers, warm.steps))
            if n in deferred:                           # the rest of N's starts, after N +- 1
                starts = deferred[n]
            elif n == counts[0]:
                starts = self.starts(nlp, warm, z0, x0, distance)
            else:                                       # at N +- 1 the shifted start, at N - 1 also the skipping one
                skips = (1, 2) if n < counts[0] and self.settings.skip_start and \
                    self.next_foothold_out_of_reach(warm, z0, x0) else (1,)
                starts = (self.shifted(nlp, warm, z0, x0, distance, skip) for skip in skips)
            for w0 in starts:
                w, multipliers, status = self._solve(n, w0, bounds, nlp, p, min_step, cands)
                retry = self._first_foothold_retry(nlp, w, z0, x0, bounds, multipliers) if (
                    status is not Status.SOLVED and self.settings.first_foothold_retry) else None
                if retry is not None:
                    w, multipliers, status = self._solve(n, *retry, nlp, p, min_step, cands)
                last = (nlp, w, multipliers, status)
                if status is Status.SOLVED:
                    break
                if (n == counts[0] and n not in deferred and order and self.neighbours_first
                        and cands[-1].message == OFF_STONES):
                    deferred[n] = starts
                    order.append(n)
                    break
            if status is Status.SOLVED:
                break
        nlp, w, multipliers, status = last
        plan = self.planner.make_plan(nlp, w, p, z0, distance, status, clock.now() - t0, cands, multipliers)
        return dataclasses.replace(plan, solver=self.name)

    def _solve(self, N: int, w0: np.ndarray, bounds: dict, nlp: PlanNLP, p: np.ndarray, min_step, cands: list):
        """One SQP run from ``w0``; appends its :class:`Candidate` to ``cands``.  Returns
        (w, multipliers, status)."""
        solver = self.solver(N)
        t1 = clock.now()
        w, multipliers, iterations = w0, None, 0
        try:
            with c_output_to_stderr():
                sol = solver(x0=w0, **bounds)
            st = solver.stats()
            w = np.asarray(sol["x"], dtype=float).ravel()
            multipliers = np.concatenate([np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel()])
            status, message, iterations = solver_status(st), str(st["return_status"]), int(st["iter_count"])
        except RuntimeError as exc:                     # a QP plugin's own failure (e.g. OSQP's update)
            status, message = Status.FAILED, f"error: {exc}".splitlines()[0][:120]
        secs = clock.now() - t1
        if status is Status.SOLVED and not (nlp.feasible(w, p, min_step, tol=self.settings.tol)
                                            and self.planner.on_stones(nlp, w, p)):
            status, message = Status.FAILED, OFF_STONES      # re-checked: not a plan
        f = float(nlp.info(w, p)[0]) if status is Status.SOLVED else math.inf
        cands.append(Candidate(N, f, iterations, status=status, message=message, seconds=secs))
        return w, multipliers, status

    def _first_foothold_retry(self, nlp: PlanNLP, w: np.ndarray, z0, x0: float, bounds: dict, multipliers):
        """(start, bounds) of a retry from where a failed SQP run ended, ``w``, with the first
        step's placement bounded so that its foot lands on the stone in reach nearest to where it
        landed (:meth:`~stepmap.optim.planning.planner.Planner.first_foothold_bounds`), the placement moved
        into those bounds and the multipliers of the failed run; None when that foot is on a
        stone already (or none is in reach, or the run ended in NaN)."""
        if not np.all(np.isfinite(w)):
            return None
        k = self.planner.placement
        scale, u0 = nlp.scale[k], nlp.unpack(w)[0][0]
        held = self.planner.first_foothold_bounds(x0, z0, u0)
        if held is None:
            return None
        lbx, ubx, start = bounds["lbx"].copy(), bounds["ubx"].copy(), w.copy()
        lbx[k], ubx[k] = held[0] / scale, held[1] / scale
        start[k] = self.planner.placement_onto_stone(x0, z0, u0) / scale
        start[k] = min(max(start[k], lbx[k]), ubx[k])
        out = {**bounds, "lbx": lbx, "ubx": ubx}
        if multipliers is not None and np.all(np.isfinite(multipliers)):
            out.update(lam_x0=multipliers[:len(w)], lam_g0=multipliers[len(w):])
        return start, out

    def _fallback(self, z0, x0, distance, warm, steps, min_step, first: Plan | None) -> Plan:
        """The converged planner's plan; its time and candidates include the failed ``first``."""
        t0 = clock.now()
        plan = self.planner.plan(z0, x0, distance, warm=warm, steps=steps, min_step=min_step)
        before = (first.seconds, first.candidates) if first is not None else (0.0, ())
        return dataclasses.replace(plan, seconds=before[0] + clock.now() - t0,
                                   candidates=before[1] + plan.candidates,
                                   solver=f"{self.planner.settings.solver} (fallback)" if warm is not None else plan.solver)


def _after(first: Plan | None, plan: Plan) -> Plan:
    """``plan`` with the time and candidates of the failed ``first`` before its own."""
    if first is None:
        return plan
    return dataclasses.replace(plan, seconds=first.seconds + plan.seconds, candidates=first.candidates + plan.candidates)


__all__ = ["RealTimePlanner", "RealTimeSettings", "QP_OPTIONS", "c_output_to_stderr"]
