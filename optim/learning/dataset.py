"""Grid datasets of the exact step map of any model, with failure labels (thesis 7.4.2.1), and
readings of a model's failure rules (the hopper's of 7.4.1) to see which of them changes the
failure count.

    grid = dataset_grid(model, ranges={"theta": (0.035, 0.7854)}, counts=10)   # a full-factorial grid
    data = step_dataset(model, grid.points(), executor=ex, directory=out / "chunks", resume=True)
    data.failure_counts(), data.save(out / "dataset")

Each row holds the inputs (the section state, then the controls), the failure code, the next
section state as ``next_<state>`` and the recorded outputs (default: every output the model
declares); NaN where the step fails.  The failure counts are per code, over every failure the model
declares (zeros included).  The steps are run in chunks through
:func:`stepmap.optim.infra.store.run_chunked` (checkpointed, resumable) on any
:class:`~stepmap.optim.infra.parallel.Executor` (local processes or Dask).
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from ...errors import InputError
from ...version import __version__
from ...failures import Failure
from ...meta import DeclaredPhase
from ..core.integrate import ENGINE_VERSION
from ..core.model import GeneratedModel, builtin_model, generated_model, model_names
from ..core.step_map import StepMap
from ..infra import registry
from ..infra.parallel import Executor
from ..infra.store import load_table, run_chunked, save_table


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
                 counts: int | Sequence[int]) -> Grid:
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


def dataset_grid(model, ranges: Mapping[str, tuple[float, float]] | None = None,
                 counts: int | Sequence[int] = 10) -> Grid:
    """The full-factorial grid over a model's section state and controls.

    Each input's range is the one given in ``ranges``, else the one the model declares
    (``ModelBuilder.defaults``): a control's ``control_ranges``, a section state's
    ``state_ranges``, the bounds of either where none is declared.  Every range must be finite.

    Parameters
    ----------
    model : str, GeneratedModel or StepMap
        The model.
    ranges : mapping of str to (float, float), optional
        Input name -> (low, high), overriding the declared ranges.
    counts : int or sequence of int
        Values per input (one count, or one per input in the order states, then controls).

    Returns
    -------
    Grid
        Named by the model's state and control names.

    Raises
    ------
    InputError
        An unknown name in ``ranges``; an input without a finite range (the message names them).

    See Also
    --------
    step_dataset : steps the grid's points.
    stepmap.symbolic.ModelBuilder.defaults : declares a model's ``state_ranges`` and ``control_ranges``.

    Examples
    --------
    >>> from stepmap.optim import dataset_grid
    >>> g = dataset_grid("hopper_nondim", {"xdot": (0.5, 2), "y": (1.01, 1.5), "Pb": (0, 7), "Pt": (0, 7)})
    >>> g.size
    100000
    """
    m = generated_model(getattr(model, "model", model))
    names = m.state_names + m.control_names
    given = dict(ranges or {})
    unknown = sorted(set(given) - set(names))
    if unknown:
        raise InputError(f"ranges: unknown input(s) {unknown}; {m.name}'s inputs: {names}")
    declared = dict(m.defaults.state_ranges) | dict(m.defaults.control_ranges)
    lo_hi = [tuple(map(float, given.get(n, declared[n]))) for n in names]
    missing = [n for n, (lo, hi) in zip(names, lo_hi) if not (math.isfinite(lo) and math.isfinite(hi))]
    if missing:
        raise InputError(f"dataset_grid: no finite range for {missing} of {m.name} (declared: "
                         f"{ {n: declared[n] for n in missing} }); pass ranges={{name: (low, high)}} or declare "
                         f"them with ModelBuilder.defaults(state_ranges=..., control_ranges=...)")
    return Grid.linspace(names, [a for a, _ in lo_hi], [b for _, b in lo_hi], counts)


@dataclass(frozen=True)
class FailureRules:
    """A reading of a model's failure rules (the hopper's readings of 7.4.1 are its report's).

    Parameters
    ----------
    options : mapping of str to str
        Build options of a built-in model (e.g. the hopper's compression/restitution rule
        ``{"switch": "ldot"}``).
    at_exit : mapping of str to str
        Failure code -> section state: the code is not checked along any phase's path; the step
        fails with it where that coordinate of the next section state is negative instead (the
        hopper's rule (1), xdot < 0, read at the apex only: ``{"FELL_BACKWARDS": "xdot"}``).
    time_limit : float
        Multiple (>= 1) of every numeric phase's generated time limit beyond which the phase
        fails with its timeout code.
    """

    options: tuple = ()
    at_exit: tuple = ()
    time_limit: float = 1.0

    def __post_init__(self):
        for name in ("options", "at_exit"):
            v = getattr(self, name)
            pairs = tuple(sorted((str(k), str(x)) for k, x in (v.items() if isinstance(v, Mapping) else v)))
            object.__setattr__(self, name, pairs)
        if not (np.isfinite(self.time_limit) and self.time_limit >= 1.0):
            raise InputError(f"FailureRules.time_limit must be >= 1, got {self.time_limit}")

    @property
    def label(self) -> str:
        parts = [f"{k}={v}" for k, v in self.options]
        parts += [f"{code} on the next {state} only" for code, state in self.at_exit]
        if self.time_limit != 1.0:
            parts.append(f"time limit x{self.time_limit:g}")
        return ", ".join(parts) or "as declared"

    def as_json(self) -> dict:
        return {"options": dict(self.options), "at_exit": dict(self.at_exit), "time_limit": self.time_limit}


def rules_step_map(model, rules: FailureRules = FailureRules()) -> StepMap:
    """The exact step map of ``model`` under ``rules``.

    Variants reuse the generated functions: a failure checked at exit instead keeps its path
    indicator but maps it to code 0 (``Failure.NONE``), and the time limits are the phases' lengths.

    Parameters
    ----------
    model : str, GeneratedModel or StepMap
        The model (``rules.options`` need a built-in one).
    rules : FailureRules
        The reading.

    Returns
    -------
    StepMap
        Cached per model and reading.

    Raises
    ------
    InputError
        Options for a model that is not built in; unknown codes or states in ``rules.at_exit``.
    """
    return _rules_step_map(generated_model(getattr(model, "model", model)).reference, rules)


def _rules_step_map(reference: str, rules: FailureRules) -> StepMap:
    base = generated_model(reference)
    if rules.options:
        if reference not in model_names():
            raise InputError(f"rules.options: {dict(rules.options)} apply to a built-in model, not {reference}")
        base = builtin_model(reference, **dict(rules.options))
    return registry.get("rules_step_map", base, rules, lambda: _relaxed_step_map(base, rules))


def _relaxed_step_map(base: GeneratedModel, rules: FailureRules) -> StepMap:
    codes = set(base.declared_failures)
    for code, state in rules.at_exit:
        if state not in base.state_names:
            raise InputError(f"rules.at_exit: {state!r} is not a section state of {base.name} {base.state_names}")
        if code not in codes:
            raise InputError(f"rules.at_exit: {code!r} is not a failure {base.name} declares {sorted(codes)}")
    model = base
    if rules.at_exit or rules.time_limit != 1.0:
        moved = dict(rules.at_exit)

        def relaxed(ph: DeclaredPhase) -> DeclaredPhase:
            if not ph.is_numeric:
                return ph
            path = tuple("NONE" if n in moved else n for n in ph.path_failures)
            return replace(ph, path_failures=path, max_duration=ph.max_duration * rules.time_limit)

        meta = replace(base.meta, phases=tuple(relaxed(ph) for ph in base.meta.phases))
        tag = hashlib.sha256(repr((rules.at_exit, rules.time_limit)).encode()).hexdigest()[:8]
        model = GeneratedModel(name=base.name, module=f"{base.module}_rules{tag}", meta=meta,
                               functions=base.functions, path=base.path)
    return StepMap(model, compile=os.environ.get("STEPMAP_JIT", "1") != "0")


def _output_names(model: GeneratedModel, outputs: Sequence[str] | None) -> tuple[str, ...]:
    names = model.output_names if outputs is None else tuple(outputs)
    unknown = sorted(set(names) - set(model.output_names))
    if unknown:
        raise InputError(f"outputs: unknown output(s) {unknown}; {model.name}'s outputs: {model.output_names}")
    return names


def step_rows(model, rows: np.ndarray, rules: FailureRules = FailureRules(), parameters: Sequence[float] | None = None,
              outputs: Sequence[str] | None = None) -> dict:
    """Step every row (section state, then controls) with the exact map: the dataset columns.

    Parameters
    ----------
    model : str, GeneratedModel or StepMap
        The model.
    rows : array_like, shape (n, nx + nu)
        The inputs.
    rules : FailureRules
        The reading of the failure rules.
    parameters : sequence of float, optional
        The parameter vector (default: the model's).
    outputs : sequence of str, optional
        The outputs recorded (default: all).

    Returns
    -------
    dict
        ``failure``, ``next_<state>`` for each state and each output, one entry per row (NaN
        where the step failed).
    """
    F = rules_step_map(model, rules)
    m = F.model
    names = _output_names(m, outputs)
    rows = np.atleast_2d(np.asarray(rows, dtype=float))
    if rows.ndim != 2 or rows.shape[1] != m.nx + m.nu:
        raise InputError(f"rows must have shape (n, {m.nx + m.nu}) for {m.state_names + m.control_names}, "
                         f"got {rows.shape}")
    b = F.batch(rows[:, :m.nx], rows[:, m.nx:], None if parameters is None else np.asarray(parameters, dtype=float))
    fail = b.failure.copy()
    for code, state in rules.at_exit:
        j = m.state_names.index(state)
        fail[(fail == 0) & (b.next_state[:, j] < 0)] = m.failure_codes([code])[0]
    bad = fail != 0
    cols = {"failure": fail.astype(np.int64)}
    cols.update({f"next_{s}": b.next_state[:, j] for j, s in enumerate(m.state_names)})
    cols.update({n: b.output(n) for n in names})
    for n in list(cols)[1:]:
        cols[n] = np.where(bad, np.nan, cols[n])
    return cols


def _step_chunk(part, reference: str, rules: FailureRules, parameters, outputs) -> dict:
    return step_rows(reference, np.asarray(part), rules, parameters, outputs)


class StepVariables:
    """The names a table of steps goes by (mixed into :class:`StepDataset` and the surrogates):
    its ``state_names`` and ``control_names``, the inputs they make (states, then controls) and the
    next section state's columns ``next_<state>``."""

    state_names: tuple[str, ...]
    control_names: tuple[str, ...]

    @property
    def input_names(self) -> tuple[str, ...]:
        return self.state_names + self.control_names

    @property
    def map_names(self) -> tuple[str, ...]:
        """The next section state's columns, ``next_<state>``."""
        return tuple(f"next_{s}" for s in self.state_names)


@dataclass(frozen=True)
class StepDataset(StepVariables):
    """Inputs, failure codes and outputs, one row per step (NaN outputs where the step failed).

    Parameters
    ----------
    inputs : ndarray, shape (n, nx + nu)
        The section state, then the controls.
    failure : ndarray, shape (n,)
        Failure codes (0: the step succeeded).
    outputs : dict of str to ndarray
        ``next_<state>`` for each state, then the recorded outputs.
    metadata : dict
        Model, formulation hash, parameters, rules, versions, ``failure_names`` (code -> name)
        and ``failures`` (the names the model declares).
    state_names, control_names : tuple of str
        The model's section state and controls (the inputs' columns).
    """

    inputs: np.ndarray
    failure: np.ndarray
    outputs: dict[str, np.ndarray]
    metadata: dict
    state_names: tuple[str, ...]
    control_names: tuple[str, ...]

    def __post_init__(self):
        n = len(self.state_names) + len(self.control_names)
        if np.ndim(self.inputs) != 2 or np.shape(self.inputs)[1] != n:
            raise InputError(f"StepDataset: inputs of shape (rows, {n}) expected, got {np.shape(self.inputs)}")
        missing = [f"next_{s}" for s in self.state_names if f"next_{s}" not in self.outputs]
        if missing:
            raise InputError(f"StepDataset: outputs {missing} are required")

    @property
    def output_names(self) -> tuple[str, ...]:
        """The recorded outputs besides the next state."""
        return tuple(n for n in self.outputs if n not in self.map_names)

    @property
    def ok(self) -> np.ndarray:
        return self.failure == int(Failure.NONE)

    def __len__(self) -> int:
        return len(self.failure)

    def failure_counts(self) -> dict[str, int]:
        """Steps per failure code: every failure the model declares (zeros included), then any
        other code found."""
        names = {int(k): v for k, v in self.metadata.get("failure_names", {}).items()}
        codes = {v: k for k, v in names.items()}
        counts = {n: int(np.sum(self.failure == codes[n])) for n in self.metadata.get("failures", ()) if n in codes}
        known = [0] + [codes[n] for n in counts]
        for code in np.unique(self.failure[~np.isin(self.failure, known)]):
            counts[names.get(int(code), str(int(code)))] = int(np.sum(self.failure == code))
        return counts

    def take(self, rows) -> StepDataset:
        """The rows ``rows`` (indices or a boolean mask)."""
        rows = np.asarray(rows)
        return StepDataset(self.inputs[rows], self.failure[rows], {k: v[rows] for k, v in self.outputs.items()},
                           dict(self.metadata), self.state_names, self.control_names)

    def save(self, path: Path) -> Path:
        cols = {n: self.inputs[:, i] for i, n in enumerate(self.input_names)}
        cols["failure"] = self.failure
        cols.update(self.outputs)
        meta = dict(self.metadata, state_names=list(self.state_names), control_names=list(self.control_names),
                    output_names=list(self.outputs), failure_counts=self.failure_counts(),
                    successes=int(self.ok.sum()))
        return save_table(Path(path), cols, meta)

    @classmethod
    def load(cls, path: Path) -> StepDataset:
        cols, meta = load_table(Path(path))
        keys = ("state_names", "control_names", "output_names")
        if any(k not in meta for k in keys):
            raise InputError(f"{path}: not a step dataset (its metadata lacks {[k for k in keys if k not in meta]})")
        names = tuple(meta["state_names"]) + tuple(meta["control_names"])
        missing = [n for n in (*names, "failure", *meta["output_names"]) if n not in cols]
        if missing:
            raise InputError(f"{path}: not a step dataset (missing columns {missing})")
        X = np.column_stack([cols[n] for n in names])
        return cls(X, cols["failure"].astype(np.int64), {n: cols[n] for n in meta["output_names"]}, meta,
                   tuple(meta["state_names"]), tuple(meta["control_names"]))


def dataset_metadata(model, rules: FailureRules = FailureRules(), parameters: Sequence[float] | None = None) -> dict:
    """Model, formulation hash, parameters, rules, failure names and versions of a dataset."""
    F = rules_step_map(model, rules)
    m = F.model
    p = m.parameter_vector() if parameters is None else np.asarray(parameters, dtype=float)
    base = generated_model(getattr(model, "model", model))
    failures = list(m.declared_failures) + [c for c, _ in rules.at_exit if c not in m.declared_failures]
    return {"model": m.name, "reference": base.reference, "module": m.module, "formulation_hash": m.formulation_hash,
            "parameters": dict(zip(m.parameter_names, map(float, p))), "rules": rules.as_json(),
            "rules_label": rules.label, "failures": failures,
            "failure_names": {str(k): v for k, v in m.failure_names.items()}, "engine": ENGINE_VERSION,
            "stepmap_version": __version__, "thesis": "7.4.1, 7.4.2.1"}


def step_dataset(model, points: np.ndarray, rules: FailureRules = FailureRules(),
                 parameters: Sequence[float] | None = None, outputs: Sequence[str] | None = None,
                 executor: Executor | None = None, directory: Path | None = None, resume: bool = False,
                 chunk_size: int = 5000, desc: str = "dataset") -> StepDataset:
    """Step every input row with the exact map of ``model``: a dataset as that of 7.4.2.1.

    With ``directory`` the rows go through :func:`run_chunked` in chunks of ``chunk_size`` on
    ``executor`` (each finished chunk saved); without it they are stepped in this process.

    Parameters
    ----------
    model : str, GeneratedModel or StepMap
        The model (a built-in name, or one from ``stepmap.load_model``).
    points : array_like, shape (n, nx + nu)
        Input rows: the section state, then the controls, in the model's order (e.g.
        ``dataset_grid(model).points()``).
    rules : FailureRules
        The reading of the model's failure rules (default: as generated).
    parameters : sequence of float, optional
        The model's parameter vector, in its order (default: the model's).
    outputs : sequence of str, optional
        The outputs recorded beside the next state (default: every output of the model).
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
        The inputs, the failure code of every row, ``next_<state>`` and the outputs (NaN where
        the step failed) and the metadata (model, formulation hash, parameters, rules, versions).

    Raises
    ------
    ValueError
        ``points`` not of shape (n, nx + nu); unknown outputs; with ``resume``, a folder holding a
        different job.

    See Also
    --------
    fit_step_surrogate, fit_success_classifier : fitted on it.
    dataset_grid : the full-factorial inputs (the thesis's 100,000 of 7.4.2.1).

    Examples
    --------
    >>> import stepmap.optim as so
    >>> data = so.step_dataset("hopper_nondim", [[1.0, 1.1, 0.3, 0.0, 0.0], [0.1, 1.1, 0.6, 0.0, 0.0]])
    >>> len(data), data.ok.tolist()
    (2, [True, False])
    """
    m = rules_step_map(model, rules).model
    names = _output_names(m, outputs)
    points = np.atleast_2d(np.asarray(points, dtype=float))
    if points.ndim != 2 or points.shape[1] != m.nx + m.nu:
        raise InputError(f"points must have shape (n, {m.nx + m.nu}) for {m.state_names + m.control_names}, "
                         f"got {points.shape}")
    meta = dataset_metadata(model, rules, parameters)
    p = None if parameters is None else tuple(map(float, parameters))
    if directory is None:
        cols = step_rows(model, points, rules, p, names)
    else:
        spec = {**meta, "outputs": list(names), "n": len(points), "chunk_size": chunk_size,
                "points_sha256": hashlib.sha256(np.ascontiguousarray(points).tobytes()).hexdigest()}
        fn = functools.partial(_step_chunk, reference=meta["reference"], rules=rules, parameters=p, outputs=names)
        cols = run_chunked(fn, list(points), Path(directory), spec, executor=executor, chunk_size=chunk_size,
                           resume=resume, desc=desc)
    outs = {f"next_{s}": cols[f"next_{s}"] for s in m.state_names} | {n: cols[n] for n in names}
    return StepDataset(points, cols["failure"].astype(np.int64), outs, meta, m.state_names, m.control_names)


@dataclass(frozen=True)
class RuleCount:
    """Failure counts of one reading of the rules on one input set."""

    label: str
    grid: str
    rules: FailureRules
    counts: dict[str, int]
    failures: int
    successes: int


def rule_variants(model, grids: dict[str, np.ndarray], variants: Sequence[FailureRules]) -> list[RuleCount]:
    """Failure counts of every rule variant on every named input set (stepped in this process,
    recording no outputs)."""
    out = []
    for gname, pts in grids.items():
        for rules in variants:
            d = step_dataset(model, pts, rules, outputs=())
            counts = d.failure_counts()
            out.append(RuleCount(rules.label, gname, rules, counts, int((~d.ok).sum()), int(d.ok.sum())))
    return out


__all__ = ["StepVariables", "Grid", "dataset_grid", "FailureRules", "rules_step_map", "step_rows", "StepDataset",
           "step_dataset", "dataset_metadata", "RuleCount", "rule_variants"]
