"""A disk cache of the mechanics' simplifications (issue 27.4: first use without long waits).

:func:`~stepmap.symbolic.mechanics.lagrange_accelerations` and
:func:`~stepmap.symbolic.mechanics.impact_velocities` simplify their linear systems entry by entry
(``trigsimp``): 12 of the 13 CPU seconds of freezing the compass gait with push-off.  The same
system (a model's equations, whatever its outputs, defaults or bounds) was simplified again at
every freeze of every model deriving it, in every process: a command on a user's model file
freezes it each time.  :func:`tidied` keeps each simplified matrix in the compile cache's folder
``derivations/``, keyed by the SHA-256 of SymPy's version, the source of this module and of
``mechanics``, and the ``srepr`` of the matrix simplified.

A matrix is stored as a JSON tree of SymPy nodes (a class name and its arguments in their order)
and read back node by node with ``evaluate=False``: the expressions are the very ones computed,
their arguments in the same order (the same formulation hash, the same printed code).  Reading
builds only the classes of :data:`NODES`, symbols and numbers from literal data (nothing is
evaluated, no code runs), after the file's recorded SHA-256 is checked; a file that fails either
is computed again, and so is everything when the cache cannot be used.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Callable

import sympy as sp

from .. import files
from ..errors import InputError

log = logging.getLogger(__name__)

#: the SymPy classes a stored expression may hold besides symbols, integers, rationals, floats
#: and pi, by name: rebuilt as ``cls(*args, evaluate=False)``
NODES = {cls.__name__: cls for cls in (sp.Add, sp.Mul, sp.Pow, sp.sin, sp.cos, sp.tan, sp.exp, sp.log,
                                       sp.Abs, sp.sign, sp.atan2)}


class Unstorable(ValueError):
    """An expression with a node the store does not write (a Dummy, a function not in NODES)."""


def to_tree(e: sp.Basic):
    """``e`` as literal data: ``[class name, ...]`` (see the module docstring).

    Parameters
    ----------
    e : sympy.Basic
        An expression of :data:`NODES`, symbols and numbers.

    Returns
    -------
    list
        JSON-ready.

    Raises
    ------
    Unstorable
        A node of another kind.

    Examples
    --------
    >>> import sympy as sp
    >>> to_tree(sp.Symbol("x", real=True) + 1)[0]
    'Add'
    """
    if type(e) is sp.Symbol:        # the assumptions as declared (what srepr prints), not all implied ones
        return ["Symbol", e.name, dict(e._assumptions_orig)]
    if isinstance(e, sp.Integer):
        return ["Integer", str(e.p)]
    if isinstance(e, sp.Rational):
        return ["Rational", str(e.p), str(e.q)]
    if isinstance(e, sp.Float):
        sign, man, exp, bc = e._mpf_
        return ["Float", [sign, str(man), exp, bc], e._prec]
    if e is sp.pi:
        return ["pi"]
    name = type(e).__name__
    if NODES.get(name) is not type(e):
        raise Unstorable(f"no stored form for {name}")
    return [name, [to_tree(a) for a in e.args]]


def from_tree(tree) -> sp.Basic:
    """The expression :func:`to_tree` wrote, node by node with ``evaluate=False``.

    Parameters
    ----------
    tree : list
        Literal data.

    Returns
    -------
    sympy.Basic

    Raises
    ------
    Unstorable
        Anything but the nodes :func:`to_tree` writes.

    Examples
    --------
    >>> import sympy as sp
    >>> x = sp.Symbol("x", real=True)
    >>> e = sp.Mul(-2, x + 1, evaluate=False)
    >>> from_tree(to_tree(e)).args == e.args
    True
    """
    if not isinstance(tree, list) or not tree or not isinstance(tree[0], str):
        raise Unstorable(f"not a stored node: {str(tree)[:80]}")
    kind, rest = tree[0], tree[1:]
    try:
        if kind == "Symbol":
            name, assumptions = rest
            if not (isinstance(name, str) and isinstance(assumptions, dict)
                    and all(isinstance(k, str) and isinstance(v, bool) for k, v in assumptions.items())):
                raise Unstorable("a symbol's name and assumptions")
            return sp.Symbol(name, **assumptions)
        if kind == "Integer":
            return sp.Integer(int(rest[0]))
        if kind == "Rational":
            return sp.Rational(int(rest[0]), int(rest[1]))
        if kind == "Float":
            (sign, man, exp, bc), prec = rest
            return sp.Float._new((int(sign), int(man), int(exp), int(bc)), int(prec))
        if kind == "pi" and not rest:
            return sp.pi
        cls = NODES.get(kind)
        if cls is None or len(rest) != 1 or not isinstance(rest[0], list):
            raise Unstorable(f"no node {kind!r}")
        return cls(*[from_tree(a) for a in rest[0]], evaluate=False)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, Unstorable):
            raise
        raise Unstorable(f"a malformed {kind}: {exc}") from None


def _key(A: sp.Matrix) -> str:
    h = hashlib.sha256(sp.__version__.encode())
    for module in (__file__, str(Path(__file__).with_name("mechanics.py"))):
        h.update(Path(module).read_bytes())
    h.update(sp.srepr(A).encode())
    return h.hexdigest()[:32]


def tidied(A: sp.Matrix, simplify: Callable[[sp.Matrix], sp.Matrix]) -> sp.Matrix:
    """``simplify(A)``, from the cache when it holds it (see the module docstring), else computed
    and stored.

    Parameters
    ----------
    A : sympy.Matrix
        The matrix to simplify.
    simplify : callable
        The simplification (deterministic: its result is stored under ``A`` alone).

    Returns
    -------
    sympy.Matrix
        What ``simplify(A)`` returns.

    Examples
    --------
    >>> import sympy as sp
    >>> x = sp.Symbol("x", real=True)
    >>> tidied(sp.Matrix([sp.sin(x)**2 + sp.cos(x)**2]), lambda M: M.applyfunc(sp.trigsimp))  # doctest: +SKIP
    Matrix([[1]])
    """
    try:
        path = files.cache_folder("derivations") / f"tidy_{_key(A)}.json"
    except (OSError, InputError) as exc:          # no usable cache: compute
        log.info("derivation cache unavailable (%s); simplifying", exc)
        return simplify(A)
    if path.exists():
        try:
            files.check_cached(path)
            problem = files.recorded_hash_problem(path)
            if problem is None:
                stored = json.loads(path.read_text(encoding="utf-8"))
                out = sp.Matrix(stored["rows"], stored["cols"], [from_tree(t) for t in stored["entries"]])
                if out.shape == A.shape:
                    return out
                problem = f"shape {out.shape}, expected {A.shape}"
            log.warning("stored derivation %s: %s; simplifying again", path, problem)
        except (OSError, InputError, Unstorable, KeyError, TypeError, json.JSONDecodeError) as exc:
            log.warning("stored derivation %s: %s; simplifying again", path, exc)
    out = simplify(A)
    try:
        text = json.dumps({"rows": out.rows, "cols": out.cols, "entries": [to_tree(e) for e in out]})
        files.write_text(path, text, 0o600)
        files.record_hash(path, 0o600)
    except (OSError, InputError, Unstorable) as exc:
        log.info("derivation not stored (%s)", exc)
    return out


__all__ = ["NODES", "Unstorable", "to_tree", "from_tree", "tidied"]
