"""The exact step map F(x, u, p) -> StepResult, its Jacobians and batch evaluation.

The whole step (constants, entry, every phase, transitions, exit, outputs) is one CasADi
function built from the generated model functions; numeric phases go through
:class:`~stepmap.optim.core.integrate.PhaseIntegrator`.  It is compiled to C when a compiler is
available (see :mod:`stepmap.optim.core.compile`).  Derivatives are CasADi's automatic
differentiation through the event-located integration (saltation-correct).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
from dataclasses import dataclass, field
from functools import cache, cached_property, lru_cache
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from ...errors import InputError
from ...failures import Failure
from ...meta import DeclaredPhase
from ..infra import registry
from ..infra.deprecation import renamed_keywords
from .compile import start_native
from .inputs import check_controls, check_parameters, real_array
from .integrate import ENGINE_VERSION, EVENT_TOL, PhaseIntegrator
from .model import GeneratedModel, generated_model

BATCH_CHUNK = 256
#: rows left over after the full chunks go in chunks of this size (a lockstep rollout's shrinking
#: set of live episodes would otherwise pay for 256 padded steps whatever its size)
SMALL_CHUNK = 16
JACOBIAN_MAX_C_BYTES = 1_200_000
#: step Jacobians up to this size compile at -O3 (above it at -O1, :data:`~stepmap.optim.core.compile.LARGE_C_BYTES`):
#: the hopper's Jacobian is the inner loop of the exact-map planners, and -O3 pays for its longer
#: compile there (docs/design-notes.md, "Measurements behind the constants")
JACOBIAN_O3_MAX_C_BYTES = 750_000


@dataclass(frozen=True)
class StepResult:
    """One step: the next section state (NaN on failure), the failure code and the outputs.

    ``failure`` is a built-in :class:`~stepmap.failures.Failure` or a code the model declares
    (:class:`~stepmap.optim.core.model.ModelFailure`); both have a ``name``.
    ``grazes`` counts, per phase, the located guard crossings that were grazes: the guard came
    back above zero within the integration step that crossed it (e.g. a swing foot that dips
    under the ground for less than a step; see docs/design-notes.md, event location).

    Attributes
    ----------
    state, controls : dict of str to float
        The step's section state and controls.
    next_state : dict of str to float
        x_{k+1} (NaN on failure).
    failure : Failure or ModelFailure
        ``Failure.NONE`` when the step succeeded.
    outputs : dict of str to float
        The model's declared outputs (costs, quadratures, tracked extrema).
    durations : dict of str to float
        Time spent in each phase.
    grazes : dict of str to int
        Per phase, the located guard crossings that were grazes.

    See Also
    --------
    StepMap : returns it.
    stepmap.failures.Failure : the failure codes.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> r = so.step_map("hopper")({"xdot": 5.0, "y": 1.3}, {"theta": 0.35})
    >>> r.ok, r.failure.name, sorted(r.durations)
    (True, 'NONE', ['fall', 'rise', 'stance'])
    >>> round(r.outputs["mcot"], 4)
    0.4277
    """

    state: dict[str, float]
    next_state: dict[str, float]
    controls: dict[str, float]
    failure: Failure | int
    outputs: dict[str, float]
    durations: dict[str, float]
    grazes: dict[str, int] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.failure == Failure.NONE

    @property
    def next_vector(self) -> np.ndarray:
        return np.array(list(self.next_state.values()))


@dataclass(frozen=True)
class BatchResult:
    """Many steps: arrays with one row per step.  A row with non-finite input fails with
    ``Failure.NON_FINITE_INPUT`` (one bad row does not stop a batch)."""

    next_state: np.ndarray   # (n, nx)
    failure: np.ndarray      # (n,) integer Failure codes
    outputs: np.ndarray      # (n, ny)
    durations: np.ndarray    # (n, n_phases)
    state_names: tuple[str, ...]
    output_names: tuple[str, ...]
    phase_names: tuple[str, ...]
    failure_names: dict = field(default_factory=lambda: {int(f): f.name for f in Failure})  #: code -> name
    grazes: np.ndarray | None = None    # (n, n_phases) located crossings that were grazes

    def output(self, name: str) -> np.ndarray:
        if name not in self.output_names:
            raise InputError(f"unknown output {name!r}; outputs: {self.output_names}")
        return self.outputs[:, self.output_names.index(name)]

    @property
    def ok(self) -> np.ndarray:
        return self.failure == int(Failure.NONE)

    def failure_counts(self) -> dict[str, int]:
        codes, counts = np.unique(self.failure, return_counts=True)
        return {self.failure_names.get(int(c), str(int(c))): int(n) for c, n in zip(codes, counts)}


@dataclass(frozen=True)
class StepJacobian:
    """Derivatives of the next state and outputs at (x, u, p) (NaN where the step fails)."""

    dx_dx: np.ndarray   # (nx, nx)
    dx_du: np.ndarray   # (nx, nu)
    dy_dx: np.ndarray   # (ny, nx)
    dy_du: np.ndarray   # (ny, nu)
    result: StepResult


def _first_failure(fail, conditions, codes: Sequence[int]):
    """Keep an earlier failure; else the code of the first negative condition; else 0."""
    new, hit = 0, 0
    for i, code in enumerate(codes):
        bad = ca.logic_and(conditions[i] < 0, hit < 0.5)
        new = new + bad * code
        hit = hit + bad
    return ca.if_else(fail > 0, fail, new)


def _terminal_guard_at_start(model: GeneratedModel, phase: DeclaredPhase, z, c, u, p):
    """Non-negative unless the phase's terminal guard starts below zero while enabled.  The event
    fires where its guard goes from positive to zero, so a phase that then times out never saw
    its guard on the right side: the step says so (``Failure.GUARD_STARTS_NEGATIVE``) instead of
    the timeout code.  (A guard that starts negative and later crosses from above is fine, e.g. a
    swing foot below a step's height at first.)"""
    k = phase.terminal_event
    g, _, enabled = model.functions[f"{phase.name}_events"](z, 0, c, u, p)
    return ca.if_else(enabled[k] > 0, g[k] + EVENT_TOL, 1)


def build_step_function(model: GeneratedModel) -> ca.Function:
    """step(x, u, p) -> (x_next, fail, y, T, q, phase_ends, grazes) as one CasADi function (MX)."""
    meta, fns = model.meta, model.functions
    x = ca.MX.sym("x", model.nx)
    u = ca.MX.sym("u", model.nu)
    p = ca.MX.sym("p", model.np)
    allin = ca.vertcat(x, u, p)
    finite = ca.mmin(ca.fabs(allin) < ca.inf) if allin.numel() else ca.MX(1)
    fail = ca.if_else(finite, 0, int(Failure.NON_FINITE_INPUT))
    c = fns["constants"](x, u, p)
    z, entry_fail = fns["entry"](x, u, p, c)
    fail = _first_failure(fail, entry_fail, model.failure_codes(meta.entry_failures))
    inside = [x[i] - q.lower for i, q in enumerate(model.section) if np.isfinite(q.lower)]
    inside += [q.upper - x[i] for i, q in enumerate(model.section) if np.isfinite(q.upper)]
    fail = _first_failure(fail, inside, [int(Failure.OUTSIDE_SECTION)] * len(inside))
    q = ca.MX.zeros(len(meta.quadratures))
    ends, durations, tracks, raw_ends, grazes = [], [], [], [], []
    for i, ph in enumerate(meta.phases):
        if ph.is_numeric:
            start = _terminal_guard_at_start(model, ph, z, c, u, p)
            before = fail
            z_end, q, dur, fail, track, grazed = PhaseIntegrator(model, i).integrate(z, q, c, u, p, fail)
            timeout = model.failure_codes([ph.timeout_failure])[0]
            wrong_side = ca.logic_and(ca.logic_and(before < 0.5, fail == timeout), start < 0)
            fail = ca.if_else(wrong_side, int(Failure.GUARD_STARTS_NEGATIVE), fail)
            tracks.append(track)
        else:
            dur, z_end = fns[f"{ph.name}_solution"](z, c, u, p)
            grazed = ca.MX(0)
        grazes.append(grazed)
        z, trans_fail = fns[f"{ph.name}_transition"](z_end, dur, c, u, p)
        fail = _first_failure(fail, trans_fail, model.failure_codes(ph.transition_failures))
        ends.append(ca.vertcat(*[z_end[j] for j in ph.final_states]) if ph.final_states else ca.MX(0, 1))
        raw_ends.append(z_end)
        durations.append(dur)
    x_next = z
    fail = _first_failure(fail, fns["exit_failures"](x_next, u, p, c), model.failure_codes(meta.exit_failures))
    T = ca.vertcat(*durations)
    y = fns["outputs"](x, u, p, c, *ends, T, q, ca.vertcat(*tracks) if tracks else ca.MX(0, 1))
    ok = fail < 0.5
    nan = float("nan")
    return ca.Function("step", [x, u, p],
                       [ca.if_else(ok, x_next, nan * ca.DM.ones(model.nx)), fail,
                        ca.if_else(ok, y, nan * ca.DM.ones(y.numel())), ca.if_else(ok, T, nan * ca.DM.ones(T.numel())),
                        ca.if_else(ok, q, nan * ca.DM.ones(q.numel())), ca.vertcat(*raw_ends), ca.vertcat(*grazes)],
                       ["x", "u", "p"], ["x_next", "fail", "y", "T", "q", "phase_ends", "grazes"])


class StepMap:
    """The exact step map of a generated model (the section-to-section map x_{k+1} = F(x_k, u_k)
    of 2.3, 4.2 and 5.2): event-located RK8 integration of every phase, compiled to C.

    Parameters
    ----------
    model : GeneratedModel or str
        A loaded model or a built-in name (prefer :func:`step_map`, which caches one per model).
    compile : bool
        Compile the CasADi functions to C (else run them interpreted, slower).
    **options : str
        A built-in model's options (e.g. ``switch="ldot"``).

    See Also
    --------
    step_map : the cached step map of a model (the usual way to get one).
    StepResult : what a call returns.
    fixed_point, OCLF : the solvers built on it.

    Examples
    --------
    >>> from stepmap.optim import StepMap
    >>> F = StepMap("hopper")
    >>> r = F({"xdot": 5, "y": 1.3}, {"theta": 0.3465, "Pb": 0, "Pt": 0})
    >>> r.failure.name, round(r.next_state["y"], 4)
    ('NONE', 1.2999)
    """

    def __init__(self, model: GeneratedModel | str, compile: bool = True, **options: str):
        self.model = generated_model(model, **options)
        self._compile = compile
        self._made: list[Evaluator] = []          # every Evaluator made so far (wait_for_compilation)
        self._jacobians: dict[tuple, Evaluator] = {}

    @cached_property
    def function(self) -> ca.Function:
        """The whole step as one CasADi function (:func:`build_step_function`), built on first use:
        a step whose compiled library the cache holds already is evaluated without it."""
        return build_step_function(self.model)

    # -- compiled functions --------------------------------------------------------------
    def recipe(self, *what) -> str | None:
        """What this step map's compiled functions ``what`` are made from, to find their library
        without building them (:func:`~stepmap.optim.core.compile.native_by_recipe`): the SHA-256 of
        the generated module the model's functions come from, of its META (a variant may change
        it, e.g. the dataset's failure rules) and :func:`engine_fingerprint`; None when the
        functions' module has no file (their libraries are then found by their serialisation)."""
        path = getattr(self.model.functions, "source", None)
        if path is None or not os.path.isfile(path):
            return None
        return "|".join([_file_hash(path), self._meta_hash, engine_fingerprint(), repr(what)])

    @cached_property
    def _meta_hash(self) -> str:
        """The SHA-256 of the model's META as printed (frozen: written once per step map, not once
        per compiled function looked up)."""
        meta = json.dumps(self.model.meta.to_dict(), sort_keys=True, default=repr)
        return hashlib.sha256(meta.encode()).hexdigest()

    def _evaluators(self, suffix: str, build, names: Sequence[str], what: tuple = (),
                    interpret=None, **kw) -> list["Evaluator"]:
        """:class:`Evaluator` s of the functions ``names`` that ``build()`` makes: compiled (their
        library found by recipe where there is one, :func:`~stepmap.optim.core.compile.start_native`),
        or interpreted while a background process compiles them (or without a compiler).
        ``interpret(f)`` turns a CasADi function into a callable returning what the compiled one
        returns (flat arrays by default)."""
        build = cache(build)
        shaped = interpret is _shaped
        tag = f"{self.model.module}_{ENGINE_VERSION.replace('/', '')}" + (f"_{suffix}" if suffix else "")
        out = start_native(build, names, tag, self.recipe(suffix, *what), **kw) if self._compile else None
        if isinstance(out, dict):
            made = [Evaluator(n, compiled=out[n], shaped=shaped) for n in names]
        else:
            made = [Evaluator(n, interpreted=(interpret or _flat)(f), build=out, shaped=shaped)
                    for n, f in zip(names, build())]
        self._made.extend(made)
        return made

    @cached_property
    def _fast(self) -> "StepFunctions":
        """The step's callables returning flat (column-major) output arrays: compiled C through
        ctypes, or the CasADi virtual machine until it is compiled or without a compiler."""
        def build():
            return [self.function, self.function.map(BATCH_CHUNK, "serial"), self.function.map(SMALL_CHUNK, "serial")]

        single, big, small = self._evaluators("", build, ("step", f"map{BATCH_CHUNK}_step", f"map{SMALL_CHUNK}_step"))
        return StepFunctions({"single": single, BATCH_CHUNK: big, SMALL_CHUNK: small})

    def wait_for_compilation(self) -> bool:
        """Wait for the step's libraries being compiled in the background (the step's and those of
        the derivatives asked for so far); whether they all run compiled now.  For callers that
        evaluate so often that they should not start interpreted (planners)."""
        self._fast
        return all([e.wait() for e in self._made])

    @cached_property
    def jacobian_function(self) -> "Evaluator":
        """(x, u, p) -> (dx'/dx, dx'/du, dy/dx, dy/du, x', fail, y), by forward-mode AD."""
        return self._jacobian_function(tuple(range(self.model.nx)), tuple(range(self.model.nu)))

    @property
    def jacobian_compiled(self) -> bool:
        """Whether the full step Jacobian runs as compiled C now (else in the CasADi virtual machine)."""
        return self.jacobian_function.native

    def _jacobian_function(self, states: tuple[int, ...], controls: tuple[int, ...]):
        """Forward-mode derivatives along the chosen state and control directions only (built
        once per step map and choice of directions).

        Compiled when its C source is below ``JACOBIAN_MAX_C_BYTES`` (every model so far: the
        phase integrator's kernels call one RK-step function and take one derivative direction
        at a time, see docs/design-notes.md); above it the CasADi virtual machine runs it."""
        if (states, controls) not in self._jacobians:
            self._jacobians[(states, controls)] = self._build_jacobian(states, controls)
        return self._jacobians[(states, controls)]

    def _build_jacobian(self, states: tuple[int, ...], controls: tuple[int, ...]) -> "Evaluator":
        def build():
            m = self.model
            x, u, p = (ca.MX.sym(n, k) for n, k in (("x", m.nx), ("u", m.nu), ("p", m.np)))
            outs = self.function(x, u, p)
            ns, nc = len(states), len(controls)
            sx, su = ca.DM.zeros(m.nx, ns + nc), ca.DM.zeros(m.nu, ns + nc)
            for j, i in enumerate(states):
                sx[i, j] = 1
            for j, i in enumerate(controls):
                su[i, ns + j] = 1
            d = self.function.forward(ns + nc)(x, u, p, *outs, sx, su, ca.DM.zeros(m.np, ns + nc))
            dxn, dy = d[0], d[2]
            return [ca.Function("step_jacobian", [x, u, p],
                                [ca.densify(e) for e in (dxn[:, :ns], dxn[:, ns:], dy[:, :ns], dy[:, ns:])]
                                + list(outs[:3]),
                                ["x", "u", "p"], ["dxn_dx", "dxn_du", "dy_dx", "dy_du", "x_next", "fail", "y"])]

        return self._derivative("jac", build, ("step_jacobian",), states, controls)[0]

    @cached_property
    def adjoint_function(self):
        """(x, u, p, c_x, c_y) -> (d/dx, d/du) of c_x' x' + c_y' y, by reverse-mode AD through the
        located events (one adjoint sweep: the gradient of one weighted sum of the outputs, where
        the Jacobian takes one forward sweep per input), then fail.  Compiled like
        :attr:`jacobian_function`."""
        return self._adjoints[0]

    @cached_property
    def adjoint_batch(self):
        """:attr:`adjoint_function` at nx + nu points in one call: (X, U, p, c_x, c_y) with the points
        as the columns of X (nx, nx + nu) and U (nu, nx + nu) -> (d/dx, d/du) per column, fail
        (1, nx + nu).  A forward-difference stencil of the second derivatives of c_x' x' + c_y' y
        has that many perturbed points; one call of compiled C instead of one per point (each a
        ctypes call and its arrays: 40 % of the time of the hopper's stencil)."""
        return self._adjoints[1]

    @cached_property
    def _adjoints(self):
        def build():
            m = self.model
            x, u, p, cx, cy = (ca.MX.sym(n, k) for n, k in (("x", m.nx), ("u", m.nu), ("p", m.np), ("c_x", m.nx),
                                                             ("c_y", len(m.output_names))))
            xn, fail, y = self.function(x, u, p)[:3]
            d = ca.densify(ca.gradient(ca.dot(cx, xn) + ca.dot(cy, y), ca.vertcat(x, u)))     # one reverse sweep
            f = ca.Function("step_adjoint", [x, u, p, cx, cy], [d[:m.nx], d[m.nx:], fail],
                            ["x", "u", "p", "c_x", "c_y"], ["d_dx", "d_du", "fail"])
            return [f, f.map("step_adjoints", "serial", m.nx + m.nu, [2, 3, 4], [])]  # p and the weights shared

        return self._derivative("adj", build, ("step_adjoint", "step_adjoints"))

    def _derivative(self, suffix: str, build, names: Sequence[str], *what) -> list["Evaluator"]:
        """:class:`Evaluator` s of the functions ``build()`` makes (named ``names``), compiled into
        one library of C called through ctypes, each returning arrays of its output shapes (-O3 up
        to ``JACOBIAN_O3_MAX_C_BYTES``; never compiled above ``JACOBIAN_MAX_C_BYTES``)."""
        return self._evaluators(suffix, build, names, what, interpret=_shaped, opt="-O3",
                                max_c_bytes=JACOBIAN_MAX_C_BYTES, large_c_bytes=JACOBIAN_O3_MAX_C_BYTES)

    # -- inputs --------------------------------------------------------------------------
    def _inputs(self, x, u, p) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = self.model
        xv = m.state_vector(x) if isinstance(x, Mapping) else m.as_vector("state", x, m.nx)
        if u is None:
            uv = self._default_controls
        else:
            uv = m.control_vector(u) if isinstance(u, Mapping) else \
                check_controls(m.name, m.controls, m.as_vector("controls", u, m.nu))
        if p is None:
            pv = self._default_parameters
        elif isinstance(p, Mapping):
            pv = m.parameter_vector(p)
        else:
            pv = check_parameters(m.name, m.parameters, m.as_vector("parameters", p, m.np))
        return xv, uv, pv

    @cached_property
    def _default_parameters(self) -> np.ndarray:
        return self.model.parameter_vector()

    @cached_property
    def _default_controls(self) -> np.ndarray:
        return self.model.control_vector()

    def parameters(self, **values: float) -> np.ndarray:
        return self.model.parameter_vector(values)

    # -- evaluation ----------------------------------------------------------------------
    @renamed_keywords(p="parameters")
    def __call__(self, x, u=None, parameters=None) -> StepResult:
        """One step from section state ``x`` with controls ``u`` and ``parameters`` (each a mapping
        by name or a vector; None: the model's defaults)."""
        xv, uv, pv = self._inputs(x, u, parameters)
        if not math.isfinite(xv.sum() + uv.sum() + pv.sum()):     # one test for the common case
            m = self.model
            for what, v, names in (("state", xv, m.state_names), ("control", uv, m.control_names),
                                   ("parameter", pv, m.parameter_names)):
                bad = [n for n, val in zip(names, v) if not np.isfinite(val)]
                if bad:
                    raise InputError(f"{m.name}: {what} {', '.join(bad)} must be finite, got {v.tolist()}")
        xn, fail, y, T, _, _, grazes = self._fast["single"](xv, uv, pv)
        return self._result(xv, uv, xn, float(fail[0]), y, T, grazes)

    def _result(self, xv, uv, xn, fail, y, T, grazes=None) -> StepResult:
        m = self.model
        # (failure codes and graze counts are whole numbers in the compiled step's doubles)
        return StepResult(state=dict(zip(m.state_names, np.asarray(xv, dtype=float).tolist())),
                          next_state=dict(zip(m.state_names, np.asarray(xn, dtype=float).tolist())),
                          controls=dict(zip(m.control_names, np.asarray(uv, dtype=float).tolist())),
                          failure=m.failure(int(fail)), outputs=dict(zip(m.output_names, np.asarray(y).tolist())),
                          durations=dict(zip(m.phase_names, np.asarray(T, dtype=float).tolist())),
                          grazes={} if grazes is None else dict(zip(m.phase_names, map(int, np.asarray(grazes).tolist()))))

    @renamed_keywords(P="parameters")
    def batch(self, X, U, parameters=None) -> BatchResult:
        """Steps for the rows of X (n, nx) and U (n, nu); ``parameters`` is (np,), (n, np) or None
        (the defaults).

        Inputs are validated as every route is (:mod:`~stepmap.optim.core.inputs`): real numbers,
        controls inside their declared bounds, finite parameters inside their declared ranges (a
        NaN row fails with ``Failure.NON_FINITE_INPUT``); otherwise
        :class:`~stepmap.errors.InputError` names the row."""
        m = self.model
        X = np.atleast_2d(real_array(f"{m.name}: X", X, m.state_names))
        U = np.atleast_2d(real_array(f"{m.name}: U", U, m.control_names))
        n = X.shape[0]
        if X.shape != (n, m.nx):
            raise InputError(f"{m.name}: X must have shape (n, {m.nx}) for states {m.state_names}, got {X.shape}")
        if U.shape == (1, m.nu) and n > 1:
            U = np.repeat(U, n, axis=0)
        if U.shape != (n, m.nu):
            raise InputError(f"{m.name}: U must have shape ({n}, {m.nu}) for controls {m.control_names}, got {U.shape}")
        check_controls(m.name, m.controls, U)
        if parameters is None:
            P = np.repeat(m.parameter_vector()[None, :], n, axis=0)
        else:
            P = np.atleast_2d(real_array(f"{m.name}: parameters", parameters, m.parameter_names))
            if P.shape == (1, m.np):
                P = np.repeat(P, n, axis=0)
            if P.shape != (n, m.np):
                raise InputError(f"{m.name}: parameters must have shape ({m.np},) or ({n}, {m.np}) for "
                                 f"{m.parameter_names}")
            check_parameters(m.name, m.parameters, P)
        widths = (m.nx, 1, len(m.output_names), len(m.phase_names), len(m.phase_names))
        out = [np.empty((n, k)) for k in widths]
        def chunk(piece):
            start, size = piece
            stop = min(start + size, n)
            k = stop - start
            def pad(A):
                return np.vstack([A[start:stop], np.repeat(A[stop - 1:stop], size - k, axis=0)])
            res = self._fast[size](pad(X).T, pad(U).T, pad(P).T)
            for o, r, wd in zip(out, res[:4] + res[6:7], widths):
                o[start:stop] = r.reshape(size, wd)[:k]

        if n > SMALL_CHUNK and not self._fast["native"]:
            self._fast.wait()                 # a batch is worth waiting for the compiled step
        full = n - n % BATCH_CHUNK
        pieces = [(s0, BATCH_CHUNK) for s0 in range(0, full, BATCH_CHUNK)]
        pieces += [(s0, SMALL_CHUNK) for s0 in range(full, n, SMALL_CHUNK)]
        if self._fast["native"] and len(pieces) > 1 and threads() > 1:
            list(thread_pool().map(chunk, pieces))
        else:
            for piece in pieces:
                chunk(piece)
        return BatchResult(out[0], np.rint(out[1][:, 0]).astype(int), out[2], out[3],
                           m.state_names, m.output_names, m.phase_names, m.failure_names, np.rint(out[4]).astype(int))

    @renamed_keywords(p="parameters")
    def jacobian(self, x, u=None, parameters=None, controls: Sequence[str] | None = None,
                 states: bool = True) -> StepJacobian:
        """Jacobians at (x, u, parameters); ``controls`` limits dx_du/dy_du to those columns
        (cheaper), ``states=False`` skips dx_dx/dy_dx."""
        xv, uv, pv = self._inputs(x, u, parameters)
        m = self.model
        si = tuple(range(m.nx)) if states else ()
        ci = tuple(range(m.nu)) if controls is None else tuple(m.control_names.index(c) for c in controls)
        A, B, C, D, xn, fail, y = self._jacobian_function(si, ci)(xv, uv, pv)
        res = self._result(xv, uv, np.asarray(xn).ravel(), float(np.asarray(fail).ravel()[0]), np.asarray(y).ravel(),
                           np.full(len(self.model.phase_names), np.nan))
        def arr(M):
            return np.asarray(M, dtype=float)
        return StepJacobian(arr(A), arr(B), arr(C), arr(D), res)

    def symbolic(self, x, u, p):
        """The step as CasADi expressions (for building NLPs): (x_next, fail, y)."""
        xn, fail, y = self.function(x, u, p)[:3]
        return xn, fail, y

    @renamed_keywords(p="parameters")
    def phase_ends(self, x, u=None, parameters=None) -> dict[str, np.ndarray]:
        """The full state at the end of each phase (before its transition), e.g. for checking
        that the terminal guard is zero there."""
        xv, uv, pv = self._inputs(x, u, parameters)
        flat = np.asarray(self.function(xv, uv, pv)[5]).ravel()
        out, i = {}, 0
        for ph in self.model.meta.phases:
            n = len(ph.states)
            out[ph.name] = flat[i:i + n]
            i += n
        return out


#: the modules whose code builds a step's CasADi graph: a library found by
#: :meth:`StepMap.recipe` is stale once any of their source (or constants) changes
_ENGINE_MODULES = ("stepmap.optim.core.integrate", "stepmap.optim.core.step_map", "stepmap.optim.core.model",
                   "stepmap.optim.core.dop853", "stepmap.failures", "stepmap.meta")


@lru_cache(maxsize=None)
def _file_hash(path: str) -> str:
    with open(path, "rb") as fh:
        return hashlib.sha256(fh.read()).hexdigest()


def engine_fingerprint() -> str:
    """A hash of the source of the modules that build a step's graph (:data:`_ENGINE_MODULES`) and
    of their public upper-case constants as they are now (a constant set at run time, e.g. in a
    test, makes another graph).  Part of :meth:`StepMap.recipe`."""
    h = hashlib.sha256()
    for name in _ENGINE_MODULES:
        mod = sys.modules.get(name) or __import__(name, fromlist=["_"])
        h.update(_file_hash(mod.__file__).encode())
        constants = [(k, repr(v)) for k, v in vars(mod).items()
                     if k.isupper() and not k.startswith("_") and isinstance(v, (bool, int, float, str, tuple, dict))]
        h.update(repr(sorted(constants)).encode())
    return h.hexdigest()


def _flat(f: ca.Function):
    return lambda *a: [np.asarray(r).ravel(order="F") for r in f(*a)]


def _shaped(f: ca.Function):
    return lambda *a: [np.asarray(r) for r in f(*a)]


class Evaluator:
    """One of a step map's functions: compiled C once its library is loaded, else the CasADi
    virtual machine (while a :class:`~stepmap.optim.core.compile.BackgroundBuild` compiles the
    library, or without a compiler).  Called like the compiled function; switches to it on the
    first call after its library is there.

    Parameters
    ----------
    name : str
        The function's name in its library.
    compiled : NativeFunction, optional
        The compiled function, when loaded already.
    interpreted : callable, optional
        The interpreted function, returning what the compiled one returns.
    build : BackgroundBuild, optional
        The library being compiled.
    shaped : bool
        Return the outputs in their shapes (else flat, column-major).
    """

    def __init__(self, name: str, compiled=None, interpreted=None, build=None, shaped: bool = False):
        self.name, self._interpreted, self._build, self._shaped = name, interpreted, build, shaped
        self._compiled = self.library = None
        if compiled is not None:
            self._adopt(compiled)

    def _adopt(self, native) -> None:
        self.library = native.library
        if self._shaped:
            shapes = native.out_shapes
            self._compiled = lambda *a: [r.reshape(sh, order="F") for r, sh in zip(native(*a), shapes)]
        else:
            self._compiled = native

    def _take(self, wait: bool) -> None:
        out = self._build.result(wait)
        if out is not None:
            self._build = None
            self._adopt(out[self.name])
        elif self._build.failed:
            self._build = None

    @property
    def native(self) -> bool:
        """Whether it runs compiled now."""
        if self._build is not None:
            self._take(False)
        return self._compiled is not None

    def wait(self) -> bool:
        """Wait until its library is compiled (if it is being compiled); whether it runs compiled."""
        if self._build is not None:
            self._take(True)
        return self._compiled is not None

    def __call__(self, *args):
        if self._build is not None:
            self._take(False)
        return (self._compiled or self._interpreted)(*args)


class StepFunctions(Mapping):
    """The step's :class:`Evaluator` s by key (``"single"``, :data:`BATCH_CHUNK`,
    :data:`SMALL_CHUNK`); ``["native"]`` says whether they all run compiled now."""

    def __init__(self, evaluators: dict):
        self.evaluators = evaluators

    def __getitem__(self, key):
        if key == "native":
            return all(e.native for e in self.evaluators.values())
        return self.evaluators[key]

    def __iter__(self):
        return iter([*self.evaluators, "native"])

    def __len__(self) -> int:
        return len(self.evaluators) + 1

    def wait(self) -> bool:
        return all([e.wait() for e in self.evaluators.values()])


def threads() -> int:
    """Threads for batch evaluation: $STEPMAP_THREADS, else the machine's cores."""
    return max(1, int(os.environ.get("STEPMAP_THREADS", os.cpu_count() or 1)))


@lru_cache(maxsize=1)
def thread_pool():
    """The threads that evaluate compiled functions in parallel (:func:`threads` of them; the
    compiled C releases the GIL): batches of steps, the planner's per-step derivatives."""
    from concurrent.futures import ThreadPoolExecutor

    return ThreadPoolExecutor(max_workers=threads(), thread_name_prefix="stepmap-batch")


def step_map(model, **options: str) -> StepMap:
    """The step map of ``model``, one per model formulation and process.

    Parameters
    ----------
    model : str, GeneratedModel, StepMap or generated module
        A built-in model name (with ``options``, e.g. ``switch="ldot"``), a model from
        ``stepmap.load_model(...)`` (a user's file, module or frozen declaration), a step map
        (returned as it is) or a module printed by ``stepmap codegen``.
    **options : str
        A built-in model's options (e.g. ``switch="ldot"`` for the hopper).

    Returns
    -------
    StepMap
        Built once per process for the model's generated module and formulation hash
        (:mod:`~stepmap.optim.infra.registry`).

    Raises
    ------
    ValueError
        For any other kind of object, saying what to pass.

    See Also
    --------
    StepMap : the step map itself, its batch, Jacobian and adjoint.
    fixed_point : a period-one cycle of the step map.
    trajectory : the continuous motion within the steps.
    stepmap.load_model : a user's model for ``model``.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> F = so.step_map("hopper")
    >>> r = F({"xdot": 5.0, "y": 1.3}, {"theta": 0.35, "Pb": 0.0, "Pt": 0.0})
    >>> r.failure.name, {k: round(v, 4) for k, v in r.next_state.items()}
    ('NONE', {'xdot': 4.9727, 'y': 1.3136})
    >>> F is so.step_map("hopper")
    True
    """
    if isinstance(model, StepMap):
        if options:
            raise InputError(f"options {options} apply to a built-in model name only, not to a StepMap")
        return model
    m = generated_model(model, **options)
    return registry.get("step_map", m, (), lambda: StepMap(m, compile=os.environ.get("STEPMAP_JIT", "1") != "0"))


__all__ = ["StepMap", "StepResult", "BatchResult", "StepJacobian", "step_map", "build_step_function"]
