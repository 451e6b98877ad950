"""Ballistic flight phases of the hoppers (eq 4.10 / 7.4), solved in closed form.

``fall``: apex -> touchdown, where y = y_touchdown (= l0 cos theta);
``rise``: take-off -> apex, where ydot = 0 (the Poincare section of ch. 4-7).
"""

from __future__ import annotations

import sympy as sp

from ..model import ModelBuilder, PhaseBuilder


def fall(b: ModelBuilder, states, section, y_touchdown, g) -> PhaseBuilder:
    """Enter at the apex (x = 0) and fall to the touchdown height."""
    x, xdot, y, ydot = states
    xdot_k, y_k = section
    b.enter({x: 0, xdot: xdot_k, y: y_k, ydot: 0})
    b.fails_if_negative("NO_TOUCHDOWN", y_k - y_touchdown, "apex below the touchdown height", at="entry")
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


def step_outputs(b: ModelBuilder, quadratures, x, t_switch, F_max, weight, units: dict, foot) -> None:
    """The hoppers' step outputs (eq 4.12 / 7.3): work terms, step length, MCOT, phase times,
    where the foot landed and the step's duration.

    ``weight`` is m g (1 when nondimensional); ``units`` maps "energy", "length", "time",
    "force" to unit strings for the docs; ``foot`` is the stance foot's position relative to
    the apex the step starts from (the stance state x_c, set at touchdown)."""
    E_k, E_b, E_t = quadratures
    T_fall, T_stance, T_rise = (sp.Symbol(f"T_{n}", real=True) for n in ("fall", "stance", "rise"))
    u = {k: f" ({v})" if v else "" for k, v in units.items()}
    b.output("E_k", E_k, f"spring work, integral of |k (l0 - l) ldot|{u['energy']}")
    b.output("E_b", E_b, f"work of P^b, integral of |P^b ldot| over compression{u['energy']}")
    b.output("E_t", E_t, f"work of P^t, integral of |P^t ldot| over restitution{u['energy']}")
    b.output("energy", E_k + E_b + E_t, f"mechanical energy of the step, E_i of eq 7.3{u['energy']}")
    b.output("step_length", x, f"horizontal distance apex to apex{u['length']}")
    b.output("mcot", (E_k + E_b + E_t) / (weight * x), "mechanical cost of transport (eq 4.12)")
    b.output("t_fall", T_fall, f"apex to touchdown{u['time']}")
    b.output("t_stance", T_stance, f"touchdown to take-off{u['time']}")
    b.output("t_compression", t_switch, f"touchdown to the switch{u['time']}")
    b.output("t_restitution", T_stance - t_switch, f"switch to take-off{u['time']}")
    b.output("t_rise", T_rise, f"take-off to apex{u['time']}")
    b.output("F_max", F_max, f"largest leg force in stance{u['force']}")
    b.output("foothold", foot, f"where the foot lands, ahead of the body's position at the apex{u['length']}")
    b.output("step_time", T_fall + T_stance + T_rise, f"apex to apex{u['time']}")


def draw(b: ModelBuilder, states, theta, l0, stance: dict, units: dict | None = None) -> None:
    """The hoppers' drawing: the body on a spring leg over the ground y = 0; in flight the leg
    hangs at its touchdown angle ``theta``, in stance ``stance`` gives "body" and "foot";
    ``units`` of length and time (default m and s)."""
    x, _, y, _ = states
    foot = stance["foot"]
    b.draw({"body": (x, y), "foot": (x + l0 * sp.sin(theta), y - l0 * sp.cos(theta)),
            "ground_a": (x, 0), "ground_b": (x + l0, 0)},
           phases={"stance": {**stance, "ground_a": (foot[0], 0), "ground_b": (foot[0] + l0, 0)}},
           springs=[("foot", "body")], masses=["body"], ground=("ground_a", "ground_b"), anchor="body",
           units=units)
