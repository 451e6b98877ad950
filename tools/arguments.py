"""Values of the ``stepmap`` command's arguments, parsed once for every subcommand
(:mod:`~stepmap.tools.cli` and :mod:`~stepmap.tools.animate`), and the step map of its MODEL."""

from __future__ import annotations

import sys
import threading
from contextlib import contextmanager
from typing import Sequence

from ..errors import InputError


class UsageError(InputError):
    """A command-line argument that cannot be used (exit 2)."""


def assignments(items: Sequence[str] | None, what: str, form: str = "NAME=VALUE") -> dict[str, str]:
    """``NAME=VALUE`` arguments of ``--what`` as strings by name (names stripped).

    A name given twice is refused, as a duplicate CSV column is (the last value silently won).

    Parameters
    ----------
    items : sequence of str or None
        The arguments as given (``["v=2", "P=0.5"]``).
    what : str
        The option's name without dashes, for the message.
    form : str
        What one argument looks like, for the message.

    Returns
    -------
    dict of str to str

    Raises
    ------
    UsageError
        An item without ``=``, or a name given twice.

    Examples
    --------
    >>> assignments(["v = 2", "P=0.5"], "state")
    {'v': '2', 'P': '0.5'}
    """
    out: dict[str, str] = {}
    for item in items or ():
        if "=" not in item:
            raise UsageError(f"--{what} expects {form}, got {item!r}")
        name, value = item.split("=", 1)
        name = name.strip()
        if name in out:
            raise UsageError(f"--{what}: {name} is given twice ({name}={out[name]} and {name}={value}); give it once")
        out[name] = value
    return out


def name_values(items: Sequence[str] | None, what: str) -> dict[str, float]:
    """``NAME=VALUE`` arguments of ``--what`` as numbers by name (UsageError naming ``--what``
    for a value that is not a number or a name given twice, see :func:`assignments`)."""
    out: dict[str, float] = {}
    for name, value in assignments(items, what).items():
        try:
            out[name] = float(value)
        except ValueError:
            raise UsageError(f"--{what} {name}: {value!r} is not a number") from None
    return out


def typed_values(items: Sequence[str] | None, what: str) -> dict[str, int | float | str]:
    """``NAME=VALUE`` arguments of ``--what`` by name, each value an int where it reads as one,
    else a float where it reads as one, else the string (a solver's options: ``max_iter=0``,
    ``tol=1e-8``, ``mu_strategy=adaptive``); a name given twice is refused (:func:`assignments`).

    Examples
    --------
    >>> typed_values(["max_iter=0", "tol=1e-8", "mu_strategy=adaptive"], "ipopt")
    {'max_iter': 0, 'tol': 1e-08, 'mu_strategy': 'adaptive'}
    """
    out: dict[str, int | float | str] = {}
    for name, text in assignments(items, what).items():
        text = text.strip()
        for kind in (int, float):
            try:
                out[name] = kind(text)
                break
            except ValueError:
                continue
        else:
            out[name] = text
    return out


def model_options(items: Sequence[str] | None) -> dict[str, str]:
    """``--option NAME=VALUE`` arguments as strings by name (a model's variant options; a name
    given twice is refused)."""
    return assignments(items, "option")


def non_negative(what: str, value: int) -> int:
    """``value`` if it is >= 0 (a seed), else UsageError naming ``what``."""
    if value < 0:
        raise UsageError(f"{what} must be >= 0, got {value}")
    return value


#: seconds a model may take to build before the command says what it is waiting for
BUILD_NOTICE_SECONDS = 2.0


@contextmanager
def notice_if_slow(text: str, seconds: float = BUILD_NOTICE_SECONDS):
    """Print ``text`` on stderr once, if the block is still running after ``seconds`` (a user's
    ``build()`` that hangs says what is being built; Ctrl-C stops it).  Silenced, as progress
    is, by ``STEPMAP_PROGRESS=0``."""
    from ..optim.infra.parallel import progress_enabled

    if not progress_enabled():
        yield
        return
    timer = threading.Timer(seconds, lambda: print(f"{text} (still running after {seconds:g} s; Ctrl-C stops it)",
                                                   file=sys.stderr, flush=True))
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


def model_step_map(args):
    """The step map of ``args.model`` (built-in, file or module) with its ``--option``s; a user's
    model that takes long to build is named on stderr while it builds (:func:`notice_if_slow`)."""
    from ..models import load_model
    from ..optim.core.model import model_names
    from ..optim.core.step_map import step_map

    options = model_options(args.option)
    if args.model in model_names():
        return step_map(load_model(args.model, **options))
    with notice_if_slow(f"stepmap {args.command}: building the model {args.model}"):
        model = load_model(args.model, **options)           # a user's build() may take long, or hang
    return step_map(model)


__all__ = ["UsageError", "assignments", "name_values", "typed_values", "model_options", "non_negative", "notice_if_slow",
           "BUILD_NOTICE_SECONDS", "model_step_map"]
