"""Polynomial surrogates of any model's step map and its outputs (thesis 7.3.2, eq 7.2, 7.4.2.2).

Second-order polynomials in the inputs (the section state, then the controls; 21 coefficients in
the hopper's five) for each coordinate of the next section state, third-order ones (56 for the
hopper) for the recorded outputs, fitted by least squares on the successful steps of a
:class:`~stepmap.optim.learning.dataset.StepDataset` with a seeded 75/25 train/test split.  The inputs are scaled to [-1, 1] over the data range first (the same
polynomial space, better conditioned).  Accuracy is the thesis's measure, the share of test points
within 90% accuracy (relative error <= 10%), plus RMS and worst-case errors.

A :class:`StepSurrogate` evaluates in numpy and as a CasADi function (x, u) -> (x_next, aux) for
NLPs; it is saved and loaded as ``.npz`` (coefficients) + ``.json`` (metadata), never as code.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Mapping, Sequence

import casadi as ca
import numpy as np

from ...errors import InputError
from .dataset import StepDataset, StepVariables
from ..infra.store import load_table, save_table


def monomials(n_inputs: int, degree: int) -> tuple[tuple[int, ...], ...]:
    """Exponent tuples of every monomial of total degree <= ``degree``, by degree then lexicographic
    (descending); C(n + d, d) of them (21 for n = 5, d = 2; 56 for d = 3)."""
    if n_inputs < 1 or degree < 0:
        raise InputError(f"monomials: need n_inputs >= 1 and degree >= 0, got {n_inputs}, {degree}")
    exps = [e for e in itertools.product(range(degree + 1), repeat=n_inputs) if sum(e) <= degree]
    return tuple(sorted(exps, key=lambda e: (sum(e), tuple(-k for k in e))))


@dataclass(frozen=True)
class Polynomial:
    """p(x) = sum_k c_k prod_j z_j^e_kj with z = (x - center) / half_width."""

    input_names: tuple[str, ...]
    exponents: tuple[tuple[int, ...], ...]
    coefficients: np.ndarray
    center: np.ndarray
    half_width: np.ndarray

    def __post_init__(self):
        n = len(self.input_names)
        if any(len(e) != n for e in self.exponents):
            raise InputError(f"Polynomial: every exponent tuple needs {n} entries")
        if np.shape(self.coefficients) != (len(self.exponents),):
            raise InputError(f"Polynomial: {len(self.exponents)} coefficients expected, got {np.shape(self.coefficients)}")
        if np.any(np.asarray(self.half_width) <= 0):
            raise InputError("Polynomial: half_width must be positive")

    @property
    def degree(self) -> int:
        return max(sum(e) for e in self.exponents)

    def design(self, X: np.ndarray) -> np.ndarray:
        """(n, n_terms) matrix of the monomials at the rows of X."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape[1] != len(self.input_names):
            raise InputError(f"Polynomial: X must have {len(self.input_names)} columns {self.input_names}, got {X.shape}")
        return design_matrix((X - self.center) / self.half_width, self.exponents)

    def __call__(self, X: np.ndarray) -> np.ndarray:
        return self.design(X) @ self.coefficients

    def columns(self, prefix: str = "") -> dict[str, np.ndarray]:
        """The arrays that define it (for saving)."""
        return {f"{prefix}coefficients": self.coefficients, f"{prefix}exponents": np.asarray(self.exponents, dtype=np.int64),
                f"{prefix}center": self.center, f"{prefix}half_width": self.half_width}

    @classmethod
    def from_columns(cls, cols: Mapping[str, np.ndarray], input_names: Sequence[str], prefix: str = "") -> "Polynomial":
        return cls(tuple(input_names), tuple(map(tuple, cols[f"{prefix}exponents"].tolist())),
                   cols[f"{prefix}coefficients"], cols[f"{prefix}center"], cols[f"{prefix}half_width"])

    def casadi(self, x) -> ca.SX | ca.MX:
        """The polynomial as a CasADi expression of the input vector ``x`` (multivariate Horner
        form: few operations, so that NLP derivatives stay small)."""
        z = [(x[j] - float(self.center[j])) / float(self.half_width[j]) for j in range(len(self.input_names))]
        return _horner([(tuple(e), float(c)) for e, c in zip(self.exponents, self.coefficients)], z, 0)


def _horner(terms, z, v):
    """sum_k c_k prod_j z_j^e_kj, nested in z_v, z_{v+1}, ... (terms: (exponents, coefficient))."""
    if v == len(z):
        return sum(c for _, c in terms)
    groups: dict[int, list] = {}
    for e, c in terms:
        groups.setdefault(e[v], []).append((e, c))
    out = 0
    for k in range(max(groups), -1, -1):
        q = _horner(groups[k], z, v + 1) if k in groups else 0
        out = out * z[v] + q if k < max(groups) else q
    return out


def design_matrix(Z: np.ndarray, exponents: Sequence[Sequence[int]]) -> np.ndarray:
    """Columns prod_j Z[:, j] ** e_j for each exponent tuple e."""
    E = np.asarray(exponents, dtype=int)
    powers = [np.ones_like(Z)]
    for _ in range(int(E.max(initial=0))):
        powers.append(powers[-1] * Z)
    A = np.ones((Z.shape[0], len(E)))
    for k, e in enumerate(E):
        for j, d in enumerate(e):
            if d:
                A[:, k] *= powers[d][:, j]
    return A


def fit_polynomial(X: np.ndarray, y: np.ndarray, degree: int, input_names: Sequence[str] | None = None,
                   lower: np.ndarray | None = None, upper: np.ndarray | None = None,
                   min_value: float | None = None) -> Polynomial:
    """Least-squares polynomial of total degree ``degree`` through (X, y).

    ``input_names`` name the columns of X (default ``x0``, ``x1``, ...); ``lower``/``upper`` fix
    the input scaling (default: the range of X).  ``min_value`` adds the constraint
    p(x_i) >= min_value at every training input and solves with cvxpy (e.g. energies and times
    that must not come out negative).
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    y = np.asarray(y, dtype=float).ravel()
    if X.shape[0] != y.shape[0]:
        raise InputError(f"fit_polynomial: X has {X.shape[0]} rows but y has {y.shape[0]}")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(y))):
        raise InputError("fit_polynomial: X and y must be finite (drop the failed steps first)")
    exps = monomials(X.shape[1], degree)
    if X.shape[0] < len(exps):
        raise InputError(f"fit_polynomial: {len(exps)} coefficients need at least as many rows, got {X.shape[0]}")
    lo = X.min(axis=0) if lower is None else np.asarray(lower, dtype=float)
    hi = X.max(axis=0) if upper is None else np.asarray(upper, dtype=float)
    center, half = (hi + lo) / 2, np.where(hi > lo, (hi - lo) / 2, 1.0)
    A = design_matrix((X - center) / half, exps)
    if min_value is None:
        coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    else:
        coef = _constrained_lstsq(A, y, float(min_value))
    names = tuple(f"x{j}" for j in range(X.shape[1])) if input_names is None else tuple(input_names)
    return Polynomial(names, exps, coef, center, half)


def _constrained_lstsq(A: np.ndarray, y: np.ndarray, min_value: float) -> np.ndarray:
    import cvxpy as cp

    Q, R = np.linalg.qr(A)                      # ||A c - y||^2 = ||R c - Q'y||^2 + const
    c = cp.Variable(A.shape[1])
    prob = cp.Problem(cp.Minimize(cp.sum_squares(R @ c - Q.T @ y)), [A @ c >= min_value])
    prob.solve(solver=cp.CLARABEL if "CLARABEL" in cp.installed_solvers() else None)
    if prob.status not in ("optimal", "optimal_inaccurate") or c.value is None:
        raise RuntimeError(f"fit_polynomial: constrained least squares failed ({prob.status})")
    return np.asarray(c.value, dtype=float)


@dataclass(frozen=True)
class FitQuality:
    """Errors on the test points: the share within 90% accuracy (|error| <= 10% of |true|), RMS,
    worst absolute and worst relative error."""

    within_90pct: float
    rms: float
    max_abs: float
    max_rel: float
    n: int


def fit_quality(true: np.ndarray, predicted: np.ndarray, tolerance: float = 0.1) -> FitQuality:
    t, p = np.asarray(true, dtype=float), np.asarray(predicted, dtype=float)
    if t.shape != p.shape or t.size == 0:
        raise InputError(f"fit_quality: true and predicted need the same non-empty shape, got {t.shape}, {p.shape}")
    err = np.abs(p - t)
    with np.errstate(divide="ignore", invalid="ignore"):     # a true 0: relative error 0 if exact, else inf
        rel = np.where(t == 0, np.where(err == 0, 0.0, np.inf), err / np.abs(t))
    return FitQuality(float(np.mean(err <= tolerance * np.abs(t))), float(np.sqrt(np.mean(err**2))),
                      float(err.max()), float(np.max(rel)), int(t.size))


@dataclass(frozen=True)
class StepSurrogate(StepVariables):
    """The approximate step map (eq 7.2) and auxiliary outputs as polynomials of (x, u).

    Parameters
    ----------
    polynomials : dict of str to Polynomial
        ``next_<state>`` for every section state, then the auxiliary outputs.
    domain_lower, domain_upper : ndarray
        The range of the inputs fitted (section state, then controls).
    metadata : dict
        Model, formulation hash, parameters, rules, split and what was fitted.
    state_names, control_names : tuple of str
        The model's section state and controls (the inputs, in this order).
    """

    polynomials: dict[str, Polynomial]
    domain_lower: np.ndarray
    domain_upper: np.ndarray
    metadata: dict
    state_names: tuple[str, ...]
    control_names: tuple[str, ...]

    def __post_init__(self):
        missing = [n for n in self.map_names if n not in self.polynomials]
        if missing:
            raise InputError(f"StepSurrogate: polynomials for {missing} are required")
        wrong = sorted(n for n, p in self.polynomials.items() if p.input_names != self.input_names)
        if wrong:
            raise InputError(f"StepSurrogate: polynomials {wrong} are not of the inputs {self.input_names}")

    @property
    def aux_names(self) -> tuple[str, ...]:
        return tuple(n for n in self.polynomials if n not in self.map_names)

    def predict(self, X: np.ndarray, U: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Every output at the rows of [X U] (or of an X holding the controls too)."""
        Z = np.atleast_2d(np.asarray(X, dtype=float))
        if U is not None:
            Z = np.column_stack([Z, np.atleast_2d(np.asarray(U, dtype=float))])
        return {n: p(Z) for n, p in self.polynomials.items()}

    @cached_property
    def function(self) -> ca.Function:
        """CasADi (x[nx], u[nu]) -> (x_next[nx], aux[len(aux_names)])."""
        x, u = ca.SX.sym("x", len(self.state_names)), ca.SX.sym("u", len(self.control_names))
        z = ca.vertcat(x, u)
        xn = ca.vertcat(*[self.polynomials[n].casadi(z) for n in self.map_names])
        aux = ca.vertcat(*[self.polynomials[n].casadi(z) for n in self.aux_names])
        return ca.Function("surrogate", [x, u], [xn, aux], ["x", "u"], ["x_next", "aux"])

    def save(self, path: Path) -> Path:
        cols = {}
        for n, p in self.polynomials.items():
            cols.update(p.columns(f"{n}__"))
        cols["domain_lower"], cols["domain_upper"] = self.domain_lower, self.domain_upper
        return save_polynomials(path, "stepmap.StepSurrogate", cols, self._meta(), self.input_names)

    def _meta(self) -> dict:
        return dict(self.metadata, outputs=list(self.polynomials), state_names=list(self.state_names),
                    control_names=list(self.control_names),
                    degrees={n: p.degree for n, p in self.polynomials.items()})

    @classmethod
    def load(cls, path: Path) -> "StepSurrogate":
        cols, meta, names = load_polynomials(path, "stepmap.StepSurrogate")
        return cls.from_columns(cols, meta, names)

    @classmethod
    def from_columns(cls, cols: Mapping, meta: dict, names: Sequence[str], prefix: str = "") -> "StepSurrogate":
        """The surrogate of the arrays and metadata :meth:`save` writes (columns under ``prefix``)."""
        meta = dict(meta)
        states, controls = tuple(meta.pop("state_names")), tuple(meta.pop("control_names"))
        if states + controls != tuple(names):
            raise InputError(f"surrogate: inputs {tuple(names)} are not the states {states} and controls {controls}")
        polys = {n: Polynomial.from_columns(cols, names, f"{prefix}{n}__") for n in meta.pop("outputs")}
        meta.pop("degrees", None)
        return cls(polys, cols[f"{prefix}domain_lower"], cols[f"{prefix}domain_upper"], meta, states, controls)


def save_polynomials(path: Path, kind: str, columns: dict, metadata: Mapping, input_names: Sequence[str]) -> Path:
    """npz (coefficients, exponents, scaling) + JSON (``kind``, input names, metadata)."""
    meta = dict(metadata, kind=kind, input_names=list(input_names))
    return save_table(Path(path), columns, meta, csv_too=False)


def load_polynomials(path: Path, kind: str) -> tuple[dict, dict, tuple[str, ...]]:
    """(columns, metadata without bookkeeping keys, input names) of a file written by :func:`save_polynomials`."""
    cols, meta = load_table(Path(path))
    if meta.get("kind") != kind:
        raise InputError(f"{path}: not a saved {kind} (kind {meta.get('kind')!r})")
    names = tuple(meta["input_names"])
    meta = {k: v for k, v in meta.items() if k not in ("kind", "input_names", "columns", "stepmap_version")}
    return cols, meta, names


@dataclass(frozen=True)
class SurrogateFit:
    """A fitted surrogate with its test-set quality per output and the split used."""

    surrogate: StepSurrogate
    quality: dict[str, FitQuality]
    train: np.ndarray          # row indices into the dataset
    test: np.ndarray
    test_true: dict[str, np.ndarray] = field(repr=False)
    test_predicted: dict[str, np.ndarray] = field(repr=False)


def train_test_split(n: int, train_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    if not 0 < train_fraction < 1:
        raise InputError(f"train_fraction must be in (0, 1), got {train_fraction}")
    perm = np.random.default_rng(seed).permutation(n)
    k = int(round(train_fraction * n))
    return np.sort(perm[:k]), np.sort(perm[k:])


def fit_step_surrogate(data: StepDataset, seed: int = 0, train_fraction: float = 0.75, map_degree: int = 2,
                       aux_degree: int = 3, min_values: Mapping[str, float] | None = None,
                       select: np.ndarray | None = None, label: str = "all successful steps",
                       outputs: Sequence[str] | None = None) -> SurrogateFit:
    """Fit the polynomial surrogate of the step map (eq 7.2) and its auxiliary outputs (7.4.2.2).

    Least squares on a seeded train split of the successful steps of ``data``; the quality is
    measured on the rest.

    Parameters
    ----------
    data : StepDataset
        Exact steps with failure labels (:func:`step_dataset`); failed rows are never fitted.
    seed : int
        Seed of the random train/test split.
    train_fraction : float
        Share of the fitted rows used for training, in (0, 1) (0.75: the thesis's 75/25 split).
    map_degree : int
        Total degree of the next-state polynomials (2: 21 coefficients in five inputs).
    aux_degree : int
        Total degree of the auxiliary-output polynomials (3: 56 coefficients in five inputs).
    min_values : mapping of str to float, optional
        Output name -> lower bound the polynomial must respect at every training input (e.g.
        energies and times that must not come out negative; solved with cvxpy).
    select : ndarray of bool, shape (n,), optional
        Row mask: fit only the successful steps where it holds (default: all successful steps).
    label : str
        What was fitted, recorded in the metadata as ``fitted_on``.
    outputs : sequence of str, optional
        The auxiliary outputs fitted (default: every output the dataset records).

    Returns
    -------
    SurrogateFit
        The :class:`StepSurrogate`, the test-set :class:`FitQuality` per output and the split.

    Raises
    ------
    ValueError
        No successful step to fit; ``select`` with the wrong length; ``train_fraction`` outside
        (0, 1); fewer training rows than coefficients; outputs the dataset does not hold.
    RuntimeError
        The constrained least squares of ``min_values`` fails.

    See Also
    --------
    step_dataset : the data.
    fit_planning_surrogate : the fit the planners use.
    surrogate_model : the planners' model from a fit.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> grid = so.dataset_grid("hopper_nondim", {"xdot": (0.5, 2), "y": (1.01, 1.5), "Pb": (0, 7), "Pt": (0, 7)}, 5)
    >>> data = so.step_dataset("hopper_nondim", grid.points())
    >>> fit = so.fit_step_surrogate(data, seed=0)
    >>> [n for n in fit.quality if n.startswith("next_")], fit.quality["next_y"].within_90pct > 0.5
    (['next_xdot', 'next_y'], True)
    """
    if select is not None and np.shape(select) != data.ok.shape:
        raise InputError(f"fit_step_surrogate: select must have one entry per row ({len(data)}), got {np.shape(select)}")
    aux = data.output_names if outputs is None else tuple(outputs)
    unknown = sorted(set(aux) - set(data.output_names))
    if unknown:
        raise InputError(f"outputs: {unknown} are not in the dataset (it holds {data.output_names})")
    use = data.ok if select is None else data.ok & np.asarray(select, dtype=bool)
    ok = np.flatnonzero(use)
    if len(ok) == 0:
        raise InputError("fit_step_surrogate: no successful steps to fit")
    tr, te = train_test_split(len(ok), train_fraction, seed)
    tr, te = ok[tr], ok[te]
    X = data.inputs
    lo, hi = X.min(axis=0), X.max(axis=0)
    polys, quality, truth, pred = {}, {}, {}, {}
    for name in data.map_names + aux:
        deg = map_degree if name in data.map_names else aux_degree
        mv = (min_values or {}).get(name)
        p = fit_polynomial(X[tr], data.outputs[name][tr], deg, data.input_names, lo, hi, min_value=mv)
        polys[name] = p
        truth[name], pred[name] = data.outputs[name][te], p(X[te])
        quality[name] = fit_quality(truth[name], pred[name])
    meta = {k: data.metadata.get(k) for k in ("model", "formulation_hash", "parameters", "rules", "engine")}
    meta.update(seed=seed, train_fraction=train_fraction, n_train=int(len(tr)), n_test=int(len(te)),
                thesis="7.4.2.2", min_values=dict(min_values or {}), fitted_on=label)
    return SurrogateFit(StepSurrogate(polys, lo, hi, meta, data.state_names, data.control_names), quality, tr, te,
                        truth, pred)


def in_box(data: StepDataset, lower: Sequence[float] | None = None, upper: Sequence[float] | None = None) -> np.ndarray:
    """Rows whose next section state lies in [lower, upper] (default: the box of the dataset's
    section-state inputs, e.g. 7.4.2.1's apex speeds and heights)."""
    nx = len(data.state_names)
    X = data.inputs[:, :nx]
    lo = X.min(axis=0) if lower is None else np.asarray(lower, dtype=float)
    hi = X.max(axis=0) if upper is None else np.asarray(upper, dtype=float)
    if lo.shape != (nx,) or hi.shape != (nx,):
        raise InputError(f"lower, upper: {nx} entries {data.state_names} expected")
    N = np.column_stack([data.outputs[n] for n in data.map_names])
    with np.errstate(invalid="ignore"):
        return np.all((N >= lo) & (N <= hi), axis=1)


def fit_planning_surrogate(data: StepDataset, seed: int = 0, outputs: Sequence[str] | None = None) -> SurrogateFit:
    """The surrogate a stepping-stone planner uses (7.4.2.2, for the MPC of 7.4.3).

    As :func:`fit_step_surrogate` with its defaults, on the successful steps whose next section
    state stays in the box of the dataset's states (:func:`in_box`: the planner keeps every state
    there, so steps leaving it are never planned).

    Parameters
    ----------
    data : StepDataset
        Exact steps with failure labels (:func:`step_dataset`).
    seed : int
        Seed of the random train/test split.
    outputs : sequence of str, optional
        The auxiliary outputs fitted (default: every output the dataset records).

    Returns
    -------
    SurrogateFit

    Raises
    ------
    ValueError
        No successful step whose next state stays in the box.

    See Also
    --------
    fit_step_surrogate : the fit on every successful step.
    surrogate_model : the planners' model from it.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> grid = so.dataset_grid("hopper_nondim", {"xdot": (0.5, 2), "y": (1.01, 1.5), "Pb": (0, 7), "Pt": (0, 7)}, 5)
    >>> fit = so.fit_planning_surrogate(so.step_dataset("hopper_nondim", grid.points()))
    >>> fit.surrogate.metadata["fitted_on"]
    'successful steps whose next state stays in the data box'
    """
    return fit_step_surrogate(data, seed=seed, select=in_box(data), outputs=outputs,
                              label="successful steps whose next state stays in the data box")


__all__ = ["save_polynomials", "load_polynomials", "in_box", "fit_planning_surrogate", "monomials", "Polynomial",
           "fit_polynomial", "FitQuality", "fit_quality", "StepSurrogate", "SurrogateFit", "fit_step_surrogate",
           "train_test_split"]
