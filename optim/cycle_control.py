"""The OCLF controller of one limit cycle (thesis 4.4.2, 5.4.2-5.4.4, 6.5.1) as picklable data,
and its solver, built once per process.

A :class:`ControllerSpec` names the cycle's fixed point x_i, the diagonal of S_i (eq 6.3: S =
diag(1/s1^2, 1/s2^2)), alpha, the control box and the path bounds (the leg force ``F_max``), and
the force structure:

* ``"free"``: both constant forces free in every step (the OCLF problem as posed, eqs 5.3-5.4);
* ``"energy"``: the energy-switched structure of thesis 4.4.2 (Fig. 19), the OCLF's
  ``energy_switch`` (:mod:`~stepmap.optim.energy_switch`): braking only above the cycle's total
  energy TE_i, thrust only below.  The thesis's funnel and RRT results have this structure (Table
  I's text, Table III's text, 6.6.4); the free problem's optimum brakes and thrusts together.

Specs are frozen and hashable: worker processes receive specs and build their solvers here
(:func:`controller`), cached per spec (an :class:`~stepmap.optim.oclf.OCLF` cannot be pickled).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Mapping

import numpy as np

from .lyapunov import QuadraticLyapunov, check_alpha
from .model import Model
from .oclf import OCLF, OCLFBounds, OCLFSolution
from .stepmap import step_map

STRUCTURES = ("free", "energy")


@dataclass(frozen=True)
class ControllerSpec:
    """One cycle's OCLF problem as data.  ``controls``: (name, lower, upper) overrides of the
    model's default box; ``path_max``: (output name, upper bound) overrides, e.g.
    ``(("F_max", inf),)`` for no leg-force bound."""

    fixed_point: tuple[float, ...]
    S: tuple[float, ...]
    alpha: float = 0.9
    controls: tuple[tuple[str, float, float], ...] = ()
    path_max: tuple[tuple[str, float], ...] = ()
    structure: str = "energy"
    model: str = "hopper"

    def __post_init__(self):
        object.__setattr__(self, "fixed_point", tuple(float(v) for v in self.fixed_point))
        S = np.asarray(self.S, dtype=float)
        if S.ndim != 1 or S.size != len(self.fixed_point) or not np.all(np.isfinite(S)) or np.any(S <= 0):
            raise ValueError(f"S: {len(self.fixed_point)} positive diagonal entries expected, got {self.S}")
        object.__setattr__(self, "S", tuple(float(v) for v in S))
        object.__setattr__(self, "alpha", check_alpha(self.alpha))
        if self.structure not in STRUCTURES:
            raise ValueError(f"structure must be one of {STRUCTURES}, got {self.structure!r}")
        object.__setattr__(self, "controls", tuple((str(n), float(a), float(b)) for n, a, b in self.controls))
        object.__setattr__(self, "path_max", tuple((str(n), float(b)) for n, b in self.path_max))

    @classmethod
    def from_axes(cls, fixed_point, axes, **kw) -> "ControllerSpec":
        """S = diag(1/s_1^2, 1/s_2^2) from the level-1 ellipse's semi-axes (eq 6.3)."""
        a = np.asarray(axes, dtype=float)
        if np.any(~np.isfinite(a)) or np.any(a <= 0):
            raise ValueError(f"axes must be positive, got {axes}")
        return cls(tuple(fixed_point), tuple(1.0 / a ** 2), **kw)

    @classmethod
    def with_bounds(cls, fixed_point, S, controls: Mapping[str, tuple[float, float]] | None = None,
                    path_max: Mapping[str, float] | None = None, **kw) -> "ControllerSpec":
        return cls(tuple(fixed_point), tuple(S),
                   controls=tuple((n, a, b) for n, (a, b) in sorted((controls or {}).items())),
                   path_max=tuple(sorted((path_max or {}).items())), **kw)

    def replaced(self, **changes) -> "ControllerSpec":
        return replace(self, **changes)

    @property
    def lyapunov(self) -> QuadraticLyapunov:
        return QuadraticLyapunov(np.array(self.fixed_point), np.array(self.S))

    @property
    def axes(self) -> np.ndarray:
        """Semi-axes of the level-1 ellipse."""
        return 1.0 / np.sqrt(np.array(self.S))

    def bounds(self, model: Model) -> OCLFBounds:
        return OCLFBounds.default(model, controls={n: (a, b) for n, a, b in self.controls},
                                  path_max=dict(self.path_max))

    def as_json(self) -> dict:
        return {"fixed_point": list(self.fixed_point), "S": list(self.S), "alpha": self.alpha,
                "controls": {n: [a, b] for n, a, b in self.controls}, "path_max": dict(self.path_max),
                "structure": self.structure, "model": self.model}


class CycleController:
    """The OCLF control of one cycle (``spec``): ``solve(x, warm)`` -> OCLFSolution."""

    def __init__(self, spec: ControllerSpec):
        self.spec = spec
        self.F = step_map(spec.model)
        self.model = self.F.model
        self.lyapunov = spec.lyapunov
        self.oclf = OCLF(list(spec.fixed_point), S=list(spec.S), alpha=spec.alpha, bounds=spec.bounds(self.model),
                         model=self.F, energy_switch=spec.structure == "energy")
        self.u_star = self.oclf.u_star

    def V(self, x) -> float:
        return float(self.lyapunov(np.asarray(x, dtype=float)))

    def solve(self, x, warm=None) -> OCLFSolution:
        return self.oclf.solve(x, warm=warm)


_CONTROLLERS: dict[ControllerSpec, CycleController] = {}


def controller(spec: ControllerSpec) -> CycleController:
    """The process's solver for ``spec`` (built on first use, ~0.4 s with the NLP cached on disk)."""
    if spec not in _CONTROLLERS:
        _CONTROLLERS[spec] = CycleController(spec)
    return _CONTROLLERS[spec]


__all__ = ["ControllerSpec", "CycleController", "controller", "STRUCTURES"]
