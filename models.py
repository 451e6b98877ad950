"""``stepmap.load_model``: any model -- built-in or a user's own -- as optim's generated model.

The bridge between the layers: it may import both ``stepmap.symbolic`` (to freeze and print a
user's declaration) and ``stepmap.optim`` (whose :class:`~stepmap.optim.core.model.GeneratedModel`
it returns); optim itself never imports sympy.  A *source* is one of

* a built-in model name, e.g. ``"hopper"`` (options such as ``switch="ldot"`` select a variant);
* a Python file with an optional function, ``"path/to/walker.py"`` or ``"path/to/walker.py:build"``;
* an importable module with an optional function, ``"mypkg.walker"`` or ``"mypkg.walker:build"``;
* a frozen declaration (:class:`stepmap.symbolic.Model`), or a function returning one;
* a generated module (printed by ``stepmap codegen MODEL --out DIR``), imported or by its name.

The function (default ``build``) is called with the options and must return the frozen model.
Its CasADi module is printed into the compile cache (``$STEPMAP_CACHE``, default
``~/.cache/stepmap``, folder ``models/``) under the model's name and formulation hash, and reused
whenever the hash matches; a module the user committed (``stepmap codegen --out``) is imported
directly when its path or name is given.
"""

from __future__ import annotations

import importlib
import os
from dataclasses import dataclass
from pathlib import Path


from .errors import InputError

DEFAULT_FUNCTION = "build"
#: how the command line describes a MODEL argument (every command that takes one)
SOURCE_HELP = ("a built-in model (compass_gait, simplest_walker, kuo_walker, hopper, hopper_nondim), a user's "
               "FILE.py[:build] or a MODULE[:build] whose function returns the frozen model")


@dataclass(frozen=True)
class ModelSource:
    """A parsed source text: a file or module and the function in it that builds the model."""

    text: str
    file: Path | None
    module: str | None
    function: str

    @property
    def label(self) -> str:
        """How the source is named in generated headers and messages."""
        return f"{self.file or self.module}:{self.function}"


def parse_source(text: str) -> ModelSource:
    """Split ``file.py[:function]`` or ``pkg.module[:function]``.

    Parameters
    ----------
    text : str
        The source as given on the command line.

    Returns
    -------
    ModelSource
    """
    head, sep, func = text.rpartition(":")
    if not sep or "/" in func or func.endswith(".py"):
        head, func = text, ""
    func = func or DEFAULT_FUNCTION
    if not func.isidentifier():
        raise InputError(f"model: {text!r}: {func!r} is not a function name (expected FILE.py[:FUNCTION] "
                         "or MODULE[:FUNCTION])")
    if head.endswith(".py") or os.sep in head or "/" in head:
        return ModelSource(text, Path(head), None, func)
    return ModelSource(text, None, head, func)


def load_model(source, **options: str):
    """The generated model of ``source`` (see the module docstring for what a source may be).

    Parameters
    ----------
    source : str or path, frozen stepmap.symbolic.Model, callable, module or GeneratedModel
        What to load.
    **options : str
        Built-in variant options (``switch="ldot"``) or keyword arguments of the build function.

    Returns
    -------
    stepmap.optim.core.model.GeneratedModel
        What ``stepmap.optim.step_map`` and every optim function take.

    Raises
    ------
    ValueError
        When the source is none of the above, a file or module does not define the function, or
        the function returns something other than a frozen model; the message names what was
        given and what is expected.

    See Also
    --------
    stepmap.optim.step_map : the step map of the loaded model.
    stepmap.symbolic.ModelBuilder : declares a model of one's own.
    stepmap.optim.builtin_model : a built-in model by name (what a name loads).

    Examples
    --------
    A built-in model by name, and a user's file (its ``build()`` returns the frozen model):

    >>> import stepmap
    >>> stepmap.load_model("hopper").state_names
    ('xdot', 'y')
    >>> from pathlib import Path
    >>> wheel = Path(stepmap.__file__).parent / "examples" / "models" / "rimless_wheel.py"
    >>> model = stepmap.load_model(wheel)
    >>> model.name, model.state_names, model.control_names
    ('rimless_wheel', ('omega',), ('P',))
    """
    from .optim.core.model import GeneratedModel, builtin_model, model_names

    if isinstance(source, os.PathLike):
        source = os.fspath(source)
    if isinstance(source, GeneratedModel):
        return source
    if isinstance(source, str):
        if source in model_names():
            return builtin_model(source, **options)       # without importing SymPy (a second)
        return _from_text(source, options)
    from .symbolic.model import Model

    if isinstance(source, Model):
        return _from_declaration(source, label=f"<{source.name} declared in Python>")
    if hasattr(source, "META") and hasattr(source, "build"):
        return GeneratedModel.from_module(source)
    if callable(source):
        return _from_declaration(_call(source, getattr(source, "__qualname__", repr(source)), options),
                                 label=getattr(source, "__module__", "?") + ":" + getattr(source, "__name__", "?"))
    raise InputError(f"model: expected a built-in name {model_names()}, FILE.py[:FUNCTION], MODULE[:FUNCTION], a "
                     f"frozen stepmap.symbolic.Model or a generated module; got {type(source).__name__}")


def _from_text(text: str, options: dict):
    from .optim.core.model import GeneratedModel

    src = parse_source(text)
    module = _import_source(src)
    if hasattr(module, "META") and hasattr(module, "FORMULATION_HASH"):
        return GeneratedModel.from_module(module)          # a committed generated module
    return _from_declaration(declaration(src, options, module), label=src.label)


def declaration(source: ModelSource | str, options: dict | None = None, module=None):
    """The frozen declaration a file or module source builds (``function(**options)``).

    Parameters
    ----------
    source : ModelSource or str
        Where the model is declared.
    options : dict, optional
        Keyword arguments of the function.
    module : module, optional
        The source's module when already imported.

    Returns
    -------
    stepmap.symbolic.Model
    """
    src = parse_source(source) if isinstance(source, str) else source
    if module is None:
        module = _import_source(src)
    fn = getattr(module, src.function, None)
    if not callable(fn):
        raise InputError(f"model: {src.text!r} defines no function {src.function!r} "
                         f"(expected {src.file or src.module}:FUNCTION returning a frozen stepmap.symbolic.Model)")
    return _call(fn, src.label, options or {})


def _import_source(src: ModelSource):
    """The module of a file or module source; ValueError when there is none."""
    from .optim.core.model import import_file, model_names

    if src.file is not None:
        if not src.file.is_file():
            raise InputError(f"model: {src.text!r} is neither a built-in model {model_names()} nor an existing file "
                             "(expected FILE.py[:FUNCTION] or MODULE[:FUNCTION])")
        return import_file(src.file)
    try:
        return importlib.import_module(src.module)
    except ImportError as exc:
        raise InputError(f"model: {src.text!r} is neither a built-in model {model_names()} nor an importable "
                         f"module ({exc}); expected FILE.py[:FUNCTION] or MODULE[:FUNCTION]") from None


def _call(fn, label: str, options: dict):
    from .symbolic.model import Model

    try:
        model = fn(**options)
    except TypeError as exc:
        raise InputError(f"model: {label}(**{options}) failed: {exc}") from None
    if not isinstance(model, Model):
        raise InputError(f"model: {label} returned {type(model).__name__}, expected a frozen stepmap.symbolic.Model "
                         "(call ModelBuilder.freeze())")
    return model


def generated_path(model) -> Path:
    """Where the cache keeps the generated module of a frozen declaration: by name, formulation
    hash, META schema version (a cache shared by two versions of stepmap keeps one module for
    each) and, for a model with a drawing, a digest of the drawing (which the formulation hash
    leaves out: it changes no number of the step, but it is printed into the module)."""
    import hashlib

    from .meta import SCHEMA_VERSION
    from .optim.core.compile import cache_dir

    drawing = "" if model.drawing is None else "_" + hashlib.sha256(repr(model.drawing).encode()).hexdigest()[:8]
    return cache_dir() / "models" / f"{model.name}_{model.formulation_hash()[:16]}{drawing}_meta{SCHEMA_VERSION}.py"


def _from_declaration(model, label: str):
    """Print ``model`` into the cache unless a module of the same formulation hash is there, then
    import that module."""
    from .optim.core.model import GeneratedModel, import_file
    from .symbolic.codegen import module_source

    path = generated_path(model)
    digest = model.formulation_hash()
    if not (path.exists() and _hash_of(path) == digest):
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(module_source(model, path.stem, source=label))
        tmp.replace(path)
    module = import_file(path, reuse=True)
    if getattr(module, "FORMULATION_HASH", None) != digest:
        raise RuntimeError(f"{path}: formulation hash {getattr(module, 'FORMULATION_HASH', None)} != {digest}")
    return GeneratedModel.from_module(module)


def _hash_of(path: Path) -> str | None:
    """The FORMULATION_HASH line of a generated module, without importing it."""
    for line in path.read_text().splitlines()[:40]:
        if line.startswith("FORMULATION_HASH = "):
            return line.split("=", 1)[1].strip().strip("'\"")
    return None


__all__ = ["load_model", "declaration", "parse_source", "ModelSource", "generated_path"]
