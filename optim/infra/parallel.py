"""One executor interface for parallel sweeps: local processes by default, a Dask cluster on request.

    with executor(workers=2) as ex:                 # local processes (workers=1: in-process)
        results = ex.map(solve_one, items, desc="OCLF")
    with executor(scheduler="tcp://host:8786") as ex:   # a dask.distributed cluster
        ...

``map`` keeps the order of ``items`` and shows a progress bar (tqdm, on stderr; set
``STEPMAP_PROGRESS=0`` to silence it).  ``fn`` must be a module-level function (it is pickled).

A Dask scheduler that cannot be reached within ``connect_timeout``, or that has no workers for
``timeout`` seconds (``$STEPMAP_DASK_TIMEOUT``, default 60) at the start or while tasks wait, raises
:class:`~stepmap.errors.InputError` (the command exits 2 with the reason) instead of waiting for
ever.  Workers resolve relative paths against their own working directory, so callers pass
absolute paths (``run_chunked`` does), on a file system every worker shares.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import contextmanager
from typing import Callable, Sequence

from ...errors import InputError

#: seconds a Dask scheduler may be unreachable or without workers before a command gives up
DASK_TIMEOUT = 60.0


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
    """Tasks on a dask.distributed cluster given by its scheduler address (or a Client).

    Parameters
    ----------
    scheduler : str or distributed.Client
        ``tcp://host:port`` of a running scheduler, or a connected client.
    timeout : float, optional
        Seconds to wait for the scheduler to have a worker (at the start and whenever every
        worker has gone while tasks wait); default ``$STEPMAP_DASK_TIMEOUT`` or 60.  Past it
        :class:`~stepmap.errors.InputError` is raised.
    connect_timeout : float, optional
        Seconds to wait for the scheduler at ``scheduler`` (an address) to answer; default
        ``timeout``.  Past it :class:`~stepmap.errors.InputError` is raised.

    Notes
    -----
    An address is checked (it answers as a Dask scheduler that has a worker) by an asynchronous
    client on an event loop of its own, run to its end in a thread this call waits for; only
    then is the client of the sweep opened (its Dask event-loop thread started).  A wrong address
    or a cluster without workers thus leaves no Dask thread behind.
    """

    name = "dask"

    def __init__(self, scheduler, timeout: float | None = None, connect_timeout: float | None = None):
        from dask.distributed import Client

        self.timeout = dask_timeout() if timeout is None else _positive("timeout", timeout)
        self.connect_timeout = self.timeout if connect_timeout is None else _positive("connect_timeout",
                                                                                      connect_timeout)
        self._own = not isinstance(scheduler, Client)
        if self._own:
            self.address = str(scheduler)
            _in_own_thread(self._check_address)
            with self._connection_errors():
                self.client = Client(scheduler, timeout=self.connect_timeout)
        else:
            self.client = scheduler
            self.address = getattr(self.client.scheduler, "address", scheduler)
        self._wait_for_workers()

    @contextmanager
    def _connection_errors(self):
        """Connection failures as :class:`~stepmap.errors.InputError` naming the address."""
        try:
            yield
        except (OSError, TimeoutError) as exc:
            raise InputError(f"--scheduler {self.address}: no Dask scheduler answered within "
                             f"{self.connect_timeout:g} s ({type(exc).__name__}: {str(exc)[:200]})") from None
        except (MemoryError, ValueError, TypeError) as exc:   # another server's reply read as a Dask frame
            raise InputError(f"--scheduler {self.address}: what answers there is not a Dask scheduler "
                             f"({type(exc).__name__}: {str(exc)[:200]})") from None

    def _check_address(self) -> None:
        """The address answers as a Dask scheduler with a worker, within the timeouts (asynchronous
        client on this thread's own event loop)."""
        import asyncio

        from dask.distributed import Client

        async def check():
            client = Client(self.address, asynchronous=True, timeout=self.connect_timeout)
            try:
                with self._connection_errors():
                    await client
                try:
                    await client.wait_for_workers(1, timeout=self.timeout)
                except (TimeoutError, OSError) as exc:
                    raise self._no_worker() from exc
            finally:
                await client.close()

        asyncio.run(check())

    def _no_worker(self) -> InputError:
        return InputError(f"--scheduler {self.address}: no worker joined within {self.timeout:g} s "
                          f"(start one with `dask worker {self.address}`)")

    def _wait_for_workers(self) -> None:
        try:
            self.client.wait_for_workers(1, timeout=self.timeout)
        except (TimeoutError, OSError) as exc:
            self.close()
            raise self._no_worker() from exc

    def map(self, fn, items, desc=""):
        from dask.distributed import wait

        futures = self.client.map(fn, list(items), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        out = [None] * len(items)
        pending = set(futures)
        self._no_workers_since = None
        poll = min(1.0, self.timeout)
        with progress_bar(len(items), desc) as bar:
            while pending:
                try:
                    done, pending = wait(pending, timeout=poll, return_when="FIRST_COMPLETED")
                except TimeoutError:
                    done = set()
                for fut in done:
                    out[index[fut.key]] = self._result(fut, pending, len(items))
                    bar.update(1)
                if not done:
                    self._check_workers(pending, len(items))
        return out

    def _result(self, fut, pending, n: int):
        """A finished task's result; it lives on a worker, so fetching it waits (for a recompute)
        while workers remain, and gives up like :meth:`_check_workers` when none do."""
        while True:
            try:
                result = fut.result(timeout=min(1.0, self.timeout))
                self._no_workers_since = None
                return result
            except TimeoutError:
                self._check_workers(pending | {fut}, n)

    def _check_workers(self, pending, n: int) -> None:
        if self.client.nthreads():                   # asks the scheduler (scheduler_info() is a cache)
            self._no_workers_since = None
        elif self._no_workers_since is None:
            self._no_workers_since = time.monotonic()
        elif time.monotonic() - self._no_workers_since > self.timeout:
            self.client.cancel(list(pending))
            raise InputError(f"--scheduler {self.address}: every worker left and none came back within "
                             f"{self.timeout:g} s; {len(pending)} of {n} tasks unfinished "
                             "(finished chunks are kept: rerun with --resume)")

    def close(self):
        if self._own:
            self.client.close()


def _in_own_thread(fn: Callable[[], None]) -> None:
    """Call ``fn`` in a new thread and wait for it to end (for as long as it takes), raising what
    it raised: an event loop of its own there, whatever loop runs in the caller's thread."""
    import threading

    raised: list[BaseException] = []

    def call():
        try:
            fn()
        except BaseException as exc:          # handed to the caller
            raised.append(exc)

    thread = threading.Thread(target=call, name="stepmap scheduler check", daemon=True)
    thread.start()
    thread.join()
    if raised:
        raise raised[0]


def _quiet_worker():
    os.environ.setdefault("STEPMAP_THREADS", "1")   # one core per worker: no oversubscription


def dask_timeout() -> float:
    """``$STEPMAP_DASK_TIMEOUT`` seconds (default :data:`DASK_TIMEOUT`)."""
    return _positive("STEPMAP_DASK_TIMEOUT", os.environ.get("STEPMAP_DASK_TIMEOUT", DASK_TIMEOUT))


def _positive(what: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a number of seconds, got {value!r}") from None
    if not (v > 0 and v < float("inf")):
        raise InputError(f"{what} must be a positive finite number of seconds, got {value!r}")
    return v


def default_workers() -> int:
    return max(1, int(os.environ.get("STEPMAP_WORKERS", os.cpu_count() or 1)))


def executor(workers: int | None = None, scheduler=None, timeout: float | None = None,
             connect_timeout: float | None = None) -> Executor:
    """The executor of a parallel sweep: a Dask cluster when ``scheduler`` is given, else local
    processes.

    Use it as a context manager (``with executor(2) as ex: ex.map(fn, items, desc)``): closing
    it shuts the pool down (or the Dask client this call opened).

    Parameters
    ----------
    workers : int, optional
        Local worker processes, >= 1 (1 runs in this process, with no pool); default
        ``$STEPMAP_WORKERS`` or the number of CPUs.  Ignored when ``scheduler`` is given.
    scheduler : str or distributed.Client, optional
        ``tcp://host:port`` of a running Dask scheduler, or a connected client.
    timeout : float, optional
        Seconds a Dask scheduler may be without workers (see :class:`DaskExecutor`); default
        ``$STEPMAP_DASK_TIMEOUT`` or 60.
    connect_timeout : float, optional
        Seconds a Dask scheduler may take to answer; default ``timeout``.

    Returns
    -------
    Executor
        A :class:`SerialExecutor`, :class:`LocalExecutor` or :class:`DaskExecutor`.

    Raises
    ------
    ValueError
        ``workers`` < 1; a non-positive ``timeout``; a Dask scheduler that does not answer or has
        no worker within ``timeout``.

    See Also
    --------
    run_chunked : runs a resumable job on one.
    tabulate : takes ``workers``/``scheduler`` or an executor.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> with so.executor(1) as ex:
    ...     list(ex.map(abs, [-1, 2, -3], "abs"))
    [1, 2, 3]
    """
    if scheduler is not None:
        return DaskExecutor(scheduler, timeout=timeout, connect_timeout=connect_timeout)
    n = default_workers() if workers is None else int(workers)
    if n < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    return SerialExecutor() if n == 1 else LocalExecutor(n)


def chunks(items: Sequence, size: int) -> list[Sequence]:
    """Consecutive slices of at most ``size`` items."""
    if size < 1:
        raise InputError(f"chunk size must be >= 1, got {size}")
    return [items[i:i + size] for i in range(0, len(items), size)]


__all__ = ["Executor", "SerialExecutor", "LocalExecutor", "DaskExecutor", "executor", "chunks", "progress_bar", "dask_timeout"]
