"""Tables and datasets on disk: ``.npz`` arrays + JSON metadata (+ CSV for people), and a chunked,
resumable job runner so that nothing computed is lost when a long sweep is interrupted.

    table = run_chunked(solve_chunk, items, Path("out/oclf"), executor=ex, chunk_size=32, resume=True)

``solve_chunk(list_of_items) -> dict[str, np.ndarray]`` (one row per item).  Each finished chunk
is written as ``chunk_<i>.npz`` at once, recording its job, its index and the chunk size; with
``resume=True`` existing chunks are loaded instead of recomputed (a metadata file guards against
resuming a different job).  A run owns its folder (a lock file inside it): a second run on the
same folder is refused, naming the first one's PID, before it touches anything.

Nothing is lost and nothing is silent: every file is written atomically (:func:`atomic_file`: a
temporary file in the same folder, flushed to disk, then renamed over the target), so a kill
leaves either the old file or the new one; every ``.npz`` carries a SHA-256 of its arrays (and of
its table's metadata), checked on load.  A damaged checkpoint is named in a warning and
recomputed; a damaged table raises :class:`~stepmap.errors.DamagedFileError` naming the file.
JSON is strict (NaN and infinities are written as ``null``).
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import logging
import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from ...version import __version__
from ...errors import DamagedFileError, InputError
from ...files import atomic_file, folder_lock, write_text
from .parallel import Executor, SerialExecutor, chunks

log = logging.getLogger(__name__)

#: the array inside every ``.npz`` written here that holds the checksum of the others
CHECKSUM = "_sha256"
#: the array inside a chunk naming the job it belongs to (its :func:`job_key`)
JOB = "_job"
#: the arrays inside a chunk holding its index in the job and the job's chunk size
INDEX, CHUNK_SIZE = "_index", "_chunk_size"
#: the array inside a table's ``.npz`` holding the SHA-256 of its ``.json`` metadata
META_CHECKSUM = "_sha256_json"


# -- atomic writes and strict JSON ------------------------------------------------------------
# (atomic_file and write_text live in stepmap.files, below every layer; re-exported here)


def finite_json(o):
    """``o`` with NaN and infinities replaced by ``None`` (JSON ``null``), NumPy arrays and scalars
    as lists and numbers: what strict JSON (RFC 8259) can hold."""
    if isinstance(o, Mapping):
        return {k: finite_json(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [finite_json(v) for v in o]
    if isinstance(o, np.ndarray):
        return finite_json(o.tolist())
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def dumps(obj, **kw) -> str:
    """Strict JSON text of ``obj`` (:func:`finite_json`; anything else unknown as its string)."""
    return json.dumps(finite_json(obj), allow_nan=False, default=jsonable, **kw)


def jsonable(o):
    """``json.dumps`` default for NumPy arrays and scalars (anything else as its string)."""
    if isinstance(o, np.ndarray):
        return finite_json(o)
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return finite_json(o)
    return str(o)


def write_json(path, obj) -> Path:
    """Strict JSON (:func:`dumps`, indented), written atomically."""
    return write_text(path, dumps(obj, indent=2) + "\n")


SEAL = "sha256"


def write_sealed_json(path, record: Mapping) -> Path:
    """:func:`write_json` of the mapping ``record`` plus the SHA-256 of its content under
    ``"sha256"``; :func:`read_sealed_json` verifies it."""
    plain = json.loads(dumps(record))           # as it reads back: tuples as lists, NaN as null
    if SEAL in plain:
        raise ValueError(f"write_sealed_json: {SEAL!r} is reserved for the seal")
    return write_json(path, {**plain, SEAL: _text_hash(dumps(plain, sort_keys=True))})


def read_sealed_json(path) -> dict:
    """The mapping :func:`write_sealed_json` wrote (without its seal), verified.

    Raises
    ------
    DamagedFileError
        The file is not JSON, has no seal, or its content does not match it.
    """
    path = Path(path)
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise DamagedFileError(path, f"not valid JSON ({str(exc)[:120]})") from None
    if not isinstance(record, dict) or SEAL not in record:
        raise DamagedFileError(path, f"no {SEAL!r} checksum (not written by this stepmap, or damaged)")
    stored = record.pop(SEAL)
    if stored != _text_hash(dumps(record, sort_keys=True)):
        raise DamagedFileError(path, "checksum mismatch (the file was changed or damaged)")
    return record


# -- checksummed arrays ---------------------------------------------------------------------
def _digest(arrays: Mapping[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for k in sorted(arrays):
        a = np.ascontiguousarray(arrays[k])
        h.update(f"{k}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_arrays(path, arrays: Mapping[str, np.ndarray]) -> Path:
    """``np.savez`` of ``arrays`` plus their checksum, atomically."""
    arrays = {k: np.asarray(v) for k, v in arrays.items()}
    with atomic_file(path) as fh:
        np.savez(fh, **arrays, **{CHECKSUM: np.array(_digest(arrays))})
    return Path(path)


def load_arrays(path, required: bool = True) -> dict[str, np.ndarray]:
    """The arrays of a ``.npz`` written by :func:`save_arrays`, checksum verified.

    Raises
    ------
    DamagedFileError
        The file is empty, truncated, not a ``.npz``, or its arrays do not match the stored
        checksum (or it has none and ``required``).
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
        if not raw:
            raise DamagedFileError(path, "empty file")
        with np.load(io.BytesIO(raw), allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except DamagedFileError:
        raise
    except (zipfile.BadZipFile, ValueError, EOFError, KeyError, OSError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise
        raise DamagedFileError(path, f"not a readable .npz ({type(exc).__name__}: {exc})") from None
    stored = arrays.pop(CHECKSUM, None)
    if stored is None:
        if required:
            raise DamagedFileError(path, "no checksum (not written by stepmap, or damaged)")
        return arrays
    if str(stored) != _digest(arrays):
        raise DamagedFileError(path, "checksum mismatch (the file was changed or damaged)")
    return arrays


# -- tables ---------------------------------------------------------------------------------
def save_table(path: Path, columns: Mapping[str, np.ndarray], metadata: Mapping, csv_too: bool = True) -> Path:
    """Write a table: ``path``.json (metadata), ``path``.npz (arrays, with the SHA-256 of the
    metadata text) and ``path``.csv (the 1-D columns), each atomically.

    Parameters
    ----------
    path : path-like
        The table's name; any suffix is replaced by ``.json``, ``.npz`` and ``.csv``.  Missing
        folders are made.
    columns : mapping of str to array_like
        The arrays by name (one row per item; columns of any shape go to the ``.npz``).
    metadata : mapping
        What the table is (model, settings, ...): written as strict JSON with the stepmap
        version and the column names added.
    csv_too : bool
        Also write the 1-D columns as CSV, for people and spreadsheets.

    Returns
    -------
    Path
        The ``.npz`` written.

    See Also
    --------
    load_table : reads it back, checking its checksum.

    Examples
    --------
    >>> import numpy as np
    >>> import stepmap.optim as so
    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = so.save_table(pathlib.Path(d) / "steps", {"x": np.arange(3.0)}, {"what": "example"})
    ...     columns, meta = so.load_table(path)
    >>> columns["x"], meta["what"]
    (array([0., 1., 2.]), 'example')
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {k: np.asarray(v) for k, v in columns.items()}
    meta = {"stepmap_version": __version__, **dict(metadata), "columns": list(arrays)}
    meta_text = dumps(meta, indent=2) + "\n"
    write_text(path.with_suffix(".json"), meta_text)
    save_arrays(path.with_suffix(".npz"), {**arrays, META_CHECKSUM: np.array(_text_hash(meta_text))})
    if csv_too:
        flat = {k: v for k, v in arrays.items() if v.ndim == 1}
        if flat:
            n = len(next(iter(flat.values())))
            with atomic_file(path.with_suffix(".csv"), "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(flat)
                for i in range(n):
                    w.writerow([_cell(flat[k][i]) for k in flat])
    return path.with_suffix(".npz")


def load_table(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """The arrays and metadata written by :func:`save_table` (checksum verified; a table from
    before checksums loads unverified).

    Parameters
    ----------
    path : path-like
        The table's name, with or without a suffix (``.npz`` and ``.json`` are read).

    Returns
    -------
    columns : dict of str to ndarray
        The arrays by name.
    metadata : dict
        The metadata (empty when the ``.json`` is absent).

    Raises
    ------
    DamagedFileError
        Naming the ``.npz`` or ``.json`` that is damaged or does not match the other.

    See Also
    --------
    save_table : writes it.

    Examples
    --------
    >>> import numpy as np
    >>> import stepmap.optim as so
    >>> import tempfile, pathlib
    >>> with tempfile.TemporaryDirectory() as d:
    ...     columns, meta = so.load_table(so.save_table(pathlib.Path(d) / "t", {"y": np.ones(2)}, {}))
    >>> columns["y"]
    array([1., 1.])
    """
    path = Path(path)
    npz, js = path.with_suffix(".npz"), path.with_suffix(".json")
    try:
        meta_text = js.read_text(encoding="utf-8") if js.exists() else ""
    except UnicodeDecodeError:
        raise DamagedFileError(js, "not UTF-8 text") from None
    arrays = load_arrays(npz, required=False)
    recorded = arrays.pop(META_CHECKSUM, None)
    if recorded is not None and str(recorded) != _text_hash(meta_text):
        raise DamagedFileError(js, f"missing or changed: does not match the checksum recorded in {npz.name}")
    try:
        meta = json.loads(meta_text) if meta_text else {}
    except json.JSONDecodeError as exc:
        raise DamagedFileError(js, f"not valid JSON ({exc})") from None
    return arrays, meta


def _text_hash(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def _cell(v):
    if isinstance(v, (np.floating, float)):
        return repr(float(v))
    if isinstance(v, (np.integer, int)):
        return int(v)
    return str(v)


# -- resumable chunked jobs -------------------------------------------------------------------
def job_key(spec: Mapping) -> str:
    """A hash identifying a job (model, settings, inputs) for safe resumption."""
    return hashlib.sha256(dumps(spec, sort_keys=True).encode()).hexdigest()[:16]


def run_chunked(fn: Callable[[Sequence], Mapping[str, np.ndarray]], items: Sequence, directory: Path,
                spec: Mapping, executor: Executor | None = None, chunk_size: int = 64, resume: bool = False,
                desc: str = "") -> dict[str, np.ndarray]:
    """Apply ``fn`` to chunks of ``items`` in parallel, saving each chunk as it finishes.

    What comes back from a worker is checked: one verified chunk file per task, the same
    columns in every chunk.

    Parameters
    ----------
    fn : callable
        ``fn(list_of_items) -> dict[str, array]``, one row per item; a module-level function
        (it is pickled to the workers).
    items : sequence
        The work, split into consecutive chunks.
    directory : path-like
        Folder of the checkpoints (``job.json``, ``chunk_<i>.npz``), owned by this run while it
        lasts (:func:`stepmap.files.folder_lock`).  Made absolute before any task leaves this
        process (Dask workers have their own working directory; on several machines it must be
        on a shared file system).
    spec : mapping
        Describes the job (model, settings, inputs); its hash (:func:`job_key`) is stored in
        ``job.json`` and in every chunk, so that a resume never mixes two jobs.
    executor : Executor, optional
        Runs the chunks (default: in this process).
    chunk_size : int
        Items per chunk (and per checkpoint file), >= 1.
    resume : bool
        Load the chunks already in ``directory`` instead of recomputing them; a damaged or
        empty ``job.json`` or chunk, or a chunk recording another index or chunk size, is named
        in a warning and rewritten or recomputed.  Without it an existing folder's chunks are
        discarded.
    desc : str
        Label of the progress bar (default: the number of items).

    Returns
    -------
    dict of str to ndarray
        The chunks' columns concatenated, in the order of ``items``.

    Raises
    ------
    FolderInUseError
        Another run (its PID named) holds ``directory``; nothing of it is touched.
    ValueError
        With ``resume``, when ``directory`` holds a different job (both keys named);
        ``chunk_size`` < 1.
    RuntimeError
        A worker returned something other than its chunk, wrote a damaged chunk, or chunks
        disagree on their columns.

    See Also
    --------
    save_table, load_table : the chunks' file format.
    executor : where the chunks run.

    Examples
    --------
    >>> import numpy as np
    >>> import stepmap.optim as so
    >>> import tempfile
    >>> squares = lambda xs: {"square": np.square(xs)}
    >>> with tempfile.TemporaryDirectory() as d:
    ...     cols = so.run_chunked(squares, [1.0, 2.0, 3.0], d, {"what": "squares"}, chunk_size=2)
    >>> cols["square"]
    array([1., 4., 9.])
    """
    directory = Path(directory).absolute()
    key = job_key(spec)
    marker = directory / "job.json"
    parts = chunks(list(items), chunk_size)
    with folder_lock(directory):          # one run per folder: its start-up deletes what it does not resume
        if resume:
            old = _read_job(marker)
            if old is not None and old != key:
                raise InputError(f"--resume: {directory} holds a different job ({old} != {key}); "
                                 "use another output folder or drop --resume")
        for f in directory.glob(".*.tmp"):      # the temporary files of writes a kill interrupted
            f.unlink(missing_ok=True)
        if not resume:
            for f in directory.glob("chunk_*.npz"):
                f.unlink()
        write_sealed_json(marker, {"key": key, "spec": spec})
        paths = [directory / f"chunk_{i:05d}.npz" for i in range(len(parts))]
        tasks = [ChunkTask(fn, parts[i], str(paths[i]), key, i, chunk_size) for i in range(len(parts))]
        loaded = {t.index: _resumed_chunk(t) for t in tasks if paths[t.index].exists()}
        todo = [t for t in tasks if loaded.get(t.index) is None]
        ex = executor or SerialExecutor()
        if todo:
            done = ex.map(_run_and_save, todo, desc=desc or f"{len(items)} items")
            for t, returned in zip(todo, done):
                if returned != t.path:
                    raise RuntimeError(f"worker returned {returned!r} for chunk {t.path}")
                try:
                    loaded[t.index] = _chunk(t)
                except DamagedFileError as exc:
                    raise RuntimeError(f"a worker wrote a damaged chunk: {exc}") from None
    out: dict[str, list] = {}
    columns = set(loaded[0]) if parts else set()
    for i in range(len(parts)):
        if set(loaded[i]) != columns:
            raise RuntimeError(f"{paths[i]}: columns {sorted(loaded[i])} differ from the first chunk's {sorted(columns)}")
        for k, v in loaded[i].items():
            out.setdefault(k, []).append(v)
    return {k: np.concatenate(v) for k, v in out.items()}


@dataclass(frozen=True)
class ChunkTask:
    """One chunk of a :func:`run_chunked` job, as sent to a worker: the function, its items, the
    file it writes and what that file must record (the job's key, the chunk's index and the
    job's chunk size), so that a chunk of another job, another index or another chunking is
    never taken for this one."""

    fn: Callable
    items: Sequence
    path: str
    key: str
    index: int
    chunk_size: int


def _read_job(marker: Path) -> str | None:
    """The key in ``job.json``, or None (with a warning naming it) when it is missing or damaged."""
    if not marker.exists():
        return None
    try:
        key = read_sealed_json(marker).get("key")
    except DamagedFileError:
        key = None
    if isinstance(key, str):
        return key
    log.warning("%s is damaged or empty; rewriting it (the chunks are checked one by one)", marker)
    return None


def _chunk(task: ChunkTask) -> dict[str, np.ndarray]:
    """A finished chunk's columns, verified: its checksum, its job (InputError: another job's
    folder), its index, its chunk size and its rows (DamagedFileError: a foreign chunk)."""
    path = Path(task.path)
    arrays = load_arrays(path)
    job = str(arrays.pop(JOB, ""))
    if job != task.key:
        raise InputError(f"--resume: {path} belongs to a different job ({job} != {task.key}); "
                         "use another output folder or drop --resume")
    recorded = (_integer(arrays.pop(INDEX, None)), _integer(arrays.pop(CHUNK_SIZE, None)))
    if recorded != (task.index, task.chunk_size):
        raise DamagedFileError(path, f"it records chunk {recorded[0]} of size {recorded[1]}, this is chunk "
                                     f"{task.index} of size {task.chunk_size} (moved, or another chunking)")
    rows = {k: len(v) for k, v in arrays.items() if v.ndim}
    n = len(task.items)       # each item gives a column the same number of rows (one, or e.g. a rollout's steps)
    if any((r % n) if n else r for r in rows.values()) or len(rows) != len(arrays):
        raise DamagedFileError(path, f"its columns have {sorted(set(rows.values()))} rows, not a multiple of the "
                                     f"chunk's {n} items")
    return arrays


def _integer(a) -> int | None:
    return int(a) if a is not None and a.shape == () and a.dtype.kind in "iu" else None


def _resumed_chunk(task: ChunkTask) -> dict[str, np.ndarray] | None:
    """A finished chunk, or None (warned, removed) when it is damaged or foreign: it is then
    recomputed."""
    try:
        return _chunk(task)
    except DamagedFileError as exc:
        log.warning("damaged checkpoint %s (%s): recomputing it", task.path, exc.reason)
        Path(task.path).unlink()
        return None


def _run_and_save(task: ChunkTask) -> str:
    result = {k: np.asarray(v) for k, v in task.fn(task.items).items()}
    save_arrays(task.path, {**result, JOB: np.array(task.key), INDEX: np.array(task.index),
                            CHUNK_SIZE: np.array(task.chunk_size)})
    return task.path


__all__ = ["atomic_file", "write_text", "write_json", "write_sealed_json", "read_sealed_json", "dumps", "finite_json", "jsonable", "save_arrays",
           "load_arrays", "save_table", "load_table", "job_key", "run_chunked"]
