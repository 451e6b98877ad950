"""``stepmap check``: the generated step map of a model against an independent simulation of its declaration.

A bridge between the layers (like :mod:`stepmap.models`): the generated map comes from
``stepmap.optim`` (CasADi, fixed-step RK8 with located events, compiled C), the reference from
:mod:`stepmap.symbolic.simulate` (the SymPy declaration lambdified to NumPy, scipy's adaptive
DOP853 with event-dense location, no CasADi in the loop).  Both take the same states and
controls, sampled in the model's declared ranges (seeded), and :func:`check_model` reports the
largest differences of the next state, the phase durations and the outputs, the samples whose
failure codes disagree, and the grazes either side saw.

Tolerance: a difference counts against ``tol`` (default 1e-6) relative to the size of its
quantity over the samples: a state coordinate to the largest magnitude it takes (start or next
state), a phase's duration to the longest step, an output to its largest magnitude; a quantity
whose magnitude stays below ``SIZE_FLOOR`` at every sample is zero up to rounding (such as the
length of a step that ends where it began) and its difference counts as it is.  The check
passes when no failure code disagrees, every relative difference is within ``tol``, at least one
sample steps successfully on both sides, and the generated module was printed from this very
declaration (same formulation hash).

Usable in a user's own test suite::

    import stepmap

    def test_my_model_steps_as_declared():
        report = stepmap.check_model("my_model.py", samples=10)
        assert report.ok, report.summary()
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

DEFAULT_TOL = 1e-6
DEFAULT_SPREAD = 0.2
#: below this magnitude at every sample a quantity is zero up to rounding (sqrt of the double
#: precision epsilon): its difference counts absolutely
SIZE_FLOOR = float(np.sqrt(np.finfo(float).eps))


@dataclass(frozen=True)
class Mismatch:
    """A sample whose step the generated map and the reference end differently.

    Attributes
    ----------
    sample : int
        Its index.
    state, controls : dict of str to float
        Where it starts.
    generated, reference : str
        The failure code names (``"NONE"``: the step succeeded).
    """

    sample: int
    state: dict
    controls: dict
    generated: str
    reference: str


@dataclass(frozen=True)
class Graze:
    """A located guard crossing that was a graze (the guard came back above zero within a grid
    step) on either side: a near-tangent event, where small errors decide what happens."""

    sample: int
    phase: str
    generated: int
    reference: int


@dataclass(frozen=True)
class Largest:
    """The largest relative difference of one kind: its value, the quantity and the sample."""

    error: float = 0.0
    quantity: str = ""
    sample: int = -1


@dataclass(frozen=True)
class ModelCheck:
    """What :func:`check_model` found.

    Attributes
    ----------
    model : str
        The model's name.
    samples : int
        Steps compared.
    stepped : int
        Samples whose step succeeded on both sides.
    tolerance : float
        The relative tolerance (see the module docstring).
    state, duration, output : Largest
        The largest relative differences of the next state, the phase durations and the outputs
        over the samples that stepped.
    mismatches : tuple of Mismatch
        Samples whose failure codes disagree.
    grazes : tuple of Graze
        Samples with a graze on either side.
    tracked_gap : float
        How far, relative to its size, a tracked path maximum or minimum (taken, as declared,
        at the grid and event states) lies from the continuous one (information: refine the
        grid if it matters).
    hash_matches : bool
        The generated module was printed from this declaration.
    states, controls : ndarray
        The sampled start states and controls, one row per sample.
    parameters : dict of str to float
        The parameters of every step.
    seconds : float
        Wall-clock time of the check.
    """

    model: str
    samples: int
    stepped: int
    tolerance: float
    state: Largest
    duration: Largest
    output: Largest
    mismatches: tuple[Mismatch, ...]
    grazes: tuple[Graze, ...]
    tracked_gap: float
    hash_matches: bool
    states: np.ndarray = field(repr=False)
    controls: np.ndarray = field(repr=False)
    parameters: dict = field(default_factory=dict)
    seconds: float = float("nan")

    @property
    def ok(self) -> bool:
        """True when the generated map agrees with the reference (see the module docstring)."""
        return (self.hash_matches and not self.mismatches and self.stepped > 0
                and max(self.state.error, self.duration.error, self.output.error) <= self.tolerance)

    @property
    def message(self) -> str:
        """Why the check fails (empty when it passes)."""
        if not self.hash_matches:
            return "the generated module was not printed from this declaration (formulation hashes differ): regenerate it"
        if self.mismatches:
            m = self.mismatches[0]
            return (f"{len(self.mismatches)} of {self.samples} samples end differently, e.g. sample {m.sample} "
                    f"(state {m.state}, controls {m.controls}): generated {m.generated}, reference {m.reference}")
        if self.stepped == 0:
            return (f"none of the {self.samples} samples stepped successfully, so the flows were not compared: "
                    "give states and controls near a gait")
        for what, big in (("next state", self.state), ("phase duration", self.duration), ("output", self.output)):
            if big.error > self.tolerance:
                return (f"{what} {big.quantity} differs by {big.error:.2e} of its size at sample {big.sample} "
                        f"(tolerance {self.tolerance:.0e}): refine the phase's grid (steps_per_scale) or look for a "
                        "mistake in the generated module")
        return ""

    def summary(self) -> str:
        """The check in a few lines of text (the verdict and its reason first)."""
        verdict = "agrees with" if self.ok else "DISAGREES with"
        head = (f"{self.model}: {verdict} the reference simulation ({self.samples} samples, {self.stepped} stepped, "
                f"tolerance {self.tolerance:.0e} relative)")
        lines = [head]
        if self.message:
            lines.append(f"  {self.message}")
        for what, big in (("next state", self.state), ("duration", self.duration), ("outputs", self.output)):
            if big.sample >= 0:
                lines.append(f"  largest {what} difference {big.error:.2e} ({big.quantity}, sample {big.sample})")
        if self.stepped == 0:
            lines.append("  next states, durations and outputs not compared (no sample stepped on both sides)")
        for m in self.mismatches[1:6]:
            lines.append(f"  sample {m.sample}: generated {m.generated}, reference {m.reference}")
        if self.grazes:
            lines.append(f"  grazes at samples {sorted({g.sample for g in self.grazes})} (near-tangent events)")
        if self.tracked_gap > self.tolerance:
            lines.append(f"  tracked extrema are taken at the grid: up to {self.tracked_gap:.1e} of their size from "
                         "the continuous ones")
        return "\n".join(lines)

    def as_json(self) -> dict:
        def big(b):
            return {"error": b.error, "quantity": b.quantity, "sample": b.sample}
        return {"model": self.model, "ok": self.ok, "message": self.message, "samples": self.samples,
                "stepped": self.stepped, "tolerance": self.tolerance, "state": big(self.state),
                "duration": big(self.duration), "output": big(self.output),
                "mismatches": [{"sample": m.sample, "state": m.state, "controls": m.controls,
                                "generated": m.generated, "reference": m.reference} for m in self.mismatches],
                "grazes": [{"sample": g.sample, "phase": g.phase, "generated": g.generated,
                            "reference": g.reference} for g in self.grazes],
                "tracked_gap": self.tracked_gap, "hash_matches": self.hash_matches,
                "parameters": self.parameters, "seconds": self.seconds}


def _declaration_and_model(source, options: dict, generated=None):
    """(frozen declaration, generated model) of a built-in name, a source text, a frozen model or
    a function returning one; ``generated`` (a generated model or module) instead of the one
    generated from the declaration."""
    from .models import declaration, load_model
    from .optim.core.model import (
        GeneratedModel,
        builtin_model,
        generated_model,
        model_names,
    )
    from .symbolic.model import Model

    if isinstance(source, GeneratedModel) or (hasattr(source, "META") and hasattr(source, "build")):
        raise InputError("check: needs the model's declaration (a built-in name, FILE.py[:FUNCTION], MODULE[:FUNCTION] "
                         "or a frozen stepmap.symbolic.Model), not only its generated module")
    if isinstance(source, str) and source in model_names():
        from .symbolic.models import MODELS

        decl = MODELS[source](**options)
        return decl, builtin_model(source, **options) if generated is None else generated_model(generated)
    if isinstance(source, Model):
        decl = source
    elif isinstance(source, str) or callable(source):
        decl = declaration(source, options)
    else:
        raise InputError(f"check: expected a model source, got {type(source).__name__}")
    return decl, load_model(decl) if generated is None else generated_model(generated)


def sample_box(quantities, centers, spread: float, ranges: Mapping | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) of the box each quantity is sampled in: ``ranges[name]`` (an optimiser's
    declared range) where finite, else the declared bounds around its center (guess or default)
    by ``spread`` of its size (its magnitude, or 1 where it is zero), clipped to the bounds.

    Parameters
    ----------
    quantities : sequence of DeclaredQuantity
        The declared states or controls.
    centers : array_like
        The guess or default of each.
    spread : float
        Half-width of the box relative to the quantity's size.
    ranges : mapping, optional
        Declared optimiser ranges by name (controls).

    Returns
    -------
    tuple of ndarray
    """
    lo, hi = [], []
    for q, c0 in zip(quantities, centers):
        r = (ranges or {}).get(q.name)
        if r is not None and np.isfinite(r[0]) and np.isfinite(r[1]):
            a, b = max(r[0], q.lower), min(r[1], q.upper)
        else:
            c0 = 0.0 if c0 is None or not np.isfinite(c0) else float(c0)
            half = spread * (abs(c0) if c0 != 0 else 1.0)
            a, b = max(c0 - half, q.lower), min(c0 + half, q.upper)
        lo.append(a)
        hi.append(b)
    return np.array(lo, dtype=float), np.array(hi, dtype=float)


def check_model(model, samples: int = 20, *, seed: int = 0, states=None, controls=None,
                parameters: Mapping[str, float] | None = None, tol: float = DEFAULT_TOL,
                spread: float = DEFAULT_SPREAD, generated=None, **options) -> ModelCheck:
    """Step the generated map of ``model`` and an independent simulation of its declaration at the
    same sampled states and controls, and compare (see the module docstring).

    Parameters
    ----------
    model : str, stepmap.symbolic.Model or callable
        A built-in name (with ``options``), ``FILE.py[:FUNCTION]``, ``MODULE[:FUNCTION]``, a frozen
        declaration or a function returning one.
    samples : int
        How many states and controls to sample (ignored where ``states`` are given).
    seed : int
        Seed of the sampling.
    states, controls : array_like, optional
        Start states and controls (rows, in the model's order) to compare at instead of sampled
        ones; one row of controls is used for every state.
    parameters : mapping, optional
        Parameters by name (the rest at their defaults).
    tol : float
        Relative tolerance of the next state, the durations and the outputs.
    spread : float
        Half-width of the sampling box around each state's guess (and each control's default
        where the model declares no range for it, ``ModelBuilder.defaults(control_ranges=...)``),
        relative to its size (>= 0).
    generated : GeneratedModel, optional
        The generated model to check (default: the one generated from the declaration); for
        checking a module printed elsewhere.
    **options : str
        A built-in model's variant options or the keyword arguments of the build function.

    Returns
    -------
    ModelCheck
        ``ok``, ``message`` and ``summary()`` say whether and where the two disagree.

    Raises
    ------
    InputError
        A source that is no model, fewer than one sample, states or controls of the wrong shape
        or outside their declared bounds, unknown parameters.

    Examples
    --------
    >>> report = check_model("hopper", samples=2)
    >>> report.ok, report.stepped > 0
    (True, True)
    """
    from .optim.core.integrate import ENABLE_TOL, EVENT_TOL
    from .optim.core.step_map import step_map
    from .symbolic.simulate import ReferenceSimulator

    t0 = time.perf_counter()
    for what, value, positive in (("tol", tol, True), ("spread", spread, False)):
        if not (isinstance(value, (int, float)) and np.isfinite(value) and (value > 0 if positive else value >= 0)):
            raise InputError(f"check: {what} must be a finite number {'> 0' if positive else '>= 0'}, got {value!r}")
    decl, gen = _declaration_and_model(model, options, generated)
    F = step_map(gen)
    m = F.model
    def names(qs):
        return tuple(q.name for q in qs)
    if (m.state_names, m.control_names, m.parameter_names, m.phase_names, m.output_names) != (
            decl.section_names, decl.control_names, decl.parameter_names, names(decl.phases), decl.output_names):
        raise InputError(f"check: the generated model {m.name!r} is not of the declaration {decl.name!r} (their states, "
                         "controls, parameters, phases or outputs differ)")
    p = m.parameter_vector(dict(parameters or {}))
    rng = np.random.default_rng(seed)
    X, U = _samples(m, samples, rng, states, controls, spread)
    ref = ReferenceSimulator(decl, event_tol=EVENT_TOL, enable_tol=ENABLE_TOL)
    b = F.batch(X, U, p)
    R = [ref.step(x, u, p) for x, u in zip(X, U)]
    ref_ok = np.array([r.ok for r in R])
    both = b.ok & ref_ok
    mismatches = tuple(Mismatch(i, m.named("state", X[i]), m.named("control", U[i]), m.failure(b.failure[i]).name,
                                R[i].failure_name)
                       for i in range(len(X)) if m.failure(b.failure[i]).name != R[i].failure_name)
    ref_next = np.array([r.next_state for r in R])
    ref_T = np.array([r.durations for r in R])
    ref_y = np.array([r.outputs for r in R]).reshape(len(X), len(m.output_names))
    size_x = np.nanmax(np.abs(np.vstack([X, np.where(both[:, None], ref_next, np.nan)])), axis=0)
    size_T = np.nanmax(np.where(both, np.nansum(ref_T, axis=1), np.nan)) if both.any() else 1.0
    size_y = np.nanmax(np.abs(np.where(both[:, None], ref_y, np.nan)), axis=0) if both.any() else \
        np.ones(len(m.output_names))
    state = _largest(b.next_state, ref_next, size_x, both, m.state_names)
    duration = _largest(b.durations, ref_T, np.full(len(m.phase_names), size_T), both, m.phase_names)
    output = _largest(b.outputs, ref_y, size_y, both, m.output_names)
    grazes = tuple(Graze(i, ph, int(b.grazes[i, k]), int(R[i].grazes[k]))
                   for i in range(len(X)) for k, ph in enumerate(m.phase_names)
                   if b.grazes is not None and (b.grazes[i, k] or R[i].grazes[k]))
    return ModelCheck(model=m.name, samples=len(X), stepped=int(both.sum()), tolerance=float(tol), state=state,
                      duration=duration, output=output, mismatches=mismatches, grazes=grazes,
                      tracked_gap=max([r.tracked_gap for r in R if r.ok], default=0.0),
                      hash_matches=m.formulation_hash == decl.formulation_hash(), states=X, controls=U,
                      parameters=m.named("parameter", p), seconds=time.perf_counter() - t0)


def _samples(m, n: int, rng, states, controls, spread: float) -> tuple[np.ndarray, np.ndarray]:
    """The start states and controls: given, or the model's guess and default controls first and
    then uniform in the sampling boxes (:func:`sample_box`)."""
    if states is not None:
        X = np.atleast_2d(np.asarray(states, dtype=float))
        if X.shape[1] != m.nx:
            raise InputError(f"check: states must have {m.nx} columns {m.state_names}, got shape {X.shape}")
        for row in X:
            m.section_point(row, "check: state")
        if controls is None:
            U = np.repeat(m.control_vector()[None, :], len(X), axis=0)
        else:
            U = np.atleast_2d(np.asarray(controls, dtype=float))
            if U.shape[1] != m.nu:
                raise InputError(f"check: controls must have {m.nu} columns {m.control_names}, got shape {U.shape}")
            U = np.repeat(U, len(X), axis=0) if len(U) == 1 else U
            if len(U) != len(X):
                raise InputError(f"check: give one row of controls or one per state, got {len(U)} for {len(X)}")
        return X, U
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise InputError(f"check: samples must be a whole number >= 1, got {n!r}")
    guess = np.array([np.nan if q.default is None else q.default for q in m.section])
    default_u = m.control_vector()
    xl, xh = sample_box(m.section, guess, spread)
    ul, uh = sample_box(m.controls, default_u, spread, m.meta.defaults.control_ranges)
    X = rng.uniform(xl, xh, size=(n, m.nx))
    U = rng.uniform(ul, uh, size=(n, m.nu))
    X[0] = np.clip(np.nan_to_num(guess, nan=0.0), xl, xh)
    U[0] = np.clip(default_u, ul, uh)
    return X, U


def _largest(gen: np.ndarray, ref: np.ndarray, size: np.ndarray, rows: np.ndarray,
             names: Sequence[str]) -> Largest:
    """The largest |gen - ref| / size over ``rows``, with its quantity and row."""
    if not rows.any() or gen.shape[1] == 0:
        return Largest()
    with np.errstate(invalid="ignore", divide="ignore"):
        rel = np.abs(gen - ref) / np.where(size > SIZE_FLOOR, size, 1.0)
    rel = np.where(rows[:, None], np.where(np.isnan(rel), np.inf, rel), -1.0)
    i, k = np.unravel_index(int(np.argmax(rel)), rel.shape)
    return Largest(float(rel[i, k]), names[k], int(i))


__all__ = ["Graze", "Largest", "Mismatch", "ModelCheck", "check_model", "sample_box"]
