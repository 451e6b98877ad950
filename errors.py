"""The exception a user's bad input raises, shared by every layer (no dependencies).

:class:`InputError` is a :class:`ValueError`, so ``except ValueError`` keeps working, but it is
the only one the ``stepmap`` command turns into exit 2 and one line: any other exception is an
internal error (exit 1, with its traceback).  Validation raises it; numerics never do.
"""


class InputError(ValueError):
    """Bad input from the user: an argument, a value or a file, named in the message."""


class ModelError(ValueError):
    """A model declaration that does not validate (raised by ``stepmap.symbolic``: the builder,
    ``freeze()`` and a drawing's declaration)."""


class DamagedFileError(InputError):
    """A file on disk (a table, a checkpoint, a cache entry) is truncated, empty or changed:
    its checksum or its format does not hold.  The message names the file."""

    def __init__(self, path, reason: str):
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")


__all__ = ["InputError", "ModelError", "DamagedFileError"]
