"""Rimless wheel on a slope with an impulsive push at impact (McGeer 1990; Coleman et al. 1997).

A point mass ``m`` at the hub, spokes of length ``l`` spaced ``2 alpha`` apart, slope ``gamma``.
``theta`` is the stance spoke's angle from the vertical (positive downhill), so stance is an
inverted pendulum, theta_ddot = (g / l) sin(theta), from theta = gamma - alpha to the impact of the
next spoke at theta = gamma + alpha.  At impact the hub may be pushed by an impulse ``P`` along the
trailing spoke; angular momentum about the new contact gives the post-impact rate

    omega+ = cos(2 alpha) omega- + sin(2 alpha) P / (m l).

Section: just after impact, state ``omega`` = theta_dot.  Closed forms with P = 0 (energy
conservation in stance): the cycle's rate omega* = cos(2 alpha) sqrt(4 (g/l) sin(alpha) sin(gamma) /
(1 - cos^2(2 alpha))) and its multiplier cos^2(2 alpha).

This file is a user's model: it uses only the public declaration API ``stepmap.symbolic``.
"""

import sympy as sp

from stepmap.symbolic import ModelBuilder

#: half the angle between spokes: 8 spokes
ALPHA = sp.pi / 8


def build():
    b = ModelBuilder("rimless_wheel", doc="Rimless wheel with an impulsive push at impact; section just after impact.",
                     thesis="McGeer 1990; Coleman, Chatterjee and Ruina 1997")
    m = b.parameter("m", 1.0, "kg", (0, None), "hub mass")
    leg = b.parameter("l", 1.0, "m", (0, None), "spoke length")
    g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
    alpha = b.parameter("alpha", float(ALPHA), "rad", (0, 1.5), "half the angle between spokes")
    gamma = b.parameter("gamma", 0.1, "rad", (-0.5, 0.5), "slope (positive downhill)")
    P = b.control("P", 0.0, "N s", (0, None), "push impulse along the trailing spoke at impact")
    omega_k = b.section_state("omega", "rad/s", (0, None), "stance spoke rate just after impact", guess=1.5)
    b.section("just after impact: theta = gamma - alpha")

    theta, theta_dot = sp.symbols("theta theta_dot", real=True)
    b.enter({theta: gamma - alpha, theta_dot: omega_k})
    stance = b.numeric_phase("stance", (theta, theta_dot), "the hub vaults over the stance spoke")
    stance.set_flow({theta: theta_dot, theta_dot: g / leg * sp.sin(theta)})
    stance.event("impact", gamma + alpha - theta, terminal=True, doc="the next spoke touches the slope")
    stance.fails_if_negative("FELL_BACKWARDS", theta_dot, "the hub rolls back before vaulting over the spoke", at="path")
    stance.grid(sp.sqrt(leg / g), max_duration=20.0, steps_per_scale=16)
    stance.then({omega_k: sp.cos(2 * alpha) * theta_dot + sp.sin(2 * alpha) * P / (m * leg)})

    b.output("step_time", sp.Symbol("T_stance", real=True), "time between impacts (s)")
    b.output("push", P, "push impulse (N s)")
    b.output("push_energy", P**2 / (2 * m), "kinetic energy an impulse P gives the hub at rest (J)")
    b.defaults(control_ranges={"P": (0.0, 2.0)}, cost="push_energy", S={"omega": 1.0})

    # how stepmap animate draws it: the hub on its spokes over the slope, the stance spoke's foot
    # at the origin (the hub is the anchor: the next impact moves the origin to the next foot)
    hub = (leg * sp.sin(theta), leg * sp.cos(theta))
    spokes = int(sp.pi / ALPHA)                    # drawn for the default alpha (2 pi / (2 alpha) spokes)
    tips = {f"tip_{j}": (hub[0] - leg * sp.sin(theta + 2 * alpha * j), hub[1] - leg * sp.cos(theta + 2 * alpha * j))
            for j in range(spokes)}
    b.draw({"hub": hub, **tips, "slope_a": (0, 0), "slope_b": (sp.cos(gamma), -sp.sin(gamma))},
           links=[("hub", tip) for tip in tips], masses=["hub"], ground=("slope_a", "slope_b"), anchor="hub",
           units={"length": "m", "time": "s"})
    return b.freeze()
