"""A model's declared control switch around a fixed point (thesis 4.4.1-4.4.3, Fig. 19).

A model may declare a control switch (``ModelBuilder.control_switch``): a measure m(x, p) of the section state
and the controls held at 0 on either side of the fixed point x* a controller steers to,

    m(x) > m(x*):  the controls ``off_above`` are 0        m(x) < m(x*):  the controls ``off_below`` are 0
    m(x) = m(x*):  both are 0

The tie is |m(x) - m(x*)| <= TIE_RTOL max(1, |m(x*)|) (rounding only; it holds at x* itself).
The hopper's measure is the apex total energy TE = m xdot^2 / 2 + m g y (4.4.1): foot placement
only trades kinetic for potential energy, the braking force only removes energy and the thrust only
adds it, so a state above the cycle's energy is braked (thrust off) and one below is pushed
(braking off), as in the policies of 4.4.3.1-4.4.3.3; the published SNOPT solutions (data/peer)
follow this structure on every solved row.  The measure is the model's generated function
``switch_measure``; the controls are read by name from the model's META
(:attr:`~stepmap.optim.core.model.GeneratedModel.control_switch`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ...errors import InputError
from ..core.model import GeneratedModel

#: relative tolerance of the tie m(x) = m(x*)
TIE_RTOL = 1e-12
ABOVE, TIE, BELOW = 1, 0, -1


@dataclass(frozen=True)
class ControlSwitch:
    """A model's declared switch around one fixed point (see the module doc).

    Built by :meth:`for_model`.  ``level`` is the fixed point's measure m(x*); every method also
    takes other levels (one per row: the switch of each row's own fixed point).

    Parameters
    ----------
    level : float
        m(x*), the measure at the fixed point.
    off_above, off_below : tuple of int
        Indices (in the model's control order) of the controls held at 0 above and below.
    parameters : ndarray
        The model parameters the measure is evaluated with.
    function : casadi.Function
        The model's ``switch_measure(x, p)``.
    nu : int
        Number of controls.

    See Also
    --------
    stepmap.symbolic.ModelBuilder.control_switch : declares it.
    OCLF : ``control_switch=True`` holds the switched controls at 0.

    Examples
    --------
    >>> import stepmap.optim as so
    >>> m = so.builtin_model("hopper")
    >>> switch = so.ControlSwitch.for_model(m, [5.0, 1.3], m.parameter_vector())
    >>> int(switch.side([4.2, 1.48])), int(switch.side([5.5, 1.3]))   # less, more energy than the cycle
    (-1, 1)
    >>> [m.control_names[i] for i in switch.off_above], [m.control_names[i] for i in switch.off_below]
    (['Pt'], ['Pb'])
    """

    level: float
    off_above: tuple[int, ...]
    off_below: tuple[int, ...]
    parameters: np.ndarray = field(repr=False)
    function: ca.Function = field(repr=False, compare=False)
    nu: int

    @staticmethod
    def supports(model: GeneratedModel) -> bool:
        """Whether ``model`` declares a switch."""
        return model.control_switch is not None

    @classmethod
    def for_model(cls, model: GeneratedModel, x_star, parameters) -> ControlSwitch:
        """The switch ``model`` declares, around ``x_star`` with ``parameters``.

        Parameters
        ----------
        model : GeneratedModel
            A model that declares a control switch (``ModelBuilder.control_switch``).
        x_star : array_like, shape (nx,)
            The fixed point.
        parameters : array_like, shape (np,)
            The model parameters.

        Returns
        -------
        ControlSwitch

        Raises
        ------
        InputError
            The model declares no switch.
        """
        declared = model.control_switch
        if declared is None:
            raise InputError(f"control_switch: model {model.name!r} declares no control switch "
                             "(declare one with ModelBuilder.control_switch, or pass control_switch=False)")
        index = model.control_names.index
        sw = cls(0.0, tuple(index(n) for n in declared.off_above), tuple(index(n) for n in declared.off_below),
                 np.asarray(parameters, dtype=float), model.functions["switch_measure"], model.nu)
        return cls(sw.measure(np.asarray(x_star, dtype=float)), sw.off_above, sw.off_below, sw.parameters,
                   sw.function, sw.nu)

    @property
    def switched(self) -> tuple[int, ...]:
        """Indices of every control the switch may hold at 0."""
        return self.off_above + self.off_below

    def measure(self, X) -> np.ndarray | float:
        """m of section state(s) X (..., nx)."""
        X = np.asarray(X, dtype=float)
        flat = X.reshape(-1, X.shape[-1])
        m = np.asarray(self.function(flat.T, self.parameters), dtype=float).reshape(X.shape[:-1])
        return float(m) if m.ndim == 0 else m

    def side(self, X, level=None) -> np.ndarray | int:
        """ABOVE (+1), TIE (0) or BELOW (-1) the level (default: the fixed point's)."""
        level = self.level if level is None else np.asarray(level, dtype=float)
        d = np.asarray(self.measure(X)) - level
        s = np.where(np.abs(d) <= TIE_RTOL * np.maximum(1.0, np.abs(level)), TIE, np.sign(d)).astype(int)
        return int(s) if s.ndim == 0 else s

    def allowed(self, X, level=None) -> np.ndarray:
        """(..., nu) booleans: may each control be non-zero at X."""
        s = np.asarray(self.side(X, level))
        out = np.ones(s.shape + (self.nu,), dtype=bool)
        for j in self.off_above:
            out[..., j] = s == BELOW
        for j in self.off_below:
            out[..., j] = s == ABOVE
        return out

    def bounds_at(self, x, lower: np.ndarray, upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The control bounds at start state x with the controls held at 0 there fixed at 0."""
        lo, hi = np.array(lower, dtype=float), np.array(upper, dtype=float)
        off = ~self.allowed(x)
        lo[off] = hi[off] = 0.0
        return lo, hi

    def apply(self, X, U, level=None) -> np.ndarray:
        """Controls U (..., nu) with the controls held at 0 at X set to 0 (the policies' switch)."""
        return np.where(self.allowed(X, level), np.asarray(U, dtype=float), 0.0)

    def expression(self, x, controls: list) -> list:
        """The switch as CasADi expressions: ``controls`` (one expression per control) with each
        switched control 0 on its side of the level, x the state column (SX or MX)."""
        d = self.function(x, ca.DM(self.parameters)) - self.level
        tol = TIE_RTOL * max(1.0, abs(self.level))
        out = list(controls)
        for j in self.off_above:
            out[j] = ca.if_else(d < -tol, out[j], 0)
        for j in self.off_below:
            out[j] = ca.if_else(d > tol, out[j], 0)
        return out


__all__ = ["ABOVE", "BELOW", "TIE", "TIE_RTOL", "ControlSwitch"]
