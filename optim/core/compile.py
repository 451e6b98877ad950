"""Optional compiled-C cache for CasADi functions (CasADi's own code generation + a C compiler).

``compiled(functions, tag)`` writes the functions as one C file, compiles it to a shared library
in the cache folder (``$STEPMAP_CACHE``, default ``~/.cache/stepmap``) and loads them back with
``casadi.external``.  The library's name carries a hash of the functions' serialisation, so a
changed model or engine never reuses a stale library; a file ``<library>.sha256`` beside it holds
the SHA-256 of the library's bytes, checked before every load (a truncated library would crash
the process when loaded, a changed one would run other code).  A library that fails that check or
fails to load is rebuilt once; if it still fails, :class:`CompiledLibraryError` names the file and
the cache folder.  Without a compiler (or with
``STEPMAP_JIT=0``) the CasADi virtual machine runs the same functions, only slower.

A warm process need not even build the functions: :func:`native_by_recipe` records each library
under a hash of what its functions are made from (the source of the modules that build them) in
an index file beside it, and loads the library that index names, shapes read from the library's
own exports (:class:`NativeFunction` by name).
"""

from __future__ import annotations

import hashlib
import logging
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Sequence, TypeVar

import casadi as ca
import numpy as np

from ... import files
from ...errors import InputError
from ...files import CACHE_FIX, cache_dir, cache_folder, check_cached, write_text  # noqa: F401 (the cache's API here too)

log = logging.getLogger(__name__)
_warned = False
T = TypeVar("T")


class CompiledLibraryError(RuntimeError):
    """A compiled library in the cache is damaged or does not load, even after a rebuild."""
#: C sources above this size are compiled at -O1 even when -O2/-O3 is asked for (gcc's time
#: grows faster than the speed it buys on the generated straight-line code)
LARGE_C_BYTES = 500_000
#: CasADi's C generation: no header, and no comment per operation (``verbose``), which were 40%
#: of a walker's derivative C
CODEGEN_OPTIONS = {"with_header": False, "verbose": False}


def jit_enabled() -> bool:
    return os.environ.get("STEPMAP_JIT", "1") != "0" and compiler() is not None


def compiler() -> str | None:
    for cc in (os.environ.get("CC"), "gcc", "cc", "clang"):
        if cc and shutil.which(cc):
            return cc
    return None


def _key(functions: Sequence[ca.Function], opt: str) -> str:
    h = hashlib.sha256(ca.__version__.encode())
    h.update(opt.encode())
    for f in functions:
        h.update(f.name().encode())
        h.update(f.serialize().encode())
    return h.hexdigest()[:20]


def library(functions: Sequence[ca.Function], tag: str, opt: str = "-O3",
            max_c_bytes: int | None = None, large_c_bytes: int = LARGE_C_BYTES) -> Path | None:
    """The shared library holding ``functions`` (built on first use), or None when there is no
    compiler, compilation fails, or the C source exceeds ``max_c_bytes`` (too slow to compile to
    be worth it; remembered with a marker file).  Sources above ``large_c_bytes`` compile at -O1
    whatever ``opt`` asks for (:data:`LARGE_C_BYTES`)."""
    global _warned
    if not jit_enabled():
        if not _warned:
            log.warning("no C compiler (or STEPMAP_JIT=0): CasADi functions run interpreted, slower")
            _warned = True
        return None
    lib = cache_folder() / f"{tag}_{_key(functions, opt)}.so"
    skip = lib.with_suffix(".skip")
    if skip.exists():
        return None
    if not lib.exists():
        try:
            if not _build(functions, lib, opt, max_c_bytes, large_c_bytes):
                write_text(skip, "", PRIVATE)
                return None
            record_library_hash(lib)
        except (OSError, subprocess.CalledProcessError) as exc:  # a broken toolchain must not stop the user
            log.warning("compiling %s failed (%s); using interpreted CasADi functions", tag, exc)
            return None
    return lib


# -- verified loading ---------------------------------------------------------------------------
#: modes of the cache's files: data, and the libraries (loaded as code)
PRIVATE, PRIVATE_LIBRARY = 0o600, 0o700


def record_library_hash(lib: Path) -> None:
    """Write ``<lib>.sha256`` (atomically, ``0600``) with the SHA-256 of the library just built."""
    files.record_hash(lib, PRIVATE)


def damage(lib: Path) -> str | None:
    """Why ``lib`` must not be loaded (missing, empty, no recorded hash, hash mismatch), or None.

    Raises
    ------
    UnsafeFileError
        The library or its recorded hash is not this user's own file (:func:`check_cached`):
        never loaded, never rebuilt over.
    """
    if lib.exists():
        check_cached(lib)
    if files.hash_path(lib).exists():
        check_cached(files.hash_path(lib))
    return files.recorded_hash_problem(lib)


def load_verified(lib: Path, load: Callable[[Path], T], rebuild: Callable[[], bool]) -> T:
    """``load(lib)`` once ``lib``'s bytes match their recorded hash.

    A mismatch or a load error removes the library and calls ``rebuild()`` (which must write it
    and its hash again) once; a second failure raises :class:`CompiledLibraryError` naming the
    file and the cache folder.
    """
    for attempt in range(2):
        reason = damage(lib)
        if reason is None:
            try:
                return load(lib)
            except (OSError, RuntimeError, AttributeError) as exc:    # AttributeError: a symbol is missing
                reason = f"failed to load ({exc})".replace("\n", " ")[:500]
        if attempt == 1:
            break
        # a library from before hashes were recorded is expected after an upgrade: not a warning
        level = logging.INFO if reason.startswith("no recorded hash") else logging.WARNING
        log.log(level, "compiled library %s: %s; rebuilding it", lib, reason)
        for f in (lib, files.hash_path(lib)):
            f.unlink(missing_ok=True)
        try:
            built = rebuild()
        except (OSError, subprocess.CalledProcessError) as exc:
            reason, built = f"rebuild failed ({exc})", False
        if not built:
            break
    raise CompiledLibraryError(f"compiled library {lib}: {reason}, even after a rebuild; remove it from the cache "
                               f"folder {lib.parent} (set by STEPMAP_CACHE) or run with STEPMAP_JIT=0")


def _loaded(functions: Sequence[ca.Function], tag: str, load: Callable[[Path], T], opt: str = "-O3",
            max_c_bytes: int | None = None, large_c_bytes: int = LARGE_C_BYTES) -> T | None:
    lib = library(functions, tag, opt=opt, max_c_bytes=max_c_bytes, large_c_bytes=large_c_bytes)
    if lib is None:
        return None

    def rebuild() -> bool:
        if not _build(functions, lib, opt, max_c_bytes, large_c_bytes):
            return False
        record_library_hash(lib)
        return True

    return load_verified(lib, load, rebuild)


def require_symbols(lib: Path, names: Sequence[str]) -> None:
    """AttributeError unless the shared library ``lib`` exports every one of ``names``.

    The library is opened to look and closed again (``dlclose``), so that a library rebuilt at
    the same path is mapped afresh: the dynamic loader would hand back the mapping of the one it
    still holds open under that name.
    """
    import ctypes

    handle = ctypes.CDLL(str(lib))
    try:
        missing = [n for n in names if not hasattr(handle, n)]
    finally:
        import _ctypes

        if hasattr(_ctypes, "dlclose"):
            _ctypes.dlclose(handle._handle)
    if missing:
        raise AttributeError(f"the library exports no {', '.join(missing)}")


def compiled(functions: Sequence[ca.Function], tag: str, **kw) -> dict[str, ca.Function] | None:
    """Compiled copies of ``functions`` by name (casadi.external), or None (see :func:`library`)."""
    def load(lib):
        require_symbols(lib, [f.name() for f in functions])
        return {f.name(): ca.external(f.name(), str(lib)) for f in functions}

    return _loaded(functions, tag, load, **kw)


def _generate(functions: Sequence[ca.Function], name: str, folder: Path) -> Path:
    """The C source ``folder``/``name``.c of ``functions`` (CasADi's code generation)."""
    cg = ca.CodeGenerator(f"{name}.c", CODEGEN_OPTIONS)
    for f in functions:
        cg.add(f)
    cg.generate(str(folder) + os.sep)
    return folder / f"{name}.c"


def _compile(source: Path, lib: Path, opt: str, large_c_bytes: int = LARGE_C_BYTES) -> None:
    """``source`` compiled into the shared library ``lib`` of the cache (written atomically, ``0700``:
    parallel workers may compile the same library at once); sources above ``large_c_bytes`` at -O1."""
    if source.stat().st_size > large_c_bytes and opt in ("-O2", "-O3"):
        opt = "-O1"     # measured: half of -O3's gcc time on a 0.4 MB step; IEEE results unchanged
    out = source.with_suffix(".so")
    subprocess.run([compiler(), opt, "-shared", "-fPIC", str(source), "-o", str(out), "-lm"],
                   check=True, capture_output=True)
    files.write_bytes(lib, out.read_bytes(), PRIVATE_LIBRARY)     # an unpredictable temporary name, 0700


def _build(functions: Sequence[ca.Function], lib: Path, opt: str, max_c_bytes: int | None,
           large_c_bytes: int = LARGE_C_BYTES) -> bool:
    with tempfile.TemporaryDirectory() as tmp:
        source = _generate(functions, lib.stem, Path(tmp))
        if max_c_bytes is not None and source.stat().st_size > max_c_bytes:
            return False
        _compile(source, lib, opt, large_c_bytes)
    return True


# -- compiling in the background ----------------------------------------------------------------
def compile_in_background() -> bool:
    """Whether a library missing from the cache is compiled by a process of its own while the
    caller goes on with interpreted functions (``STEPMAP_COMPILE=background``, the default), or
    before the first call returns (``STEPMAP_COMPILE=foreground``)."""
    mode = os.environ.get("STEPMAP_COMPILE", "background")
    if mode not in ("background", "foreground"):
        raise InputError(f"STEPMAP_COMPILE must be 'background' or 'foreground', not {mode!r}")
    return mode == "background"


class BackgroundBuild:
    """A library compiled by a process of its own (``python -m stepmap.optim.core.compile``): the
    C is generated here (CasADi is not thread-safe), gcc runs there, and the process records the
    library's hash (and its recipe's index) itself, so that a command that ends first still
    leaves the library in the cache for the next one.

    Parameters
    ----------
    source : Path
        The C source, in a folder of its own that the process removes when done.
    lib : Path
        The library to write.
    load : callable
        ``load(lib)`` -> the loaded functions, once the library is there (verified first).
    opt : str
        The optimisation level.
    index : Path, optional
        A recipe's index file to write with the library's name (:func:`native_by_recipe`).
    claimed : bool
        This process holds the library's build marker (:func:`claim_build`): the build process
        takes it over and removes it when done.
    """

    def __init__(self, source: Path, lib: Path, load: Callable[[Path], T], opt: str,
                 large_c_bytes: int = LARGE_C_BYTES, index: Path | None = None, claimed: bool = False):
        self.lib, self._load, self._loaded, self.failed = lib, load, None, False
        self.started = time.perf_counter()
        self.seconds: float | None = None
        command = [sys.executable, "-m", "stepmap.optim.core.compile", str(source), str(lib), opt,
                   str(large_c_bytes), str(index or ""), str(building_marker(lib)) if claimed else ""]
        try:
            self.process = subprocess.Popen(command, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                            stderr=subprocess.PIPE)
        except OSError as exc:          # no process to compile in (e.g. this Python cannot be started again)
            self.process, self.failed = None, True
            shutil.rmtree(source.parent, ignore_errors=True)
            if claimed:
                building_marker(lib).unlink(missing_ok=True)
            log.warning("compiling %s in the background cannot start (%s); its functions stay interpreted",
                        lib.name, exc)

    def result(self, wait: bool = False):
        """The loaded functions once compiled (None while compiling, or when compiling failed)."""
        if self._loaded is not None or self.failed:
            return self._loaded
        if not wait and self.process.poll() is None:
            return None
        _, err = self.process.communicate()
        self.seconds = time.perf_counter() - self.started
        if self.process.returncode != 0:
            self.failed = True
            log.warning("compiling %s in the background failed (%s); its functions stay interpreted", self.lib.name,
                        (err or b"").decode(errors="replace").strip().splitlines()[-1:] or "no message")
            return None
        return _load_finished(self)


def _load_finished(build: "BackgroundBuild | OtherBuild"):
    """The functions of a finished build's library (verified), or None with ``build.failed`` set
    (its functions stay interpreted)."""
    try:
        build._loaded = load_verified(build.lib, build._load, lambda: False)
    except CompiledLibraryError as exc:
        build.failed = True
        log.warning("%s; its functions stay interpreted", exc)
    return build._loaded


def _build_process(argv: Sequence[str]) -> int:
    """The background build's process: take over the build marker (its own process id, so that
    it outlives the command that started it), compile, record the hash, write the index, clean
    up (the marker last: whoever waits on it then finds the library whole)."""
    source, lib, opt, large, index, marker = argv
    try:
        if marker:
            write_text(Path(marker), f"{os.getpid()}\n", PRIVATE)
        _compile(Path(source), Path(lib), opt, int(large))
        record_library_hash(Path(lib))
        if index:
            write_text(Path(index), Path(lib).name + "\n", PRIVATE)
    finally:
        shutil.rmtree(Path(source).parent, ignore_errors=True)
        if marker:
            Path(marker).unlink(missing_ok=True)
    return 0


# -- one build per library ----------------------------------------------------------------------
def building_marker(lib: Path) -> Path:
    """``<lib>.building``: the process id of the process compiling ``lib`` in the background."""
    return lib.with_suffix(".building")


#: seconds a build marker may stay empty (claimed, its process id not written yet) before it is stale
CLAIM_SECONDS = 10.0


def _builder(lib: Path) -> int | None:
    """The process id of a live process compiling ``lib`` (its marker's; 0 for a marker claimed
    this instant, its id not written yet), else None; a marker whose process is gone (killed
    mid-build) is removed.  The marker is refused when not this user's own file, as every file
    of the cache is (:func:`check_cached`)."""
    marker = building_marker(lib)
    try:
        check_cached(marker)
        text = marker.read_text().strip()
        if not text and time.time() - marker.stat().st_mtime < CLAIM_SECONDS:
            return 0
    except FileNotFoundError:
        return None
    try:
        pid = int(text)
        if pid > 0:                         # never 0 or -1: kill() would ask the group or everyone
            os.kill(pid, 0)
            return pid
    except (ValueError, ProcessLookupError, PermissionError):    # PermissionError: another user's process
        pass
    marker.unlink(missing_ok=True)
    return None


def claim_build(lib: Path, load: Callable[[Path], T]) -> "bool | OtherBuild":
    """Claim the background build of ``lib``: True when this process is to build it (its marker
    made, exclusively, with this process's id until the build process takes it over), or an
    :class:`OtherBuild` (loading the library with ``load`` once there) when a live process
    builds it already.  A second command started while the first one's gcc runs (a script
    stepping a new model in a loop) then waits for that library instead of compiling it again.

    Parameters
    ----------
    lib : Path
        The library to build, in the cache.
    load : callable
        ``load(lib)`` -> its functions, for the :class:`OtherBuild`.

    Returns
    -------
    bool or OtherBuild

    Examples
    --------
    >>> claim = claim_build(cache_folder() / "step_0123456789abcdef0123.so", print)   # doctest: +SKIP
    >>> claim is True or claim.result(wait=True)                                    # doctest: +SKIP
    """
    marker = building_marker(lib)
    for _ in range(2):
        pid = _builder(lib)
        if pid is not None:
            return OtherBuild(lib, pid, load)
        try:
            fd = os.open(marker, os.O_WRONLY | os.O_CREAT | os.O_EXCL, PRIVATE)
        except FileExistsError:             # another process claimed it just now
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(f"{os.getpid()}\n")
        return True
    return True                             # a marker that comes back at once, twice: build anyway


class OtherBuild:
    """A library that another process compiles (:func:`claim_build`): ``result`` gives nothing
    while that process (``pid``) lives, then ``load(lib)`` (the library verified as every library
    is), or nothing and ``failed`` when it ended without a whole library.  Has
    :class:`BackgroundBuild`'s ``result`` and ``failed``."""

    #: seconds between looks at the marker while waiting
    POLL = 0.05

    def __init__(self, lib: Path, pid: int, load: Callable[[Path], T]):
        self.lib, self.pid, self._load, self.failed, self._loaded = lib, pid, load, False, None
        self.started = time.perf_counter()
        self.seconds: float | None = None

    def result(self, wait: bool = False):
        """The loaded functions once the other process is done (None before, or if it failed)."""
        if self._loaded is not None or self.failed:
            return self._loaded
        while _builder(self.lib) is not None:
            if not wait:
                return None
            time.sleep(self.POLL)
        self.seconds = time.perf_counter() - self.started
        if damage(self.lib) is not None:
            self.failed = True
            log.info("the process that compiled %s ended without it; its functions stay interpreted", self.lib.name)
            return None
        return _load_finished(self)


def start_native(build: Callable[[], Sequence[ca.Function]], names: Sequence[str], tag: str, recipe: str | None,
                 **kw) -> "dict[str, NativeFunction] | BackgroundBuild | OtherBuild | None":
    """The compiled functions ``names`` that ``build()`` makes, at once when the cache holds their
    library (by ``recipe``, :func:`native_by_recipe`, or by the functions' serialisation), else a
    :class:`BackgroundBuild` compiling it (with :func:`compile_in_background`; otherwise compiled
    here, before this returns), or an :class:`OtherBuild` when another process compiles it now
    (:func:`claim_build`); None without a compiler or above ``max_c_bytes``."""
    if not compile_in_background() or not jit_enabled():
        return native(build(), tag, **kw) if recipe is None else native_by_recipe(build, names, tag, recipe, **kw)
    index = None
    if recipe is not None:
        index = cache_folder() / f"{tag}_{recipe_key(recipe, **kw)}.index"
        found = _by_index(index, tag, names)
        if found is not None:
            return found
    functions = build()
    opt, max_c, large = kw.get("opt", "-O3"), kw.get("max_c_bytes"), kw.get("large_c_bytes", LARGE_C_BYTES)
    lib = cache_folder() / f"{tag}_{_key(functions, opt)}.so"
    if lib.with_suffix(".skip").exists():
        return None

    def cached():
        out = native(functions, tag, **kw)
        if out is not None and index is not None:
            write_text(index, lib.name + "\n", PRIVATE)
        return out

    def load(path):
        return {f.name(): NativeFunction(path, f) for f in functions}

    # a library another process is writing is not loaded (nor rebuilt) before its hash is recorded
    if lib.exists() and _builder(lib) is None:
        return cached()
    claim = claim_build(lib, load)
    if isinstance(claim, OtherBuild):        # no second gcc for the same library
        return claim
    if lib.exists():                         # finished between the two looks
        building_marker(lib).unlink(missing_ok=True)
        return cached()
    folder = Path(tempfile.mkdtemp(prefix="stepmap-build-"))
    source = _generate(functions, lib.stem, folder)
    if max_c is not None and source.stat().st_size > max_c:
        shutil.rmtree(folder, ignore_errors=True)
        write_text(lib.with_suffix(".skip"), "", PRIVATE)
        building_marker(lib).unlink(missing_ok=True)
        return None
    return BackgroundBuild(source, lib, load, opt, large, index, claimed=True)


class NativeFunction:
    """A compiled CasADi function called directly through ctypes.

    CasADi's Python call converts every argument to a DM and back (tens of microseconds); this
    calls the generated C entry point with preallocated buffers (about a microsecond), and
    releases the GIL during the call, so threads evaluate batches on several cores.  Inputs and
    outputs must be dense; matrices are column-major (CasADi's order).
    """

    def __init__(self, lib: Path, f: ca.Function | str):
        """``f``: the function (its shapes are checked against it), or the name of one the library
        exports (its shapes read from the library's own sparsity functions: no graph needed)."""
        import ctypes

        self._ct = ctypes
        self.library = Path(lib)
        self._lib = ctypes.CDLL(str(lib))
        if isinstance(f, str):
            self.name = f
            self.in_shapes, self.out_shapes = _exported_shapes(self._lib, f)
        else:
            self.name = f.name()
            for i in range(f.n_in()):
                if not f.sparsity_in(i).is_dense():
                    raise ValueError(f"{self.name}: input {i} is not dense")
            for i in range(f.n_out()):
                if not f.sparsity_out(i).is_dense():
                    raise ValueError(f"{self.name}: output {i} is not dense")
            self.in_shapes = [f.size_in(i) for i in range(f.n_in())]
            self.out_shapes = [f.size_out(i) for i in range(f.n_out())]
        fn = getattr(self._lib, self.name)
        dp = ctypes.POINTER(ctypes.c_double)
        fn.argtypes = [ctypes.POINTER(dp), ctypes.POINTER(dp), ctypes.POINTER(ctypes.c_longlong), dp, ctypes.c_int]
        fn.restype = ctypes.c_int
        self._fn = fn
        sizes = [ctypes.c_longlong() for _ in range(4)]
        getattr(self._lib, f"{self.name}_work")(*[ctypes.byref(s) for s in sizes])
        self._sizes = [s.value for s in sizes]
        import threading

        self._local = threading.local()

    def _buffers(self):
        b = getattr(self._local, "b", None)
        if b is None:
            ct = self._ct
            n_arg, n_res, n_iw, n_w = self._sizes
            dp = ct.POINTER(ct.c_double)
            ins = [np.zeros(r * c) for r, c in self.in_shapes]
            # the outputs are views of one buffer, so that a call copies them out at once
            sizes = [r * c for r, c in self.out_shapes]
            whole = np.zeros(max(sum(sizes), 1))
            bounds = np.cumsum([0, *sizes])
            outs = [whole[a:b] for a, b in zip(bounds[:-1], bounds[1:])]
            arg = (dp * max(n_arg, 1))(*[x.ctypes.data_as(dp) for x in ins])
            res = (dp * max(n_res, 1))(*[x.ctypes.data_as(dp) for x in outs])
            iw = np.zeros(max(n_iw, 1), dtype=np.int64)
            w = np.zeros(max(n_w, 1))
            b = (ins, whole, bounds.tolist(), arg, res, iw.ctypes.data_as(ct.POINTER(ct.c_longlong)),
                 w.ctypes.data_as(dp), iw, w, outs)
            self._local.b = b
        return b

    def __call__(self, *inputs) -> list[np.ndarray]:
        """Evaluate; returns copies of the outputs as flat column-major arrays."""
        ins, whole, bounds, arg, res, iw_p, w_p = self._buffers()[:7]
        for buf, x in zip(ins, inputs):
            buf[:] = x if np.ndim(x) < 2 else np.ravel(x, order="F")
        if self._fn(arg, res, iw_p, w_p, 0) != 0:
            raise RuntimeError(f"{self.name}: evaluation failed")
        out = whole.copy()
        return [out[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


def _exported_shapes(handle, name: str) -> tuple[list[tuple[int, int]], list[tuple[int, int]]]:
    """(input shapes, output shapes) of the function ``name`` of a loaded CasADi-generated library,
    from its ``<name>_n_in``/``_sparsity_in`` exports; ValueError unless every one is dense."""
    import ctypes

    shapes = []
    for side in ("in", "out"):
        count = getattr(handle, f"{name}_n_{side}")
        count.restype = ctypes.c_longlong
        sparsity = getattr(handle, f"{name}_sparsity_{side}")
        sparsity.restype, sparsity.argtypes = ctypes.POINTER(ctypes.c_longlong), [ctypes.c_longlong]
        found = []
        for i in range(count()):
            sp = sparsity(i)
            rows, cols = sp[0], sp[1]
            # CasADi writes a dense pattern compactly as {rows, cols, 1}; else colind[cols] is its nonzeros
            if not (sp[2] == 1 or sp[2 + cols] == rows * cols):
                raise ValueError(f"{name}: {side}put {i} is not dense")
            found.append((int(rows), int(cols)))
        shapes.append(found)
    return shapes[0], shapes[1]


def native(functions: Sequence[ca.Function], tag: str, **kw) -> dict[str, "NativeFunction"] | None:
    """Like :func:`compiled` but callable through ctypes (see :class:`NativeFunction`)."""
    def load(lib):
        require_symbols(lib, [n for f in functions for n in (f.name(), f"{f.name()}_work")])
        return {f.name(): NativeFunction(lib, f) for f in functions}

    return _loaded(functions, tag, load, **kw)


def recipe_key(recipe: str, **options) -> str:
    """The 20-digit key of a library by what its functions are made from (``recipe``, e.g. hashes
    of the source that builds them) and how they are compiled (``options``, CasADi's version)."""
    h = hashlib.sha256(ca.__version__.encode())
    h.update(repr(sorted(options.items())).encode())
    h.update(recipe.encode())
    return h.hexdigest()[:20]


def _by_index(index: Path, tag: str, names: Sequence[str]) -> "dict[str, NativeFunction] | None":
    """The functions ``names`` of the library a recipe's ``index`` names, when it names one of this
    cache that is intact; else None (then it is built again)."""
    if not index.is_file():
        return None
    check_cached(index)                  # another user's index could name a library of theirs
    name = index.read_text().strip()
    lib = index.parent / name
    if not re.fullmatch(re.escape(tag) + r"_[0-9a-f]{20}\.so", name) or damage(lib) is not None:
        return None
    try:
        return {n: NativeFunction(lib, n) for n in names}
    except (OSError, AttributeError, ValueError) as exc:      # AttributeError: a missing export
        log.info("compiled library %s (index %s): %s; building it again", lib, index.name, exc)
        return None


def native_by_recipe(build: Callable[[], Sequence[ca.Function]], names: Sequence[str], tag: str, recipe: str,
                     **kw) -> dict[str, "NativeFunction"] | None:
    """:func:`native` of the functions ``build()`` makes, found again by their ``recipe`` without
    building them: the library a first call compiles (keyed as always by the functions' own
    serialisation) is recorded under :func:`recipe_key` in an index file ``<tag>_<key>.index``
    beside it, and later calls load the named functions (``names``) from the library that names,
    once its bytes match their recorded hash.  Building a step's graph and serialising it for its
    key took most of a warm command's second; a library found by recipe needs neither.

    ``recipe`` must change whenever the functions would: hash the source of everything that builds
    them (:func:`stepmap.optim.core.step_map.StepMap.recipe` does).  The index only names a file
    of the cache, which is verified as every library is; a damaged or stale entry is rebuilt.
    """
    if not jit_enabled():
        return native(build(), tag, **kw)
    index = cache_folder() / f"{tag}_{recipe_key(recipe, **kw)}.index"
    found = _by_index(index, tag, names)
    if found is not None:
        return found
    functions = build()
    if [f.name() for f in functions] != list(names):
        raise ValueError(f"native_by_recipe: built {[f.name() for f in functions]}, named {list(names)}")
    out = native(functions, tag, **kw)
    if out is not None:
        write_text(index, next(iter(out.values())).library.name + "\n", PRIVATE)
    return out


def nlp_library_key(solver: ca.Function, plugin: str, opt: str) -> str:
    """The 20-digit key of the library of an NLP solver's functions: a hash of what its C is
    generated from (``solver.generate_dependencies``: the oracle ``nlp`` and every function the
    solver derived from it, by their serialisation), the C generator's options
    (:data:`CODEGEN_OPTIONS`), the C compiler's ``opt``, the ``plugin`` it is loaded into and
    CasADi's version.

    The solver's options enter only through the functions they change (an exact or a
    limited-memory Hessian, ``expand``, a given ``hess_lag``), so that options of the iterations
    alone (``ipopt.max_iter``, ``ipopt.tol``, ``ipopt.print_level``, ...) never compile the same C
    again.

    Raises
    ------
    RuntimeError
        A function cannot be serialised (a Python callback in the NLP): it has no C either.

    Examples
    --------
    >>> import casadi as ca
    >>> x = ca.MX.sym("x", 2)
    >>> nlp = {"x": x, "f": ca.sumsqr(x - 1)}
    >>> quiet = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"}
    >>> a = ca.nlpsol("a", "ipopt", nlp, {**quiet, "ipopt.max_iter": 1})
    >>> b = ca.nlpsol("b", "ipopt", nlp, {**quiet, "ipopt.tol": 1e-3})
    >>> nlp_library_key(a, "ipopt", "-O1") == nlp_library_key(b, "ipopt", "-O1")
    True
    >>> c = ca.nlpsol("c", "ipopt", nlp, {**quiet, "ipopt.hessian_approximation": "limited-memory"})
    >>> nlp_library_key(c, "ipopt", "-O1") == nlp_library_key(a, "ipopt", "-O1")
    False
    """
    functions = [solver.oracle(), *(solver.get_function(n) for n in sorted(solver.get_function()))]
    packed = ca.StringSerializer()
    packed.pack(functions)      # one stream: what the functions share (the oracle's graph) is written once
    h = hashlib.sha256(ca.__version__.encode())
    h.update(repr((plugin, opt, sorted(CODEGEN_OPTIONS.items()), [f.name() for f in functions])).encode())
    h.update(packed.encode().encode())
    return h.hexdigest()[:20]


def compiled_nlpsol(name: str, plugin: str, nlp: dict, options: dict, tag: str, opt: str = "-O1",
                    background: bool = False):
    """``casadi.nlpsol`` whose NLP functions (objective, constraints and the derivatives the
    solver needs) are compiled C from the cache (built on first use, keyed by
    :func:`nlp_library_key`: by the functions the C is generated from, not by the solver's
    options, so that solves with other iteration limits, tolerances or print levels share one
    library, ``options`` given to the solver loaded from it); the interpreted solver without a
    compiler or if compiling fails.

    With ``background`` (and :func:`compile_in_background`) an NLP missing from the cache does not
    wait for gcc: an :class:`UpgradingSolver` solves interpreted while a :class:`BackgroundBuild`
    compiles it, and switches to the compiled solver for the solves after; a solver of the same
    C made while that build runs (other options) starts no other: it solves interpreted too and
    upgrades when that build is done (:class:`LoadWhenBuilt`)."""
    solver = ca.nlpsol(name, plugin, nlp, options)
    if not jit_enabled():
        return solver
    try:
        key = nlp_library_key(solver, plugin, opt)
    except RuntimeError as exc:                     # a Python callback in the NLP: neither a key nor C
        log.warning("the NLP %s cannot be compiled (%s); using interpreted CasADi functions", tag,
                    str(exc).splitlines()[0][:120])
        return solver
    lib = cache_folder() / f"{tag}_{key}.so"

    def load(path: Path):
        return ca.nlpsol(name, plugin, str(path), options)

    def generate(folder: Path) -> Path:
        cwd = os.getcwd()
        try:
            os.chdir(folder)
            return folder / solver.generate_dependencies(f"{lib.stem}.c", CODEGEN_OPTIONS)
        finally:
            os.chdir(cwd)

    def build() -> bool:
        with tempfile.TemporaryDirectory() as tmp:
            _compile(generate(Path(tmp)), lib, opt, large_c_bytes=2**62)
        record_library_hash(lib)
        return True

    if not lib.exists():
        if background and compile_in_background():
            building = _nlp_builds.get(lib)
            if building is not None and not building.failed:    # this C is compiling for other options
                return UpgradingSolver(solver, LoadWhenBuilt(building, load))
            build_now = BackgroundBuild(generate(Path(tempfile.mkdtemp(prefix="stepmap-build-"))), lib, load, opt, 2**62)
            _nlp_builds[lib] = build_now
            return UpgradingSolver(solver, build_now)
        try:
            build()
        except (OSError, subprocess.CalledProcessError) as exc:
            log.warning("compiling the NLP %s failed (%s); using interpreted CasADi functions", tag, exc)
            return solver
    return load_verified(lib, load, build)


#: the NLP libraries this process compiles in the background, by path: a solver of the same C
#: with other options waits for that build (:class:`LoadWhenBuilt`) instead of starting another
_nlp_builds: dict[Path, BackgroundBuild] = {}


class LoadWhenBuilt:
    """``load`` of the library a :class:`BackgroundBuild` of this process is compiling for another
    loader (an NLP solver of the same C with other options); asked like the build itself."""

    def __init__(self, build: BackgroundBuild, load: Callable[[Path], T]):
        self._build, self._load, self._loaded, self.failed = build, load, None, False

    def result(self, wait: bool = False):
        """The loaded functions once the build is done (None while compiling, or when it failed)."""
        if self._loaded is not None or self.failed:
            return self._loaded
        if self._build.result(wait) is None:
            self.failed = self._build.failed
            return None
        try:
            self._loaded = load_verified(self._build.lib, self._load, lambda: False)
        except CompiledLibraryError as exc:
            self.failed = True
            log.warning("%s; its functions stay interpreted", exc)
        return self._loaded


class UpgradingSolver:
    """An NLP solver that solves interpreted until its compiled twin (a :class:`BackgroundBuild`)
    is there, then compiled; called and asked for ``stats()`` like a CasADi solver."""

    def __init__(self, interpreted: ca.Function, build: "BackgroundBuild | LoadWhenBuilt"):
        self._interpreted = self._solver = self._last = interpreted
        self._build = build

    @property
    def compiled(self) -> bool:
        """Whether the solves run compiled now."""
        self._upgrade(False)
        return self._solver is not self._interpreted

    def _upgrade(self, wait: bool) -> None:
        if self._build is not None:
            out = self._build.result(wait)
            if out is not None:
                self._solver = out
            if out is not None or self._build.failed:
                self._build = None

    def wait(self) -> None:
        """Wait for the compiled solver (if it is being compiled)."""
        self._upgrade(True)

    def __call__(self, **kwargs):
        self._upgrade(False)
        self._last = self._solver
        return self._solver(**kwargs)

    def stats(self) -> dict:
        return self._last.stats()


if __name__ == "__main__":        # the process of a BackgroundBuild
    sys.exit(_build_process(sys.argv[1:]))
