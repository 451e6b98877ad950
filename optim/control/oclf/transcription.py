"""How an OCLF problem becomes an NLP: the transcription you plug in (thesis 6.5.1).

Each transcription builds its NLP once per model and process (the start state, the fixed point,
S and alpha are NLP parameters and every bound is a solve-time input, so one NLP serves every
sample of every fixed point), and says which attempts a solve makes from one start:

* :class:`SingleShooting` (default): the exact step map (``StepMap.function``) as one shooting
  interval, as the thesis does (6.5.1); derivatives by AD through the event-located integration
  (saltation-correct), limited-memory Hessian; its NLP functions are compiled C (cached).  Path
  bounds apply to the step map's tracked maxima (every integration grid and event state).
* :class:`MultipleShooting`: the multiple-shooting transcription of
  :mod:`~stepmap.optim.core.shooting`, exact Hessian, interpreted (its C is tens of MB).  The
  event order of the step changes with u; the attempts follow the exact map's order and, when a
  segment between two events shrinks to zero, try the swapped order.  Slower and less robust than
  single shooting here (see the peer-oclf report).

The NLP's parameters are ``[P; p; path_scale]``: ``P`` laid out by :func:`parameter_layout`
(x_k, x*, S, alpha and the controls' scales, read by name), the model parameters ``p`` and one
scale per bounded path output.  The NLP's variables are the controls divided by their scales,
then (multiple shooting) the transcription's own.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Iterator

import casadi as ca
import numpy as np

from ....errors import InputError
from ....status import Status
from ...core.compile import compiled_nlpsol
from ...core.model import GeneratedModel
from ...core.shooting import Mesh, StepTrace, StepTranscription, Schedule, trace_step, transcribe
from ...core.step_map import StepMap
from ...infra import registry
from ...infra.layout import Layout
from .attempt import Attempt, AttemptRunner, Verdict

#: the NLP asks for V_next <= (1 - alpha) V - BACKOFF (margin for the re-simulation)
BACKOFF = 1e-9

#: IPOPT's defaults for the OCLF: the work is bounded by ``max_iter``, never by a wall-time cap, so
#: that a result does not depend on the machine's load (a 5 s cap made the first solve of a model
#: fail under load while its NLP ran interpreted, compiling in the background); a caller that
#: wants a time bound passes ``ipopt={"max_wall_time": ...}`` (``OCLFProblem.ipopt``)
IPOPT_OPTIONS = {"ipopt.print_level": 0, "print_time": False, "show_eval_warnings": False, "calc_lam_p": False,
                 "ipopt.sb": "yes",
                 "ipopt.tol": 1e-10, "ipopt.acceptable_tol": 1e-7, "ipopt.acceptable_iter": 5,
                 "ipopt.max_iter": 200, "ipopt.constr_viol_tol": 1e-10, "ipopt.honor_original_bounds": "yes"}
IPOPT_SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def ipopt_options(base: dict, ipopt: tuple = ()) -> dict:
    """``base`` (CasADi's nlpsol options) with the problem's IPOPT options, named without
    ``"ipopt."`` (:attr:`~stepmap.optim.control.oclf.problem.OCLFProblem.ipopt`), on top."""
    return {**base, **{f"ipopt.{k}": v for k, v in ipopt}}
IPOPT_INFEASIBLE = ("Infeasible_Problem_Detected",)
#: IPOPT stopped by a limit of its own (``max_iter``; a CPU or wall-time cap when the caller sets
#: one): :attr:`~stepmap.status.Status.MAX_ITERATIONS`, not converged and not refuted
IPOPT_LIMITS = ("Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded", "Maximum_WallTime_Exceeded")


def parameter_layout(model: GeneratedModel) -> Layout:
    """The blocks of the NLP parameter ``P``: start state, fixed point, S, alpha, control scales."""
    nx = model.nx
    return Layout(x_k=nx, x_star=nx, S=(nx, nx), alpha=1, u_scale=model.nu)


@dataclass(frozen=True)
class NLP:
    """One transcribed OCLF problem (built once per process and key)."""

    solver: ca.Function
    n_u: int
    lbw: np.ndarray             # bounds of the variables after the controls
    ubw: np.ndarray
    lbg: np.ndarray             # bounds of the constraint rows before the OCLF rows
    ubg: np.ndarray
    path_rows: dict             # path output name -> number of rows (after the OCLF rows, sorted by name),
    #                             each divided by its path_scale parameter
    transcription: StepTranscription | None
    problem: dict = field(repr=False)   # x, p, f, g expressions (for inspection and tests)


def _oclf_rows(P: dict, x, x_next):
    """[V(x_next) - (1 - alpha) V(x_k); x_next - x*] (eqs 4.7-4.8), from the blocks of ``P``."""
    dn, dk = x_next - P["x_star"], x - P["x_star"]
    return ca.vertcat(ca.bilin(P["S"], dn, dn) - (1 - P["alpha"]) * ca.bilin(P["S"], dk, dk), x_next - P["x_star"])


@dataclass(frozen=True)
class SingleShooting:
    """The step map as the only shooting interval (thesis 6.5.1; the default).

    See Also
    --------
    MultipleShooting : the other transcription.
    OCLF : takes either as ``transcription``.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> oc = so.OCLF([5.0, 1.3], model="hopper", S=[1.0, 11.1], transcription=so.SingleShooting())
    >>> oc.solve({"xdot": 4.2, "y": 1.48}).status
    <Status.SOLVED: 'solved'>
    """

    def nlp(self, F: StepMap, cost: str, ipopt: tuple = ()) -> NLP:
        """The NLP for step map ``F`` minimising output ``cost`` (compiled C, cached), with the
        IPOPT options ``ipopt`` on top of :data:`IPOPT_OPTIONS`."""
        def build():
            m = F.model
            lay = parameter_layout(m)
            P, p, v = ca.MX.sym("P", lay.size), ca.MX.sym("p", m.np), ca.MX.sym("v", m.nu)
            blocks = lay.unpack(P)
            x = blocks["x_k"]
            out = F.function(x, v * blocks["u_scale"], p)
            x_next, y = out[0], out[2]
            names = m.output_names
            path = sorted(m.defaults.path_bounds)
            ps = ca.MX.sym("path_scale", len(path))
            g = ca.vertcat(_oclf_rows(blocks, x, x_next), *[y[names.index(n)] / ps[i] for i, n in enumerate(path)])
            problem = {"x": v, "p": ca.vertcat(P, p, ps), "f": y[names.index(cost)], "g": g}
            opts = ipopt_options(dict(IPOPT_OPTIONS, **{"ipopt.hessian_approximation": "limited-memory"}), ipopt)
            tag = f"oclf_single_{m.module}"
            solver = compiled_nlpsol(tag, "ipopt", problem, opts, tag, background=True)
            return NLP(solver, m.nu, np.zeros(0), np.zeros(0), np.zeros(0), np.zeros(0), {n: 1 for n in path},
                       None, problem)
        return registry.get("oclf_nlp", F.model, ("single", cost, ipopt), build)

    def built(self, F: StepMap, cost: str, ipopt: tuple = ()) -> list[NLP]:
        """The NLPs this transcription has built for ``F``, ``cost`` and the IPOPT options
        ``ipopt`` in this process (the key :meth:`nlp` builds them under)."""
        nlp = registry.find("oclf_nlp", F.model, ("single", cost, ipopt))
        return [] if nlp is None else [nlp]

    def attempts(self, oc: AttemptRunner, x, Vk, u0, box) -> Iterator[tuple[Attempt, Verdict]]:
        """One NLP solve from ``u0`` (none when the exact step fails there: IPOPT cannot start)."""
        if oc.F(x, u0, oc.p).ok:
            att = oc.run(self.nlp(oc.F, oc.cost, oc.ipopt), x, u0, np.zeros(0), BACKOFF, box)
            yield att, oc.judge(x, Vk, att, box)

    def as_json(self) -> dict:
        return {"kind": "single"}


@dataclass(frozen=True)
class MultipleShooting:
    """The multiple-shooting transcription of :mod:`~stepmap.optim.core.shooting`: the step's
    phases cut into shooting intervals, the events as segment ends with free durations.

    Parameters
    ----------
    mesh : Mesh
        Intervals per segment and RK8 steps per interval.
    split_kinks : bool
        Shoot across the kinks of absolute values (e.g. ``|P|`` in an energy cost) as segment ends,
        so that each segment's NLP functions are smooth.

    See Also
    --------
    SingleShooting : the default transcription.
    transcribe : the multiple-shooting transcription of a step.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> from stepmap.optim.core.shooting import Mesh
    >>> ms = so.MultipleShooting(Mesh(intervals=2, substeps=2))
    >>> ms.mesh
    Mesh(intervals=2, substeps=2)
    >>> oc = so.OCLF([5.0, 1.3], model="hopper", S=[1.0, 11.1], transcription=ms)
    >>> type(oc.transcription).__name__
    'MultipleShooting'
    """

    mesh: Mesh = Mesh()
    split_kinks: bool = True

    def nlp(self, model: GeneratedModel, schedule: Schedule, cost: str, ipopt: tuple = ()) -> NLP:
        """The NLP for one event order ``schedule`` (interpreted, cached), with the IPOPT options
        ``ipopt`` on top of :data:`IPOPT_OPTIONS`."""
        mesh = self.mesh

        def build():
            T = transcribe(model, schedule, mesh)
            lay = parameter_layout(model)
            P, p, v = ca.SX.sym("P", lay.size), ca.SX.sym("p", model.np), ca.SX.sym("v", model.nu)
            blocks = lay.unpack(P)
            x = blocks["x_k"]

            def sub(e):
                return ca.substitute([e], [T.x, T.u, T.p], [x, v * blocks["u_scale"], p])[0]
            path = sorted(T.path)
            ps = ca.SX.sym("path_scale", len(path))
            g = ca.vertcat(sub(T.g), _oclf_rows(blocks, x, sub(T.x_next)),
                           *[sub(T.path[n]) / ps[i] for i, n in enumerate(path)])
            problem = {"x": ca.vertcat(v, T.w), "p": ca.vertcat(P, p, ps), "f": sub(T.output(cost)), "g": g}
            solver = ca.nlpsol(f"oclf_multiple_{model.module}", "ipopt", problem, ipopt_options(IPOPT_OPTIONS, ipopt))
            return NLP(solver, model.nu, T.lbw, T.ubw, T.lbg, T.ubg, {n: T.path[n].numel() for n in path}, T,
                       problem)
        return registry.get("oclf_nlp", model, ("multiple", schedule, mesh, cost, ipopt), build)

    def built(self, F: StepMap, cost: str, ipopt: tuple = ()) -> list[NLP]:
        """None to wait for: the multiple-shooting NLPs run interpreted."""
        return []

    def trace(self, oc: AttemptRunner, x, u) -> StepTrace:
        """The exact step's event order at (x, u) (kinks left out unless ``split_kinks``)."""
        tr = trace_step(oc.model, x, u, oc.p)
        if self.split_kinks:
            return tr
        return tr.without(oc.model.meta.kink_names)

    def attempts(self, oc: AttemptRunner, x, Vk, u0, box) -> Iterator[tuple[Attempt, Verdict]]:
        """Follow the event order of the exact map at the solution, try the swapped order across
        a segment that shrank to zero, and tighten the margin of the OCLF row by the
        transcription error seen on the exact map."""
        tr = self.trace(oc, x, u0)
        if not tr.ok:
            return
        schedule, durations, seen, backoff, u = tr.schedule, tr.durations, set(), BACKOFF, u0
        for _ in range(5):
            nlp = self.nlp(oc.model, schedule, oc.cost, oc.ipopt)
            w0 = nlp.transcription.guess(x, u, oc.p, durations)
            att = oc.run(nlp, x, u, w0, backoff, box)
            verdict = oc.judge(x, Vk, att, box)
            yield att, verdict
            seen.add((schedule, backoff))
            if att.solver_status in IPOPT_INFEASIBLE or not np.all(np.isfinite(att.u)):
                return
            # where next: the exact map's event order at the iterate, else the neighbouring order
            # across a segment that shrank to zero (IPOPT stalls at that corner), else a larger
            # margin on the OCLF row if the exact map found the transcription slightly off
            tr = self.trace(oc, x, np.clip(att.u, *box))
            d = nlp.transcription.seconds(att.u, oc.p, att.w)
            swaps = [schedule.swapped(int(s)) for s in np.flatnonzero(d < 1e-6)]
            swaps = [s for s in swaps if s is not None and (s, backoff) not in seen]
            if tr.ok and tr.schedule != schedule:
                schedule, durations, u = tr.schedule, tr.durations, att.u
            elif swaps:
                schedule, durations, u = swaps[0], d, att.u
            elif verdict.status is Status.FAILED and verdict.violation > 0 and tr.ok:
                backoff, u, durations = BACKOFF + 2 * verdict.violation, att.u, tr.durations
            else:
                return
            if (schedule, backoff) in seen:
                return

    def as_json(self) -> dict:
        return {"kind": "multiple", **asdict(self)}


TRANSCRIPTIONS = {"single": SingleShooting, "multiple": MultipleShooting}


def transcription_of(value) -> SingleShooting | MultipleShooting:
    """A transcription object from itself or its name ``"single"``/``"multiple"``; ValueError otherwise."""
    if isinstance(value, (SingleShooting, MultipleShooting)):
        return value
    if isinstance(value, str) and value in TRANSCRIPTIONS:
        return TRANSCRIPTIONS[value]()
    raise InputError(f"transcription must be SingleShooting(), MultipleShooting(...) or one of "
                     f"{sorted(TRANSCRIPTIONS)}, got {value!r}")


__all__ = ["SingleShooting", "MultipleShooting", "NLP", "parameter_layout", "transcription_of", "BACKOFF",
           "IPOPT_OPTIONS"]
