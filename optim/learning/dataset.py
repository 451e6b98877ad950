"""Grid datasets of the exact step map with failure labels (thesis 7.4.2.1), and variants of the
failure rules of 7.4.1 to see which of them changes the failure count.

    grid = thesis_grid()                                   # 10 values each of xdot, y, theta, Pb, Pt
    data = step_dataset(grid.points(), executor=ex, directory=out / "chunks", resume=True)
    data.failure_counts(), data.save(out / "dataset")

Each row keeps the failure code, the next apex state and the auxiliary outputs (energy, apex to
touchdown, stance, take-off to apex, step length); NaN where the step fails.  The steps are run
in chunks through :func:`stepmap.optim.infra.store.run_chunked` (checkpointed, resumable) on any
:class:`~stepmap.optim.infra.parallel.Executor` (local processes or Dask).
"""

from __future__ import annotations

import functools
import hashlib
import os
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Sequence

import numpy as np

from ...errors import InputError
from ...version import __version__
from ...failures import Failure
from ...meta import DeclaredPhase
from ..core.integrate import ENGINE_VERSION
from ..core.model import GeneratedModel, builtin_model
from ..infra import registry
from ..infra.parallel import Executor
from ..core.step_map import StepMap
from ..infra.store import load_table, run_chunked, save_table

MODEL = "hopper_nondim"
INPUT_NAMES = ("xdot", "y", "theta", "Pb", "Pt")
#: the columns of a dataset row besides the inputs and the failure code (7.4.2.1)
OUTPUT_NAMES = ("next_xdot", "next_y", "energy", "t_fall", "t_stance", "t_rise", "step_length")
#: the failure codes a hopper step can end with: the four rules of 7.4.1 and two more
RULES = {
    "FELL_BACKWARDS": "rule (1): xdot < 0",
    "BELOW_GROUND": "rule (2): body below the ground",
    "TOOK_OFF_DOWNWARDS": "rule (3): ydot < 0 at take-off",
    "APEX_BELOW_LEG_LENGTH": "rule (4): next apex below l0",
    "NO_TOUCHDOWN": "apex below the touchdown height cos(theta)",
    "EVENT_NOT_FOUND": "no take-off within the stance time limit",
    "NON_FINITE_INPUT": "NaN or inf input",
}


@dataclass(frozen=True)
class Grid:
    """A full-factorial grid: one tuple of values per input (the last input varies fastest)."""

    names: tuple[str, ...]
    axes: tuple[tuple[float, ...], ...]

    def __post_init__(self):
        if len(self.names) != len(self.axes):
            raise InputError(f"Grid: {len(self.names)} names but {len(self.axes)} axes")
        for n, a in zip(self.names, self.axes):
            if len(a) < 1 or not np.all(np.isfinite(a)):
                raise InputError(f"Grid: axis {n!r} must hold at least one finite value, got {a}")

    @classmethod
    def linspace(cls, names: Sequence[str], lower: Sequence[float], upper: Sequence[float],
                 counts: int | Sequence[int]) -> "Grid":
        counts = [counts] * len(names) if isinstance(counts, int) else list(counts)
        if not (len(names) == len(lower) == len(upper) == len(counts)):
            raise InputError("Grid.linspace: names, lower, upper and counts must have the same length")
        for n, lo, hi, k in zip(names, lower, upper, counts):
            if k < 1 or not lo <= hi:
                raise InputError(f"Grid.linspace: axis {n!r} needs counts >= 1 and lower <= upper, got {k}, [{lo}, {hi}]")
        return cls(tuple(names), tuple(tuple(float(v) for v in np.linspace(lo, hi, k))
                                       for lo, hi, k in zip(lower, upper, counts)))

    @property
    def size(self) -> int:
        return int(np.prod([len(a) for a in self.axes]))

    def points(self) -> np.ndarray:
        """(size, len(names)) array of every combination."""
        mesh = np.meshgrid(*[np.asarray(a) for a in self.axes], indexing="ij")
        return np.stack(mesh, axis=-1).reshape(-1, len(self.names))

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array([min(a) for a in self.axes]), np.array([max(a) for a in self.axes])


#: the input ranges of 7.4.2.1 (apex speed, apex height, theta in rad, Pb and Pt in m g)
THESIS_RANGES = {"xdot": (0.5, 2.0), "y": (1.01, 1.5), "theta": (0.035, 0.7854), "Pb": (0.0, 7.0), "Pt": (0.0, 7.0)}


def thesis_grid(counts: int | Sequence[int] = 10) -> Grid:
    """The 7.4.2.1 grid: ten values of each input (100,000 points)."""
    lo, hi = zip(*THESIS_RANGES.values())
    return Grid.linspace(INPUT_NAMES, lo, hi, counts)


def literal_increment_grid() -> Grid:
    """7.4.2.1 read literally for the height: 1.01 in 0.05 increments (ten values end at 1.46, not
    1.5; the other printed increments equal (upper - lower) / 9)."""
    g = thesis_grid()
    axes = list(g.axes)
    axes[1] = tuple(float(v) for v in 1.01 + 0.05 * np.arange(10))
    return Grid(g.names, tuple(axes))


@dataclass(frozen=True)
class FailureRules:
    """A reading of the failure rules of 7.4.1.

    ``switch``: compression -> restitution where ydot = 0 (default) or l' = 0 (model option).
    ``backwards``: rule (1) checked at every stance state ("stance", as generated) or only on the
    next apex speed ("apex"; the flight keeps xdot, so this is the take-off speed).
    ``stance_limit``: multiple of the generated stance time limit (12 / sqrt(beta)) beyond which
    a step is EVENT_NOT_FOUND.
    """

    switch: str = "ydot"
    backwards: str = "stance"
    stance_limit: float = 1.0

    def __post_init__(self):
        if self.switch not in ("ydot", "ldot"):
            raise InputError(f"FailureRules.switch must be 'ydot' or 'ldot', got {self.switch!r}")
        if self.backwards not in ("stance", "apex"):
            raise InputError(f"FailureRules.backwards must be 'stance' or 'apex', got {self.backwards!r}")
        if not (np.isfinite(self.stance_limit) and self.stance_limit >= 1.0):
            raise InputError(f"FailureRules.stance_limit must be >= 1, got {self.stance_limit}")

    @property
    def label(self) -> str:
        parts = [f"switch {self.switch}", f"rule (1) {'in stance' if self.backwards == 'stance' else 'at apex'}"]
        if self.stance_limit != 1.0:
            parts.append(f"stance limit x{self.stance_limit:g}")
        return ", ".join(parts)


def rules_step_map(rules: FailureRules) -> StepMap:
    """The exact step map of ``hopper_nondim`` under ``rules`` (built once per process).

    Variants reuse the generated functions: a rule that is not enforced along the stance keeps its
    indicator but maps to code 0 (``Failure.NONE``), and the stance time limit is the fold's length.
    """
    model = builtin_model(MODEL, switch=rules.switch)
    return registry.get("rules_step_map", model, rules, lambda: _rules_step_map(model, rules))


def _rules_step_map(model: GeneratedModel, rules: FailureRules) -> StepMap:
    if rules.backwards != "stance" or rules.stance_limit != 1.0:
        def relaxed(ph: DeclaredPhase) -> DeclaredPhase:
            if not ph.is_numeric:
                return ph
            path = tuple("NONE" if n == "FELL_BACKWARDS" and rules.backwards == "apex" else n for n in ph.path_failures)
            return replace(ph, path_failures=path, max_duration=ph.max_duration * rules.stance_limit)

        meta = replace(model.meta, phases=tuple(relaxed(ph) for ph in model.meta.phases))
        tag = f"{model.module}_b{rules.backwards}_s{rules.stance_limit:g}".replace(".", "p")
        model = type(model)(name=model.name, module=tag, meta=meta, functions=model.functions)
    return StepMap(model, compile=os.environ.get("STEPMAP_JIT", "1") != "0")


def step_rows(rows: np.ndarray, rules: FailureRules = FailureRules(), parameters: Sequence[float] | None = None) -> dict:
    """Step every row (xdot, y, theta, Pb, Pt) with the exact map: the dataset columns."""
    rows = np.atleast_2d(np.asarray(rows, dtype=float))
    if rows.shape[1] != len(INPUT_NAMES):
        raise InputError(f"rows must have shape (n, 5) for {INPUT_NAMES}, got {rows.shape}")
    F = rules_step_map(rules)
    b = F.batch(rows[:, :2], rows[:, 2:], None if parameters is None else np.asarray(parameters, dtype=float))
    fail = b.failure.copy()
    if rules.backwards == "apex":
        fail[(fail == 0) & (b.next_state[:, 0] < 0)] = int(Failure.FELL_BACKWARDS)
    bad = fail != 0
    cols = {"failure": fail.astype(np.int64), "next_xdot": b.next_state[:, 0], "next_y": b.next_state[:, 1]}
    for name in OUTPUT_NAMES[2:]:
        cols[name] = b.output(name)
    for name in OUTPUT_NAMES:
        cols[name] = np.where(bad, np.nan, cols[name])
    return cols


def _step_chunk(part, rules: FailureRules, parameters) -> dict:
    return step_rows(np.asarray(part), rules, parameters)


@dataclass(frozen=True)
class StepDataset:
    """Inputs, failure codes and outputs, one row per step (NaN outputs where the step failed)."""

    inputs: np.ndarray                     # (n, 5): xdot, y, theta, Pb, Pt
    failure: np.ndarray                    # (n,) Failure codes
    outputs: dict[str, np.ndarray]         # OUTPUT_NAMES -> (n,)
    metadata: dict = field(default_factory=dict)
    input_names: tuple[str, ...] = INPUT_NAMES

    @property
    def ok(self) -> np.ndarray:
        return self.failure == int(Failure.NONE)

    def __len__(self) -> int:
        return len(self.failure)

    def failure_counts(self) -> dict[str, int]:
        """Steps per failure code (every rule of :data:`RULES` listed, zeros included)."""
        counts = {name: int(np.sum(self.failure == int(Failure[name]))) for name in RULES}
        other = ~np.isin(self.failure, [0] + [int(Failure[n]) for n in RULES])
        if other.any():
            for code in np.unique(self.failure[other]):
                counts[Failure(int(code)).name] = int(np.sum(self.failure == code))
        return counts

    def save(self, path: Path) -> Path:
        cols = {n: self.inputs[:, i] for i, n in enumerate(self.input_names)}
        cols["failure"] = self.failure
        cols.update(self.outputs)
        meta = dict(self.metadata, failure_names={int(f): f.name for f in Failure},
                    failure_counts=self.failure_counts(), successes=int(self.ok.sum()))
        return save_table(Path(path), cols, meta)

    @classmethod
    def load(cls, path: Path) -> "StepDataset":
        cols, meta = load_table(Path(path))
        missing = [n for n in (*INPUT_NAMES, "failure", *OUTPUT_NAMES) if n not in cols]
        if missing:
            raise InputError(f"{path}: not a step dataset (missing columns {missing})")
        X = np.column_stack([cols[n] for n in INPUT_NAMES])
        return cls(X, cols["failure"].astype(np.int64), {n: cols[n] for n in OUTPUT_NAMES}, meta)


def dataset_metadata(rules: FailureRules, parameters: Sequence[float] | None = None) -> dict:
    """Model, formulation hash, parameters, rules and versions of a dataset."""
    F = rules_step_map(rules)
    m = F.model
    p = m.parameter_vector() if parameters is None else np.asarray(parameters, dtype=float)
    return {"model": m.name, "module": builtin_model(MODEL, switch=rules.switch).module,
            "formulation_hash": m.formulation_hash, "parameters": dict(zip(m.parameter_names, map(float, p))),
            "rules": asdict(rules), "rules_label": rules.label, "engine": ENGINE_VERSION,
            "stepmap_version": __version__, "thesis": "7.4.1, 7.4.2.1"}


def step_dataset(points: np.ndarray, rules: FailureRules = FailureRules(), parameters: Sequence[float] | None = None,
                 executor: Executor | None = None, directory: Path | None = None, resume: bool = False,
                 chunk_size: int = 5000, desc: str = "dataset") -> StepDataset:
    """Step every input row with the exact map of ``hopper_nondim``: the dataset of 7.4.2.1.

    With ``directory`` the rows go through :func:`run_chunked` in chunks of ``chunk_size`` on
    ``executor`` (each finished chunk saved); without it they are stepped in this process.

    Parameters
    ----------
    points : array_like, shape (n, 5)
        Input rows (xdot, y, theta, Pb, Pt): nondimensional apex speed and height, the leg angle
        in rad and the stance forces in m g (e.g. ``thesis_grid().points()``).
    rules : FailureRules
        The reading of the failure rules of 7.4.1 (default: as generated).
    parameters : sequence of float, optional
        The model's parameter vector, in its order (default: the model's).
    executor : Executor, optional
        Runs the chunks when ``directory`` is given (default: in this process).
    directory : path-like, optional
        Folder of the chunk checkpoints; None steps every row in this process, unsaved.
    resume : bool
        Keep the chunks already in ``directory``, after checking they belong to the same job.
    chunk_size : int
        Rows per chunk.
    desc : str
        Label of the progress bar.

    Returns
    -------
    StepDataset
        The inputs, the failure code of every row, the outputs of :data:`OUTPUT_NAMES` (NaN where
        the step failed) and the metadata (model, formulation hash, parameters, rules, versions).

    Raises
    ------
    ValueError
        ``points`` not of shape (n, 5); with ``resume``, a folder holding a different job.
    """
    points = np.atleast_2d(np.asarray(points, dtype=float))
    if points.ndim != 2 or points.shape[1] != len(INPUT_NAMES):
        raise InputError(f"points must have shape (n, 5) for {INPUT_NAMES}, got {points.shape}")
    meta = dataset_metadata(rules, parameters)
    if directory is None:
        cols = step_rows(points, rules, parameters)
    else:
        spec = {**meta, "points_sha256": hashlib.sha256(np.ascontiguousarray(points).tobytes()).hexdigest(),
                "n": len(points), "chunk_size": chunk_size}
        fn = functools.partial(_step_chunk, rules=rules, parameters=None if parameters is None else tuple(map(float, parameters)))
        cols = run_chunked(fn, list(points), Path(directory), spec, executor=executor, chunk_size=chunk_size,
                           resume=resume, desc=desc)
    return StepDataset(points, cols["failure"].astype(np.int64), {n: cols[n] for n in OUTPUT_NAMES}, meta)


@dataclass(frozen=True)
class RuleCount:
    """Failure counts of one reading of the rules on one input set."""

    label: str
    grid: str
    rules: FailureRules
    counts: dict[str, int]
    failures: int
    successes: int


def rule_variants(grids: dict[str, np.ndarray], variants: Sequence[FailureRules]) -> list[RuleCount]:
    """Failure counts of every rule variant on every named input set (stepped in this process)."""
    out = []
    for gname, pts in grids.items():
        for rules in variants:
            d = step_dataset(pts, rules)
            counts = d.failure_counts()
            out.append(RuleCount(rules.label, gname, rules, counts, int((~d.ok).sum()), int(d.ok.sum())))
    return out


__all__ = ["Grid", "thesis_grid", "literal_increment_grid", "FailureRules", "rules_step_map", "step_rows",
           "StepDataset", "step_dataset", "dataset_metadata", "RuleCount", "rule_variants", "RULES",
           "INPUT_NAMES", "OUTPUT_NAMES", "THESIS_RANGES"]
