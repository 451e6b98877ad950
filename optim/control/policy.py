"""Control policies fitted to an OCLF tabulation, with the model's control switch (thesis 4.4.3).

Each control is one fitted function of the section state x, u_j = f_j(x), clipped to the
tabulation's control bounds (the actuator's range).  A table tabulated with the model's declared
control switch (``OCLFProblem(control_switch=True)``; :mod:`~stepmap.optim.control.switch`) gives a
policy with it: a switched control is 0 on its side of the fixed point's measure.  The hopper's
switch is its total energy TE (4.4.3.1-4.4.3.3, Fig. 19):

    theta = f_theta(x)
    Pb    = f_Pb(x)  if TE > TE0, else 0
    Pt    = f_Pt(x)  if TE < TE0, else 0

Without the switch every control is fitted on every solved row.  Three kinds, in dx = x - x*:

* ``"linear"`` (4.4.3.1): f = c0 + sum_i c_i dx_i (the hopper: 3 per control, 9 in all);
* ``"quadratic"`` (4.4.3.2): f = c0 + sum_i c_i dx_i + sum_{i <= j} c_ij dx_i dx_j (the hopper: 18);
* ``"network"`` (4.4.3.3): one MLP per control (:mod:`~stepmap.optim.learning.neural`, Levenberg-Marquardt).

An unswitched control is fitted on every solved row, a switched one on the solved rows of the side
where it acts (least squares; where the unconstrained fit would leave a switched control's bounds at
a training state, cvxpy solves it again with the control constrained to its bounds there).  A policy is a CasADi expression
(:meth:`Policy.function`, :meth:`Policy.generate_c`), evaluates rows with NumPy
(:meth:`Policy.batch`, the rollout controller) and single states through its compiled C
(:meth:`Policy.__call__`).  :func:`verify` is the one-step check of Fig. 21.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from ...errors import InputError
from .switch import ControlSwitch
from ..core.lyapunov import QuadraticLyapunov
from ..core.model import GeneratedModel, generated_model
from ..learning.neural import MLP, generate_c, n_params, train_mlp
from ..infra.store import load_table, save_table

POLICY_KINDS = ("linear", "quadratic", "network")


@dataclass(frozen=True)
class PolicyContext:
    """What every policy of one fixed point shares: the model, x*, S (for V), the parameters,
    the control bounds (clipping) and whether the model's control switch applies."""

    model: str
    module: str
    options: dict
    x_star: np.ndarray
    S: np.ndarray
    parameters: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    state_names: tuple[str, ...]
    control_names: tuple[str, ...]
    control_switch: bool = True

    @classmethod
    def from_table(cls, table) -> "PolicyContext":
        """From a :class:`~stepmap.optim.control.tabulation.Tabulation` of one fixed point."""
        fps = table.fixed_points()
        if len(fps) != 1:
            raise InputError(f"table: a policy is fitted around one fixed point; the table has {len(fps)} "
                             "(select one with table.at(fixed_point))")
        meta = table.metadata
        spec = meta["spec"]
        options = dict(spec.get("options", ()))
        reference = spec.get("model", meta["model"])
        m = generated_model(reference, **options)
        b = meta["bounds"]["controls"]
        return cls(reference, m.module, options, np.array(fps[0]), np.asarray(meta["S"], dtype=float),
                   m.parameter_vector(dict(spec.get("parameters", ()))),
                   np.array([b[n][0] for n in m.control_names], dtype=float),
                   np.array([b[n][1] for n in m.control_names], dtype=float), m.state_names, m.control_names,
                   bool(spec.get("control_switch", True)))

    def load_model(self) -> GeneratedModel:
        return generated_model(self.model, **self.options)

    def switch(self) -> ControlSwitch | None:
        """The control switch around the table's fixed point, or None when it was tabulated without."""
        if not self.control_switch:
            return None
        return ControlSwitch.for_model(self.load_model(), self.x_star, self.parameters)

    @property
    def lyapunov(self) -> QuadraticLyapunov:
        return QuadraticLyapunov(self.x_star, self.S)

    def as_json(self) -> dict:
        return {"model": self.model, "module": self.module, "options": self.options, "x_star": self.x_star.tolist(),
                "S": self.S.tolist(), "parameters": dict(zip(self.load_model().parameter_names, self.parameters.tolist())),
                "lower": self.lower.tolist(), "upper": self.upper.tolist(), "state_names": list(self.state_names),
                "control_names": list(self.control_names), "control_switch": self.control_switch}

    @classmethod
    def from_json(cls, d: dict) -> "PolicyContext":
        m = generated_model(d["model"], **d.get("options", {}))
        return cls(d["model"], m.module, dict(d.get("options", {})), np.array(d["x_star"]), np.array(d["S"]),
                   m.parameter_vector(d["parameters"]), np.array(d["lower"]), np.array(d["upper"]),
                   tuple(d["state_names"]), tuple(d["control_names"]), bool(d.get("control_switch", True)))


class Policy:
    """u = clip(switch(f(x))) (see the module doc).  Subclasses give the unswitched f."""

    kind = "policy"

    def __init__(self, context: PolicyContext, fit_info: dict | None = None):
        self.context = context
        self.switch = context.switch()
        self.fit_info = dict(fit_info or {})
        self._native = None

    # -- subclasses ---------------------------------------------------------------------------
    def raw_batch(self, X: np.ndarray) -> np.ndarray:
        """(n, nx) states -> (n, nu) unswitched, unclipped controls."""
        raise NotImplementedError

    def raw_expression(self, x):
        """The same as a CasADi column of the state column ``x``."""
        raise NotImplementedError

    @property
    def n_params(self) -> int:
        raise NotImplementedError

    def _arrays(self) -> dict:
        raise NotImplementedError

    def _describe(self) -> dict:
        raise NotImplementedError

    # -- evaluation ---------------------------------------------------------------------------
    def batch(self, X) -> np.ndarray:
        """Controls for the rows of X (n, nx): the rollout controller."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape[1] != len(self.context.state_names):
            raise InputError(f"X must have columns {self.context.state_names}, got shape {X.shape}")
        U = self.raw_batch(X) if self.switch is None else self.switch.apply(X, self.raw_batch(X))
        return np.clip(U, self.context.lower, self.context.upper)

    def __call__(self, x) -> np.ndarray:
        """Controls at one state (compiled C through ctypes when a compiler is available)."""
        if self._native is None:
            from ..core.compile import native

            f = self.function()
            fast = native([f], f"policy_{self.kind}", opt="-O2")
            self._native = fast[f.name()] if fast is not None else False
        if self._native is False:
            return self.batch(np.asarray(x, dtype=float)[None])[0]
        return self._native(x)[0]

    def expression(self, x):
        """The policy as a CasADi expression of the state column ``x`` (switch and clipping
        included)."""
        raw = self.raw_expression(x)
        if self.switch is not None:
            raw = ca.vertcat(*self.switch.expression(x, [raw[j] for j in range(raw.numel())]))
        return ca.fmin(ca.fmax(raw, ca.DM(self.context.lower)), ca.DM(self.context.upper))

    def function(self, name: str | None = None) -> ca.Function:
        x = ca.SX.sym("x", len(self.context.state_names))
        return ca.Function(name or f"policy_{self.kind}", [x], [self.expression(x)], ["x"], ["u"])

    def generate_c(self, path, name: str | None = None) -> Path:
        """C for the policy (CasADi code generation): ``path`` (.c) and its header; the function
        ``policy_<kind>(x) -> u`` (CasADi's calling convention)."""
        return generate_c([self.function(name)], path)

    # -- storage ------------------------------------------------------------------------------
    def save(self, path) -> Path:
        """``path``.npz (coefficients or weights) + ``path``.json (context, structure, fit)."""
        meta = {"what": "stepmap policy", "kind": self.kind, "context": self.context.as_json(),
                "switch_level": None if self.switch is None else self.switch.level, "n_params": self.n_params,
                "fit": self.fit_info, **self._describe()}
        return save_table(Path(path), self._arrays(), meta, csv_too=False)

    def as_json(self) -> dict:
        return {"kind": self.kind, "n_params": self.n_params,
                "switch_level": None if self.switch is None else self.switch.level, "fit": self.fit_info,
                **self._describe()}


# -- polynomial policies -------------------------------------------------------------------------
def features(dX: np.ndarray, degree: int) -> np.ndarray:
    """[1, dx_0, dx_1, (dx_0^2, dx_0 dx_1, dx_1^2)] per row (degree 1 or 2)."""
    cols = [np.ones(len(dX))] + [dX[:, i] for i in range(dX.shape[1])]
    if degree == 2:
        n = dX.shape[1]
        cols += [dX[:, i] * dX[:, j] for i in range(n) for j in range(i, n)]
    return np.column_stack(cols)


def feature_names(state_names, degree: int) -> list[str]:
    d = [f"d{n}" for n in state_names]
    out = ["1", *d]
    if degree == 2:
        out += [f"{a}*{b}" if a != b else f"{a}^2" for i, a in enumerate(d) for b in d[i:]]
    return out


class PolynomialPolicy(Policy):
    """Linear (degree 1) or quadratic (degree 2) policy; ``coef`` (nu, n_features), rows in the
    control order, columns as :func:`feature_names`."""

    def __init__(self, context: PolicyContext, degree: int, coef, fit_info: dict | None = None):
        if degree not in (1, 2):
            raise InputError(f"degree must be 1 (linear) or 2 (quadratic), got {degree}")
        super().__init__(context, fit_info)
        self.degree = degree
        self.kind = "linear" if degree == 1 else "quadratic"
        nf = len(feature_names(context.state_names, degree))
        self.coef = np.asarray(coef, dtype=float).reshape(len(context.control_names), nf)

    @property
    def n_params(self) -> int:
        return int(self.coef.size)

    def raw_batch(self, X):
        return features(X - self.context.x_star, self.degree) @ self.coef.T

    def raw_expression(self, x):
        d = x - ca.DM(self.context.x_star)
        n = d.numel()
        phi = [1] + [d[i] for i in range(n)]
        if self.degree == 2:
            phi += [d[i] * d[j] for i in range(n) for j in range(i, n)]
        return ca.mtimes(ca.DM(self.coef), ca.vertcat(*phi))

    def coefficients(self) -> dict[str, dict[str, float]]:
        names = feature_names(self.context.state_names, self.degree)
        return {u: dict(zip(names, map(float, row))) for u, row in zip(self.context.control_names, self.coef)}

    def _arrays(self):
        return {"coef": self.coef}

    def _describe(self):
        return {"degree": self.degree, "features": feature_names(self.context.state_names, self.degree),
                "coefficients": self.coefficients()}


class NetworkPolicy(Policy):
    """One MLP per control (inputs: the state; output: that control)."""

    kind = "network"

    def __init__(self, context: PolicyContext, nets: list[MLP], fit_info: dict | None = None):
        super().__init__(context, fit_info)
        if len(nets) != len(context.control_names) or any(n.n_in != len(context.state_names) or n.n_out != 1
                                                          for n in nets):
            raise InputError("nets: one single-output MLP of the state per control")
        self.nets = list(nets)

    @property
    def n_params(self) -> int:
        return int(sum(n.n_params for n in self.nets))

    def raw_batch(self, X):
        return np.column_stack([n(X)[:, 0] for n in self.nets])

    def raw_expression(self, x):
        return ca.vertcat(*[n.expression(x) for n in self.nets])

    def _arrays(self):
        out = {}
        for name, net in zip(self.context.control_names, self.nets):
            out.update(net.arrays(f"{name}_"))
        return out

    def _describe(self):
        return {"nets": {name: net.describe() for name, net in zip(self.context.control_names, self.nets)}}


def load_policy(path) -> Policy:
    """A policy saved with :meth:`Policy.save`."""
    arrays, meta = load_table(Path(path))
    if meta.get("what") != "stepmap policy":
        raise InputError(f"path: {path} is not a saved stepmap policy")
    ctx = PolicyContext.from_json(meta["context"])
    if meta["kind"] in ("linear", "quadratic"):
        return PolynomialPolicy(ctx, int(meta["degree"]), arrays["coef"], meta.get("fit"))
    nets = [MLP.from_arrays(arrays, meta["nets"][n], f"{n}_") for n in ctx.control_names]
    return NetworkPolicy(ctx, nets, meta.get("fit"))


# -- fitting ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Rows:
    """The solved rows of a table and which of them train each control."""

    X: np.ndarray
    U: np.ndarray
    train: list              # per control: boolean rows


def _training_rows(table, ctx: PolicyContext, sw: ControlSwitch | None) -> _Rows:
    ok = table.ok
    if not ok.any():
        raise InputError("table: no solved rows to fit")
    X, U = table.states[ok], table.controls[ok]
    if sw is None:
        return _Rows(X, U, [np.ones(len(X), dtype=bool)] * len(ctx.control_names))
    allowed = sw.allowed(X)
    return _Rows(X, U, [allowed[:, j] for j in range(len(ctx.control_names))])


def _lstsq(A, y, lo: float, hi: float, switched: bool) -> tuple[np.ndarray, str]:
    """Least squares; for a switched control, constrained to [lo, hi] at the training rows (cvxpy)
    when the unconstrained fit leaves them."""
    c, *_ = np.linalg.lstsq(A, y, rcond=None)
    pred = A @ c
    span = max(1.0, float(np.max(np.abs(y))))
    if not switched or (pred.min() >= lo - 1e-9 * span and pred.max() <= hi + 1e-9 * span):
        return c, "lstsq"
    import cvxpy as cp

    v = cp.Variable(A.shape[1])
    cons = [A @ v >= lo] + ([A @ v <= hi] if np.isfinite(hi) else [])
    prob = cp.Problem(cp.Minimize(cp.sum_squares(A @ v - y) / span ** 2), cons)
    prob.solve()
    if v.value is None or prob.status not in ("optimal", "optimal_inaccurate"):
        return c, f"lstsq (cvxpy: {prob.status})"
    return np.asarray(v.value, dtype=float), f"cvxpy ({prob.status})"


def fit_polynomial_policy(table, degree: int) -> PolynomialPolicy:
    """Linear (1) or quadratic (2) policy by least squares on a one-fixed-point table."""
    if degree not in (1, 2):
        raise InputError(f"degree must be 1 (linear) or 2 (quadratic), got {degree}")
    ctx = PolicyContext.from_table(table)
    sw = ctx.switch()
    rows = _training_rows(table, ctx, sw)
    Phi = features(rows.X - ctx.x_star, degree)
    coef, info = np.zeros((len(ctx.control_names), Phi.shape[1])), {}
    for j, name in enumerate(ctx.control_names):
        sel = rows.train[j]
        if sel.sum() == 0:
            info[name] = {"rows": 0, "method": "none (no training rows: 0)"}
            continue
        if sel.sum() < Phi.shape[1]:
            raise InputError(f"table: {int(sel.sum())} training rows for {name} are fewer than the "
                             f"{Phi.shape[1]} coefficients")
        c, how = _lstsq(Phi[sel], rows.U[sel, j], ctx.lower[j], ctx.upper[j], sw is not None and j in sw.switched)
        coef[j] = c
        res = Phi[sel] @ c - rows.U[sel, j]
        info[name] = {"rows": int(sel.sum()), "method": how, "rmse": float(np.sqrt(np.mean(res ** 2)))}
    return PolynomialPolicy(ctx, degree, coef, info)


def fit_network_policy(table, hidden=(12,), seed: int = 0, restarts: int = 3, l2: float = 1e-6) -> NetworkPolicy:
    """One MLP per control, trained by Levenberg-Marquardt (thesis 4.4.3.3) on the same rows."""
    ctx = PolicyContext.from_table(table)
    sw = ctx.switch()
    rows = _training_rows(table, ctx, sw)
    nets, info = [], {}
    for j, name in enumerate(ctx.control_names):
        sel = rows.train[j]
        if sel.sum() == 0:
            nx = len(ctx.state_names)
            nets.append(MLP((nx, *hidden, 1), np.zeros(n_params((nx, *hidden, 1))), np.zeros(nx), np.ones(nx),
                            [0.0], [1.0]))
            info[name] = {"rows": 0}
            continue
        res = train_mlp(rows.X[sel], rows.U[sel, j], hidden=hidden, seed=seed + 100 * j, restarts=restarts, l2=l2)
        nets.append(res.mlp)
        info[name] = {"rows": int(sel.sum()), **res.as_json()}
    return NetworkPolicy(ctx, nets, info)


def fit_policy(table, kind: str, **kw) -> Policy:
    """Fit a control policy to an OCLF tabulation of one fixed point (4.4.3.1-4.4.3.3).

    With the table's control switch (the module doc) each switched control is fitted on the rows of
    the side where it acts; the result is clipped to the tabulation's control bounds.

    Parameters
    ----------
    table : Tabulation
        A tabulation of one fixed point (:func:`tabulate`; select one with ``table.at(...)``).
    kind : {"linear", "quadratic", "network"}
        Linear (4.4.3.1) or quadratic (4.4.3.2) in x - x* by least squares, or one MLP per
        control trained by Levenberg-Marquardt (4.4.3.3).
    **kw
        For ``"network"`` only, passed to :func:`fit_network_policy`: ``hidden``, ``seed``,
        ``restarts``, ``l2`` (see :func:`train_mlp`); refused for the polynomial kinds.

    Returns
    -------
    Policy
        A :class:`PolynomialPolicy` or :class:`NetworkPolicy`.

    Raises
    ------
    ValueError
        An unknown ``kind``; keyword arguments with a polynomial kind; a table of several fixed points or without solved rows; fewer
        training rows than coefficients.

    See Also
    --------
    tabulate : the table.
    verify : the exact check of a fitted policy.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> problem = so.OCLFProblem(model="hopper", S=(1.0, 11.1), alpha=0.9, control_switch=True)
    >>> table = so.tabulate(problem, so.level_set_samples([(5.0, 1.3)], problem.S, levels=[0.5, 1.0], points=9), workers=1)
    >>> policy = so.fit_policy(table, "linear")
    >>> policy.n_params, policy([5.0, 1.3]).round(3).tolist()
    (9, [0.305, 0.0, 0.0])
    """
    if kw and kind in ("linear", "quadratic"):
        raise InputError(f"fit_policy: {', '.join(sorted(kw))} apply to kind='network' only, not {kind!r}")
    if kind == "linear":
        return fit_polynomial_policy(table, 1)
    if kind == "quadratic":
        return fit_polynomial_policy(table, 2)
    if kind == "network":
        return fit_network_policy(table, **kw)
    raise InputError(f"kind must be one of {POLICY_KINDS}, got {kind!r}")


# -- verification (Fig. 21) ----------------------------------------------------------------------
#: the histogram bins of Fig. 21 (V after one step); a failed step counts above the last bin
VERIFY_BINS = (0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0)


@dataclass(frozen=True)
class Verification:
    """One exact step from each start state with the policy's controls."""

    kind: str
    states: np.ndarray = field(repr=False)
    controls: np.ndarray = field(repr=False)
    V: np.ndarray = field(repr=False)
    V_next: np.ndarray = field(repr=False)       # inf where the step failed
    failure: np.ndarray = field(repr=False)

    def share_below(self, c: float) -> float:
        return float(np.mean(self.V_next < c))

    def histogram(self, bins=VERIFY_BINS) -> dict:
        """Shares per bin of V_next (the last entries: above the last edge, failed steps)."""
        finite = np.isfinite(self.V_next)
        counts, _ = np.histogram(self.V_next[finite], bins=bins)
        return {"edges": list(bins), "shares": (counts / len(self.V_next)).tolist(),
                "above": float(np.mean(finite & (self.V_next >= bins[-1]))), "failed": float(np.mean(~finite))}

    def summary(self) -> dict:
        return {"kind": self.kind, "n": int(len(self.V)), "share_below_0.1": self.share_below(0.1),
                "share_below_0.2": self.share_below(0.2), "share_below_0.3": self.share_below(0.3),
                "share_decreased": float(np.mean(self.V_next < self.V)), "failed": int(np.sum(self.failure != 0)),
                "V_next_median": float(np.median(self.V_next)), "V_next_max": float(np.max(self.V_next)),
                "histogram": self.histogram()}


def verification_states(context: PolicyContext, n: int = 1500, seed: int = 0, c: float = 1.0) -> np.ndarray:
    """``n`` seeded start states uniformly inside V <= c (4.4.3.4: about 1500 inside V <= 1)."""
    if n < 1:
        raise InputError(f"n must be >= 1, got {n}")
    return context.lyapunov.sample_inside(n, np.random.default_rng(seed), c=c)


def verify(policy: Policy, states) -> Verification:
    """One exact step from each start state with the policy's controls: the check of Fig. 21.

    Parameters
    ----------
    policy : Policy
        A fitted policy (:func:`fit_policy`); its context gives the model, parameters and V.
    states : array_like, shape (n, nx)
        Start states at the section, e.g. :func:`verification_states` (uniform inside V <= 1,
        4.4.3.4).

    Returns
    -------
    Verification
        V at the start states, V after the step (inf where the step failed), the controls and
        the failure codes.

    Raises
    ------
    ValueError
        ``states`` without one column per section state.

    See Also
    --------
    fit_policy : the policy.
    stepmap.optim.control.policy.verification_states : start states inside V <= 1.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> problem = so.OCLFProblem(model="hopper", S=(1.0, 11.1), alpha=0.9, control_switch=True)
    >>> table = so.tabulate(problem, so.level_set_samples([(5.0, 1.3)], problem.S, levels=[0.5, 1.0], points=9), workers=1)
    >>> check = so.verify(so.fit_policy(table, "linear"), [[4.8, 1.32], [5.1, 1.29]])
    >>> check.failure.tolist(), bool((check.V_next < 0.3).all())
    ([0, 0], True)
    """
    from ..core.step_map import step_map

    ctx = policy.context
    F = step_map(ctx.model, **ctx.options)
    X = np.atleast_2d(np.asarray(states, dtype=float))
    U = policy.batch(X)
    r = F.batch(X, U, ctx.parameters)
    ly = ctx.lyapunov
    Vn = np.where(r.ok, ly(np.where(r.ok[:, None], r.next_state, ctx.x_star)), np.inf)
    return Verification(policy.kind, X, U, np.asarray(ly(X)), Vn, r.failure)


__all__ = ["Policy", "PolicyContext", "PolynomialPolicy", "NetworkPolicy", "POLICY_KINDS", "fit_polynomial_policy",
           "fit_network_policy", "fit_policy", "load_policy", "features", "feature_names", "Verification", "verify",
           "verification_states", "VERIFY_BINS"]
