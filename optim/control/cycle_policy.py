"""A control policy over fixed points, u = f(x_i, x_k) (thesis 6.5.2.2, 6.6.2-6.6.3).

Trained on OCLF solutions tabulated for several limit cycles x_i (:mod:`.tabulation`), one
network per control (:mod:`.neural`, Levenberg-Marquardt, one hidden layer of 12 as the thesis's
``fitnet(12)``).  With the model's control switch (:mod:`.switch`; the hopper's energy-switched
forces of 4.4.3.3 and Fig. 19) a switched control is trained on the samples of the side where it
acts around the sample's own cycle and is 0 on the other side (the hopper: P^b on the samples whose
total energy is above the cycle's, P^t on those below); an unswitched control on every solved
sample.  Outputs are clipped to the tabulated problem's control bounds.

Two input forms (``inputs``):

* ``"absolute"`` (the thesis's): the networks map (x_k, x_i) to u;
* ``"relative"`` (default): they map (x_k - x_i, x_i) to u - u_i, anchored at the cycle:
  u = u_i + n(x_k - x_i, x_i) - n(0, x_i), so that u(x_i, x_i) = u_i exactly and x_i is a fixed
  point of the closed loop.  u_i are the controls of the limit cycle through x_i, from the
  policy's :class:`~stepmap.optim.core.limit_cycle.CycleFamily` (the hopper: theta_i solved with
  Pb = Pt = 0).  On cycles outside the training set this is what generalises (compared in
  ``stepmap reproduce hopper-rrt``).  The anchor assumes that the OCLF steers x_i itself with u_i;
  where a cycle has other fixed-point controls (more controls than the step needs, e.g. a walker's
  foot placement and push-off) the OCLF may choose another pair there, and
  :attr:`PolicyFit.anchor_gap` says by how much (build the family from the OCLF's own choice).

Because x_i is an input the policy proposes controls for fixed points never tabulated, which the
RRT of Algorithm 2 relies on; :func:`verify_policy` is the test of 6.6.3 (one step from random
states inside V_i <= 1, the histogram of V after it, and whether V rises afterwards).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Sequence

import numpy as np

from ...errors import InputError
from .switch import ControlSwitch
from ..core.limit_cycle import CycleFamily
from ..core.lyapunov import QuadraticLyapunov
from ..core.model import generated_model, model_names
from ..learning.neural import MLP, train_mlp
from ..core.step_map import step_map
from ..infra.store import load_table, save_table
from .tabulation import Tabulation

INPUTS = ("relative", "absolute")


@dataclass(frozen=True)
class CyclePolicy:
    """One network per control, the input form, the control bounds and the family of cycles the
    fixed points belong to; ``controls(fixed, X)`` -> (n, nu).

    Parameters
    ----------
    nets : dict of str to MLP
        Control name -> a network with 2 nx inputs and one output.
    lower, upper : array_like, shape (nu,)
        The control bounds the outputs are clipped to.
    family : CycleFamily
        The cycles through the fixed points (their controls u_i, the model and its parameters).
    inputs : {"relative", "absolute"}
        The networks' inputs (module doc).
    control_switch : bool
        Whether the model's declared control switch applies around each fixed point.
    """

    nets: dict = field(repr=False)
    lower: np.ndarray
    upper: np.ndarray
    family: CycleFamily
    inputs: str = "relative"
    control_switch: bool = False

    def __post_init__(self):
        m = self.model
        if set(self.nets) != set(m.control_names):
            raise InputError(f"nets: one network per control {m.control_names} expected, got {sorted(self.nets)}")
        for n, net in self.nets.items():
            if net.n_in != 2 * m.nx or net.n_out != 1:
                raise InputError(f"nets[{n!r}]: {2 * m.nx} inputs and 1 output expected, got {net.sizes}")
        if self.inputs not in INPUTS:
            raise InputError(f"inputs must be one of {INPUTS}, got {self.inputs!r}")
        object.__setattr__(self, "lower", np.asarray(self.lower, dtype=float))
        object.__setattr__(self, "upper", np.asarray(self.upper, dtype=float))

    @property
    def model(self):
        """The generated model of the family."""
        return generated_model(self.family.model)

    @cached_property
    def parameters(self) -> np.ndarray:
        """The parameter vector the policy's steps take (the family's)."""
        return self.model.parameter_vector(dict(self.family.parameters))

    @cached_property
    def _switch(self) -> ControlSwitch | None:
        m = self.model
        return ControlSwitch.for_model(m, m.state_guess, self.parameters) if self.control_switch else None

    def cycle_controls(self, fixed) -> np.ndarray:
        """u_i of the cycle through ``fixed`` (InputError if the family has none there)."""
        lc = self.family.through(fixed)
        if not lc.ok:
            raise InputError(f"fixed: no limit cycle through {tuple(np.ravel(fixed))} ({lc.status})")
        return np.array(list(lc.controls.values()))

    def _raw(self, X, Fx) -> np.ndarray:
        names = self.model.control_names
        if self.inputs == "absolute":
            Z = np.hstack([X, Fx])
            return np.column_stack([self.nets[n](Z)[:, 0] for n in names])
        Z, Z0 = np.hstack([X - Fx, Fx]), np.hstack([np.zeros_like(X), Fx])
        U = np.column_stack([self.nets[n](Z)[:, 0] - self.nets[n](Z0)[:, 0] for n in names])
        return U + np.array([self.cycle_controls(f) for f in Fx])

    def controls(self, fixed, X) -> np.ndarray:
        """u = f(x_i, x_k) for rows X (n, nx) (or one state) and fixed point(s) ``fixed``."""
        m = self.model
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1
        X = np.atleast_2d(X)
        Fx = np.array(np.broadcast_to(np.asarray(fixed, dtype=float), X.shape))
        if X.shape[1] != m.nx or not np.all(np.isfinite(X)) or not np.all(np.isfinite(Fx)):
            raise InputError(f"X and fixed: finite section states {m.state_names} expected, got shapes "
                             f"{X.shape}, {Fx.shape}")
        U = self._raw(X, Fx)
        if self._switch is not None:
            U = self._switch.apply(X, U, level=self._switch.measure(Fx))
        U = np.clip(U, self.lower, self.upper)
        return U[0] if single else U

    def save(self, path, metadata: dict | None = None) -> Path:
        names = self.model.control_names
        arrays = {}
        for n in names:
            arrays.update(self.nets[n].arrays(prefix=f"{n}_"))
        arrays.update(lower=self.lower, upper=self.upper)
        fam = self.family
        return save_table(Path(path), arrays, {"what": "policy over fixed points (thesis 6.5.2.2)",
                                               "model": fam.model, "formulation_hash": self.model.formulation_hash,
                                               "family": {"free": list(fam.free), "controls": dict(fam.controls),
                                                          "parameters": dict(fam.parameters)},
                                               "inputs": self.inputs, "control_switch": self.control_switch,
                                               "nets": {n: self.nets[n].describe() for n in names},
                                               **(metadata or {})}, csv_too=False)

    @classmethod
    def load(cls, path, model=None) -> "CyclePolicy":
        """A policy saved with :meth:`save`, for ``model`` (default: the built-in model the file
        names; a model of a user's file is never imported from a name in a data file: pass it).
        InputError when the file's formulation hash is not the model's."""
        arrays, meta = load_table(Path(path))
        if model is None and meta["model"] not in model_names():
            raise InputError(f"{path}: a policy of the model {meta['model']!r}, not a built-in one: "
                             "pass model=stepmap.load_model(...)")
        m = generated_model(meta["model"] if model is None else model)
        if meta.get("formulation_hash") != m.formulation_hash:
            raise InputError(f"{path}: a policy of another formulation of {m.name} (hash "
                             f"{str(meta.get('formulation_hash'))[:12]}, the model's {m.formulation_hash[:12]})")
        nets = {n: MLP.from_arrays(arrays, meta["nets"][n], prefix=f"{n}_") for n in m.control_names}
        f = meta["family"]
        family = CycleFamily(m.reference, tuple(f["free"]), tuple(sorted(f["controls"].items())),
                             tuple(sorted(f["parameters"].items())))
        return cls(nets, arrays["lower"], arrays["upper"], family, meta["inputs"], bool(meta["control_switch"]))


@dataclass(frozen=True)
class PolicyFit:
    """A trained policy with each network's fit (rows used, RMSE in the control's units) and, per
    control, ``anchor_gap``: the largest |u - u_i| over the table's solved rows at a fixed point
    itself (V = 0; NaN without such rows), where the relative form returns u_i."""

    policy: CyclePolicy
    fits: dict = field(repr=False)            # control -> TrainResult
    rows: dict
    anchor_gap: dict = field(default_factory=dict)

    def as_json(self) -> dict:
        return {n: {"rows": self.rows[n], "rmse": float(self.fits[n].rmse[0]), **self.fits[n].mlp.describe(),
                    "anchor_gap": self.anchor_gap.get(n, float("nan"))} for n in self.fits}


def train_cycle_policy(table: Tabulation, hidden: Sequence[int] = (12,), seed: int = 0, restarts: int = 2,
                       inputs: str = "relative", max_nfev: int = 1000, family: CycleFamily | None = None) -> PolicyFit:
    """Fit one network per control of the policy over fixed points to the solved rows of
    ``table`` (6.5.2.2; see the module doc).

    Parameters
    ----------
    table : Tabulation
        OCLF solutions around several fixed points (:func:`tabulate`).
    hidden : sequence of int
        Hidden layer sizes of each network (the thesis's ``fitnet(12)``: ``(12,)``).
    seed : int
        Seed of the initial weights (control j, restart r uses ``seed + j + r``).
    restarts : int
        Levenberg-Marquardt runs per network; the best is kept.
    inputs : {"relative", "absolute"}
        The networks' inputs: (x_k - x_i, x_i) anchored at the cycle, or (x_k, x_i) as the thesis.
    max_nfev : int
        Function evaluations per Levenberg-Marquardt run.
    family : CycleFamily, optional
        The cycles through the fixed points (default: the model's declared free controls, the
        table's parameters, the other controls at their defaults); it must give the table's
        fixed-point controls at its fixed points.

    Returns
    -------
    PolicyFit
        The policy and its training errors.

    Raises
    ------
    ValueError
        An unknown ``inputs``, fewer than 10 solved rows, a family whose cycles are not the
        table's.

    See Also
    --------
    tabulate : the training table around several fixed points.
    plan_rrt, plan_rrt_star : plan with the policy.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> import numpy as np
    >>> from stepmap.optim.agility.rrt import RRTSettings
    >>> S = (1.0, 1 / 0.09)
    >>> problem = so.OCLFProblem(model="hopper", S=S, alpha=0.9, control_switch=True)
    >>> table = so.tabulate(problem, so.level_set_samples([(2, 1.3), (3, 1.3), (4, 1.4)], S, levels=[0.5, 1.0], points=5), workers=1)
    >>> fit = so.train_cycle_policy(table, hidden=(6,), restarts=1, max_nfev=100)
    >>> sorted(fit.as_json()), fit.rows["theta"]
    (['Pb', 'Pt', 'theta'], 30)
    """
    if inputs not in INPUTS:
        raise InputError(f"inputs must be one of {INPUTS}, got {inputs!r}")
    ok = table.ok
    if ok.sum() < 10:
        raise InputError(f"table: {int(ok.sum())} solved rows are too few to train on")
    spec = table.metadata["spec"]
    fam = family or CycleFamily.of(spec["model"], parameters=dict(spec.get("parameters", ())))
    m = generated_model(fam.model)
    if tuple(table.control_names) != m.control_names or tuple(table.state_names) != m.state_names:
        raise InputError(f"table: a tabulation of {m.name} expected (controls {m.control_names}), "
                         f"got {table.control_names}")
    for fp in table.fixed_points():
        u = table.fixed_controls[np.flatnonzero(np.all(table.fixed == fp, axis=1))[0]]
        lc = fam.through(fp)
        if not lc.ok or not np.allclose(list(lc.controls.values()), u, rtol=1e-8, atol=1e-10):
            raise InputError(f"family: its cycle through {fp} ({lc.status}, controls {lc.controls}) is not the "
                             f"table's (controls {dict(zip(m.control_names, u))})")
    b = table.metadata["bounds"]["controls"]
    lower, upper = [b[n][0] for n in m.control_names], [b[n][1] for n in m.control_names]
    X, Fx, U = table.states, table.fixed, table.controls.copy()
    if inputs == "absolute":
        Z = np.hstack([X, Fx])
    else:
        Z = np.hstack([X - Fx, Fx])
        U -= table.fixed_controls
    switched = bool(spec.get("control_switch", False))
    if switched:
        sw = ControlSwitch.for_model(m, m.state_guess, m.parameter_vector(dict(spec.get("parameters", ()))))
        allowed = sw.allowed(X, level=sw.measure(Fx))
    else:
        allowed = np.ones(U.shape, dtype=bool)
    fits, rows = {}, {}
    for j, n in enumerate(m.control_names):
        sel = ok & allowed[:, j]
        fits[n] = train_mlp(Z[sel], U[sel, j], hidden=hidden, seed=seed + j, restarts=restarts, max_nfev=max_nfev)
        rows[n] = int(sel.sum())
    policy = CyclePolicy({n: f.mlp for n, f in fits.items()}, lower, upper, fam, inputs, switched)
    at = ok & (table["V"] == 0.0)
    gap = np.abs(table.controls[at] - table.fixed_controls[at]).max(axis=0) if at.any() else np.full(m.nu, np.nan)
    return PolicyFit(policy, fits, rows, dict(zip(m.control_names, map(float, gap))))


@dataclass(frozen=True)
class PolicyCheck:
    """6.6.3: ``V[:, j]`` is V_i after j steps under the policy (NaN after a failed step)."""

    fixed_point: tuple[float, ...]
    states: np.ndarray = field(repr=False)
    V: np.ndarray = field(repr=False)
    failed: np.ndarray = field(repr=False)    # (n,) a step of the run failed

    def share_below(self, level: float, step: int = 1) -> float:
        return float(np.mean(self.V[:, step] < level))

    def increases(self, tol: float = 1e-9) -> np.ndarray:
        """Runs whose V rises after the first step (V_{j+1} > V_j + tol for some j >= 1)."""
        dV = np.diff(self.V[:, 1:], axis=1)
        return self.failed | np.any(dV > tol, axis=1)

    def histogram(self, edges: Sequence[float] = (0, 0.1, 0.2, 0.3, 0.4, 0.5, 1.0, np.inf)) -> tuple:
        """Percentages of the states in each V bin after one step (Fig. 31)."""
        counts, _ = np.histogram(np.where(np.isfinite(self.V[:, 1]), self.V[:, 1], np.inf), bins=np.asarray(edges))
        return tuple(edges), tuple(100.0 * counts / len(self.V))

    def as_json(self) -> dict:
        edges, pct = self.histogram()
        return {"fixed_point": list(self.fixed_point), "n": len(self.V), "share_V1_below_0.3": self.share_below(0.3),
                "max_V1": float(np.nanmax(self.V[:, 1])), "failed": int(self.failed.sum()),
                "runs_with_increase": int(self.increases().sum()), "histogram_edges": list(edges),
                "histogram_percent": list(pct)}


def verify_policy(policy: CyclePolicy, fixed_point, S, n: int, rng: np.random.Generator, steps: int = 5,
                  c: float = 1.0) -> PolicyCheck:
    """Simulate ``steps`` steps of the policy from ``n`` uniform random states inside V_i <= c."""
    if n < 1 or steps < 1:
        raise InputError(f"n and steps must be >= 1, got {n}, {steps}")
    F = step_map(policy.family.model)
    ly = QuadraticLyapunov(np.asarray(fixed_point, dtype=float), np.asarray(S, dtype=float))
    X = ly.sample_inside(n, rng, c=c)
    V = np.full((n, steps + 1), np.nan)
    V[:, 0] = ly(X)
    failed = np.zeros(n, dtype=bool)
    x = X.copy()
    for j in range(1, steps + 1):
        live = ~failed
        r = F.batch(x[live], policy.controls(ly.x_star, x[live]), policy.parameters)
        idx = np.flatnonzero(live)
        failed[idx[~r.ok]] = True
        good = idx[r.ok]
        x[good] = r.next_state[r.ok]
        V[good, j] = ly(x[good])
    return PolicyCheck(tuple(float(v) for v in fixed_point), X, V, failed)


__all__ = ["CyclePolicy", "PolicyFit", "PolicyCheck", "train_cycle_policy", "verify_policy", "INPUTS"]
