"""A control policy over fixed points, u = f(x_i, x_k) (thesis 6.5.2.2, 6.6.2-6.6.3).

Trained on OCLF solutions tabulated for several limit cycles x_i (:mod:`.tabulation`), one
network per control (:mod:`.neural`, Levenberg-Marquardt, one hidden layer of 12 as the thesis's
``fitnet(12)``): theta on every solved sample, P^b on the samples whose total energy is above the
cycle's and P^t on those below (the energy-switched structure of 4.4.3.3 and Fig. 19; the force
switched off is 0).  Outputs are clipped to the tabulated problem's control bounds.

Two input forms (``inputs``):

* ``"absolute"`` (the thesis's): the networks map (xdot_k, y_k, xdot_i, y_i) to u;
* ``"relative"`` (default): they map (x_k - x_i, x_i) to theta - theta_i (theta_i of the limit
  cycle through x_i, solved by :func:`~stepmap.optim.core.limit_cycle.fixed_point` with theta free) and to the
  forces, anchored at the cycle: u = u_i + n(x_k - x_i, x_i) - n(0, x_i), so that u(x_i, x_i) =
  u_i = {theta_i, 0, 0} exactly and x_i is a fixed point of the closed loop.  On cycles outside
  the training set this is what generalises (compared in ``stepmap reproduce hopper-rrt``).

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
from .energy_switch import ABOVE, BELOW, EnergySwitch
from ..core.limit_cycle import fixed_point
from ..core.lyapunov import QuadraticLyapunov
from ..core.model import GeneratedModel, builtin_model, generated_model
from ..learning.neural import MLP, train_mlp
from ..core.step_map import step_map
from ..infra import registry
from ..infra.store import load_table, save_table
from .tabulation import Tabulation

CONTROLS = ("theta", "Pb", "Pt")
INPUTS = ("relative", "absolute")


def _theta_star(model: GeneratedModel, xdot: float, y: float) -> float:
    lc = fixed_point(model, [xdot, y])            # the controls the model declares free (the hopper: theta)
    if not lc.ok:
        raise InputError(f"fixed: no limit cycle through ({xdot}, {y}) ({lc.status})")
    return float(lc.controls["theta"])


def theta_star(fixed, model: str = "hopper") -> float:
    """theta_i of the limit cycle through apex ``fixed`` (Pb = Pt = 0, eq 6.2; solved once per
    process)."""
    m, xdot, y = generated_model(model), float(fixed[0]), float(fixed[1])
    return registry.get("theta_star", m, (xdot, y), lambda: _theta_star(m, xdot, y))


@dataclass(frozen=True)
class CyclePolicy:
    """Three networks, the input form and the control bounds; ``controls(fixed, X)`` -> (n, 3)."""

    nets: dict = field(repr=False)             # control name -> MLP with 4 inputs, 1 output
    lower: np.ndarray
    upper: np.ndarray
    inputs: str = "relative"
    model: str = "hopper"

    def __post_init__(self):
        if set(self.nets) != set(CONTROLS):
            raise InputError(f"nets: one network per control {CONTROLS} expected, got {sorted(self.nets)}")
        for n, net in self.nets.items():
            if net.n_in != 4 or net.n_out != 1:
                raise InputError(f"nets[{n!r}]: 4 inputs and 1 output expected, got {net.sizes}")
        if self.inputs not in INPUTS:
            raise InputError(f"inputs must be one of {INPUTS}, got {self.inputs!r}")
        object.__setattr__(self, "lower", np.asarray(self.lower, dtype=float))
        object.__setattr__(self, "upper", np.asarray(self.upper, dtype=float))

    @cached_property
    def _switch(self) -> EnergySwitch:
        m = builtin_model(self.model)
        return EnergySwitch.for_model(m, m.state_guess, m.parameter_vector())

    def _raw(self, X, Fx) -> np.ndarray:
        if self.inputs == "absolute":
            Z = np.hstack([X, Fx])
            return np.column_stack([self.nets[n](Z)[:, 0] for n in CONTROLS])
        Z, Z0 = np.hstack([X - Fx, Fx]), np.hstack([np.zeros_like(X), Fx])
        U = np.column_stack([self.nets[n](Z)[:, 0] - self.nets[n](Z0)[:, 0] for n in CONTROLS])
        U[:, 0] += [theta_star(f, self.model) for f in Fx]
        return U

    def controls(self, fixed, X) -> np.ndarray:
        """u = f(x_i, x_k) for rows X (n, 2) (or one state) and fixed point(s) ``fixed``."""
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1
        X = np.atleast_2d(X)
        Fx = np.array(np.broadcast_to(np.asarray(fixed, dtype=float), X.shape))
        if X.shape[1] != 2 or not np.all(np.isfinite(X)) or not np.all(np.isfinite(Fx)):
            raise InputError(f"X and fixed: finite apex states (xdot, y) expected, got shapes {X.shape}, {Fx.shape}")
        U = self._raw(X, Fx)
        sw = self._switch
        d = sw.energy(X) - sw.energy(Fx)
        U[:, 1] = np.where(d > 0, U[:, 1], 0.0)
        U[:, 2] = np.where(d < 0, U[:, 2], 0.0)
        U = np.clip(U, self.lower, self.upper)
        return U[0] if single else U

    def save(self, path, metadata: dict | None = None) -> Path:
        arrays = {}
        for n in CONTROLS:
            arrays.update(self.nets[n].arrays(prefix=f"{n}_"))
        arrays.update(lower=self.lower, upper=self.upper)
        return save_table(Path(path), arrays, {"what": "policy over fixed points (thesis 6.5.2.2)", "model": self.model,
                                               "inputs": self.inputs,
                                               "nets": {n: self.nets[n].describe() for n in CONTROLS},
                                               **(metadata or {})}, csv_too=False)

    @classmethod
    def load(cls, path) -> "CyclePolicy":
        arrays, meta = load_table(Path(path))
        nets = {n: MLP.from_arrays(arrays, meta["nets"][n], prefix=f"{n}_") for n in CONTROLS}
        return cls(nets, arrays["lower"], arrays["upper"], meta["inputs"], meta["model"])


@dataclass(frozen=True)
class PolicyFit:
    """A trained policy with each network's fit (rows used, RMSE in the control's units)."""

    policy: CyclePolicy
    fits: dict = field(repr=False)            # control -> TrainResult
    rows: dict

    def as_json(self) -> dict:
        return {n: {"rows": self.rows[n], "rmse": float(self.fits[n].rmse[0]), **self.fits[n].mlp.describe()}
                for n in CONTROLS}


def train_cycle_policy(table: Tabulation, hidden: Sequence[int] = (12,), seed: int = 0, restarts: int = 2,
                       inputs: str = "relative", max_nfev: int = 1000) -> PolicyFit:
    """Fit the three networks (theta, P^b, P^t) of the policy over fixed points to the solved
    rows of ``table`` (6.5.2.2; see the module doc).

    Parameters
    ----------
    table : Tabulation
        OCLF solutions of the hopper around several fixed points (:func:`tabulate`).
    hidden : sequence of int
        Hidden layer sizes of each network (the thesis's ``fitnet(12)``: ``(12,)``).
    seed : int
        Seed of the initial weights (restart r uses ``seed + r``).
    restarts : int
        Levenberg-Marquardt runs per network; the best is kept.
    inputs : {"relative", "absolute"}
        The networks' inputs: (x_k - x_i, x_i) anchored at the cycle, or (x_k, x_i) as the thesis.
    max_nfev : int
        Function evaluations per Levenberg-Marquardt run.

    Returns
    -------
    PolicyFit
        The policy and its training errors.

    Raises
    ------
    ValueError
        A table of another model, an unknown ``inputs``, fewer than 10 solved rows.
    """
    if tuple(table.control_names) != CONTROLS or tuple(table.state_names) != ("xdot", "y"):
        raise InputError(f"table: a hopper tabulation expected (controls {CONTROLS}), got {table.control_names}")
    if inputs not in INPUTS:
        raise InputError(f"inputs must be one of {INPUTS}, got {inputs!r}")
    ok = table.ok
    if ok.sum() < 10:
        raise InputError(f"table: {int(ok.sum())} solved rows are too few to train on")
    b = table.metadata["bounds"]["controls"]
    lower, upper = [b[n][0] for n in CONTROLS], [b[n][1] for n in CONTROLS]
    X, Fx, U = table.states, table.fixed, table.controls.copy()
    if inputs == "absolute":
        Z = np.hstack([X, Fx])
    else:
        Z = np.hstack([X - Fx, Fx])
        U[:, 0] -= [theta_star(f, table.metadata["model"]) for f in Fx]
    side = table["TE_side"]
    sel = {"theta": ok, "Pb": ok & (side == ABOVE), "Pt": ok & (side == BELOW)}
    fits, rows = {}, {}
    for j, n in enumerate(CONTROLS):
        fits[n] = train_mlp(Z[sel[n]], U[sel[n], j], hidden=hidden, seed=seed + j, restarts=restarts,
                            max_nfev=max_nfev)
        rows[n] = int(sel[n].sum())
    policy = CyclePolicy({n: f.mlp for n, f in fits.items()}, lower, upper, inputs, table.metadata["model"])
    return PolicyFit(policy, fits, rows)


@dataclass(frozen=True)
class PolicyCheck:
    """6.6.3: ``V[:, j]`` is V_i after j steps under the policy (NaN after a failed step)."""

    fixed_point: tuple[float, float]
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
    F = step_map(policy.model)
    ly = QuadraticLyapunov(np.asarray(fixed_point, dtype=float), np.asarray(S, dtype=float))
    X = ly.sample_inside(n, rng, c=c)
    V = np.full((n, steps + 1), np.nan)
    V[:, 0] = ly(X)
    failed = np.zeros(n, dtype=bool)
    x = X.copy()
    for j in range(1, steps + 1):
        live = ~failed
        r = F.batch(x[live], policy.controls(ly.x_star, x[live]))
        idx = np.flatnonzero(live)
        failed[idx[~r.ok]] = True
        good = idx[r.ok]
        x[good] = r.next_state[r.ok]
        V[good, j] = ly(x[good])
    return PolicyCheck(tuple(float(v) for v in fixed_point), X, V, failed)


__all__ = ["CyclePolicy", "PolicyFit", "PolicyCheck", "train_cycle_policy", "verify_policy", "CONTROLS", "INPUTS"]
