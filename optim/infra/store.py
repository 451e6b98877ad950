"""Tables and datasets on disk: ``.npz`` arrays + JSON metadata (+ CSV for people), and a chunked,
resumable job runner so that nothing computed is lost when a long sweep is interrupted.

    table = run_chunked(solve_chunk, items, Path("out/oclf"), executor=ex, chunk_size=32, resume=True)

``solve_chunk(list_of_items) -> dict[str, np.ndarray]`` (one row per item).  Each finished chunk
is written as ``chunk_<i>.npz`` at once; with ``resume=True`` existing chunks are loaded instead of
recomputed (a metadata file guards against resuming a different job).
"""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from ... import __version__
from .parallel import Executor, SerialExecutor, chunks


def save_table(path: Path, columns: Mapping[str, np.ndarray], metadata: Mapping, csv_too: bool = True) -> Path:
    """Write ``path``.npz (arrays), ``path``.json (metadata) and ``path``.csv (1-D columns)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: np.asarray(v) for k, v in columns.items()}
    np.savez(path.with_suffix(".npz"), **arrays)
    meta = {"stepmap_version": __version__, **dict(metadata), "columns": list(arrays)}
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2, default=jsonable) + "\n")
    if csv_too:
        flat = {k: v for k, v in arrays.items() if v.ndim == 1}
        if flat:
            n = len(next(iter(flat.values())))
            with path.with_suffix(".csv").open("w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(flat)
                for i in range(n):
                    w.writerow([_cell(flat[k][i]) for k in flat])
    return path.with_suffix(".npz")


def load_table(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    path = Path(path)
    with np.load(path.with_suffix(".npz"), allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    meta = json.loads(path.with_suffix(".json").read_text()) if path.with_suffix(".json").exists() else {}
    return arrays, meta


def _cell(v):
    if isinstance(v, (np.floating, float)):
        return repr(float(v))
    if isinstance(v, (np.integer, int)):
        return int(v)
    return str(v)


def jsonable(o):
    """``json.dumps`` default for NumPy arrays and scalars (anything else as its string)."""
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    return str(o)


def job_key(spec: Mapping) -> str:
    """A hash identifying a job (model, settings, inputs) for safe resumption."""
    return hashlib.sha256(json.dumps(spec, sort_keys=True, default=jsonable).encode()).hexdigest()[:16]


def run_chunked(fn: Callable[[Sequence], Mapping[str, np.ndarray]], items: Sequence, directory: Path,
                spec: Mapping, executor: Executor | None = None, chunk_size: int = 64, resume: bool = False,
                desc: str = "") -> dict[str, np.ndarray]:
    """Apply ``fn`` to chunks of ``items`` in parallel, saving each chunk as it finishes.

    ``spec`` describes the job (its hash is stored); resuming a directory written by a different
    job raises.  Without ``resume`` an existing directory's chunks are discarded.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    key = job_key(spec)
    marker = directory / "job.json"
    if marker.exists():
        old = json.loads(marker.read_text())
        if resume and old.get("key") != key:
            raise ValueError(f"--resume: {directory} holds a different job ({old.get('key')} != {key}); "
                             "use another output folder or drop --resume")
    if not resume:
        for f in directory.glob("chunk_*.npz"):
            f.unlink()
    marker.write_text(json.dumps({"key": key, "spec": spec}, indent=2, default=jsonable) + "\n")
    parts = chunks(list(items), chunk_size)
    todo = [i for i in range(len(parts)) if not (directory / f"chunk_{i:05d}.npz").exists()]
    ex = executor or SerialExecutor()
    tasks = [(fn, parts[i], directory / f"chunk_{i:05d}.npz") for i in todo]
    if tasks:
        ex.map(_run_and_save, tasks, desc=desc or f"{len(items)} items")
    out: dict[str, list] = {}
    for i in range(len(parts)):
        with np.load(directory / f"chunk_{i:05d}.npz", allow_pickle=False) as data:
            for k in data.files:
                out.setdefault(k, []).append(data[k])
    return {k: np.concatenate(v) for k, v in out.items()}


def _run_and_save(task) -> str:
    fn, part, path = task
    result = {k: np.asarray(v) for k, v in fn(part).items()}
    tmp = path.with_name(path.stem + ".partial.npz")
    np.savez(tmp, **result)
    tmp.replace(path)
    return str(path)
