"""The clock that plan times are measured with: wall time (default) or the process's CPU time.

A plan's ``seconds`` and ``preparation`` (:class:`~stepmap.optim.planning.planner.Plan`) and the
real-time budget they are compared with (a step's duration,
:func:`~stepmap.optim.planning.run.preparation_budget`) are read from :func:`now`.  Wall time is
what a robot's planner has; on a machine whose cores other processes share it also counts the
time the planner waited for a core.  The process's CPU time (all its threads) is the time the
plan takes on one core of its own: the figure to compare with a real-time budget there, and an
upper bound of the wall time on an idle core (the step's derivatives run in parallel threads).

Examples
--------
>>> with measured_by("cpu"):
...     t0 = now()
>>> measured_by("wall").__class__.__name__
'_GeneratorContextManager'
"""

from __future__ import annotations

import contextlib
import time

from ...errors import InputError

#: the clocks plan times can be measured with
CLOCKS = {"wall": time.perf_counter, "cpu": time.process_time}
_clock = ["wall"]


def now() -> float:
    """Seconds on the clock in use (:func:`measured_by`; wall time unless told otherwise)."""
    return CLOCKS[_clock[-1]]()


def current() -> str:
    """The name of the clock in use, a key of :data:`CLOCKS`."""
    return _clock[-1]


@contextlib.contextmanager
def measured_by(kind: str):
    """Measure plan times with clock ``kind`` ("wall" or "cpu") inside the ``with`` block."""
    if kind not in CLOCKS:
        raise InputError(f"clock must be one of {sorted(CLOCKS)}, got {kind!r}")
    _clock.append(kind)
    try:
        yield kind
    finally:
        _clock.pop()


__all__ = ["CLOCKS", "now", "current", "measured_by"]
