"""Small multilayer perceptrons as CasADi expressions (thesis 4.4.3.3, 6.5.2.2, 6.6.2).

    y = D_y( W_L tanh( ... tanh(W_1 N_x(x) + b_1) ... ) + b_L )

with N_x(x) = (x - x_offset) / x_scale and D_y(z) = y_offset + y_scale z (input/output
normalisation, from the training data).  The network is a CasADi expression, so it can be
evaluated in a CasADi Function, embedded in an NLP or printed as C for a robot
(:meth:`MLP.generate_c`); :meth:`MLP.__call__` evaluates rows of inputs with NumPy.

Training (:func:`train_mlp`) is a Levenberg-Marquardt fit of the mean squared error, as the thesis
(MATLAB's trainlm): ``scipy.optimize.least_squares(method="lm")`` on the residuals, with their
Jacobian by CasADi's automatic differentiation, from ``restarts`` seeded initialisations (the best
is kept).  A small ridge term ``l2`` (residuals sqrt(l2) * w) keeps the fit well posed.
Everything is seeded: the same data and seed give the same network.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import casadi as ca
import numpy as np

from ...errors import InputError
from ...result import Result
from ...status import Status
from ..infra.store import load_table, save_table

ACTIVATIONS = ("tanh",)


def _rows(X, what: str) -> np.ndarray:
    """A 2-D float array of rows (a 1-D array is one column)."""
    X = np.asarray(X, dtype=float)
    return X[:, None] if X.ndim == 1 else X


def _as_2d(X, n: int, what: str) -> np.ndarray:
    X = _rows(X, what)
    if X.ndim != 2 or X.shape[1] != n:
        raise InputError(f"{what} must have {n} column(s), got shape {np.shape(X)}")
    if not np.all(np.isfinite(X)):
        raise InputError(f"{what} must be finite")
    return X


@dataclass(frozen=True)
class MLP:
    """A fully connected network ``sizes = (n_in, h_1, ..., n_out)``: tanh hidden layers, a linear
    output layer.  ``weights`` is flat: per layer, W (row-major, n_out x n_in) then b."""

    sizes: tuple[int, ...]
    weights: np.ndarray = field(repr=False)
    x_offset: np.ndarray = field(repr=False)
    x_scale: np.ndarray = field(repr=False)
    y_offset: np.ndarray = field(repr=False)
    y_scale: np.ndarray = field(repr=False)
    activation: str = "tanh"

    def __post_init__(self):
        sizes = tuple(int(s) for s in self.sizes)
        if len(sizes) < 2 or min(sizes) < 1:
            raise InputError(f"sizes must be (n_in, hidden..., n_out) with positive entries, got {self.sizes}")
        if self.activation not in ACTIVATIONS:
            raise InputError(f"activation must be one of {ACTIVATIONS}, got {self.activation!r}")
        object.__setattr__(self, "sizes", sizes)
        p = np.asarray(self.weights, dtype=float).ravel()
        if p.size != n_params(sizes):
            raise InputError(f"weights must have {n_params(sizes)} entries for sizes {sizes}, got {p.size}")
        object.__setattr__(self, "weights", p)
        for name, n in (("x_offset", sizes[0]), ("x_scale", sizes[0]), ("y_offset", sizes[-1]), ("y_scale", sizes[-1])):
            v = np.asarray(getattr(self, name), dtype=float).ravel()
            if v.shape != (n,) or not np.all(np.isfinite(v)):
                raise InputError(f"{name} must be {n} finite numbers, got {v}")
            if name.endswith("scale") and np.any(v <= 0):
                raise InputError(f"{name} must be positive, got {v}")
            object.__setattr__(self, name, v)

    @property
    def n_in(self) -> int:
        return self.sizes[0]

    @property
    def n_out(self) -> int:
        return self.sizes[-1]

    @property
    def n_params(self) -> int:
        return self.weights.size

    # -- construction --------------------------------------------------------------------------
    @classmethod
    def initial(cls, sizes: Sequence[int], seed: int = 0, X=None, Y=None) -> "MLP":
        """Glorot-uniform weights, zero biases (seeded); normalisation from data X, Y (mean and
        standard deviation per column) when given, else none."""
        sizes = tuple(int(s) for s in sizes)
        rng = np.random.default_rng(seed)
        parts = []
        for a, b in zip(sizes[:-1], sizes[1:]):
            lim = np.sqrt(6.0 / (a + b))
            parts += [rng.uniform(-lim, lim, (b, a)).ravel(), np.zeros(b)]
        xo, xs = _normaliser(X, sizes[0], "X")
        yo, ys = _normaliser(Y, sizes[-1], "Y")
        return cls(sizes, np.concatenate(parts), xo, xs, yo, ys)

    def with_weights(self, weights) -> "MLP":
        return MLP(self.sizes, weights, self.x_offset, self.x_scale, self.y_offset, self.y_scale, self.activation)

    def layers(self, weights=None) -> list[tuple]:
        """[(W, b), ...] views of ``weights`` (NumPy array or CasADi vector)."""
        p = self.weights if weights is None else weights
        out, i = [], 0
        for a, b in zip(self.sizes[:-1], self.sizes[1:]):
            if isinstance(p, np.ndarray):
                W = p[i:i + a * b].reshape(b, a)
            else:
                W = ca.reshape(p[i:i + a * b], a, b).T          # row-major, as the NumPy view
            out.append((W, p[i + a * b:i + a * b + b]))
            i += a * b + b
        return out

    # -- evaluation ----------------------------------------------------------------------------
    def __call__(self, X) -> np.ndarray:
        """Rows of inputs (n, n_in) -> (n, n_out); a single input (n_in,) -> (n_out,)."""
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1 and (self.n_in > 1 or X.size == 1)
        H = (_as_2d(X[None] if single else X, self.n_in, "X") - self.x_offset) / self.x_scale
        L = self.layers()
        for W, b in L[:-1]:
            H = np.tanh(H @ W.T + b)
        W, b = L[-1]
        Y = self.y_offset + self.y_scale * (H @ W.T + b)
        return Y[0] if single else Y

    def normalised_expression(self, xn, weights):
        """The network on normalised input ``xn`` (CasADi column), normalised output, with
        ``weights`` (numeric or symbolic)."""
        h = xn
        L = self.layers(weights)
        for W, b in L[:-1]:
            h = ca.tanh(ca.mtimes(W, h) + b)
        W, b = L[-1]
        return ca.mtimes(W, h) + b

    def expression(self, x):
        """The network as a CasADi expression of the column ``x`` (n_in), weights embedded."""
        xn = (x - ca.DM(self.x_offset)) / ca.DM(self.x_scale)
        return ca.DM(self.y_offset) + ca.DM(self.y_scale) * self.normalised_expression(xn, ca.DM(self.weights))

    def function(self, name: str = "mlp") -> ca.Function:
        x = ca.SX.sym("x", self.n_in)
        return ca.Function(name, [x], [self.expression(x)], ["x"], ["y"])

    def generate_c(self, path, name: str = "mlp") -> Path:
        """Write the network as C (CasADi code generation): ``path`` (.c) and its header."""
        return generate_c([self.function(name)], path)

    # -- storage -------------------------------------------------------------------------------
    def arrays(self, prefix: str = "") -> dict[str, np.ndarray]:
        return {f"{prefix}params": self.weights, f"{prefix}x_offset": self.x_offset, f"{prefix}x_scale": self.x_scale,
                f"{prefix}y_offset": self.y_offset, f"{prefix}y_scale": self.y_scale}

    def describe(self) -> dict:
        return {"sizes": list(self.sizes), "activation": self.activation, "n_params": self.n_params}

    @classmethod
    def from_arrays(cls, arrays, description: dict, prefix: str = "") -> "MLP":
        return cls(tuple(description["sizes"]), arrays[f"{prefix}params"], arrays[f"{prefix}x_offset"],
                   arrays[f"{prefix}x_scale"], arrays[f"{prefix}y_offset"], arrays[f"{prefix}y_scale"],
                   description.get("activation", "tanh"))

    def save(self, path, metadata: dict | None = None) -> Path:
        """``path``.npz (weights, normalisation) + ``path``.json (sizes, training information)."""
        return save_table(Path(path), self.arrays(), {"what": "MLP", **self.describe(), **(metadata or {})},
                          csv_too=False)

    @classmethod
    def load(cls, path) -> "MLP":
        arrays, meta = load_table(Path(path))
        return cls.from_arrays(arrays, meta)


def n_params(sizes: Sequence[int]) -> int:
    return int(sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:])))


def _normaliser(A, n: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    if A is None:
        return np.zeros(n), np.ones(n)
    A = _as_2d(A, n, what)
    sd = A.std(axis=0)
    return A.mean(axis=0), np.where(sd > 1e-12 * np.maximum(1.0, np.abs(A.mean(axis=0))), sd, 1.0)


def generate_c(functions: Sequence[ca.Function], path) -> Path:
    """CasADi C code of ``functions`` in one file ``path`` (+ header ``path`` with .h)."""
    path = Path(path)
    if path.suffix != ".c":
        path = path.with_suffix(".c")
    if not path.stem.isidentifier():
        raise InputError(f"path: the file name {path.stem!r} must be a C identifier (letters, digits, _)")
    path.parent.mkdir(parents=True, exist_ok=True)
    cg = ca.CodeGenerator(path.name, {"with_header": True})
    for f in functions:
        cg.add(f)
    with tempfile.TemporaryDirectory(dir=path.parent, prefix=".generate_c.") as tmp:
        cg.generate(tmp + os.sep)       # then renamed into place: a kill leaves no half-written C
        for written in (path, path.with_suffix(".h")):
            os.replace(Path(tmp) / written.name, written)
    return path


# -- training ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TrainResult(Result):
    """A trained network and how the fit went (``rmse`` per output, in the data's units).

    ``status``: ``SOLVED`` when ``least_squares`` met a tolerance (its ``solver_status`` > 0),
    ``MAX_ITERATIONS`` at ``max_nfev`` (0), else ``FAILED``; ``message`` is its message and
    ``seconds`` the time of all restarts."""

    mlp: MLP
    rmse: np.ndarray
    cost: float
    nfev: int
    solver_status: int
    seed: int
    restarts: int

    json_omit = ("mlp",)

    def as_json(self) -> dict:
        """The fields (:meth:`~stepmap.result.Result.as_json`) and the network's description."""
        return super().as_json() | self.mlp.describe()


def train_mlp(X, Y, hidden: Sequence[int] = (12,), seed: int = 0, restarts: int = 3, l2: float = 1e-6,
              max_nfev: int = 3000) -> TrainResult:
    """Fit an MLP to rows X -> Y by Levenberg-Marquardt, as MATLAB's trainlm (4.4.3.3, 6.5.2.2).

    The mean squared error of the normalised outputs (plus the ridge term) is minimised by
    ``scipy.optimize.least_squares(method="lm")`` with the Jacobian by CasADi's automatic
    differentiation, from ``restarts`` seeded initialisations; the lowest cost is kept.

    Parameters
    ----------
    X : array_like, shape (n, n_in) or (n,)
        Input rows (a 1-D array is one column); finite.
    Y : array_like, shape (n, n_out) or (n,)
        Target rows, as many as ``X``; finite.
    hidden : sequence of int
        Sizes of the tanh hidden layers (the output layer is linear).
    seed : int
        Seed of the first Glorot-uniform initialisation; restart ``r`` uses ``seed + r``.
    restarts : int
        Initialisations tried, >= 1.
    l2 : float
        Ridge weight on the network's weights, >= 0 (residuals ``sqrt(l2) * w``); keeps the fit
        well posed.
    max_nfev : int
        Cap on residual evaluations per restart.

    Returns
    -------
    TrainResult
        The network, the RMS error per output (in the units of ``Y``), the final cost and
        scipy's status and message.

    Raises
    ------
    ValueError
        ``X`` and ``Y`` with different rows or non-finite entries; ``restarts`` < 1; ``l2`` < 0;
        fewer residuals than weights with ``l2 = 0``.

    See Also
    --------
    fit_policy : ``kind="network"`` trains one per control.
    train_cycle_policy : the policy over fixed points.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> import numpy as np
    >>> X = np.linspace(-1, 1, 40)[:, None]
    >>> fit = so.train_mlp(X, np.sin(2 * X), hidden=(6,), seed=0, restarts=1)
    >>> float(fit.rmse[0]) < 0.05
    True
    """
    from scipy.optimize import least_squares

    X, Y = _rows(X, "X"), _rows(Y, "Y")
    X, Y = _as_2d(X, X.shape[-1], "X"), _as_2d(Y, Y.shape[-1], "Y")
    if X.shape[0] != Y.shape[0]:
        raise InputError(f"X and Y must have the same rows, got {X.shape[0]} and {Y.shape[0]}")
    if restarts < 1:
        raise InputError(f"restarts must be >= 1, got {restarts}")
    if not l2 >= 0:
        raise InputError(f"l2 must be >= 0, got {l2}")
    sizes = (X.shape[1], *[int(h) for h in hidden], Y.shape[1])
    base = MLP.initial(sizes, seed, X, Y)
    if X.shape[0] * Y.shape[1] + (base.n_params if l2 > 0 else 0) < base.n_params:
        raise InputError(f"{X.shape[0]} rows are too few for {base.n_params} weights without l2 > 0")
    res_fn, jac_fn = _residuals(base, X, Y, l2)
    best, t0 = None, time.perf_counter()
    for r in range(restarts):
        w0 = MLP.initial(sizes, seed + r).weights
        sol = least_squares(res_fn, w0, jac=jac_fn,
                            method="lm", max_nfev=max_nfev, xtol=1e-12, ftol=1e-12, gtol=1e-12)
        if best is None or sol.cost < best.cost:
            best = sol
    mlp = base.with_weights(best.x)
    rmse = np.sqrt(np.mean((mlp(X) - Y) ** 2, axis=0))
    status = Status.SOLVED if best.status > 0 else Status.MAX_ITERATIONS if best.status == 0 else Status.FAILED
    return TrainResult(mlp, rmse, float(best.cost), int(best.nfev), int(best.status), seed, restarts, status=status,
                       message=str(best.message), seconds=time.perf_counter() - t0)


#: rows per call of the compiled residual/Jacobian function (the last block is padded)
TRAIN_BLOCK = 128


def _residuals(net: MLP, X, Y, l2: float):
    """r(w) = [vec(net_w(Xn) - Yn); sqrt(l2) w] and its Jacobian: the network and its gradient in
    the weights per sample (CasADi SX, AD), mapped over blocks of rows and compiled to C (cached per
    architecture; interpreted without a compiler)."""
    from ..core.compile import native

    w = ca.SX.sym("w", net.n_params)
    xn = ca.SX.sym("xn", net.n_in)
    y = net.normalised_expression(xn, w)
    n, k, P = X.shape[0], net.n_out, net.n_params
    fj = ca.Function("mlp_fit", [xn, w], [y, ca.densify(ca.jacobian(y, w))])
    fj = fj.map("mlp_fit_block", "serial", TRAIN_BLOCK, [1], [])      # the weights are shared, not mapped
    fast = native([fj], "mlp_fit_" + "x".join(map(str, net.sizes)), opt="-O2")
    Xn = ((X - net.x_offset) / net.x_scale).T
    Yn = ((Y - net.y_offset) / net.y_scale)
    starts = range(0, n, TRAIN_BLOCK)
    blocks = []
    for s0 in starts:                            # (n_in, TRAIN_BLOCK) column blocks, the last padded
        B = Xn[:, s0:s0 + TRAIN_BLOCK]
        blocks.append(np.hstack([B, np.repeat(B[:, -1:], TRAIN_BLOCK - B.shape[1], axis=1)]))
    ridge = np.sqrt(l2)
    cache = {}

    def block(B, wv):
        if fast is not None:
            out, jac = fast[fj.name()](B, wv)
        else:
            out, jac = (np.asarray(v).ravel(order="F") for v in fj(B, wv))
        return out.reshape(TRAIN_BLOCK, k), jac.reshape(TRAIN_BLOCK, P, k).transpose(0, 2, 1)

    def both(wv):
        key = wv.tobytes()
        if key not in cache:
            cache.clear()
            parts = [block(B, wv) for B in blocks]
            out = np.concatenate([o for o, _ in parts])[:n]
            J = np.concatenate([j for _, j in parts])[:n].reshape(n * k, P)
            r = (out - Yn).ravel()                                  # row by row, output by output
            if l2 > 0:
                r, J = np.r_[r, ridge * wv], np.vstack([J, ridge * np.eye(P)])
            cache[key] = (r, J)
        return cache[key]

    return (lambda wv: both(wv)[0]), (lambda wv: both(wv)[1])


__all__ = ["MLP", "TrainResult", "train_mlp", "generate_c", "n_params"]
