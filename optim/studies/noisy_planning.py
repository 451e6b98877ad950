"""Stepping-stone MPC in closed loop with a noisy section measurement and the UKF (beyond thesis
7.4.3), for any model with a planning interface.

The planner (converged or real-time, :mod:`stepmap.optim.planning`) sees the section state (the
hopper's apex) through a sensor, z_seen = z + sigma U(-1, 1) per state, filtered by the section
UKF of :mod:`~stepmap.optim.studies.estimation` (process model: the exact map under the applied
controls); the body's position at the section is known.  Every executed step is the exact map
from the true state.
:func:`noisy_planning_study` repeats this over seeded terrains and noise draws and reports what
reached the goal, the footholds, MCOT, plan times and how the failures happened.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..core.step_map import StepMap
from ..planning.problem import PlanningProblem
from ..planning.run import Run, run_mpc
from ..planning.terrain import Terrain
from .estimation import ApexEstimator, R_FLOOR, DEFAULT_Q, uniform_variance


@dataclass(frozen=True)
class NoisyRun:
    """One closed-loop run: the seed, the run (true states) and the estimate errors per apex."""

    seed: int
    run: Run | None
    estimate_errors: np.ndarray       # (sections, nz) estimate - true state
    error: str = ""                   # why the run stopped early (a planner exception), if it did

    @property
    def reached(self) -> bool:
        return self.run is not None and self.run.ok


class FilteredApex:
    """``observe`` for :func:`~stepmap.optim.planning.run.run_mpc`: the true section state plus
    sigma U(-1, 1) noise, filtered by an :class:`ApexEstimator` on ``F`` (R: the noise's variance)
    under the planned controls (the held ones and the declared parameters of ``F``'s planning
    interface added)."""

    def __init__(self, F: StepMap, sigma: float, rng: np.random.Generator, Q: float = DEFAULT_Q):
        if not (np.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"sigma must be >= 0, got {sigma}")
        n = F.model.nx
        self.problem = PlanningProblem.of(F)
        self.sigma, self.rng = float(sigma), rng
        self.estimator = ApexEstimator(F, [max(uniform_variance(sigma), R_FLOOR)] * n, [Q] * n,
                                       parameters=self.problem.parameters)
        self.errors: list[np.ndarray] = []

    def __call__(self, k: int, z, u_prev) -> np.ndarray:
        z = np.asarray(z, float)
        measured = z + self.sigma * self.rng.uniform(-1, 1, z.shape)
        if u_prev is None:
            est = self.estimator.start(0, measured)
        else:
            self.estimator.predict(0, self.problem.full_controls(u_prev))
            est = self.estimator.update(0, measured)
        self.errors.append(est - z)
        return est


def noisy_run(make_planner: Callable[[Terrain], object], terrain: Terrain, sigma: float, seed: int,
              F: StepMap | None = None, z0=None) -> NoisyRun:
    """One closed-loop run on ``terrain`` with noise draws from ``seed``; ``F`` (default the
    planner's exact map) executes the steps, from ``z0`` (default the declared start)."""
    planner = make_planner(terrain)
    problem = PlanningProblem.of(getattr(planner, "planner", planner))
    F = F or problem.step_map
    observe = FilteredApex(F, sigma, np.random.default_rng(seed))
    try:
        run = run_mpc(planner, z0=z0, F=F, name=f"noisy seed {seed}", observe=observe)
        error = ""
    except ValueError as exc:                          # e.g. no stone within reach of the estimate
        run, error = None, str(exc).splitlines()[0][:160]
    return NoisyRun(seed, run, np.array(observe.errors).reshape(-1, problem.nz), error)


def off_stone_footholds(run: Run, terrain: Terrain) -> list[dict]:
    """Where a run's feet missed: each executed step whose foothold is off the stones, with the
    foothold its plan meant (the plan was made from the estimated apex, the step from the true
    one) and how far each is from the nearest stone (0 on a stone)."""
    off = terrain.distance_to_stone
    return [{"step": k + 1, "landed": float(step.foothold), "off_by": off(step.foothold),
             "planned": float(plan.footholds[0]), "planned_off_by": off(float(plan.footholds[0]))}
            for k, (plan, step) in enumerate(zip(run.plans, run.steps)) if not step.on_stone]


def noisy_planning_study(make_planner: Callable[[Terrain], object], terrains: Callable[[int], Terrain],
                         seeds, sigma: float) -> dict:
    """:func:`noisy_run` for each seed (terrain ``terrains(seed)``, noise from the seed); returns
    the per-seed rows and the totals: runs that reached the goal, runs with every foothold on a
    stone, MCOT median, plan time median and max (seconds) over all plans (and of their preparation during
    the step before, 0 where not prepared), the failures, and each
    foothold off the stones (:func:`off_stone_footholds`, in the rows)."""
    rows, times, mcots, ahead = [], [], [], []
    for seed in seeds:
        terrain = terrains(seed)
        r = noisy_run(make_planner, terrain, sigma, int(seed))
        row = {"seed": int(seed), "reached": r.reached, "error": r.error,
               "estimate_error_rms": float(np.sqrt(np.mean(r.estimate_errors ** 2))) if r.estimate_errors.size else
               float("nan")}
        if r.run is not None:
            s = r.run.as_json()
            row.update(status=s["status"], message=s["message"], steps=s["steps"], footholds_on_stones=s["footholds_on_stones"],
                       cost_per_distance=s["cost_per_distance"], plan_seconds_median=s["solve_seconds"]["median"],
                       plan_seconds_max=s["solve_seconds"]["max"], failed_plans=s["failed_plans"],
                       realtime_plans=sum(p.solver.startswith("realtime") for p in r.run.plans),
                       plans=len(r.run.plans), off_stones=off_stone_footholds(r.run, terrain))
            times.extend(r.run.solve_times.tolist())
            ahead.extend(r.run.preparation_times.tolist())
            if r.reached:
                mcots.append(s["cost_per_distance"])
        rows.append(row)
    return {"sigma": sigma, "runs": len(rows), "reached": sum(r["reached"] for r in rows),
            "footholds_on_stones": sum(bool(r.get("footholds_on_stones")) for r in rows),
            "cost_per_distance_median": float(statistics.median(mcots)) if mcots else float("nan"),
            "plan_seconds_median": float(statistics.median(times)) if times else float("nan"),
            "plan_seconds_max": float(max(times)) if times else float("nan"),
            "preparation_seconds_median": float(statistics.median(ahead)) if ahead else float("nan"),
            "preparation_seconds_max": float(max(ahead)) if ahead else float("nan"),
            "failures": [{k: r.get(k) for k in ("seed", "status", "message", "error")} for r in rows if not r["reached"]],
            "rows": rows}


__all__ = ["NoisyRun", "FilteredApex", "noisy_run", "noisy_planning_study", "off_stone_footholds"]
