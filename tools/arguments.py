"""Values of the ``stepmap`` command's arguments, parsed once for every subcommand
(:mod:`~stepmap.tools.cli` and :mod:`~stepmap.tools.animate`)."""

from __future__ import annotations

from typing import Sequence

from ..errors import InputError


class UsageError(InputError):
    """A command-line argument that cannot be used (exit 2)."""


def name_values(items: Sequence[str] | None, what: str) -> dict[str, float]:
    """``NAME=VALUE`` arguments of ``--what`` as numbers by name (UsageError naming ``--what`` otherwise)."""
    out: dict[str, float] = {}
    for item in items or ():
        if "=" not in item:
            raise UsageError(f"--{what} expects NAME=VALUE, got {item!r}")
        name, value = item.split("=", 1)
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise UsageError(f"--{what} {name}: {value!r} is not a number") from None
    return out


def model_options(items: Sequence[str] | None) -> dict[str, str]:
    """``--option NAME=VALUE`` arguments as strings by name (a model's variant options)."""
    out = {}
    for item in items or ():
        if "=" not in item:
            raise UsageError(f"--option expects NAME=VALUE, got {item!r}")
        k, v = item.split("=", 1)
        out[k] = v
    return out


__all__ = ["UsageError", "name_values", "model_options"]
