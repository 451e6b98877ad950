"""Walker robustness on random step terrain (thesis 2.5.2, Figs. 5-7; 3.5.3, Figs. 10-13).

A terrain is a sequence of step heights, one per step: h (eq 2.5) is the drop at that step's
foot-strike, h = sigma u, so sigma > 0 gives step-downs and sigma < 0 step-ups (the Kuo study).
The thesis's "random step heights of maximum height sigma" allows several readings of u
(``TERRAIN_READINGS``): "uniform", u uniform on [0, 1) (step-downs of at most sigma);
"difference", terrain heights uniform on [0, sigma) with h the difference of consecutive heights
(step-ups and step-downs); "half_normal", u = |N(0, 1)| (Gaussian terrain, Byl and Tedrake 2009).
The unit draws u come from the seed alone, so every controller and every sigma walks the same
terrains (common random numbers), as in the thesis ("10 terrains with 400 steps each ... for each
terrain, forward simulations for a given c").

Episodes of all (controller, sigma, terrain) combinations advance in lockstep through the batched
step map (:func:`stepmap.optim.studies.robustness.rollout`), one task per group of controllers through
the executor (:mod:`stepmap.optim.infra.parallel`); tasks are saved as they finish and resumable.
Averages follow the thesis: steps to failure averaged over terrains (n_steps if none fails);
energy per step = total hip work / total successful steps; step length averaged over successful
steps; maximum torque over all runs; costs of transport = work / distance (hip work in units of
m g l, push-off work P^2/2 in M g l, per unit leg length).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ...errors import InputError
from ...failures import Failure
from ..infra.parallel import Executor, SerialExecutor
from .robustness import Disturbance, StepInputs, rollout
from ..infra.store import run_chunked
from ..control.walker_control import (FOOT, PUSH, EigenvalueController, NominalCycle, OCLFController, PassiveController,
                             WalkerController)


TERRAIN_READINGS = ("uniform", "difference", "half_normal")


@dataclass(frozen=True)
class RandomStepTerrain:
    """Unit step heights u (n_terrains, n_steps); step k of terrain i drops sigma u[i, k]."""

    unit: np.ndarray
    seed: int
    reading: str = "uniform"

    @classmethod
    def random(cls, n_terrains: int, n_steps: int, seed: int, reading: str = "uniform") -> "RandomStepTerrain":
        """``reading``: one of ``TERRAIN_READINGS`` (module docstring)."""
        if n_terrains < 1 or n_steps < 1:
            raise InputError(f"n_terrains and n_steps must be >= 1, got {n_terrains}, {n_steps}")
        rng = np.random.default_rng(seed)
        if reading == "uniform":
            unit = rng.random((n_terrains, n_steps))
        elif reading == "difference":
            heights = rng.random((n_terrains, n_steps + 1))
            unit = heights[:, :-1] - heights[:, 1:]          # the ground at the new foot is lower by h
        elif reading == "half_normal":
            unit = np.abs(rng.standard_normal((n_terrains, n_steps)))
        else:
            raise InputError(f"reading must be one of {TERRAIN_READINGS}, got {reading!r}")
        return cls(unit, int(seed), reading)

    @property
    def n_terrains(self) -> int:
        return self.unit.shape[0]

    @property
    def n_steps(self) -> int:
        return self.unit.shape[1]

    def heights(self, sigma: float) -> np.ndarray:
        return sigma * self.unit


class TerrainDisturbance(Disturbance):
    """Sets each live episode's step height h from its terrain row and sigma (eq 2.5)."""

    def __init__(self, h_index: int, terrain: RandomStepTerrain, terrain_of: np.ndarray, sigma_of: np.ndarray):
        self.h_index, self.terrain = h_index, terrain
        self.terrain_of, self.sigma_of = np.asarray(terrain_of, dtype=int), np.asarray(sigma_of, dtype=float)

    def before_control(self, inputs: StepInputs, rng: np.random.Generator) -> None:
        rows = inputs.rows
        inputs.parameters[:, self.h_index] = self.sigma_of[rows] * self.terrain.unit[self.terrain_of[rows], inputs.step]


CONTROLLER_KINDS = ("passive", "oclf", "eigen")


@dataclass(frozen=True)
class ControllerSettings:
    """A picklable description of a controller (built in each worker from the nominal cycle)."""

    kind: str
    c: float = 1.0
    control: str = FOOT
    A: str = "energy"
    belief: tuple[tuple[str, float], ...] = ()
    label: str = ""

    def __post_init__(self):
        if self.kind not in CONTROLLER_KINDS:
            raise InputError(f"kind must be one of {CONTROLLER_KINDS}, got {self.kind!r}")
        if self.belief and self.kind != "oclf":
            raise InputError(f"belief: only the OCLF takes a believed model, not {self.kind!r}")
        if not self.label:
            object.__setattr__(self, "label", self.default_label())

    def default_label(self) -> str:
        if self.kind == "passive":
            return "passive"
        name = f"{self.kind}-{self.c:g}"
        if self.control == PUSH:
            name = f"push-{name}"
        if self.kind == "eigen":
            name += f"-A{self.A}"
        return name

    def build(self, cycle: NominalCycle) -> WalkerController:
        if self.kind == "passive":
            return PassiveController(cycle)
        if self.kind == "oclf":
            return OCLFController(cycle, self.c, self.control, belief=dict(self.belief))
        return EigenvalueController(cycle, self.c, self.control, A=self.A)


@dataclass(frozen=True)
class RobustnessRow:
    """One (controller, sigma) point of the study, over all terrains."""

    controller: str
    sigma: float
    steps_to_failure: float
    energy_per_step: float
    step_length: float
    max_torque: float
    hip_cot: float
    push_cot: float
    mean_abs_phi_minus: float
    mean_push: float
    failures: dict[str, int] = field(default_factory=dict)

    def as_json(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class RobustnessStudy:
    rows: list[RobustnessRow]
    episodes: dict[str, np.ndarray]        # one entry per (controller, sigma, terrain)
    labels: tuple[str, ...]
    sigmas: np.ndarray
    n_steps: int
    seed: int

    def row(self, controller: str, sigma: float) -> RobustnessRow:
        for r in self.rows:
            if r.controller == controller and np.isclose(r.sigma, sigma):
                return r
        raise InputError(f"no row for controller {controller!r} at sigma {sigma}; controllers: {self.labels}")

    def series(self, controller: str, field_name: str) -> np.ndarray:
        return np.array([getattr(self.row(controller, s), field_name) for s in self.sigmas])


@dataclass(frozen=True)
class _Task:
    cycle: NominalCycle
    specs: tuple[ControllerSettings, ...]
    spec_ids: tuple[int, ...]
    sigmas: tuple[float, ...]
    terrain: RandomStepTerrain


def _run_task(tasks: Sequence[_Task]) -> dict[str, np.ndarray]:
    """Module level (pickled to the workers): lockstep rollouts of the given tasks."""
    parts = [_rollout_task(t) for t in tasks]
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _rollout_task(task: _Task) -> dict[str, np.ndarray]:
    controllers = [s.build(task.cycle) for s in task.specs]
    F = controllers[0].F
    m = F.model
    nt, ns, nc = task.terrain.n_terrains, len(task.sigmas), len(controllers)
    group = np.repeat(np.arange(nc), ns * nt)
    sigma = np.tile(np.repeat(np.asarray(task.sigmas, dtype=float), nt), nc)
    terrain = np.tile(np.arange(nt), nc * ns)
    params = np.vstack([c.parameters() for c in controllers])[group]
    x0 = np.repeat(m.state_vector(task.cycle.state)[None, :], group.size, axis=0)
    dist = TerrainDisturbance(m.parameter_names.index("h"), task.terrain, terrain, sigma)
    roll = rollout(F, controllers, x0, task.terrain.n_steps, parameters=params, disturbance=dist,
                   seed=task.terrain.seed, groups=group)
    y = {name: roll.output(name) for name in ("hip_work", "step_length", "tau_max")}
    push = roll.output("push_off_work") if "push_off_work" in m.output_names else np.zeros_like(y["hip_work"])
    done = np.isfinite(y["step_length"])                 # the steps that were completed
    u = roll.controls
    foot = np.where(done, np.abs(u[:, :, m.control_names.index(FOOT)]), 0.0)
    pushes = np.where(done, u[:, :, m.control_names.index(PUSH)], 0.0) if PUSH in m.control_names \
        else np.zeros_like(foot)
    def nan0(a):
        return np.where(done, a, 0.0)
    return {"spec": np.asarray(task.spec_ids)[group], "sigma": sigma, "terrain": terrain,
            "steps": roll.steps_to_failure.astype(float), "failure": roll.failure,
            "hip_work": nan0(y["hip_work"]).sum(axis=1), "distance": nan0(y["step_length"]).sum(axis=1),
            "tau_max": np.where(done, y["tau_max"], -np.inf).max(axis=1, initial=-np.inf),
            "push_work": nan0(push).sum(axis=1), "abs_phi_minus": foot.sum(axis=1), "push": pushes.sum(axis=1)}


def robustness_study(cycle: NominalCycle, specs: Sequence[ControllerSettings], sigmas: Sequence[float],
                     n_terrains: int = 10, n_steps: int = 400, seed: int = 0, step_ups: bool = False,
                     executor: Executor | None = None, directory: Path | None = None, resume: bool = False,
                     controllers_per_task: int = 1, reading: str = "uniform") -> RobustnessStudy:
    """Steps to failure, energy, step length, torque and costs of transport per (controller, sigma).

    ``step_ups=False`` (the simplest walker's Figs. 5-7) rejects sigma < 0; ``reading`` is how
    sigma makes step heights (``TERRAIN_READINGS``)."""
    sig = np.asarray(sigmas, dtype=float)
    if sig.ndim != 1 or sig.size == 0 or not np.isfinite(sig).all():
        raise InputError(f"sigmas must be a non-empty list of finite numbers, got {sigmas}")
    if not step_ups and (sig < 0).any():
        raise InputError(f"sigmas: only step-downs (sigma >= 0) are meant here, got {sig[sig < 0].tolist()}")
    specs = list(specs)
    if not specs:
        raise InputError("specs: give at least one controller")
    labels = tuple(s.label for s in specs)
    if len(set(labels)) != len(labels):
        raise InputError(f"specs: controller labels must be unique, got {labels}")
    for s in specs:
        s.build(cycle)                              # bad specs fail here, not in a worker
    terrain = RandomStepTerrain.random(n_terrains, n_steps, seed, reading)
    groups = [tuple(range(i, min(i + controllers_per_task, len(specs)))) for i in range(0, len(specs),
                                                                                        controllers_per_task)]
    tasks = [_Task(cycle, tuple(specs[i] for i in g), g, tuple(sig.tolist()), terrain) for g in groups]
    job = {"study": "walker-robustness", "cycle": cycle.as_json(), "specs": [s.__dict__ for s in specs],
           "sigmas": sig.tolist(), "n_terrains": n_terrains, "n_steps": n_steps, "seed": seed, "reading": reading}
    if directory is None:
        parts = (executor or SerialExecutor()).map(_rollout_task, tasks, desc="terrain rollouts")
        episodes = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    else:
        episodes = run_chunked(_run_task, tasks, Path(directory), job, executor=executor, chunk_size=1,
                               resume=resume, desc="terrain rollouts")
    return RobustnessStudy(_aggregate(episodes, labels, sig, n_steps), episodes, labels, sig, n_steps, seed)


def _aggregate(ep: dict[str, np.ndarray], labels, sigmas, n_steps) -> list[RobustnessRow]:
    rows = []
    for i, label in enumerate(labels):
        for s in sigmas:
            sel = (ep["spec"] == i) & np.isclose(ep["sigma"], s)
            steps = ep["steps"][sel]
            total, dist = steps.sum(), ep["distance"][sel].sum()
            codes, counts = np.unique(ep["failure"][sel], return_counts=True)
            def div(a, b):
                return float(a / b) if b > 0 else float("nan")
            tau = ep["tau_max"][sel].max(initial=-np.inf)
            rows.append(RobustnessRow(
                controller=label, sigma=float(s), steps_to_failure=float(steps.mean()),
                energy_per_step=div(ep["hip_work"][sel].sum(), total), step_length=div(dist, total),
                max_torque=float(tau) if np.isfinite(tau) else float("nan"),
                hip_cot=div(ep["hip_work"][sel].sum(), dist), push_cot=div(ep["push_work"][sel].sum(), dist),
                mean_abs_phi_minus=div(ep["abs_phi_minus"][sel].sum(), total), mean_push=div(ep["push"][sel].sum(), total),
                failures={Failure(int(c)).name: int(k) for c, k in zip(codes, counts)}))
    return rows


__all__ = ["TERRAIN_READINGS", "RandomStepTerrain", "TerrainDisturbance", "ControllerSettings", "RobustnessRow", "RobustnessStudy",
           "robustness_study"]
