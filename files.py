"""Files as stepmap writes them: atomically, one run per folder, and in a cache nobody else can
plant code in (standard library only, so every layer may use it).

* :func:`atomic_file` (and :func:`write_text`, :func:`write_bytes`): a temporary file with an
  unpredictable name (``tempfile.mkstemp``: ``O_EXCL``, never through a symbolic link) in the
  target's folder, flushed, synced and renamed over the target; readers and a killed run see
  the old file or the new one.  An ``OSError`` without a file name (a full disk in the middle of
  a write) is raised again naming the target.
* :func:`lock` / :func:`folder_lock`: ``fcntl.flock`` on a lock file; a folder is owned by one
  run at a time (the second gets :class:`FolderInUseError`, naming the first one's PID), and a
  read-modify-write of a shared file (``MANIFEST.json``) waits for its turn.
* :func:`private_folder` / :func:`check_private`: a folder created ``0700`` whatever the umask,
  and a folder or file refused (:class:`UnsafeFileError`) when another user owns it or group or
  others may write to it.  :func:`record_hash` / :func:`recorded_hash_problem` keep a file's
  SHA-256 beside it (``NAME.sha256``).
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import stat
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

from .errors import InputError

#: the lock file a run holds inside the folder it owns
FOLDER_LOCK = ".stepmap.lock"


class FolderInUseError(InputError):
    """Another run holds the folder's lock (its PID is named)."""


class UnsafeFileError(InputError):
    """A folder or file stepmap would load code from is owned by another user or writable by
    group or others."""


# -- atomic writes ---------------------------------------------------------------------------
def umask() -> int:
    """The process's umask (read from ``/proc`` where it can be, without changing it)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def atomic_file(path, mode: str = "wb", permissions: int | None = None, **open_kw):
    """Open a temporary file beside ``path`` for writing; on a clean exit it is flushed, synced
    and renamed over ``path`` (``os.replace``), on an exception it is removed.

    Parameters
    ----------
    path : path-like
        The file to (re)place; its folder must exist.
    mode : str
        ``"wb"`` (default) or ``"w"`` (text; ``open_kw`` such as ``encoding`` or ``newline=""``
        pass through).
    permissions : int, optional
        The file's mode bits (``0o600`` for a private cache file); default a new file's mode
        under the umask (``0o666 & ~umask``).

    Raises
    ------
    OSError
        As raised, with ``path`` as its file name when it had none (a full disk, a read-only
        file system: the command reports it in one line naming the file).
    """
    path = Path(path)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
        os.fchmod(fd, (0o666 & ~umask()) if permissions is None else permissions)
        with os.fdopen(fd, mode, **open_kw) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        if isinstance(exc, OSError) and exc.errno is not None and (tmp is None or exc.filename in (None, tmp)):
            raise type(exc)(exc.errno, exc.strerror or os.strerror(exc.errno), str(path)) from exc
        raise


def write_text(path, text: str, permissions: int | None = None) -> Path:
    """``path.write_text(text)`` (UTF-8), atomically (see :func:`atomic_file`)."""
    with atomic_file(path, "w", permissions, encoding="utf-8") as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path, data: bytes, permissions: int | None = None) -> Path:
    """``path.write_bytes(data)``, atomically (see :func:`atomic_file`)."""
    with atomic_file(path, "wb", permissions) as fh:
        fh.write(data)
    return Path(path)


# -- locks -----------------------------------------------------------------------------------
_held: dict[str, list] = {}          # lock path -> [thread ident, fd, depth]
_held_guard = threading.Lock()


@contextmanager
def lock(path, wait: bool = False, owner: str | None = None):
    """Hold an exclusive ``flock`` on the file ``path`` (created, removed on release).

    Re-entrant within one thread; another thread or process is refused (or waits, with
    ``wait``).  Holding it, the file's content is this process's PID.

    Parameters
    ----------
    path : path-like
        The lock file (its folder must exist).
    wait : bool
        Wait until the holder releases it instead of raising.
    owner : str, optional
        What the lock guards, for the message (default: the lock file).

    Raises
    ------
    FolderInUseError
        Without ``wait``, when another thread or process holds it (its PID named).
    """
    key = os.path.abspath(os.fspath(path))
    me = threading.get_ident()
    with _held_guard:
        held = _held.get(key)
        if held is not None and held[0] == me:
            held[2] += 1
    if held is not None and held[0] == me:
        try:
            yield
        finally:
            with _held_guard:
                held[2] -= 1
        return
    fd = _acquire(key, wait, owner or key)
    with _held_guard:
        _held[key] = [me, fd, 1]
    try:
        yield
    finally:
        with _held_guard:
            del _held[key]
        try:
            os.unlink(key)           # removed while held: a waiter notices and locks the new file
        except OSError:
            pass
        os.close(fd)


def _acquire(path: str, wait: bool, owner: str) -> int:
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            pid = os.pread(fd, 32, 0).decode("ascii", "replace").strip() or "unknown"
            os.close(fd)
            raise FolderInUseError(f"{owner} is in use by another stepmap run (PID {pid}); wait for it to "
                                   "end, or use another folder") from None
        except BaseException:
            os.close(fd)
            raise
        try:
            now = os.stat(path, follow_symlinks=False)
        except FileNotFoundError:
            now = None
        mine = os.fstat(fd)
        if now is not None and (now.st_dev, now.st_ino) == (mine.st_dev, mine.st_ino):
            try:
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            except OSError:          # a full disk: the lock holds, only its PID goes unsaid
                pass
            return fd
        os.close(fd)                 # the holder removed this file as it released it: lock the new one


@contextmanager
def folder_lock(folder):
    """Own ``folder`` (made if missing) for the life of a run: a second run on it gets
    :class:`FolderInUseError` naming the folder and the first run's PID (see :func:`lock`)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with lock(folder / FOLDER_LOCK, owner=f"the folder {folder}"):
        yield folder


# -- private folders and files ---------------------------------------------------------------
def private_folder(path, what: str, fix: str) -> Path:
    """``path`` as a folder only this user can write to: created ``0700`` (whatever the umask,
    its missing parents as usual), then checked (:func:`check_private`).

    Parameters
    ----------
    path : path-like
        The folder.
    what : str
        What it is, for the message (e.g. ``"the compile cache"``).
    fix : str
        What to do instead, for the message (e.g. ``"set STEPMAP_CACHE to a folder of your own"``).

    Returns
    -------
    Path
    """
    path = Path(path)
    if not path.is_dir():
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            path.mkdir(mode=0o700)
            os.chmod(path, 0o700)
        except FileExistsError:
            pass
    check_private(path, what, fix)
    return path


def check_private(path, what: str, fix: str, regular: bool = False) -> None:
    """Refuse ``path`` unless this user owns it and neither group nor others may write to it.

    Parameters
    ----------
    path : path-like
        A folder (its link followed) or, with ``regular``, a file that must not be a link.
    what, fix : str
        As for :func:`private_folder`.
    regular : bool
        ``path`` must be a regular file, not a symbolic link or anything else.

    Raises
    ------
    UnsafeFileError
        Naming the path, its owner or mode, and what to do.
    """
    st = os.stat(path, follow_symlinks=not regular)
    me = os.geteuid()
    if regular and not stat.S_ISREG(st.st_mode):
        raise UnsafeFileError(f"{what} {path} is not a regular file (a link or a device): stepmap loads "
                              f"code only from its own files; remove it, or {fix}")
    if st.st_uid != me:
        raise UnsafeFileError(f"{what} {path} belongs to {_user(st.st_uid)}, not to you ({_user(me)}): "
                              f"stepmap loads code only from files of yours; {fix}, or `chown` it")
    if st.st_mode & 0o022:
        who = " and ".join(w for bit, w in ((0o020, "group"), (0o002, "others")) if st.st_mode & bit)
        raise UnsafeFileError(f"{what} {path} is writable by {who} (mode {stat.S_IMODE(st.st_mode):04o}): "
                              f"anyone could plant code in it; run `chmod go-w {path}`, or {fix}")


def _user(uid: int) -> str:
    try:
        import pwd

        return f"user {pwd.getpwuid(uid).pw_name} (uid {uid})"
    except (ImportError, KeyError):
        return f"uid {uid}"


# -- recorded hashes -------------------------------------------------------------------------
def hash_path(path) -> Path:
    """Where the SHA-256 of ``path`` is recorded: ``NAME.sha256`` beside it."""
    path = Path(path)
    return path.with_name(path.name + ".sha256")


def file_hash(path) -> str:
    """The SHA-256 of a file's bytes (hex)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def record_hash(path, permissions: int | None = None) -> None:
    """Write ``NAME.sha256`` beside ``path`` (atomically) with the SHA-256 of its bytes."""
    write_text(hash_path(path), file_hash(path) + "\n", permissions)


def recorded_hash_problem(path) -> str | None:
    """Why ``path`` does not match its recorded SHA-256 (missing, empty, no recorded hash,
    changed), or None when it does."""
    path = Path(path)
    if not path.exists():
        return "missing"
    if path.stat().st_size == 0:
        return "empty file"
    recorded = hash_path(path)
    if not recorded.exists():
        return f"no recorded hash {recorded.name}"
    if recorded.read_text(encoding="utf-8", errors="replace").strip() != file_hash(path):
        return "content does not match its recorded SHA-256 (truncated or changed)"
    return None


# -- the compile cache's folder ---------------------------------------------------------------
#: what to do about a cache that cannot be used, for messages
CACHE_FIX = "set STEPMAP_CACHE to a folder of your own"


def cache_dir() -> Path:
    """The compile cache's folder: ``$STEPMAP_CACHE``, else ``~/.cache/stepmap`` (not made here).

    Raises
    ------
    InputError
        ``STEPMAP_CACHE`` is unset and there is no home folder (a service account without
        ``HOME`` or a password entry).
    """
    given = os.environ.get("STEPMAP_CACHE")
    if given:
        return Path(given)
    try:
        return Path.home() / ".cache" / "stepmap"
    except (RuntimeError, KeyError):
        raise InputError("no home folder for the compile cache (HOME is unset and the user has no "
                         "password entry): set STEPMAP_CACHE to a folder of your own") from None


def cache_folder(sub: str = "") -> Path:
    """The compile cache's folder (or its subfolder ``sub``), made ``0700`` when missing and
    refused when another user owns it or group or others may write to it: the cache holds code
    stepmap loads (:func:`stepmap.files.private_folder`).

    Raises
    ------
    UnsafeFileError
        Naming the folder and what to do.
    """
    root = private_folder(cache_dir(), "the compile cache", CACHE_FIX)
    return private_folder(root / sub, "the compile cache folder", CACHE_FIX) if sub else root


def check_cached(path: Path) -> None:
    """Refuse a file of the cache that is not this user's own regular file, or that group or
    others may write to (:class:`~stepmap.files.UnsafeFileError`), before it is loaded."""
    check_private(path, "the cached file", CACHE_FIX, regular=True)


__all__ = ["atomic_file", "write_text", "write_bytes", "lock", "folder_lock", "FolderInUseError", "FOLDER_LOCK",
           "private_folder", "check_private", "UnsafeFileError", "umask", "hash_path", "file_hash", "record_hash",
           "recorded_hash_problem", "CACHE_FIX", "cache_dir", "cache_folder", "check_cached"]
