"""Control/state tabulation on level sets of V (thesis 4.3.3, 4.4.2, 6.5.2.1, 6.6.1).

Start states are sampled on level sets V = c of each fixed point's Lyapunov function (``points``
equally spaced angles per level, the first and last coinciding, as in the peer data), and the OCLF
problem of eqs 4.6-4.8 is solved for every one of them:

    problem = OCLFProblem("hopper", S=(1.0, 11.1), alpha=0.9, control_switch=True)     # thesis 4.4.1
    samples = level_set_samples([(5.0, 1.3)], problem.S, levels=11, points=41)   # 451 samples
    table = tabulate(problem, samples, directory="out/tab", workers=2, resume=True)
    table.save("out/oclf-table")                                   # .npz + .json + .csv

Work is split into chunks of consecutive samples; each chunk is solved in one worker (local
processes by default, a dask.distributed cluster when ``scheduler`` is given), every sample
warm-started from the nearest sample already solved in its chunk (same fixed point, metric S).
Chunks are written as they finish (:func:`~stepmap.optim.infra.store.run_chunked`), so ``resume=True``
continues an interrupted run.  A chunk's result depends only on the chunk, never on the worker,
so every executor gives the same table.  Every sample is a row: its ``status`` is "solved",
"infeasible", "max_iterations" or "failed" (never dropped).  The problem, an
:class:`~stepmap.optim.control.oclf.problem.OCLFProblem`, is picklable; each worker builds its own
solver from it (``OCLF(fixed_point, problem=problem)``, not picklable).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Sequence

import numpy as np

from ...errors import InputError
from ...version import __version__
from ...status import Status
from ..core.lyapunov import QuadraticLyapunov
from ..core.model import GeneratedModel, generated_model
from .oclf import OCLF, OCLFProblem, OCLFSolution
from ..infra import registry
from ..infra.parallel import executor as make_executor
from ..infra.store import job_key, load_table, run_chunked, save_table

#: columns that depend on the machine, not on the problem (left out of table comparisons)
TIMING_COLUMNS = ("seconds",)
#: the statuses an OCLF solve ends with (every row has one)
STATUSES = (Status.SOLVED, Status.INFEASIBLE, Status.MAX_ITERATIONS, Status.FAILED)


@dataclass(frozen=True)
class Samples:
    """Start states to tabulate, one row each, with the fixed point they belong to and, when
    known, that fixed point's controls (``controls``; None: the OCLF's default, the model's
    declared free controls solved at the fixed point)."""

    fixed: np.ndarray          # (n, nx)
    state: np.ndarray          # (n, nx)
    level: np.ndarray          # (n,) level number
    index: np.ndarray          # (n,) point on the level
    c: np.ndarray              # (n,) the level value V = c
    description: dict = field(default_factory=dict)
    controls: np.ndarray | None = None     # (n, nu) the fixed point's controls u*

    def __len__(self) -> int:
        return len(self.c)


def level_set_samples(fixed_points, S, levels: int | Sequence[float] = 11, points: int = 41,
                      c_max: float = 1.0) -> Samples:
    """Start states on the level sets V = c of each fixed point (4.3.3), at equally spaced angles.

    Thesis 4.4.2 tabulates 11 levels x 41 points = 451 samples; the peer data (ch. 6) 5 x 21.

    Parameters
    ----------
    fixed_points : sequence of sequence of float, or of LimitCycle
        The fixed points x*, one section state each, or limit cycles (their states and controls:
        e.g. a cycle library's, whose controls the OCLF then starts from).
    S : sequence of float or ndarray
        The Lyapunov matrix of V = (x - x*)^T S (x - x*) (its diagonal, or the matrix).
    levels : int or sequence of float
        A count (c = linspace(0, c_max, levels), as the peer data's 0, 0.25, ..., 1) or the c values.
    points : int
        Points per level (on a 1-D section: the two ends of the level).
    c_max : float
        The largest level when ``levels`` is a count.

    Returns
    -------
    Samples
        Each sample's fixed point, level number, point number, c and state (and with cycles
        given, their controls).

    See Also
    --------
    tabulate : solves the OCLF from them.
    QuadraticLyapunov.level_set : the points of one level.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> samples = so.level_set_samples([(5.0, 1.3)], (1.0, 11.1), levels=3, points=4)
    >>> len(samples), sorted(set(samples.c.tolist()))
    (12, [0.0, 0.5, 1.0])
    """
    cycles = [f for f in fixed_points if hasattr(f, "controls") and hasattr(f, "state")]
    if cycles and len(cycles) != len(fixed_points):
        raise InputError("fixed_points: give section states or limit cycles, not both")
    if cycles:
        fixed_points = [list(c.state.values()) for c in cycles]
    fps = np.atleast_2d(np.asarray(fixed_points, dtype=float))
    if isinstance(levels, (int, np.integer)):
        if levels < 1:
            raise InputError(f"levels must be >= 1, got {levels}")
        cs = np.linspace(0.0, c_max, int(levels)) if levels > 1 else np.array([c_max])
    else:
        cs = np.asarray(levels, dtype=float)
    if cs.size == 0 or np.any(~np.isfinite(cs)) or np.any(cs < 0):
        raise InputError(f"levels: level values must be finite and >= 0, got {cs}")
    if points < 1:
        raise InputError(f"points must be >= 1, got {points}")
    S = np.asarray(S, dtype=float)
    rows = {k: [] for k in ("fixed", "state", "level", "index", "c", "controls")}
    for i, fp in enumerate(fps):
        try:
            ly = QuadraticLyapunov(fp, np.diag(S) if S.ndim == 1 else S)
        except ValueError as exc:
            raise InputError(f"S: {exc}") from None
        for j, c in enumerate(cs):
            X = ly.level_set(float(c), points)
            rows["fixed"].append(np.repeat(fp[None], points, 0))
            rows["state"].append(X)
            rows["level"].append(np.full(points, j))
            rows["index"].append(np.arange(points))
            rows["c"].append(np.full(points, c))
            if cycles:
                rows["controls"].append(np.repeat([list(cycles[i].controls.values())], points, 0))
    out = {k: np.concatenate(v) if v else None for k, v in rows.items()}
    return Samples(**out, description={"kind": "level sets", "levels": cs.tolist(), "points": int(points),
                                       "fixed_points": fps.tolist()})


# -- one chunk, in a worker ---------------------------------------------------------------------
_LOCK = threading.Lock()        # one chunk at a time per process (threaded Dask workers share solvers)


def _solver(problem: OCLFProblem, fixed: tuple, u_star: tuple | None) -> OCLF:
    """The problem's solver around ``fixed`` (and the fixed point's controls ``u_star``), once per
    worker process."""
    return registry.get("oclf_solver", problem.load(), (problem, fixed, u_star),
                        lambda: OCLF(np.array(fixed), problem=problem, u_star=None if u_star is None else np.array(u_star)))


def _columns(model: GeneratedModel) -> list[str]:
    s, c = model.state_names, model.control_names
    return ([f"fixed_{n}" for n in s] + [f"fixed_{n}" for n in c] + ["level", "index", "c"] + list(s)
            + ["V", "status", "solver_status"]
            + list(c) + [f"next_{n}" for n in s] + ["V_next", "excess"] + list(model.output_names)
            + ["switch_side", "iterations", "attempts", "seconds", "message"])


def _row(model: GeneratedModel, item, sol: OCLFSolution, oc: OCLF) -> list:
    fixed, level, index, c, x, _ = item
    side = int(oc.switch.side(np.asarray(x))) if oc.switch is not None else 0
    excess = sol.V_next - (1 - oc.alpha) * sol.V
    return (list(fixed) + list(oc.u_star) + [level, index, c] + list(x) + [sol.V, sol.status.value, sol.solver_status]
            + list(sol.controls.values()) + list(sol.next_state.values()) + [sol.V_next, excess]
            + [sol.outputs.get(n, np.nan) for n in model.output_names]
            + [side, sol.iterations, sol.attempts, sol.seconds, sol.message])


def solve_chunk(problem: OCLFProblem, items: Sequence) -> dict[str, np.ndarray]:
    """Solve a chunk of samples ``(fixed, level, index, c, state, fixed controls or None)`` in
    order, each warm-started from the nearest state already solved in this chunk for the same
    fixed point."""
    with _LOCK:
        return _solve_chunk(problem, items)


def _solve_chunk(problem: OCLFProblem, items: Sequence) -> dict[str, np.ndarray]:
    rows, solved = [], {}
    model = None
    for item in items:
        fixed, x = tuple(item[0]), np.asarray(item[4], dtype=float)
        oc = _solver(problem, fixed, item[5])
        model = oc.model
        done = solved.setdefault(fixed, [])
        warm = None
        if done:
            d = [oc.lyapunov(x - s.state_vector + oc.x_star) for s in done]
            warm = done[int(np.argmin(d))]
        sol = oc.solve(x, warm=warm)
        if sol.ok:
            done.append(sol)
        rows.append(_row(model, item, sol, oc))
    names = _columns(model or problem.load())
    out = {}
    for j, n in enumerate(names):
        col = [r[j] for r in rows]
        out[n] = np.array(col, dtype=str) if n in ("status", "solver_status", "message") else np.array(col, float)
    for n in ("level", "index", "iterations", "attempts", "switch_side"):
        out[n] = out[n].astype(int)
    return out


# -- the table -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Tabulation:
    """The tabulated OCLF solutions: ``columns`` (name -> 1-D array, one row per sample) and
    ``metadata`` (model, formulation hash, spec, samples, version, status counts); ``model`` is
    the model it was tabulated with, in memory only (None for a table loaded from a file: the
    file names its model, and a data file never names code to import)."""

    columns: dict = field(repr=False)
    metadata: dict
    model: GeneratedModel | None = field(default=None, repr=False, compare=False)

    def __len__(self) -> int:
        return len(self.columns["status"])

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def state_names(self) -> tuple[str, ...]:
        return tuple(self.metadata["state_names"])

    @property
    def control_names(self) -> tuple[str, ...]:
        return tuple(self.metadata["control_names"])

    @property
    def ok(self) -> np.ndarray:
        return self.columns["status"] == Status.SOLVED.value

    @property
    def states(self) -> np.ndarray:
        return np.column_stack([self.columns[n] for n in self.state_names])

    @property
    def fixed(self) -> np.ndarray:
        return np.column_stack([self.columns[f"fixed_{n}"] for n in self.state_names])

    @property
    def fixed_controls(self) -> np.ndarray:
        """(n, nu) the controls u* of each row's fixed point (the OCLF's, from the samples)."""
        return np.column_stack([self.columns[f"fixed_{n}"] for n in self.control_names]) \
            if self.control_names else np.zeros((len(self), 0))

    @property
    def controls(self) -> np.ndarray:
        return np.column_stack([self.columns[n] for n in self.control_names])

    @property
    def next_states(self) -> np.ndarray:
        return np.column_stack([self.columns[f"next_{n}"] for n in self.state_names])

    def status_counts(self) -> dict[str, int]:
        return {s.value: int(np.sum(self.columns["status"] == s.value)) for s in STATUSES}

    def fixed_points(self) -> list[tuple[float, ...]]:
        return sorted({tuple(map(float, r)) for r in self.fixed})

    def take(self, rows) -> "Tabulation":
        rows = np.asarray(rows)
        return Tabulation({k: v[rows] for k, v in self.columns.items()}, dict(self.metadata), self.model)

    def at(self, fixed_point) -> "Tabulation":
        """The rows of one fixed point."""
        return self.take(np.flatnonzero(np.all(np.isclose(self.fixed, np.asarray(fixed_point, float)), axis=1)))

    def bound_activity(self, controls: Sequence[str] | None = None, rel: float = 1e-6,
                       all_above: float = 0.0) -> dict:
        """Which bounds the solved rows reach.

        Parameters
        ----------
        controls : sequence of str, optional
            The controls looked at (default: every control with a finite upper bound), e.g. the
            hopper's stance forces.
        rel : float
            A value within ``rel`` (relative) of its bound is at it.
        all_above : float
            The threshold of ``share_all_above``.

        Returns
        -------
        dict
            ``solved`` rows; ``share_<control>_at_upper_bound`` for each control and
            ``share_any_at_upper_bound``; ``share_<output>_at_bound`` for each bounded path
            output; ``share_all_above``: every one of ``controls`` above ``all_above`` at once;
            ``control_switch``: whether the table was solved with the model's switch.
        """
        ok = self.ok
        n_ok = int(ok.sum())
        bounds = self.metadata["bounds"]
        if controls is None:
            controls = [n for n in self.control_names if np.isfinite(bounds["controls"][n][1])]
        unknown = sorted(set(controls) - set(self.control_names))
        if unknown:
            raise InputError(f"controls: {unknown} are not controls of the table {self.control_names}")

        def share(mask):
            return float(mask.mean()) if n_ok else 0.0

        out, at = {"solved": n_ok}, np.zeros(n_ok, dtype=bool)
        for n in controls:
            hit = self.columns[n][ok] >= bounds["controls"][n][1] * (1 - rel)
            out[f"share_{n}_at_upper_bound"] = share(hit)
            at |= hit
        if controls:
            out["share_any_at_upper_bound"] = share(at)
        for name, ub in bounds["path_max"].items():
            if name in self.columns and np.isfinite(ub):
                out[f"share_{name}_at_bound"] = share(self.columns[name][ok] >= ub * (1 - rel))
        if controls:
            out["share_all_above"] = share(np.all([self.columns[n][ok] > all_above for n in controls], axis=0))
        out["control_switch"] = bool(self.metadata["spec"].get("control_switch", False))
        return out

    def save(self, path) -> Path:
        """``path``.npz + ``path``.json (metadata) + ``path``.csv."""
        return save_table(Path(path), self.columns, self.metadata)

    @classmethod
    def load(cls, path, model=None) -> "Tabulation":
        """A table written by :meth:`save` (checksums verified).

        Parameters
        ----------
        path : path-like
            The table's name.
        model : optional
            The model it was tabulated with (from ``stepmap.load_model``), kept as :attr:`model`;
            its formulation hash must be the table's.

        Returns
        -------
        Tabulation
        """
        columns, meta = load_table(Path(path))
        meta.pop("columns", None)
        if model is not None:
            model = generated_model(model)
            if model.formulation_hash != meta.get("formulation_hash"):
                raise InputError(f"model: {path} was tabulated with a model of formulation hash "
                                 f"{str(meta.get('formulation_hash'))[:12]}, the model given has "
                                 f"{model.formulation_hash[:12]}")
        return cls(columns, meta, model)


def tabulate(problem: OCLFProblem, samples: Samples, directory=None, workers: int | None = None, scheduler=None,
             chunk_size: int = 32, resume: bool = False, executor=None) -> Tabulation:
    """Solve the OCLF ``problem`` from every sample, around the sample's fixed point (4.4.2; see
    the module doc): chunks of neighbouring samples, each warm-started from the nearest solved one.

    Parameters
    ----------
    problem : OCLFProblem
        The OCLF problem (model, S, alpha, cost, bounds); its fixed point is each sample's.
    samples : Samples
        Start states (:func:`level_set_samples`).
    directory : path, optional
        Where the chunks are written (checksummed, atomically); a temporary folder if None.
    workers : int, optional
        Local worker processes (ignored with ``executor``).
    scheduler : str, optional
        A Dask scheduler address (``tcp://...``) instead of local workers.
    chunk_size : int
        Samples per task.
    resume : bool
        Reuse the verified chunks already in ``directory`` (which must be given).
    executor : Executor, optional
        An :class:`~stepmap.optim.infra.parallel.Executor` to run the chunks on.

    Returns
    -------
    Tabulation
        One row per sample (never dropped): state, controls, V, V_next, outputs, ``status``.

    Raises
    ------
    ValueError
        No samples; ``chunk_size`` < 1; ``resume`` without ``directory``; a directory that
        holds another job.

    See Also
    --------
    level_set_samples : the start states.
    fit_policy, train_cycle_policy : fitted to the table.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> problem = so.OCLFProblem(model="hopper", S=(1.0, 11.1), alpha=0.9, control_switch=True)
    >>> table = so.tabulate(problem, so.level_set_samples([(5.0, 1.3)], problem.S, levels=[1.0], points=5), workers=1)
    >>> len(table), table.status_counts()
    (5, {'solved': 5, 'infeasible': 0, 'max_iterations': 0, 'failed': 0})
    """
    import tempfile

    if len(samples) == 0:
        raise InputError("samples: nothing to tabulate")
    if chunk_size < 1:
        raise InputError(f"chunk_size must be >= 1, got {chunk_size}")
    fps = sorted({tuple(map(float, r)) for r in samples.fixed})
    model = problem.validate(fps)
    for i, x in enumerate(samples.state):
        model.section_point(x, f"samples.state[{i}]")
    if resume and directory is None:
        raise InputError("resume: needs a directory holding the interrupted run")
    if samples.controls is not None and np.shape(samples.controls) != (len(samples), model.nu):
        raise InputError(f"samples.controls: shape ({len(samples)}, {model.nu}) expected, got "
                         f"{np.shape(samples.controls)}")
    fixed_u = [None] * len(samples) if samples.controls is None else [tuple(map(float, u)) for u in samples.controls]
    items = [(tuple(map(float, f)), int(lv), int(ix), float(c), tuple(map(float, x)), uf)
             for f, lv, ix, c, x, uf in zip(samples.fixed, samples.level, samples.index, samples.c, samples.state,
                                            fixed_u)]
    bounds = problem.bounds(model)
    job = {"what": "oclf tabulation", "spec": problem.as_json(), "model_hash": model.formulation_hash,
           "items": job_key({"items": items}), "chunk_size": int(chunk_size), "version": __version__}
    t0 = time.perf_counter()
    tmp = tempfile.TemporaryDirectory() if directory is None else None
    try:
        folder = Path(tmp.name if tmp else directory)
        own = executor is None
        ex = make_executor(workers, scheduler) if own else executor
        try:
            cols = run_chunked(partial(solve_chunk, problem), items, folder, job, executor=ex, chunk_size=chunk_size,
                               resume=resume, desc=f"OCLF tabulation ({len(items)} samples)")
        finally:
            if own:
                ex.close()
    finally:
        if tmp:
            tmp.cleanup()
    meta = {"what": "OCLF control/state tabulation (thesis 4.3.3, 4.4.2)", "model": model.name,
            "module": model.module, "formulation_hash": model.formulation_hash, "spec": problem.as_json(),
            "S": problem.S_matrix.tolist(), "alpha": problem.alpha,
            "bounds": {"controls": {k: list(v) for k, v in bounds.controls.items()}, "path_max": dict(bounds.path_max)},
            "fixed_points": [list(f) for f in fps], "samples": samples.description,
            "state_names": list(model.state_names), "control_names": list(model.control_names),
            "version": __version__, "job_key": job_key(job), "chunk_size": int(chunk_size),
            "executor": getattr(ex, "name", "?"), "seconds": time.perf_counter() - t0}
    tab = Tabulation(cols, meta, model)
    tab.metadata["status_counts"] = tab.status_counts()
    return tab


__all__ = ["Samples", "Tabulation", "level_set_samples", "tabulate", "solve_chunk", "TIMING_COLUMNS",
           "STATUSES"]
