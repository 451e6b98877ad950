"""Spring-mass hopper with an axial leg actuator (thesis ch. 4-6, eqs 4.10-4.12, 5.4).

Point mass m, massless leg of rest length l0.  Flight is ballistic (eq 4.10); touchdown where
y = l0 cos(theta) with the foot landing at x_c = x_touchdown + l0 sin(theta), ahead of the body for
theta > 0.  In stance (eq 4.11) the leg force is F = P + k (l0 - l) - c_v ldot, with P = P^b in
compression and P^t in restitution; take-off where l = l0.  Section: the apex, ydot = 0.

Two facts found against the authors' published code (and the peer data, shared/peer):
* every hopper number of the thesis uses g = 10 (ch. 4 says 9.81); g = 10 is the default here;
* compression switches to restitution where the body's vertical velocity is zero (ydot = 0), not
  where ldot = 0 as the text says; only that rule reproduces Tables I, III and the peer data.
  ``switch="ydot"`` (default) or ``"ldot"`` selects the rule.

Step outputs: the work integrals of |F ldot| per force (spring E_k, P^b E_b, P^t E_t, eq 4.12),
with |a| smoothed as sqrt(a^2 + eps^2) (eps = 0.01 as in the thesis and the peer data; eps = 0 is
the exact absolute value), step length D, MCOT = (E_k + E_b + E_t) / (m g D), phase times.
"""

from __future__ import annotations

import sympy as sp

from ..model import Model, ModelBuilder, ModelError, t
from . import flight

SWITCH_RULES = ("ydot", "ldot")


def build(switch: str = "ydot") -> Model:
    if switch not in SWITCH_RULES:
        raise ModelError(f"hopper: switch must be one of {SWITCH_RULES}, not {switch!r}")
    b = ModelBuilder("hopper", doc=__doc__.strip().splitlines()[0], thesis="ch. 4-6, eqs 4.10-4.12, 5.4")
    b.option("switch", switch)
    m = b.parameter("m", 80.0, "kg", (0, None), "body mass")
    l0 = b.parameter("l0", 1.0, "m", (0, None), "leg rest length")
    k = b.parameter("k", 32000.0, "N/m", (0, None), "leg stiffness (gain of the simulated spring)")
    g = b.parameter("g", 10.0, "m/s^2", (0, None), "gravity (10 reproduces the thesis and the peer data)")
    c_v = b.parameter("c_v", 0.0, "N s/m", (0, None), "leg damping, unmodelled dynamics of 4.4.3.5")
    eps = b.parameter("eps", 0.01, "W", (0, None), "smoothing of |a| as sqrt(a^2 + eps^2) in the work integrals")
    xdot_k = b.section_state("xdot", "m/s", (0, None), "forward speed at the apex", guess=5.0)
    y_k = b.section_state("y", "m", (0, None), "apex height", guess=1.3)
    b.section("apex of flight, ydot = 0")
    theta = b.control("theta", 0.3, "rad", (-1.5, 1.5), "leg angle from the vertical at touchdown (foot ahead for > 0)")
    Pb = b.control("Pb", 0.0, "N", (0, None), "constant extra leg force in compression (braking)")
    Pt = b.control("Pt", 0.0, "N", (0, None), "constant extra leg force in restitution (thrust)")
    E_k, E_b, E_t = (b.quadrature(n) for n in ("E_k", "E_b", "E_t"))
    x, xdot, y, ydot, xc, sw, t_sw = sp.symbols("x xdot y ydot x_c sw t_switch", real=True)
    F_max = sp.Symbol("F_max", real=True)

    fly = (x, xdot, y, ydot)
    fall = flight.fall(b, fly, (xdot_k, y_k), l0 * sp.cos(theta), g)
    fall.then({x: x, xdot: xdot, y: y, ydot: ydot, xc: x + l0 * sp.sin(theta), sw: 0, t_sw: 0})

    # instant: a leg that lengthens from touchdown on (foot behind the body) takes off at once, and
    # the step fails by rule (3), ydot < 0 at take-off, as 7.4.1 counts it (the scipy reference agrees)
    st = b.numeric_phase("stance", fly + (xc, sw, t_sw), "touchdown to take-off; sw = 0 compression, 1 restitution",
                         instant=True)
    leg = sp.sqrt((x - xc)**2 + y**2)
    ldot = ((x - xc) * xdot + y * ydot) / leg
    P = Pb * (1 - sw) + Pt * sw
    F = P + k * (l0 - leg) - c_v * ldot
    st.set_flow({x: xdot, xdot: F * (x - xc) / (m * leg), y: ydot, ydot: F * y / (m * leg) - g})

    def smooth_abs(a):
        return sp.sqrt(a**2 + eps**2)

    st.integrands({E_k: smooth_abs(k * (l0 - leg) * ldot), E_b: (1 - sw) * smooth_abs(Pb * ldot),
                  E_t: sw * smooth_abs(Pt * ldot)})
    if switch == "ydot":
        st.event("switch", -ydot, reset={sw: 1, t_sw: t},
                 doc="compression -> restitution where ydot = 0 (authors' code)")
        st.kink("max_compression", ldot, "ldot = 0: kink of |F ldot|")
    else:
        st.event("switch", -ldot, reset={sw: 1, t_sw: t},
                 doc="compression -> restitution where ldot = 0 (4.3.5 text)")
    st.event("takeoff", l0 - leg, terminal=True, doc="leg back at its rest length")
    st.fails_if_negative("BELOW_GROUND", y, "body below the ground", at="path")
    st.fails_if_negative("FELL_BACKWARDS", xdot, "forward speed reversed", at="path")
    st.track(F_max, "max", F)
    st.grid(sp.sqrt(m / k), max_duration=12.0, steps_per_scale=5)
    st.fails_if_negative("TOOK_OFF_DOWNWARDS", ydot, "vertical velocity negative at take-off", at="end")
    st.then({x: x, xdot: xdot, y: y, ydot: ydot})
    flight.rise(b, fly, (xdot_k, y_k), g)
    b.fails_if_negative("APEX_BELOW_LEG_LENGTH", y_k - l0, "next apex below l0 (no swing-leg clearance)", at="exit")

    flight.draw(b, fly, theta, l0, {"body": (x, y), "foot": (xc, 0)})
    flight.step_outputs(b, (E_k, E_b, E_t), x, t_sw, F_max, m * g,
                        {"energy": "J", "length": "m", "time": "s", "force": "N"}, xc)
    # ch. 5-6: theta in [0, 0.6], forces up to 3000 N, the leg force capped at 10 kN; MCOT; S =
    # diag(1, 1/0.3^2) (6.5.1); the fixed point through a chosen apex solves theta (5.4.1)
    b.control_switch(m * xdot_k**2 / 2 + m * g * y_k, off_above=("Pt",), off_below=("Pb",),
             doc="apex total energy TE (4.4.1): foot placement only trades kinetic for potential energy, P^b "
                 "only removes energy and P^t only adds it, so above the cycle's TE only P^b acts, below only "
                 "P^t (4.4.3.3, Fig. 19)")
    b.defaults(control_ranges={"theta": (0.0, 0.6), "Pb": (0.0, 3000.0), "Pt": (0.0, 3000.0)},
               path_bounds={"F_max": 10000.0}, cost="mcot", S={"xdot": 1.0, "y": 1 / 0.09},
               free_controls=("theta",))
    # stepping stones at running speed: the box around the ch. 5-6 cycles, the OCLF control
    # ranges, take-off at >= 0.05 s before the apex (the nondimensional hopper's margin 0.15
    # sqrt(l0 / g)), eq 7.3's energy per m g d (m g = 800 N at the defaults)
    b.planning(progress="step_length", progress_range=(1.0, 5.0), foothold="foothold", placement="theta",
               cost="energy", cost_scale=800.0,
               controls={"theta": (0.0, 0.6), "Pb": (0.0, 3000.0), "Pt": (0.0, 3000.0)},
               states={"xdot": (2.0, 8.0), "y": (1.05, 1.6)}, constraints={"t_rise": (0.05, None)},
               duration="step_time", time_unit=1.0,
               guesses=({"Pb": 200.0, "Pt": 200.0}, {"Pb": 800.0, "Pt": 800.0}))
    return b.freeze()
