"""Load a generated model; parameter, control and state vectors by name; input validation."""

from __future__ import annotations

import importlib
import json
import math
from dataclasses import dataclass, field
from functools import cached_property, lru_cache
from importlib import resources
from typing import Mapping, Sequence

import numpy as np

from ...failures import Failure



@dataclass(frozen=True)
class Quantity:
    name: str
    default: float | None
    units: str
    lower: float
    upper: float
    doc: str


def _quantities(items) -> tuple[Quantity, ...]:
    out = []
    for q in items:
        lo, hi = q["bounds"]
        out.append(Quantity(q["name"], q.get("default", q.get("guess")), q["units"], -math.inf if lo is None else float(lo),
                            math.inf if hi is None else float(hi), q["doc"]))
    return tuple(out)


@dataclass(frozen=True)
class Model:
    """A generated model: metadata plus its CasADi functions (``functions[name]``)."""

    name: str
    module: str
    meta: dict
    functions: dict = field(repr=False, compare=False)

    @cached_property
    def formulation_hash(self) -> str:
        return self.meta["formulation_hash"]

    @cached_property
    def parameters(self) -> tuple[Quantity, ...]:
        return _quantities(self.meta["parameters"])

    @cached_property
    def controls(self) -> tuple[Quantity, ...]:
        return _quantities(self.meta["controls"])

    @cached_property
    def section(self) -> tuple[Quantity, ...]:
        return _quantities(self.meta["section"])

    @cached_property
    def parameter_names(self) -> tuple[str, ...]:
        return tuple(q["name"] for q in self.meta["parameters"])

    @cached_property
    def control_names(self) -> tuple[str, ...]:
        return tuple(q["name"] for q in self.meta["controls"])

    @cached_property
    def state_names(self) -> tuple[str, ...]:
        """Names of the section coordinates (the step map's state)."""
        return tuple(q["name"] for q in self.meta["section"])

    @cached_property
    def output_names(self) -> tuple[str, ...]:
        return tuple(o["name"] for o in self.meta["outputs"])

    @cached_property
    def state_guess(self) -> np.ndarray:
        """The model's starting guess for fixed-point searches (not a result)."""
        return np.array([q["guess"] for q in self.meta["section"]], dtype=float)

    @cached_property
    def phase_names(self) -> tuple[str, ...]:
        return tuple(ph["name"] for ph in self.meta["phases"])

    @cached_property
    def nx(self) -> int:
        return len(self.meta["section"])

    @cached_property
    def nu(self) -> int:
        return len(self.meta["controls"])

    @cached_property
    def np(self) -> int:
        return len(self.meta["parameters"])

    # -- vectors by name -----------------------------------------------------------------
    def parameter_vector(self, values: Mapping[str, float] | None = None, **overrides: float) -> np.ndarray:
        """Defaults, overridden by name; unknown names, non-finite or out-of-bounds values raise."""
        merged = dict(values or {}, **overrides)
        return self._vector("parameter", self.parameters, merged, use_defaults=True)

    def control_vector(self, values: Mapping[str, float] | None = None, **overrides: float) -> np.ndarray:
        merged = dict(values or {}, **overrides)
        return self._vector("control", self.controls, merged, use_defaults=True)

    def state_vector(self, values: Mapping[str, float] | Sequence[float] | np.ndarray) -> np.ndarray:
        """A section state from a mapping (every name required) or a sequence in order."""
        if isinstance(values, Mapping):
            return self._vector("state", self.section, dict(values), use_defaults=False)
        return self.as_vector("state", values, self.nx)

    def _vector(self, kind, quantities, values: dict, use_defaults: bool) -> np.ndarray:
        names = [q.name for q in quantities]
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise ValueError(f"{self.name}: unknown {kind} name(s) {unknown}; allowed: {names}")
        out = np.empty(len(quantities))
        for i, q in enumerate(quantities):
            if q.name in values:
                v = values[q.name]
            elif use_defaults:
                v = q.default
            else:
                raise ValueError(f"{self.name}: {kind} {q.name!r} is required (give all of {names})")
            v = _finite_float(f"{kind} {q.name}", v)
            if kind == "parameter" and not (q.lower <= v <= q.upper):
                raise ValueError(f"{self.name}: parameter {q.name} = {v} outside its range [{q.lower}, {q.upper}]")
            out[i] = v
        return out

    def section_point(self, values, what: str = "state") -> np.ndarray:
        """A section state (mapping or sequence) inside the model's domain; ValueError naming
        ``what`` and the coordinate otherwise (NaN included)."""
        try:
            v = self.state_vector(values) if isinstance(values, Mapping) else self.as_vector("state", values, self.nx)
        except ValueError as exc:
            raise ValueError(f"{what}: {exc}") from None
        for q, xi in zip(self.section, v):
            if not (np.isfinite(xi) and q.lower <= xi <= q.upper):
                raise ValueError(f"{what}: {q.name} = {xi} is outside the model's domain [{q.lower}, {q.upper}]")
        return v

    def as_vector(self, what: str, values, n: int) -> np.ndarray:
        """A float vector of length n; raises naming ``what`` on the wrong shape (NaN passes:
        a step with non-finite input reports ``Failure.NON_FINITE_INPUT``)."""
        if isinstance(values, np.ndarray) and values.dtype == float and values.shape == (n,):
            return values
        arr = np.asarray(values, dtype=float)
        if arr.shape != (n,):
            raise ValueError(f"{self.name}: {what} must have {n} entries "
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
        return [int(Failure[n]) for n in names]


def _finite_float(what: str, v) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a number, got {v!r}") from None
    if not math.isfinite(f):
        raise ValueError(f"{what} must be finite, got {f}")
    return f


def model_names() -> tuple[str, ...]:
    """Every generated model (from MANIFEST.json)."""
    return tuple(sorted({e["model"] for e in manifest()["models"].values()}))


def module_name(name: str, **options: str) -> str:
    """The generated module of model ``name`` with ``options`` (MANIFEST.json lists them)."""
    entries = manifest()["models"]
    if name not in model_names():
        raise ValueError(f"unknown model {name!r}; known models: {', '.join(model_names())}")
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
    raise ValueError(f"{name}: unsupported options {options}; generated variants: {allowed or 'none'}")


def _defaults(module: str) -> dict:
    return dict(_load(module)[0]["options"])


@lru_cache(maxsize=1)
def manifest() -> dict:
    """generated/MANIFEST.json."""
    return json.loads(resources.files("stepmap.generated").joinpath("MANIFEST.json").read_text())


@lru_cache(maxsize=None)
def _load(module: str) -> tuple[dict, dict]:
    mod = importlib.import_module(f"stepmap.generated.{module}")
    return mod.META, mod.build()


def load_model(name: str, **options: str) -> Model:
    """The generated model ``name`` (e.g. ``load_model("hopper", switch="ldot")``)."""
    module = module_name(name, **options)
    meta, functions = _load(module)
    return Model(name=name, module=module, meta=meta, functions=functions)

