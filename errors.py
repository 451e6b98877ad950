"""The exception a user's bad input raises, shared by every layer (no dependencies).

:class:`InputError` is a :class:`ValueError`, so ``except ValueError`` keeps working, but it is
the only one the ``stepmap`` command turns into exit 2 and one line: any other exception is an
internal error (exit 1, with its traceback).  Validation raises it; numerics never do.
:func:`environment_error` is the one place that tells the user's environment (a full disk, a
read-only file system, a folder without permission) from a bug among ``OSError`` exceptions.
"""

import errno


class InputError(ValueError):
    """Bad input from the user: an argument, a value or a file, named in the message.

    The ``stepmap`` command prints it on one line; a subclass whose message is a list of
    problems, one per line (a model declaration's ``ModelError``), sets ``keep_lines``."""

    keep_lines = False


class ModelError(InputError):
    """A model declaration that does not validate (raised by ``stepmap.symbolic``: the builder,
    ``freeze()`` and a drawing's declaration): the user's mistake, so the ``stepmap`` command
    exits 2 with its lines, one per problem."""

    keep_lines = True


class DamagedFileError(InputError):
    """A file on disk (a table, a checkpoint, a cache entry) is truncated, empty or changed:
    its checksum or its format does not hold.  The message names the file."""

    def __init__(self, path, reason: str):
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}")


#: the errnos that are the user's environment, not a bug: what each means and what to do
ENVIRONMENT_ERRNOS = {
    errno.ENOSPC: ("no space left on the device", "free some space or write elsewhere"),
    errno.EDQUOT: ("the disk quota is exceeded", "free some space or write elsewhere"),
    errno.EROFS: ("the file system is read-only", "write to another folder"),
    errno.EACCES: ("permission denied", "use a folder you may write to, or change its permissions"),
    errno.EPERM: ("operation not permitted", "use a folder you may write to, or change its permissions"),
}


def environment_error(exc: BaseException) -> "InputError | None":
    """The user's environment behind ``exc``, as an :class:`InputError` naming the path, what is
    wrong and what to do (``out/data.json: no space left on the device; ...``), or None when
    ``exc`` is not such an ``OSError`` (then it is a bug: exit 1 with the traceback).

    Parameters
    ----------
    exc : BaseException
        What a command raised.

    Returns
    -------
    InputError or None
    """
    if not isinstance(exc, OSError) or exc.errno not in ENVIRONMENT_ERRNOS:
        return None
    paths = [str(p) for p in (exc.filename, exc.filename2) if p is not None]
    what, fix = ENVIRONMENT_ERRNOS[exc.errno]
    return InputError(f"{' -> '.join(paths) or '(no file named)'}: {what}; {fix}")


__all__ = ["InputError", "ModelError", "DamagedFileError", "environment_error", "ENVIRONMENT_ERRNOS"]
