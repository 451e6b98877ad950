"""Ballistic flight phases of the hoppers (eq 4.10 / 7.4), solved in closed form.

``fall``: apex -> touchdown, where y = y_touchdown (= l0 cos theta);
``rise``: take-off -> apex, where ydot = 0 (the Poincare section of ch. 4-7).
"""

from __future__ import annotations

import sympy as sp

from ..model import Failure, ModelBuilder, PhaseBuilder


def fall(b: ModelBuilder, states, section, y_touchdown, g) -> PhaseBuilder:
    """Enter at the apex (x = 0) and fall to the touchdown height."""
    x, xdot, y, ydot = states
    xdot_k, y_k = section
    b.enter({x: 0, xdot: xdot_k, y: y_k, ydot: 0},
            failures=[Failure("NO_TOUCHDOWN", y_k - y_touchdown,
                              "apex below the touchdown height")])
    ph = b.closed_form_phase("fall", states, "apex to touchdown (ballistic)")
    T = ph.T
    duration = (ydot + sp.sqrt(ydot**2 + 2 * g * (y - y_touchdown))) / g
    ph.solution(duration, {x: x + xdot * T, y: y + ydot * T - g * T**2 / 2, ydot: ydot - g * T})
    return ph


def rise(b: ModelBuilder, states, section, g) -> PhaseBuilder:
    """From take-off to the next apex; maps to the section (xdot, y)."""
    x, xdot, y, ydot = states
    ph = b.closed_form_phase("rise", states, "take-off to apex (ballistic)")
    T = ph.T
    ph.solution(ydot / g, {x: x + xdot * T, y: y + ydot * T - g * T**2 / 2, ydot: ydot - g * T})
    ph.then({section[0]: xdot, section[1]: y})
    return ph
