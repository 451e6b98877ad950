"""One executor interface for parallel sweeps: local processes by default, a Dask cluster on request.

    with executor(workers=2) as ex:                 # local processes (workers=1: in-process)
        results = ex.map(solve_one, items, desc="OCLF")
    with executor(scheduler="tcp://host:8786") as ex:   # a dask.distributed cluster
        ...

``map`` keeps the order of ``items`` and shows a progress bar (tqdm, on stderr; set
``STEPMAP_PROGRESS=0`` to silence it).  ``fn`` must be a module-level function (it is pickled).
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Sequence


def progress_enabled() -> bool:
    return os.environ.get("STEPMAP_PROGRESS", "1") != "0"


def progress_bar(total: int, desc: str):
    """A tqdm bar on stderr when it is a terminal (a log file gets no carriage-return clutter)."""
    from tqdm import tqdm

    show = progress_enabled() and sys.stderr.isatty()
    return tqdm(total=total, desc=desc, file=sys.stderr, disable=not show, leave=False, dynamic_ncols=True)


class Executor:
    """Common interface: ``map(fn, items, desc)`` -> list of results in order."""

    name = "executor"

    def map(self, fn: Callable, items: Sequence, desc: str = "") -> list:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class SerialExecutor(Executor):
    name = "serial"

    def map(self, fn, items, desc=""):
        out = []
        with progress_bar(len(items), desc) as bar:
            for it in items:
                out.append(fn(it))
                bar.update(1)
        return out


class LocalExecutor(Executor):
    """A pool of local worker processes (spawned: safe beside threads and CasADi)."""

    name = "local"

    def __init__(self, workers: int):
        self.workers = workers
        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
                                         initializer=_quiet_worker)

    def map(self, fn, items, desc=""):
        futures = {self._pool.submit(fn, it): i for i, it in enumerate(items)}
        out = [None] * len(items)
        with progress_bar(len(items), desc) as bar:
            for fut in as_completed(futures):
                out[futures[fut]] = fut.result()
                bar.update(1)
        return out

    def close(self):
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor(Executor):
    """Tasks on a dask.distributed cluster given by its scheduler address (or a Client)."""

    name = "dask"

    def __init__(self, scheduler):
        from dask.distributed import Client

        self._own = not isinstance(scheduler, Client)
        self.client = Client(scheduler) if self._own else scheduler

    def map(self, fn, items, desc=""):
        from dask.distributed import as_completed as dask_completed

        futures = self.client.map(fn, list(items), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        out = [None] * len(items)
        with progress_bar(len(items), desc) as bar:
            for fut in dask_completed(futures):
                out[index[fut.key]] = fut.result()
                bar.update(1)
        return out

    def close(self):
        if self._own:
            self.client.close()


def _quiet_worker():
    os.environ.setdefault("STEPMAP_THREADS", "1")   # one core per worker: no oversubscription


def default_workers() -> int:
    return max(1, int(os.environ.get("STEPMAP_WORKERS", os.cpu_count() or 1)))


def executor(workers: int | None = None, scheduler=None) -> Executor:
    """Dask when ``scheduler`` (an address or Client) is given, else local processes
    (``workers`` = 1 runs in this process)."""
    if scheduler is not None:
        return DaskExecutor(scheduler)
    n = default_workers() if workers is None else int(workers)
    if n < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    return SerialExecutor() if n == 1 else LocalExecutor(n)


def chunks(items: Sequence, size: int) -> list[Sequence]:
    """Consecutive slices of at most ``size`` items."""
    if size < 1:
        raise ValueError(f"chunk size must be >= 1, got {size}")
    return [items[i:i + size] for i in range(0, len(items), size)]


__all__ = ["Executor", "SerialExecutor", "LocalExecutor", "DaskExecutor", "executor", "chunks", "progress_bar"]
