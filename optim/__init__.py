"""stepmap.optim: numerics on the generated CasADi functions, in layers.

=============  ===================================================================  ==============
layer          what                                                                 thesis
=============  ===================================================================  ==============
``infra``      tables on disk, chunked resumable jobs, local/Dask executors
``core``       model loading, compiled C, event-located integration, the exact      2.3-2.4, 4.2,
               step map, multiple shooting of a step, limit cycles, Lyapunov        5.2, 6.2
               functions, independent scipy references
``learning``   step datasets, polynomial surrogates, success classifier, MLPs       4.4.3.3, 7.3-7.4
``control``    OCLF, control switches, tabulation, fitted policies, policies over   2.4, 3.3, 4.3-4.4,
               fixed points, walker controllers                                     6.5-6.6
``agility``    ROA estimates, the cycle library, funnels, RRT and RRT*               5.4, 6.5.2
``planning``   terrain costs, planning models, stepping-stone MPC                    7.3-7.4
``studies``    Monte-Carlo rollouts, disturbances, UKF, walker terrains, basins      2.5, 3.5, 4.4.3.5
=============  ===================================================================  ==============

A layer imports only the layers above it in this table (``tests/test_layers.py`` checks it).
The entry points below are the front door: ``import stepmap.optim as so; so.step_map("hopper")``.
They are loaded on first use, so ``import stepmap.optim`` stays cheap.
"""

from importlib import import_module

#: entry point -> the module that defines it
_ENTRY_POINTS = {
    # core
    "builtin_model": "core.model",
    "generated_model": "core.model",
    "GeneratedModel": "core.model",
    "model_names": "core.model",
    "step_map": "core.step_map",
    "StepMap": "core.step_map",
    "StepResult": "core.step_map",
    "fixed_point": "core.limit_cycle",
    "floquet_multipliers": "core.limit_cycle",
    "LimitCycle": "core.limit_cycle",
    "continuation": "core.limit_cycle",
    "Continuation": "core.limit_cycle",
    "CycleFamily": "core.limit_cycle",
    "QuadraticLyapunov": "core.lyapunov",
    "transcribe": "core.shooting",
    "trajectory": "core.trajectory",
    "step_motion": "core.trajectory",
    # infra
    "executor": "infra.parallel",
    "run_chunked": "infra.store",
    "save_table": "infra.store",
    "load_table": "infra.store",
    "Layout": "infra.layout",
    # learning
    "step_dataset": "learning.dataset",
    "dataset_grid": "learning.dataset",
    "save_surrogate": "learning.surrogate_file",
    "load_surrogate": "learning.surrogate_file",
    "fit_step_surrogate": "learning.surrogate",
    "fit_planning_surrogate": "learning.surrogate",
    "fit_success_classifier": "learning.feasibility",
    "train_mlp": "learning.neural",
    # control
    "OCLF": "control.oclf",
    "ControlSwitch": "control.switch",
    "OCLFProblem": "control.oclf",
    "SingleShooting": "control.oclf",
    "MultipleShooting": "control.oclf",
    "level_set_samples": "control.tabulation",
    "tabulate": "control.tabulation",
    "fit_policy": "control.policy",
    "verify": "control.policy",
    "train_cycle_policy": "control.cycle_policy",
    "passive_cycle": "control.walker_control",
    "kuo_nominal_cycle": "control.walker_control",
    "kuo_cycle_family": "control.walker_control",
    "OCLFController": "control.walker_control",
    "EigenvalueController": "control.walker_control",
    # agility
    "estimate_roas": "agility.roa",
    "CycleLibrary": "agility.library",
    "funnel_transition": "agility.compose",
    "plan_rrt": "agility.rrt",
    "plan_rrt_star": "agility.rrt",
    # planning
    "thesis_terrain": "planning.terrain",
    "TerrainCost": "planning.terrain",
    "surrogate_model": "planning.planning_model",
    "exact_model": "planning.planning_model",
    "PlanningProblem": "planning.problem",
    "Planner": "planning.planner",
    "PlannerSettings": "planning.planner",
    "run_mpc": "planning.run",
    "RealTimePlanner": "planning.realtime",
    "load_stones": "planning.terrain",
    # studies
    "rollout": "studies.robustness",
    "ApexEstimator": "studies.estimation",
    "basins": "studies.basin",
}

__all__ = sorted(_ENTRY_POINTS)


def __getattr__(name):
    module = _ENTRY_POINTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
