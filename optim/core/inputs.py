"""One validation of a model's inputs, whatever route they take (a mapping by name, a vector, a
batch of rows, a CSV file's columns, the command line's ``--param``).

Every route ends here: values must be real numbers (complex values, strings and objects are
refused, never silently cast), in the declared shape, and a parameter inside its declared range
(:attr:`~stepmap.meta.DeclaredQuantity.lower`, ``upper``; thesis Tables 1-2).  States and
controls outside their declared domain are legitimate step-map inputs (the step reports a
:class:`~stepmap.failures.Failure`), and a non-finite entry of a batch row fails that row with
``Failure.NON_FINITE_INPUT``; a single step or a parameter given by name must be finite.
Errors are :class:`~stepmap.errors.InputError` naming the argument, the quantity and, for a
batch, the row.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ...errors import InputError


def real_array(what: str, values, names: Sequence[str] = ()) -> np.ndarray:
    """``values`` as a float array, refusing complex values, text and objects.

    Parameters
    ----------
    what : str
        The argument's name for the message (e.g. ``"hopper: parameters"``).
    values : array_like
        Numbers (any shape).
    names : sequence of str
        The quantities of the last axis, listed in the message.
    """
    if isinstance(values, np.ndarray) and values.dtype == float:
        return values
    try:
        raw = np.asarray(values)
    except ValueError as exc:   # ragged rows
        raise InputError(f"{what}: not a rectangular array of numbers ({exc})") from None
    if np.iscomplexobj(raw):
        raise InputError(f"{what}: complex values are not allowed (give real numbers for {', '.join(names) or 'it'})")
    if raw.dtype.kind not in "biuf":
        try:
            raw = raw.astype(float)
        except (TypeError, ValueError):
            raise InputError(f"{what}: expected real numbers for {', '.join(names) or 'it'}, "
                             f"got {np.asarray(values).ravel()[:4].tolist()}") from None
    return raw.astype(float, copy=False)


def check_parameters(model_name: str, quantities, P: np.ndarray, finite: bool = False,
                     rows: Sequence[str] | None = None) -> np.ndarray:
    """Raise unless every finite entry of ``P`` (one vector or one row per step) is inside its
    parameter's declared range; with ``finite`` a non-finite entry is refused too.  ``rows``
    names the rows in the message (default ``row 0``, ``row 1``, ...).

    Returns
    -------
    numpy.ndarray
        ``P`` unchanged.
    """
    P2 = np.atleast_2d(P)
    lower = np.array([q.lower for q in quantities])
    upper = np.array([q.upper for q in quantities])
    with np.errstate(invalid="ignore"):
        bad = np.isfinite(P2) & ((P2 < lower) | (P2 > upper))
    if finite:
        bad |= ~np.isfinite(P2)
    if bad.any():
        row, col = map(int, np.argwhere(bad)[0])
        q, v = quantities[col], P2[row, col]
        where = f" ({rows[row] if rows is not None else f'row {row}'})" if P.ndim == 2 else ""
        allowed = "a finite number" if not np.isfinite(v) else f"its range [{q.lower}, {q.upper}]"
        raise InputError(f"{model_name}: parameter {q.name} = {v}{where} outside {allowed}")
    return P


__all__ = ["real_array", "check_parameters"]
