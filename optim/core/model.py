"""A generated model: its META and CasADi functions, vectors by name, declared defaults, input checks.

:class:`GeneratedModel` is what optim computes on (the symbolic layer's frozen declaration is
``stepmap.symbolic.Model``; ``stepmap.load_model`` turns one into the other).  :func:`generated_model`
is the one place that turns "a built-in name, a generated model, a generated module or anything
holding a ``.model``" into a :class:`GeneratedModel`.
"""

from __future__ import annotations

import importlib
import json
import math
import os
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from typing import Mapping, Sequence

import numpy as np

from ...errors import DamagedFileError, InputError
from ...failures import Failure
from ...meta import MODEL_CODES_START, DeclaredQuantity, DeclaredSwitch, ModelMeta
from ..infra import registry
from ..infra.registry import ModelKey
from .inputs import check_controls, check_parameters, real_array

@dataclass(frozen=True)
class ModelDefaults:
    """Numerical defaults a model declares (``ModelBuilder.defaults``, META's
    :class:`~stepmap.meta.DeclaredDefaults`) resolved for generic code: control and state ranges
    completed by the controls' and states' bounds, S in the order of the section states.

    Attributes
    ----------
    control_ranges : dict
        Control name -> (low, high) for optimisers; the declared control bounds where not given.
    path_bounds : dict
        Output name -> upper bound along the step (e.g. the hopper's leg force ``F_max``).
    cost : str or None
        The output an OCLF step minimises by default (eqs 4.6, 5.4).
    S : tuple of float or None
        Diagonal of the default Lyapunov weight, one entry per section state (eq 4.7).
    free_controls : tuple of str
        The controls a fixed point solves for by default (empty: the state is solved).
    state_ranges : dict
        Section state name -> (low, high) sampled by default (dataset grids); the declared state
        bounds (possibly infinite) where not given.
    """

    control_ranges: dict
    path_bounds: dict
    cost: str | None
    S: tuple[float, ...] | None
    free_controls: tuple[str, ...]
    state_ranges: dict

    def require(self, what: str, value, model: str):
        """``value`` if given, else this default; ValueError naming ``what`` when neither is."""
        if value is not None:
            return value
        default = getattr(self, what)
        if default is None:
            raise InputError(f"{what}: model {model!r} declares no default {what}; pass {what}=... "
                             f"(or declare it with ModelBuilder.defaults({what}=...))")
        return default


@dataclass(frozen=True)
class GeneratedModel:
    """A generated model: metadata plus its CasADi functions (``functions[name]``).

    Built by :func:`builtin_model`, :func:`generated_model` or :meth:`from_module`, not by hand.
    Vectors by name (:meth:`state_vector`, :meth:`control_vector`, :meth:`parameter_vector`,
    :meth:`named`) and the declared numerical defaults (:attr:`defaults`) are read from ``meta``,
    the module's META parsed and checked once (:class:`stepmap.meta.ModelMeta`).

    Parameters
    ----------
    name : str
        The model's name (e.g. ``"hopper"``).
    module : str
        The generated module's name (a built-in's module in ``stepmap.generated``, e.g.
        ``"hopper_switch_ldot"``; for a user's file the name and a formulation-hash prefix): the
        key of compile and NLP caches.
    meta : stepmap.meta.ModelMeta
        The generated module's ``META``: quantities, phases, events, outputs, options, defaults
        and the formulation hash.
    functions : mapping of str to casadi.Function
        The generated module's ``build()``: its CasADi functions by name (a
        :class:`GeneratedFunctions`, built on first use).
    path : str, optional
        The generated module's file for a model outside the package (None for a built-in).

    See Also
    --------
    stepmap.load_model, builtin_model : make one.
    step_map : its step map.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> m = so.builtin_model("hopper")
    >>> m.nx, m.nu, m.parameter_names[:3]
    (2, 3, ('m', 'l0', 'k'))
    >>> m.state_vector({"xdot": 5.0, "y": 1.3})
    array([5. , 1.3])
    """

    name: str
    module: str
    meta: ModelMeta
    functions: dict = field(repr=False, compare=False)
    path: str | None = None

    @property
    def reference(self) -> str:
        """A string that :func:`generated_model` turns back into this model (picklable, for
        specifications and worker processes): the built-in name, else the generated file."""
        return self.path or self.name

    @classmethod
    def from_module(cls, module) -> "GeneratedModel":
        """The model of a generated module (anything with ``META`` and ``build()``).

        Parameters
        ----------
        module : module
            A module printed by ``stepmap codegen``, imported.

        Returns
        -------
        GeneratedModel
            Named by the model; its ``module`` is the model's name and the first 12 digits of
            its formulation hash (a key for compile and NLP caches).
        """
        raw = getattr(module, "META", None)
        name = getattr(module, "__file__", None) or getattr(module, "__name__", repr(module))
        if not isinstance(raw, dict) or not callable(getattr(module, "build", None)):
            raise InputError(f"model: {name!r} is not a generated module "
                             "(it needs META and build(); write one with `stepmap codegen MODEL --out DIR`)")
        meta = ModelMeta.from_dict(raw, source=str(name))
        path = getattr(module, "__file__", None)
        return cls(name=meta.name, module=f"{meta.name}_{meta.formulation_hash[:12]}", meta=meta,
                   functions=GeneratedFunctions(module.build, path), path=path)

    @property
    def formulation_hash(self) -> str:
        return self.meta.formulation_hash

    @cached_property
    def defaults(self) -> ModelDefaults:
        """The numerical defaults the model declares (see :class:`ModelDefaults`)."""
        d = self.meta.defaults
        ranges = {q.name: (q.lower, q.upper) for q in self.controls}
        ranges.update(d.control_ranges)
        states = {q.name: (q.lower, q.upper) for q in self.section} | dict(d.state_ranges)
        return ModelDefaults(control_ranges=ranges, path_bounds=dict(d.path_bounds), cost=d.cost,
                             S=None if d.S is None else tuple(d.S[n] for n in self.state_names),
                             free_controls=d.free_controls, state_ranges=states)

    @cached_property
    def control_switch(self) -> DeclaredSwitch | None:
        """The control switch the model declares (its measure is the generated function
        ``switch_measure``), or None."""
        return self.meta.control_switch

    @cached_property
    def cycle_conditions(self) -> tuple[str, ...]:
        """What a valid cycle of this model is, one doc per condition the model declares
        (``ModelBuilder.cycle_condition``; generated function ``cycle_conditions``, each entry >= 0
        at a valid fixed point); empty when any fixed point is one."""
        return self.meta.cycle_conditions

    @cached_property
    def failure_names(self) -> dict[int, str]:
        """Code -> name of every failure a step of this model can report (built-in and declared)."""
        names = {int(f): f.name for f in Failure}
        names.update({c.code: c.name for c in self.meta.failure_codes})
        return names

    @cached_property
    def declared_failures(self) -> tuple[str, ...]:
        """The names of every failure a step of this model can end with, in the order of the step
        (entry, each phase's path, time limit and end, exit), then ``NON_FINITE_INPUT``."""
        names = list(self.meta.entry_failures)
        for ph in self.meta.phases:
            names += ph.path_failures
            if ph.is_numeric:
                names.append(ph.timeout_failure)
            names += ph.transition_failures
        names += list(self.meta.exit_failures) + [Failure.NON_FINITE_INPUT.name]
        return tuple(dict.fromkeys(n for n in names if n != Failure.NONE.name))

    def failure(self, code: int) -> "Failure | ModelFailure":
        """The failure with integer ``code``: a built-in :class:`Failure` or a :class:`ModelFailure`."""
        code = int(code)
        if code < MODEL_CODES_START:
            return Failure(code)
        if code not in self.failure_names:
            raise InputError(f"{self.name}: unknown failure code {code}; known: {self.failure_names}")
        return ModelFailure(code, self.failure_names[code])

    @property
    def parameters(self) -> tuple[DeclaredQuantity, ...]:
        return self.meta.parameters

    @property
    def controls(self) -> tuple[DeclaredQuantity, ...]:
        return self.meta.controls

    @property
    def section(self) -> tuple[DeclaredQuantity, ...]:
        return self.meta.section

    @cached_property
    def parameter_names(self) -> tuple[str, ...]:
        return self.meta.parameter_names

    @cached_property
    def control_names(self) -> tuple[str, ...]:
        return self.meta.control_names

    @cached_property
    def state_names(self) -> tuple[str, ...]:
        """Names of the section coordinates (the step map's state)."""
        return self.meta.state_names

    @cached_property
    def output_names(self) -> tuple[str, ...]:
        return self.meta.output_names

    @cached_property
    def state_guess(self) -> np.ndarray:
        """The model's starting guess for fixed-point searches (not a result)."""
        return np.array([np.nan if q.default is None else q.default for q in self.section], dtype=float)

    @cached_property
    def phase_names(self) -> tuple[str, ...]:
        return self.meta.phase_names

    @property
    def nx(self) -> int:
        return len(self.meta.section)

    @property
    def nu(self) -> int:
        return len(self.meta.controls)

    @property
    def np(self) -> int:
        return len(self.meta.parameters)

    # -- vectors by name -----------------------------------------------------------------
    def parameter_vector(self, values: Mapping[str, float] | None = None, **overrides: float) -> np.ndarray:
        """Defaults, overridden by name; unknown names, non-finite or out-of-bounds values raise."""
        merged = dict(values or {}, **overrides)
        return self._vector("parameter", self.parameters, merged, use_defaults=True)

    def control_vector(self, values: Mapping[str, float] | None = None, **overrides: float) -> np.ndarray:
        """Defaults, overridden by name; unknown names, non-finite values or values outside a
        control's declared bounds raise."""
        merged = dict(values or {}, **overrides)
        return self._vector("control", self.controls, merged, use_defaults=True)

    def state_vector(self, values: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
        """A section state from a mapping (every name required) or a sequence in order (no domain
        check: see :meth:`section_point`)."""
        if isinstance(values, Mapping):
            return self._vector("state", self.section, dict(values), use_defaults=False)
        return self.as_vector("state", values, self.nx)

    def _vector(self, kind, quantities, values: dict, use_defaults: bool) -> np.ndarray:
        names = [q.name for q in quantities]
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise InputError(f"{self.name}: unknown {kind} name(s) {unknown}; allowed: {names}")
        out = np.empty(len(quantities))
        for i, q in enumerate(quantities):
            if q.name in values:
                v = values[q.name]
            elif use_defaults:
                v = q.default
            else:
                raise InputError(f"{self.name}: {kind} {q.name!r} is required (give all of {names})")
            out[i] = _finite_float(f"{kind} {q.name}", v)
        if kind == "parameter":
            return check_parameters(self.name, quantities, out)
        return check_controls(self.name, quantities, out) if kind == "control" else out

    def section_point(self, values, what: str = "state") -> np.ndarray:
        """A section state (mapping or sequence) inside the model's domain; ValueError naming
        ``what`` and the coordinate otherwise (NaN included)."""
        try:
            v = self.state_vector(values) if isinstance(values, Mapping) else self.as_vector("state", values, self.nx)
        except ValueError as exc:
            raise InputError(f"{what}: {exc}") from None
        for q, xi in zip(self.section, v):
            if not (np.isfinite(xi) and q.lower <= xi <= q.upper):
                raise InputError(f"{what}: {q.name} = {xi} is outside the model's domain [{q.lower}, {q.upper}]")
        return v

    def as_vector(self, what: str, values, n: int) -> np.ndarray:
        """A real float vector of length n; raises naming ``what`` on the wrong shape or complex
        or non-numeric entries (:func:`~stepmap.optim.core.inputs.real_array`; NaN passes: a
        step with non-finite input reports ``Failure.NON_FINITE_INPUT``)."""
        if isinstance(values, np.ndarray) and values.dtype == float and values.shape == (n,):
            return values
        arr = real_array(f"{self.name}: {what}", values, self._names_of(what))
        if arr.shape != (n,):
            raise InputError(f"{self.name}: {what} must have {n} entries "
                             f"({', '.join(self._names_of(what)) or 'none'}), got shape {arr.shape}")
        return arr

    def _names_of(self, what: str) -> tuple[str, ...]:
        return {"state": self.state_names, "controls": self.control_names, "control": self.control_names,
                "parameters": self.parameter_names, "parameter": self.parameter_names}.get(what, ())

    def named(self, kind: str, vector: Sequence[float]) -> dict[str, float]:
        names = {"state": self.state_names, "control": self.control_names, "parameter": self.parameter_names,
                 "output": self.output_names}[kind]
        return dict(zip(names, map(float, vector)))

    def failure_codes(self, names: Sequence[str]) -> list[int]:
        codes = {v: k for k, v in self.failure_names.items()}
        return [codes[n] for n in names]


class ModelFailure(int):
    """A failure code a model declares itself (``ModelBuilder.failure_code``), beside the built-in
    :class:`~stepmap.failures.Failure`: an ``int`` (``>= 100``) with a ``name``, so a result's
    ``failure.name`` and ``failure == Failure.NONE`` read the same for both kinds."""

    name: str

    def __new__(cls, code: int, name: str):
        obj = super().__new__(cls, code)
        obj.name = name
        return obj

    def __getnewargs__(self):
        return int(self), self.name

    def __repr__(self) -> str:
        return f"<ModelFailure.{self.name}: {int(self)}>"


def _finite_float(what: str, v) -> float:
    if isinstance(v, (complex, np.complexfloating)):
        raise InputError(f"{what} must be a real number, got {v!r}")
    if isinstance(v, (str, bytes)):
        raise InputError(f"{what} must be a number, got the text {v!r} (text is not converted)")
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise InputError(f"{what} must be a number, got {v!r}") from None
    if not math.isfinite(f):
        raise InputError(f"{what} must be finite, got {f}")
    return f


def model_names() -> tuple[str, ...]:
    """The names of every built-in generated model (from ``generated/MANIFEST.json``), sorted.

    Returns
    -------
    tuple of str

    See Also
    --------
    builtin_model : loads one of them.
    stepmap.load_model : loads a built-in or a user's model.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> so.model_names()
    ('compass_gait', 'hopper', 'hopper_nondim', 'kuo_walker', 'simplest_walker')
    """
    return tuple(sorted({e["model"] for e in manifest()["models"].values()}))


def module_name(name: str, **options: str) -> str:
    """The generated module of model ``name`` with ``options`` (MANIFEST.json lists them)."""
    entries = manifest()["models"]
    if name not in model_names():
        raise InputError(f"unknown model {name!r}; known models: {', '.join(model_names())}")
    wanted = {k: str(v) for k, v in options.items()}
    candidates = {m: e["options"] for m, e in entries.items() if e["model"] == name}
    for module, opts in sorted(candidates.items(), key=lambda kv: len(kv[1])):
        # options left out take the model's defaults, which is the variant without them
        if all(k in opts and str(opts[k]) == v for k, v in wanted.items()) and all(k in wanted for k in opts):
            return module
    for module, opts in candidates.items():
        if not opts and _defaults(module).items() >= wanted.items():
            return module
    allowed = [o for o in candidates.values() if o]
    raise InputError(f"{name}: unsupported options {options}; generated variants: {allowed or 'none'}")


def _defaults(module: str) -> dict:
    return dict(_load(module)[0].options)


@lru_cache(maxsize=1)
def manifest() -> dict:
    """generated/MANIFEST.json (read beside the package's ``generated/__init__.py``:
    ``importlib.resources`` would import its zip readers for every command, for a plain file)."""
    folder = os.path.dirname(importlib.import_module("stepmap.generated").__file__)
    with open(os.path.join(folder, "MANIFEST.json"), encoding="utf-8") as fh:
        return json.load(fh)


class GeneratedFunctions(Mapping):
    """A generated module's CasADi functions by name, built by its ``build()`` on first use (about
    0.1 s for a hopper): a step whose compiled library the cache holds needs only the module's META.

    Attributes
    ----------
    source : str or None
        The file of the module the functions come from (part of a compiled step's recipe,
        :meth:`stepmap.optim.core.step_map.StepMap.recipe`).
    """

    def __init__(self, build, source: str | None):
        self._build, self.source, self._functions = build, source, None

    def _all(self) -> dict:
        if self._functions is None:
            self._functions = self._build()
        return self._functions

    def __getitem__(self, name: str):
        return self._all()[name]

    def __iter__(self):
        return iter(self._all())

    def __len__(self) -> int:
        return len(self._all())


def _load(module: str) -> tuple[ModelMeta, GeneratedFunctions]:
    """META (parsed and checked) and the functions of the built-in generated module ``module``
    (imported once per process; the functions built on first use)."""
    key = ModelKey(module, manifest()["models"][module]["formulation_hash"])

    def build():
        mod = importlib.import_module(f"stepmap.generated.{module}")
        return (ModelMeta.from_dict(mod.META, source=f"stepmap.generated.{module}"),
                GeneratedFunctions(mod.build, getattr(mod, "__file__", None)))
    return registry.get("generated_module", key, (), build)


def builtin_model(name: str, **options: str) -> GeneratedModel:
    """The built-in generated model ``name`` (e.g. ``builtin_model("hopper", switch="ldot")``).

    ``stepmap.load_model`` also reaches models in a user's files.

    Parameters
    ----------
    name : str
        One of :func:`model_names`.
    **options : str
        Formulation options of a generated variant (``MANIFEST.json`` lists them, e.g.
        ``switch="ldot"``); options left out take the model's defaults.

    Returns
    -------
    GeneratedModel
        Its ``module`` names the variant; the generated module is imported once per process.

    Raises
    ------
    ValueError
        An unknown model name, or options no generated variant has.

    See Also
    --------
    model_names : the names.
    step_map : the step map of a model.
    stepmap.load_model : the same, for a user's model too.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> m = so.builtin_model("hopper")
    >>> m.state_names, m.control_names
    (('xdot', 'y'), ('theta', 'Pb', 'Pt'))
    >>> so.builtin_model("hopper", switch="ldot").module
    'hopper_switch_ldot'
    """
    module = module_name(name, **options)
    meta, functions = _load(module)
    return GeneratedModel(name=name, module=module, meta=meta, functions=functions)


def import_file(path, reuse: bool = False):
    """Import a Python file as a module of its own (its folder is not put on sys.path).

    Parameters
    ----------
    path : path-like
        The file.
    reuse : bool
        Return the module imported before from this path (for generated modules, whose file name
        carries the formulation hash); otherwise the file is executed afresh (it may have changed).

    Returns
    -------
    module
    """
    import importlib.util
    import sys
    import zlib
    from pathlib import Path

    path = Path(path).resolve()
    name = f"stepmap_file_{path.stem}_{zlib.crc32(str(path).encode()):08x}"
    if reuse and name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise InputError(f"model: cannot import {path} as Python")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module


def _check_recorded(path) -> None:
    """A generated module the compile cache wrote (a ``.sha256`` beside it) is imported only when
    it is the user's own file and whole; DamagedFileError (or UnsafeFileError) naming it
    otherwise.  A module the user generated elsewhere (``stepmap codegen --out``) has no record."""
    from ...files import hash_path, recorded_hash_problem
    from .compile import check_cached

    if not hash_path(path).exists():
        return
    for f in (path, hash_path(path)):
        check_cached(f)
    problem = recorded_hash_problem(path)
    if problem is not None:
        raise DamagedFileError(path, f"{problem}; delete it (loading its model again rewrites it)")


def generated_model(model, **options: str) -> GeneratedModel:
    """Turn ``model`` into a :class:`GeneratedModel`.

    Parameters
    ----------
    model : str, GeneratedModel, generated module, or an object with a ``.model`` (a step map)
        A built-in name (with ``options``) or the path of a generated ``.py`` file (a
        :attr:`GeneratedModel.reference`), an already loaded model, a module printed by
        ``stepmap codegen``, or anything holding a loaded model as ``.model``.
    **options : str
        Formulation options of a built-in variant (see :func:`builtin_model`); only with a
        built-in name.

    Returns
    -------
    GeneratedModel

    Raises
    ------
    ValueError
        For any other object, saying what to pass (a frozen ``stepmap.symbolic`` declaration goes
        through ``stepmap.load_model`` first: optim never imports the symbolic layer); for
        ``options`` with anything but a built-in name; for a ``.py`` path that is not a file.

    See Also
    --------
    builtin_model : a built-in model by name.
    stepmap.load_model : any model, a user's declaration included.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> so.generated_model("simplest_walker").state_names
    ('theta_dot', 'phi', 'phi_dot')
    """
    if isinstance(model, str):
        if model.endswith(".py") and model not in model_names():
            if options:
                raise InputError(f"options {options} apply to a built-in model name only, not to {model}")
            from pathlib import Path

            if not Path(model).is_file():
                raise InputError(f"model: {model!r} is not a file (expected a generated module's .py)")
            _check_recorded(Path(model))
            return GeneratedModel.from_module(import_file(Path(model), reuse=True))
        return builtin_model(model, **options)
    if options:
        raise InputError(f"options {options} apply to a built-in model name only, not to {type(model).__name__}")
    if isinstance(model, GeneratedModel):
        return model
    if isinstance(getattr(model, "model", None), GeneratedModel):
        return model.model
    if hasattr(model, "META") and hasattr(model, "build"):
        return GeneratedModel.from_module(model)
    hint = (" (a frozen stepmap.symbolic model: pass stepmap.load_model(model))"
            if callable(getattr(model, "formulation_hash", None)) else "")
    raise InputError(f"model: expected a built-in model name {model_names()}, a model from stepmap.load_model(...), "
                     f"a generated module or a step map; got {type(model).__name__}{hint}")

