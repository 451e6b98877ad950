"""One registry of the objects built once per model and process: step maps, NLPs and solvers,
transcriptions, tracers, samplers, compiled kernels.

Building one of them takes a CasADi graph, often a C compilation, so it is kept for the rest of
the process and found again by its key: the model's generated ``module`` and ``formulation_hash``
(a model rebuilt under the same module name is another model), the *kind* of object (a short
name, e.g. ``"step_map"``) and whatever else tells two objects of that kind apart (a schedule and
a mesh, a cost).  :func:`clear` drops them all, or one model's (tests, notebooks that edit a model,
long runs that are done with one).  Kinds that can grow without bound within one model (a
transcription per mesh) keep at most ``keep`` objects, dropping the least recently used.

    F = registry.get("step_map", model, (), lambda: StepMap(model))

This module knows no model: anything with ``module`` and ``formulation_hash`` attributes is one.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass
from typing import Callable, Hashable, TypeVar

T = TypeVar("T")


@dataclass(frozen=True)
class ModelKey:
    """What identifies a model in the registry: its generated module and formulation hash."""

    module: str
    formulation_hash: str

    @classmethod
    def of(cls, model) -> "ModelKey":
        """The key of ``model`` (a :class:`ModelKey`, or anything with ``module`` and
        ``formulation_hash``, e.g. a ``GeneratedModel``)."""
        if isinstance(model, ModelKey):
            return model
        return cls(str(model.module), str(model.formulation_hash))


#: kind -> OrderedDict of (model key, key) -> object, least recently used first
_ENTRIES: dict[str, OrderedDict] = {}
_LOCK = threading.Lock()
#: one lock per entry being built, so that two threads asking for one object build it once
_BUILDING: dict[tuple, threading.Lock] = {}


def get(kind: str, model, key: Hashable, build: Callable[[], T], keep: int | None = None) -> T:
    """The object of ``kind`` for ``model`` and ``key``, built by ``build()`` the first time.

    Parameters
    ----------
    kind : str
        What is built (one name per kind of object, e.g. ``"step_map"``, ``"oclf_nlp"``).
    model : GeneratedModel or ModelKey
        The model it is built for (its ``module`` and ``formulation_hash``).
    key : hashable
        What else the object depends on (``()`` when nothing).
    build : callable
        Builds the object (called at most once per key while it stays registered).
    keep : int, optional
        Keep at most this many objects of ``kind`` (across models), dropping the least recently
        used; None: keep all.

    Returns
    -------
    object
        The registered object.
    """
    entry = (ModelKey.of(model), key)
    with _LOCK:
        objects = _ENTRIES.setdefault(kind, OrderedDict())
        if entry in objects:
            objects.move_to_end(entry)
            return objects[entry]
        lock = _BUILDING.setdefault((kind, entry), threading.Lock())
    with lock:
        with _LOCK:
            if entry in objects:
                return objects[entry]
        try:
            obj = build()
        except BaseException:
            with _LOCK:
                _BUILDING.pop((kind, entry), None)
            raise
        with _LOCK:
            objects[entry] = obj
            _BUILDING.pop((kind, entry), None)
            while keep is not None and len(objects) > keep:
                objects.popitem(last=False)
    return obj


def find(kind: str, model, key: Hashable):
    """The object of ``kind`` for ``model`` and ``key`` if it is registered, else None (nothing is
    built: e.g. to wait for a compilation only when the object already exists).

    Parameters
    ----------
    kind : str
    model : GeneratedModel or ModelKey
    key : hashable

    Returns
    -------
    object or None
    """
    with _LOCK:
        return _ENTRIES.get(kind, {}).get((ModelKey.of(model), key))


def clear(model=None) -> int:
    """Drop every registered object, or only ``model``'s; returns how many were dropped.

    Parameters
    ----------
    model : GeneratedModel or ModelKey, optional
        The model whose objects go (None: every model's).

    Returns
    -------
    int
    """
    wanted = None if model is None else ModelKey.of(model)
    dropped = 0
    with _LOCK:
        for objects in _ENTRIES.values():
            gone = [e for e in objects if wanted is None or e[0] == wanted]
            for e in gone:
                del objects[e]
            dropped += len(gone)
    return dropped


def count(kind: str | None = None, model=None) -> int:
    """How many objects are registered (of ``kind``, for ``model``; None: any).

    Parameters
    ----------
    kind : str, optional
    model : GeneratedModel or ModelKey, optional

    Returns
    -------
    int
    """
    wanted = None if model is None else ModelKey.of(model)
    with _LOCK:
        return sum(1 for k, objects in _ENTRIES.items() if kind is None or k == kind
                   for e in objects if wanted is None or e[0] == wanted)


__all__ = ["ModelKey", "get", "find", "clear", "count"]
