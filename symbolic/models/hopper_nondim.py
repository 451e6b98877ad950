"""Nondimensional hopper with a polar stance phase (thesis ch. 7, eqs 7.4-7.5, 7.4.1).

Lengths in l0, time in sqrt(l0/g), forces in m g; the only free parameter is beta = k l0/(m g).
Flight: xddot = 0, yddot = -1 (eq 7.4).  Stance in polar coordinates about the foot (eq 7.5):
l'' = l psi'^2 - cos psi + F, l psi'' = -2 l' psi' + sin psi, with F = beta (1 - l) + P, psi the
leg angle from the vertical (psi = -theta at touchdown: the foot lands ahead of the body).
Failure rules of 7.4.1: (1) xdot < 0 (falling backwards), (2) the body below the ground,
(3) ydot < 0 at take-off, (4) next apex below l0.  The compression/restitution switch rule is
the same option as for ``hopper`` (ydot = 0 by default).
"""

from __future__ import annotations

import math

import sympy as sp

from ..model import Model, ModelBuilder, ModelError, t
from . import flight
from .hopper import SWITCH_RULES


def build(switch: str = "ydot") -> Model:
    if switch not in SWITCH_RULES:
        raise ModelError(f"hopper_nondim: switch must be one of {SWITCH_RULES}, not {switch!r}")
    b = ModelBuilder("hopper_nondim", doc=__doc__.strip().splitlines()[0], thesis="ch. 7, eqs 7.3-7.5, 7.4.1")
    b.option("switch", switch)
    beta = b.parameter("beta", 40.0, "", (0, None), "k l0 / (m g)")
    eps = b.parameter("eps", 0.0, "m g l0 / time", (0, None),
                      "smoothing of |a| as sqrt(a^2 + eps^2) in the work integrals; 0 (ch. 7): exact |a|")
    xdot_k = b.section_state("xdot", "sqrt(g l0)", (0, None), "forward speed at the apex", guess=1.0)
    y_k = b.section_state("y", "l0", (0, None), "apex height", guess=1.1)
    b.section("apex of flight, ydot = 0")
    theta = b.control("theta", 0.3, "rad", (-1.5, 1.5), "leg angle from the vertical at touchdown")
    Pb = b.control("Pb", 0.0, "m g", (0, None), "constant extra leg force in compression")
    Pt = b.control("Pt", 0.0, "m g", (0, None), "constant extra leg force in restitution")
    E_k, E_b, E_t = (b.quadrature(n) for n in ("E_k", "E_b", "E_t"))
    x, xdot, y, ydot = sp.symbols("x xdot y ydot", real=True)
    leg, psi, l_dot, psi_dot, xc, sw, t_sw = sp.symbols("l psi l_dot psi_dot x_c sw t_switch", real=True)
    F_max = sp.Symbol("F_max", real=True)

    fly = (x, xdot, y, ydot)
    one = sp.Integer(1)
    fall = flight.fall(b, fly, (xdot_k, y_k), sp.cos(theta), one)
    X, Y = -sp.sin(theta), sp.cos(theta)          # body relative to the foot at touchdown (l = 1)
    fall.then({leg: 1, psi: -theta, l_dot: X * xdot + Y * ydot, psi_dot: Y * xdot - X * ydot,
               xc: x + sp.sin(theta), sw: 0, t_sw: 0})

    # instant: a leg that lengthens from touchdown on (foot behind the body) takes off at once, and
    # the step fails by rule (3), ydot < 0 at take-off, as 7.4.1 counts it (the scipy reference agrees)
    st = b.numeric_phase("stance", (leg, psi, l_dot, psi_dot, xc, sw, t_sw), "touchdown to take-off, polar",
                         instant=True)
    P = Pb * (1 - sw) + Pt * sw
    F = beta * (1 - leg) + P
    st.set_flow({leg: l_dot, psi: psi_dot, l_dot: leg * psi_dot**2 - sp.cos(psi) + F,
                 psi_dot: (-2 * l_dot * psi_dot + sp.sin(psi)) / leg})
    st.integrands({E_k: sp.sqrt((beta * (1 - leg) * l_dot)**2 + eps**2),
                  E_b: (1 - sw) * sp.sqrt((Pb * l_dot)**2 + eps**2),
                  E_t: sw * sp.sqrt((Pt * l_dot)**2 + eps**2)})
    vx = l_dot * sp.sin(psi) + leg * psi_dot * sp.cos(psi)
    vy = l_dot * sp.cos(psi) - leg * psi_dot * sp.sin(psi)
    if switch == "ydot":
        st.event("switch", -vy, reset={sw: 1, t_sw: t}, doc="compression -> restitution where ydot = 0")
        st.kink("max_compression", l_dot, "l' = 0: kink of |F l'|")
    else:
        st.event("switch", -l_dot, reset={sw: 1, t_sw: t}, doc="compression -> restitution where l' = 0")
    st.event("takeoff", 1 - leg, terminal=True, doc="leg back at its rest length")
    st.fails_if_negative("BELOW_GROUND", leg * sp.cos(psi), "rule (2): body below the ground", at="path")
    st.fails_if_negative("FELL_BACKWARDS", vx, "rule (1): xdot < 0", at="path")
    st.track(F_max, "max", F)
    st.grid(1 / sp.sqrt(beta), max_duration=12.0, steps_per_scale=5)
    st.fails_if_negative("TOOK_OFF_DOWNWARDS", vy, "rule (3): ydot < 0 at take-off", at="end")
    st.then({x: xc + leg * sp.sin(psi), xdot: vx, y: leg * sp.cos(psi), ydot: vy})
    flight.rise(b, fly, (xdot_k, y_k), one)
    b.fails_if_negative("APEX_BELOW_LEG_LENGTH", y_k - 1, "rule (4): next apex below l0", at="exit")

    flight.draw(b, fly, theta, one, {"body": (xc + leg * sp.sin(psi), leg * sp.cos(psi)), "foot": (xc, 0)},
                units={"length": "l0", "time": "√(l0/g)"})
    flight.step_outputs(b, (E_k, E_b, E_t), x, t_sw, F_max, 1,
                        {"energy": "m g l0", "length": "l0", "time": "sqrt(l0/g)", "force": "m g"}, xc)
    # ch. 7: the fixed point through a chosen apex solves theta (as for the hopper, 5.4.1); MCOT
    b.control_switch(xdot_k**2 / 2 + y_k, off_above=("Pt",), off_below=("Pb",),
             doc="apex total energy TE per m g l0 (as the hopper's, 4.4.1): above the cycle's TE only P^b "
                 "acts, below only P^t (Fig. 19)")
    b.defaults(cost="mcot", free_controls=("theta",))
    # eq 7.3 over the 7.4.2.1 data box (where the surrogate is valid), rule 3 of 7.4.1 with a
    # margin (take-off speed t_rise >= 0.15, g = 1), the work integrals' |a| smoothed for the
    # planner's derivatives; time in sqrt(l0 / g) with l0 = 1 m, g = 9.81 m/s^2 (4.3.5)
    b.planning(progress="step_length", progress_range=(0.5, 2.0), foothold="foothold", placement="theta",
               cost="energy", controls={"theta": (0.035, 0.7854), "Pb": (0.0, 7.0), "Pt": (0.0, 7.0)},
               states={"xdot": (0.5, 2.0), "y": (1.01, 1.5)}, constraints={"t_rise": (0.15, None)},
               duration="step_time", time_unit=1 / math.sqrt(9.81), smoothing={"eps": 1e-3},
               start={"xdot": 1.0, "y": 1.1}, guesses=({"Pb": 0.5, "Pt": 0.5}, {"Pb": 2.0, "Pt": 2.0}))
    return b.freeze()
