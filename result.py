"""One shape for the result of a solve: :class:`Result` (status, message, seconds, ``ok``,
``as_json``) and :func:`to_json`, the one encoder every result's JSON goes through.

A fixed point, a family of cycles, an OCLF solve, a plan, a fit: each ends with one
:class:`~stepmap.status.Status`, a message that says why when it is not ``SOLVED``, and the
wall-clock ``seconds`` it took.  Their dataclasses inherit these three fields (keyword-only, so
that each result keeps its own positional fields) and an ``as_json`` that writes every field
through :func:`to_json`: a status as its name (``"solved"``), a step's failure code as its name
and no failure as ``null``, arrays as lists, nested results as their own JSON.  A result whose
JSON leaves a field out or adds a derived one says so in ``json_omit`` / ``json_extra``.

Example
-------
>>> from dataclasses import dataclass
>>> from stepmap.failures import Failure
>>> @dataclass(frozen=True)
... class Root(Result):
...     x: float
...     failure: Failure = Failure.NONE
>>> r = Root(1.5, status=Status.SOLVED, seconds=0.25)
>>> r.ok, r.as_json()
(True, {'x': 1.5, 'failure': None, 'status': 'solved', 'message': '', 'seconds': 0.25})
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from enum import Enum
from typing import ClassVar

import numpy as np

from .status import Status


def to_json(value):
    """``value`` as plain JSON-ready Python: the one encoder of result JSON.

    A :class:`Result` (or anything with ``as_json``) as its ``as_json()``; a
    :class:`~stepmap.status.Status` (or other string enum) as its value; a failure code (an int
    with a ``name``: :class:`~stepmap.failures.Failure`, a model's own code) as its name, and
    ``Failure.NONE`` (code 0) as ``None``; other dataclasses field by field; arrays and tuples as
    lists; NumPy scalars as Python numbers.  Non-finite floats stay (the writer,
    :func:`stepmap.optim.infra.store.dumps`, makes them ``null``).
    """
    if hasattr(value, "as_json") and not isinstance(value, type):
        return value.as_json()
    if isinstance(value, Enum) and isinstance(value, str):
        return value.value
    if isinstance(value, int) and not isinstance(value, bool) and hasattr(value, "name"):
        return value.name if int(value) != 0 else None
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_json(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, dict):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_json(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    return value


@dataclass(frozen=True)
class Result:
    """The fields every solve's result has (keyword-only, after the result's own).

    Attributes
    ----------
    status : Status
        How the solve ended; only :attr:`~stepmap.status.Status.SOLVED` is a trusted answer.
    message : str
        Why, when the status is not ``SOLVED`` (the solver's words or ours); empty on success.
    seconds : float
        Wall-clock time of the solve (NaN when not measured).
    """

    status: Status = field(kw_only=True)
    message: str = field(default="", kw_only=True)
    seconds: float = field(default=math.nan, kw_only=True)

    #: fields left out of :meth:`as_json` (e.g. a large Jacobian)
    json_omit: ClassVar[tuple[str, ...]] = ()
    #: properties added to :meth:`as_json` after the fields
    json_extra: ClassVar[tuple[str, ...]] = ()

    @property
    def ok(self) -> bool:
        """True only for :attr:`~stepmap.status.Status.SOLVED`."""
        return Status(self.status).ok

    def as_json(self) -> dict:
        """Every field except :attr:`json_omit`, then :attr:`json_extra`, through :func:`to_json`."""
        own_first = sorted(dataclasses.fields(self), key=lambda f: f.kw_only)
        names = [f.name for f in own_first if f.name not in self.json_omit] + list(self.json_extra)
        return {n: to_json(getattr(self, n)) for n in names}


__all__ = ["Result", "to_json"]
