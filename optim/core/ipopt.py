"""IPOPT options checked by IPOPT itself: :func:`check_ipopt_options` builds a one-variable
``casadi.nlpsol`` with the options (IPOPT reads them when the solver is built, no solve runs) and
turns what IPOPT refuses (an option it does not know, a value outside its range or list, a value of
the wrong type) into an :class:`~stepmap.errors.InputError` naming the option and what IPOPT allows.

The same options then reach the real solver (``OCLFProblem.ipopt``), so that a misspelt option is
refused where it is given, not by the first solve (where it would be an internal error).

Example
-------
>>> check_ipopt_options({"max_iter": 0, "mu_strategy": "adaptive"})
>>> check_ipopt_options({"max_itr": 0})
Traceback (most recent call last):
...
stepmap.errors.InputError: ipopt max_itr: IPOPT has no such option
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import os
import sys
import tempfile
from typing import Iterable, Mapping

import casadi as ca

from ...errors import InputError


@contextlib.contextmanager
def _c_stdout(into):
    """What C code prints to file descriptor 1 (IPOPT prints an option's documentation when it
    refuses a value) goes to the file ``into`` inside the block, so that stdout stays clean."""
    libc = ctypes.CDLL(None)
    with contextlib.suppress(AttributeError, OSError, ValueError):
        sys.stdout.flush()
    libc.fflush(None)
    saved = os.dup(1)
    try:
        os.dup2(into.fileno(), 1)
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved, 1)
        os.close(saved)


def _refusal(options: dict) -> str | None:
    """IPOPT's reason for refusing ``options`` (names without ``ipopt.``), None when it takes them."""
    x = ca.SX.sym("x")
    opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
            **{f"ipopt.{k}": v for k, v in options.items()}}
    printed = io.StringIO()                             # CasADi's Python build prints through sys.stdout
    with tempfile.TemporaryFile("w+") as said:
        try:
            with _c_stdout(said), contextlib.redirect_stdout(printed):
                ca.nlpsol("ipopt_options_check", "ipopt", {"x": x, "f": x * x}, opts)
            return None
        except RuntimeError as exc:
            said.seek(0)
            lines = [ln.strip() for ln in (printed.getvalue() + said.read()).splitlines() if ln.strip()]
            last = str(exc).strip().splitlines()[-1] if str(exc).strip() else ""
    if "No such IPOPT option" in last:
        return "IPOPT has no such option"
    if "type mismatch" in last:
        return "a value of the wrong type for IPOPT (a number or a string as the option needs)"
    allowed = [ln for ln in lines if "<=" in ln or ln.startswith(("Valid Settings", "Default"))]
    settings = [ln.split(" (")[0] for ln in lines[lines.index("Valid Settings:") + 1:]
                if not ln.startswith("Default")] if "Valid Settings:" in lines else []
    if settings:
        return f"not a valid setting for IPOPT; allowed: {', '.join(settings)}"
    if allowed:
        return f"not a valid setting for IPOPT; allowed: {allowed[0]} (the default in parentheses)"
    return f"refused by IPOPT ({last or 'invalid option'})"


def check_ipopt_options(options: Mapping | Iterable[tuple[str, object]], what: str = "ipopt") -> None:
    """Refuse IPOPT options that IPOPT refuses: InputError naming ``what`` and the option.

    Parameters
    ----------
    options : mapping or iterable of (name, value) pairs
        IPOPT options named without ``"ipopt."`` (``OCLFProblem.ipopt``, ``PlannerSettings.ipopt``).
    what : str
        How the caller names them, for the message (``"--ipopt"`` on the command line).

    Raises
    ------
    InputError
        ``"<what> <name>: <reason>"``: an option IPOPT does not know, a value outside its range or
        its list of settings (the allowed ones named), or of the wrong type.
    """
    given = dict(options.items() if isinstance(options, Mapping) else options)
    if not given or _refusal(given) is None:
        return
    for name, value in given.items():                # which one: each alone
        reason = _refusal({name: value})
        if reason is not None:
            raise InputError(f"{what} {name}: {reason}" if reason == "IPOPT has no such option"
                             else f"{what} {name}={value!r}: {reason}")
    raise InputError(f"{what}: IPOPT refuses these options together: {given}")


__all__ = ["check_ipopt_options"]
