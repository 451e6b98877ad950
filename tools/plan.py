"""``stepmap plan``: a stepping-stone run of any model with a planning interface over the stones
of a CSV file (thesis 7.4.3; :func:`stepmap.optim.planning.run.run_stepping_stones`).

    stepmap plan MODEL --stones FILE.csv --goal X [--surrogate FILE] [--classifier FILE]
                 [--realtime | --converged] [--state NAME=VALUE ...] [--horizon D] [--margin M]
                 [--derivatives ad|differences] [--clock wall|cpu] [--json]

MODEL is a built-in name or a user's ``FILE.py[:build]`` / ``MODULE[:build]`` that declares
``ModelBuilder.planning``; the CSV holds one stone ``start,end`` per line.  The run starts at
x = 0 (on a stone) from the declared start state (or ``--state``) and plans with the real-time
planner (default) on the exact map, or on a fitted surrogate saved by
:meth:`~stepmap.optim.learning.surrogate.StepSurrogate.save` (data only, refused when it was
fitted to another formulation of the model).  It prints the status ("reached", or why not),
whether every foothold is on a stone, the steps, the mean declared cost per step (and the cost of
transport, the hopper's MCOT), the plan times after each section crossing and the preparation
times during the steps before them.  Exit 0 when the goal is reached, 1 when not; a bad input
exits 2 with one line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from ..errors import InputError
from ..models import SOURCE_HELP


def _stats(values) -> dict:
    """{median, max} of ``values`` (None when there are none)."""
    import numpy as np

    v = np.asarray(values, dtype=float)
    return {"median": float(np.median(v)), "max": float(v.max())} if v.size else {"median": None, "max": None}


def _load(kind: str, path: str):
    """A saved surrogate or success classifier (data only), or a one-line InputError."""
    from ..optim.learning.feasibility import SuccessClassifier
    from ..optim.learning.surrogate import StepSurrogate

    if not Path(path).with_suffix(".json").is_file() and not Path(path).is_file():
        raise InputError(f"--{kind} {path}: no such file")
    try:
        return (StepSurrogate if kind == "surrogate" else SuccessClassifier).load(Path(path))
    except (OSError, KeyError, ValueError) as exc:
        if isinstance(exc, InputError):
            raise
        raise InputError(f"--{kind} {path}: not a saved {kind} ({exc})") from None


def _planning_model(model, surrogate_file: str | None, classifier_file: str | None, derivatives: str):
    """The planning model of ``--surrogate`` (checked against ``model``) or the exact map, each
    with the success classifier of ``--classifier`` (its margin constraint); None: the exact map
    alone (:func:`~stepmap.optim.planning.run.run_stepping_stones`'s default)."""
    from ..optim.planning.planning_model import exact_model, surrogate_model

    classifier = _load("classifier", classifier_file) if classifier_file else None
    if surrogate_file is None:
        return exact_model(model, classifier=classifier, derivatives=derivatives) if classifier else None
    surrogate = _load("surrogate", surrogate_file)
    fitted = surrogate.metadata.get("formulation_hash")
    if fitted is not None and fitted != model.formulation_hash:
        raise InputError(f"--surrogate {surrogate_file}: fitted to another formulation of {model.name} "
                         f"(hash {str(fitted)[:12]}, the model's {model.formulation_hash[:12]}); fit it again")
    return surrogate_model(surrogate, classifier, model=model)


@dataclass(frozen=True)
class PlanReport:
    """What ``stepmap plan`` prints: the JSON document, its text and whether the goal was reached."""

    data: dict
    text: str
    ok: bool


def plan(model_source: str, stones: str, goal: float, *, surrogate: str | None = None, classifier: str | None = None,
         converged: bool = False, state: dict | None = None, horizon: float | None = None,
         margin: float = 0.05, derivatives: str = "ad", clock: str = "wall") -> PlanReport:
    """The stepping-stone run of ``stepmap plan`` (module docstring) and its report.

    Parameters
    ----------
    model_source : str
        A built-in model name or a user's ``FILE.py[:build]`` / ``MODULE[:build]``.
    stones : str
        The CSV file of stones.
    goal : float
        The position to reach.
    surrogate, classifier : str, optional
        A saved surrogate to plan on instead of the exact map, and a saved success classifier
        whose margin every planned step keeps (on either map: the ch. 7 report's runs).
    converged : bool
        The converged IPOPT planner instead of the real-time one.
    state : dict, optional
        Section states to start from instead of the declared start.
    horizon : float, optional
        The distance each plan covers.
    margin : float
        The terrain cost's margin.
    derivatives : {"ad", "differences"}
        How the exact map's step is differentiated for the plans
        (:func:`~stepmap.optim.planning.planning_model.exact_model`): AD through the located
        events, or one stencil of its compiled values (cheaper for a model whose AD costs many
        value evaluations, e.g. a walker).
    clock : {"wall", "cpu"}
        What the plan times (and the step's budget they are compared with) are measured by:
        wall time, or the process's CPU time, the time on a core of its own
        (:mod:`stepmap.optim.planning.clock`).

    Returns
    -------
    PlanReport
    """
    import dataclasses

    from ..models import load_model
    from ..optim.planning.planner import PlannerSettings
    from ..optim.planning.clock import measured_by
    from ..optim.planning.problem import PlanningProblem
    from ..optim.planning.run import run_stepping_stones
    from ..optim.planning.terrain import load_stones

    if not math.isfinite(goal):
        raise InputError(f"--goal must be a finite number, got {goal}")
    terrain = load_stones(stones, goal)
    model = load_model(model_source)
    problem = PlanningProblem.of(model)                  # refuses a model without a planning interface
    z0 = model.section_point({**problem.interface.start, **state}, "--state") if state else None
    settings = PlannerSettings(**({"horizon": horizon} if horizon is not None else {}))
    planning_model = _planning_model(model, surrogate, classifier, derivatives)
    with measured_by(clock):
        run = run_stepping_stones(model, terrain, planning_model, realtime=not converged, settings=settings,
                                  margin=margin, z0=z0, derivatives=derivatives)
    s = run.as_json()
    prepared = run.preparation_times
    data = {"model": model.name, "planner": "converged" if converged else "realtime",
            "planning_model": "surrogate" if surrogate else "exact",
            "derivatives": None if surrogate else derivatives, "clock": clock,
            "classifier": classifier is not None,
            "status": s["message"] or s["status"], "ok": run.ok, "seconds": run.seconds,
            "footholds_on_stones": s["footholds_on_stones"], "steps": s["steps"],
            "cost": s["cost"], "cost_name": problem.interface.cost, "cost_per_distance": s["cost_per_distance"],
            "plan_seconds": _stats(run.solve_times), "preparation_seconds": _stats(prepared[prepared > 0]),
            "initial_plan_seconds": s["initial_plan_seconds"], "failed_plans": s["failed_plans"],
            "distance": s["distance"], "goal": terrain.goal, "goal_error": s["goal_error"],
            "footholds": [st.foothold for st in run.steps], "terrain": terrain.as_json(),
            "settings": {k: v for k, v in dataclasses.asdict(settings).items() if v is not None}}
    t, p = data["plan_seconds"], data["preparation_seconds"]
    text = (f"{model.name} over {len(terrain.stones)} stones to x = {terrain.goal:g} ({data['planner']} planner, "
            f"{data['planning_model']} map): {data['status']}\n"
            f"  steps {data['steps']}, every foot on a stone: {data['footholds_on_stones']}\n"
            f"  cost ({data['cost_name']}) per step {data['cost']:.5g}, per distance {data['cost_per_distance']:.5g}\n"
            f"  plan after each crossing ({clock} clock): median {_ms(t['median'])}, max {_ms(t['max'])}; "
            f"prepared during the step before: median {_ms(p['median'])}, max {_ms(p['max'])}")
    return PlanReport(data, text, run.ok)


def _ms(seconds) -> str:
    return "-" if seconds is None else f"{1e3 * seconds:.2f} ms"


def add_plan_parser(sub):
    """Register ``stepmap plan``'s arguments on the CLI's subparsers; returns its parser (the CLI
    sets its function)."""
    q = sub.add_parser("plan", help="a stepping-stone run of a model with a planning interface over a CSV of stones")
    q.add_argument("model", help=SOURCE_HELP + "; it must declare a planning interface (ModelBuilder.planning: "
                                 "the built-in hoppers and the Kuo walker do)")
    q.add_argument("--stones", required=True, metavar="FILE.csv", help="the stones, one 'start,end' per line")
    q.add_argument("--goal", required=True, type=float, help="the position to reach")
    kind = q.add_mutually_exclusive_group()
    kind.add_argument("--realtime", action="store_true", help="the real-time SQP planner (default)")
    kind.add_argument("--converged", action="store_true", help="the converged IPOPT planner")
    q.add_argument("--surrogate", metavar="FILE", help="plan on a fitted surrogate saved by StepSurrogate.save")
    q.add_argument("--classifier", metavar="FILE", help="a success classifier (SuccessClassifier.save) whose margin planned steps keep")
    q.add_argument("--state", nargs="*", metavar="NAME=VALUE", help="the initial section state (default: declared)")
    q.add_argument("--horizon", type=float, help="the distance each plan covers (default 4)")
    q.add_argument("--margin", type=float, default=0.05,
                   help="how far inside a stone's edges a foot costs nothing (default 0.05)")
    q.add_argument("--derivatives", choices=("ad", "differences"), default="ad",
                   help="the exact map's derivatives in the plans: AD through the located events (default) or one "
                        "stencil of its compiled values (cheaper where AD costs many steps, e.g. a walker)")
    q.add_argument("--clock", choices=("wall", "cpu"), default="wall",
                   help="measure plan times by wall time (default) or the process's CPU time (a core of its own)")
    q.add_argument("--json", action="store_true", help="print JSON")
    return q


__all__ = ["add_plan_parser", "plan", "PlanReport"]
