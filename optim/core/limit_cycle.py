"""Period-one limit cycles of the step map and their Floquet multipliers.

A fixed point solves x* = F(x*, u*, p) (thesis eqs 2.14, 3.12, 4.2, 5.2, 6.2).  Two kinds:

* state free, controls fixed: passive walkers (Newton on F(x) - x with the exact Jacobian);
* controls free, state fixed: the hopper, whose apex state is chosen and theta is found with
  Pb = Pt = 0 (Gauss-Newton on F(x*, u) - x*; the hopper conserves energy, so the two residuals
  are consistent and one free control suffices).

Floquet multipliers are the eigenvalues of dF/dx at the fixed point (controls held), sorted by
modulus, largest first.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from .step_map import StepMap, StepResult, step_map


@dataclass(frozen=True)
class LimitCycle:
    """A solved (or failed) fixed point: ``status`` is "converged" or says why not."""

    model: str
    state: dict[str, float]
    controls: dict[str, float]
    parameters: dict[str, float]
    multipliers: np.ndarray = field(repr=False)
    jacobian: np.ndarray = field(repr=False)
    residual: float
    period: float
    outputs: dict[str, float]
    iterations: int
    status: str

    @property
    def converged(self) -> bool:
        return self.status == "converged"

    @property
    def max_multiplier(self) -> float:
        """Largest ``|multiplier|``."""
        return float(np.abs(self.multipliers).max())

    def nontrivial_multipliers(self, tol: float = 1e-6) -> np.ndarray:
        """Multipliers other than the unit one of a conservative map (e.g. the passive hopper)."""
        m = self.multipliers
        keep = np.abs(m - 1.0) > tol
        return m[keep] if keep.any() else m

    def as_json(self) -> dict:
        return {"model": self.model, "state": self.state, "controls": self.controls, "parameters": self.parameters,
                "multipliers": [float(abs(v)) for v in self.multipliers],
                "multipliers_complex": [[float(v.real), float(v.imag)] for v in self.multipliers],
                "residual": self.residual, "period": self.period, "outputs": self.outputs,
                "iterations": self.iterations, "status": self.status}


def _resolve(model: StepMap | str) -> StepMap:
    return step_map(model) if isinstance(model, str) else model


def fixed_point(model: StepMap | str, state=None, controls=None, parameters=None, *,
                free: Sequence[str] | None = None, tol: float = 1e-11, max_iter: int = 40,
                settle: int = 25) -> LimitCycle:
    """Solve x* = F(x*, u*).

    ``free`` names what is solved for: ``None`` or ``("state",)`` solves the section state with
    the controls fixed (``state`` is then the starting guess, default the model's guess, first
    iterated ``settle`` steps so that Newton starts near a stable cycle if there is one);
    control names (e.g. ``("theta",)``) solve those controls with ``state`` held fixed.
    """
    F = _resolve(model)
    m = F.model
    x = m.state_guess.copy() if state is None else (m.state_vector(state) if isinstance(state, Mapping)
                                                    else m.as_vector("state", state, m.nx))
    u = m.control_vector(controls) if (controls is None or isinstance(controls, Mapping)) \
        else m.as_vector("controls", controls, m.nu)
    p = m.parameter_vector(parameters) if (parameters is None or isinstance(parameters, Mapping)) \
        else m.as_vector("parameters", parameters, m.np)
    if free is None or tuple(free) == ("state",):
        solve_state, idx = True, []
    else:
        unknown = [n for n in free if n not in m.control_names]
        if unknown:
            raise ValueError(f"{m.name}: free must be 'state' or control names {m.control_names}, got {unknown}")
        solve_state, idx = False, [m.control_names.index(n) for n in free]
    if solve_state and settle > 0:
        settled = _settle(F, x, u, p, settle)
        first = _newton(F, settled, u, p, idx, solve_state, tol, max_iter, free)
        if first.converged:
            return first
    return _newton(F, x, u, p, idx, solve_state, tol, max_iter, free)


def _newton(F: StepMap, x, u, p, idx, solve_state, tol, max_iter, free) -> LimitCycle:
    m = F.model
    status, it, res, J = "max_iter", 0, np.inf, None
    for it in range(1, max_iter + 1):
        J = F.jacobian(x, u, p) if solve_state else F.jacobian(x, u, p, controls=tuple(free), states=False)
        if not J.result.ok:
            status = f"step failed: {J.result.failure.name}"
            break
        g = J.result.next_vector - x
        res = float(np.abs(g).max())
        if res < tol:
            status = "converged"
            break
        if solve_state:
            delta = np.linalg.solve(J.dx_dx - np.eye(m.nx), -g)
        else:
            delta = np.linalg.lstsq(J.dx_du[:, idx], -g, rcond=None)[0]
        moved = _damped(F, x, u, p, delta, idx, solve_state, res)
        if moved is None:
            status = "no descent: every damped Newton step fails or increases the residual"
            break
        x, u = moved
        J = None
    return _cycle(F, x, u, p, res, it, status, J)


def _settle(F: StepMap, x, u, p, n: int) -> np.ndarray:
    """Iterate the map n steps (stops before a failing step)."""
    for _ in range(n):
        r = F(x, u, p)
        if not r.ok:
            break
        x = r.next_vector
    return x


def _damped(F: StepMap, x, u, p, delta, idx, solve_state, res0):
    """Backtracking on the residual: the longest of 1, 1/2, ... that reduces it (None if none)."""
    step = 1.0
    for _ in range(16):
        xt, ut = x.copy(), u.copy()
        if solve_state:
            xt = x + step * delta
        else:
            ut[idx] = u[idx] + step * delta
        r = F(xt, ut, p)
        if r.ok and np.abs(r.next_vector - xt).max() < res0:
            return xt, ut
        step /= 2
    return None


def _cycle(F: StepMap, x, u, p, res, it, status, J=None) -> LimitCycle:
    m = F.model
    J = F.jacobian(x, u, p, controls=()) if J is None or J.dx_dx.shape != (m.nx, m.nx) else J
    r: StepResult = J.result
    if r.ok:
        res = float(np.abs(r.next_vector - x).max())
        mult = np.linalg.eigvals(J.dx_dx)
        mult = mult[np.argsort(-np.abs(mult))]
        jac = J.dx_dx
    else:
        mult = np.full(m.nx, np.nan + 0j)
        jac = np.full((m.nx, m.nx), np.nan)
        if status == "converged":
            status = f"step failed: {r.failure.name}"
    steps = F(x, u, p)
    period = float(sum(steps.durations.values())) if steps.ok else float("nan")
    return LimitCycle(model=m.name, state=m.named("state", x), controls=m.named("control", u),
                      parameters=m.named("parameter", p), multipliers=mult, jacobian=jac, residual=res,
                      period=period, outputs=steps.outputs, iterations=it, status=status)


def floquet_multipliers(model: StepMap | str, state, controls=None, parameters=None) -> np.ndarray:
    """Eigenvalues of dF/dx at (state, controls), largest modulus first."""
    F = _resolve(model)
    J = F.jacobian(state, controls, parameters)
    if not J.result.ok:
        raise ValueError(f"{F.model.name}: the step from {state} fails ({J.result.failure.name})")
    mult = np.linalg.eigvals(J.dx_dx)
    return mult[np.argsort(-np.abs(mult))]


def hopper_fixed_point(xdot: float, y: float, parameters=None, theta_guess: float | None = None,
                       model: StepMap | str = "hopper") -> LimitCycle:
    """The hopper's limit cycle through apex (xdot, y): theta with Pb = Pt = 0 (5.4.1).

    The starting angle is Raibert's neutral point, asin(xdot T_s / (2 l0)) with the stance time
    T_s of the linear spring, pi sqrt(m/k), unless given."""
    F = _resolve(model)
    m = F.model
    p = m.parameter_vector(parameters) if (parameters is None or isinstance(parameters, Mapping)) else parameters
    pn = m.named("parameter", p)
    if theta_guess is None:
        if m.name == "hopper":
            ts = np.pi * np.sqrt(pn["m"] / pn["k"])
            l0 = pn["l0"]
        else:
            ts, l0 = np.pi / np.sqrt(pn["beta"]), 1.0
        theta_guess = float(np.arcsin(min(0.95, xdot * ts / (2 * l0))))
    u = m.control_vector(theta=theta_guess, Pb=0.0, Pt=0.0)
    return fixed_point(F, [xdot, y], u, p, free=("theta",))


__all__ = ["LimitCycle", "fixed_point", "floquet_multipliers", "hopper_fixed_point"]
