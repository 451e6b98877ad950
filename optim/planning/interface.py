"""A model's planning interface as the planners read it: the ``planning`` section of its META
(:class:`stepmap.meta.DeclaredPlanning`).

The model declares it with :meth:`stepmap.symbolic.ModelBuilder.planning`
(:mod:`stepmap.symbolic.planning` says what each entry means); :meth:`PlanningInterface.of` is
the one place where ``stepmap.optim`` reads it, and a model without one is refused there with a
message that names what a planner needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ...errors import InputError

#: what a planner needs of a model, in the words of ModelBuilder.planning
NEEDED = ("progress (an output) with progress_range", "foothold (an output)", "placement (a control)",
          "cost (an output)", "controls with their ranges", "states (the box of plans)",
          "duration (an output) and time_unit (seconds)")


@dataclass(frozen=True)
class PlanningInterface:
    """The declared planning interface of one model (numbers as floats, open constraint sides
    as -inf / inf; controls and states in the model's order, constraints by name).

    Attributes
    ----------
    model : str
        The model's name.
    progress, foothold, cost, duration : str
        The outputs that are a step's progress, its foothold (relative to the body's position
        at the section), its cost and its duration.
    progress_range : (float, float)
        The step lengths a plan may use.
    placement : str
        The planned control that moves the foothold.
    cost_scale : float
        The objective's normaliser: sum_i cost_i / (cost_scale d) (eq 7.3: m g).
    controls, states : dict
        Name -> (lo, hi): the planned controls' ranges and the section-state box of plans.
    constraints : dict
        Output name -> (lo, hi) kept by every planned step.
    time_unit : float
        Seconds per unit of the model's time.
    parameters, smoothing : dict
        Parameter values for plans and executed steps, and those only the planner's model uses.
    start : dict
        The section state a run starts from by default.
    guesses : tuple of dict
        Values of the other planned controls a default start tries.
    """

    model: str
    progress: str
    progress_range: tuple[float, float]
    foothold: str
    placement: str
    cost: str
    cost_scale: float
    controls: dict
    states: dict
    constraints: dict
    duration: str
    time_unit: float
    parameters: dict
    smoothing: dict
    start: dict
    guesses: tuple[dict, ...]

    @classmethod
    def of(cls, model) -> PlanningInterface:
        """The interface a generated model declares (:class:`~stepmap.optim.core.model.GeneratedModel`,
        or anything :func:`~stepmap.optim.core.step_map.step_map` takes).

        Raises
        ------
        InputError
            The model declares no planning interface (or its generated module predates them).
        """
        from ..core.model import generated_model

        gm = generated_model(getattr(model, "model", model))
        d = gm.meta.planning
        if d is None:
            raise InputError(f"model {gm.name!r} declares no planning interface: a planner needs its "
                             f"{', '.join(NEEDED)}; declare them with ModelBuilder.planning(...) and regenerate "
                             "(stepmap codegen)")
        start = d.start or {q.name: q.default for q in gm.section}
        if any(v is None for v in start.values()):
            raise InputError(f"model {gm.name!r}: its planning interface declares no start, and the section states "
                             f"{[k for k, v in start.items() if v is None]} have no guess; declare "
                             "ModelBuilder.planning(start=...)")
        return cls(model=gm.name, progress=d.progress, progress_range=d.progress_range, foothold=d.foothold,
                   placement=d.placement, cost=d.cost, cost_scale=d.cost_scale,
                   controls={k: d.controls[k] for k in gm.control_names if k in d.controls},
                   states={k: d.states[k] for k in gm.state_names},
                   constraints={k: _interval(v) for k, v in d.constraints.items()},
                   duration=d.duration, time_unit=d.time_unit, parameters=dict(d.parameters),
                   smoothing=dict(d.smoothing), start={k: float(v) for k, v in start.items()},
                   guesses=tuple(dict(g) for g in d.guesses))


def _interval(v) -> tuple[float, float]:
    """(lo, hi) as floats, an open side (None) as -inf / inf."""
    return (-math.inf if v[0] is None else float(v[0]), math.inf if v[1] is None else float(v[1]))


__all__ = ["PlanningInterface"]
