"""The energy-switched force structure of the hopper (thesis 4.4.1-4.4.3, Fig. 19).

The apex total energy is TE = 0.5 m xdot^2 + m g y (4.4.1).  Foot placement theta only trades
kinetic for potential energy, the braking force Pb only removes energy and the thrust Pt only
adds it, so a start state above the fixed point's energy TE0 is braked and one below is pushed:

    TE > TE0:  Pt = 0 (Pb free)        TE < TE0:  Pb = 0 (Pt free)        TE = TE0:  Pb = Pt = 0

The tie is |TE - TE0| <= TIE_RTOL * TE0 (rounding only; it holds at x* itself), where both forces
are zero, as in the policies of 4.4.3.1-4.4.3.3 (Pb = 0 for TE <= TE0, Pt = 0 for TE >= TE0).
The published SNOPT solutions (data/peer) follow this structure on every solved row.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.model import GeneratedModel
from ...errors import InputError

#: relative tolerance of the tie TE = TE0
TIE_RTOL = 1e-12
ABOVE, TIE, BELOW = 1, 0, -1
#: the names the structure needs: the apex section's speed and height, the braking and thrust forces
APEX_STATES, FORCES = ("xdot", "y"), ("Pb", "Pt")


@dataclass(frozen=True)
class EnergySwitch:
    """TE0 and the force switch for one fixed point of a hopper model (4.4.3.3, Fig. 19): above
    the cycle's total energy only the braking force P^b acts, below it only the thrust P^t.

    Parameters
    ----------
    TE0 : float
        The fixed point's total energy (m g y + m xdot^2 / 2).
    m, g : float
        Mass and gravity (1 for the nondimensional hopper, whose energy is per m g l0).
    state_index : (int, int)
        Indices of xdot and y in the section state.
    force_index : (int, int)
        Indices of Pb and Pt in the controls.

    See Also
    --------
    OCLF : ``energy_switch=True`` builds one.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> m = so.builtin_model("hopper")
    >>> switch = so.EnergySwitch.for_model(m, [5.0, 1.3], m.parameter_vector())
    >>> int(switch.side([4.2, 1.48])), int(switch.side([5.5, 1.3]))
    (-1, 1)
    """

    TE0: float
    m: float
    g: float
    state_index: tuple[int, int]           # indices of xdot and y in the section state
    force_index: tuple[int, int]           # indices of Pb and Pt in the controls

    @staticmethod
    def supports(model: GeneratedModel) -> bool:
        """Whether ``model`` has the structure: apex states xdot, y and the forces Pb, Pt."""
        return set(APEX_STATES) <= set(model.state_names) and set(FORCES) <= set(model.control_names)

    @classmethod
    def for_model(cls, model: GeneratedModel, x_star, parameters) -> "EnergySwitch":
        """The switch of ``model`` (a hopper: states xdot, y; controls Pb, Pt) around ``x_star``."""
        need_x, need_u = APEX_STATES, FORCES
        if not cls.supports(model):
            raise InputError(f"energy_switch: {model.name} has no apex states {need_x} and forces {need_u} "
                             "(the structure is defined for the hopper models)")
        p = dict(zip(model.parameter_names, np.asarray(parameters, dtype=float)))
        m, g = float(p.get("m", 1.0)), float(p.get("g", 1.0))
        ix = tuple(model.state_names.index(n) for n in need_x)
        iu = tuple(model.control_names.index(n) for n in need_u)
        x = np.asarray(x_star, dtype=float)
        return cls(float(0.5 * m * x[ix[0]] ** 2 + m * g * x[ix[1]]), m, g, ix, iu)

    def energy(self, X) -> np.ndarray | float:
        """TE of section state(s) X (..., nx)."""
        X = np.asarray(X, dtype=float)
        e = 0.5 * self.m * X[..., self.state_index[0]] ** 2 + self.m * self.g * X[..., self.state_index[1]]
        return float(e) if np.ndim(e) == 0 else e

    def side(self, X) -> np.ndarray | int:
        """ABOVE (+1), TIE (0) or BELOW (-1) the fixed point's energy."""
        d = np.asarray(self.energy(X)) - self.TE0
        s = np.where(np.abs(d) <= TIE_RTOL * abs(self.TE0), TIE, np.sign(d)).astype(int)
        return int(s) if s.ndim == 0 else s

    def allowed(self, X) -> np.ndarray:
        """(..., 2) booleans: may (Pb, Pt) be non-zero at X."""
        s = np.asarray(self.side(X))
        return np.stack([s == ABOVE, s == BELOW], axis=-1)

    def bounds_at(self, x, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The control bounds at start state x with the disallowed force(s) fixed at 0."""
        lo, hi = np.array(lower, dtype=float), np.array(upper, dtype=float)
        for j, ok in zip(self.force_index, self.allowed(x)):
            if not ok:
                lo[j] = hi[j] = 0.0
        return lo, hi

    def apply(self, X, U) -> np.ndarray:
        """Controls U (..., nu) with the disallowed forces set to 0 (the policies' switch)."""
        U = np.array(U, dtype=float)
        allowed = self.allowed(X)
        for k, j in enumerate(self.force_index):
            U[..., j] = np.where(allowed[..., k], U[..., j], 0.0)
        return U


__all__ = ["EnergySwitch", "TIE_RTOL", "ABOVE", "TIE", "BELOW"]
