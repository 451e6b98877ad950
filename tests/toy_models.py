"""Toy models declared outside the package, shared by the user-model tests.

The ball bounces on a floor that kicks it: thrown up at speed v from the floor, it flies
ballistically (integrated numerically, so every piece of the pipeline runs), lands at speed v and
leaves again at e v + P, where e is the restitution and P the kick the floor gives (the control;
with ``brake=True`` also a brake B: v' = e v + P - B).  Closed forms: the flight time 2 v / g, the
step map v' = e v + P (- B), the fixed point v* = P / (1 - e) (B = 0) with multiplier e.
"""

from dataclasses import dataclass

import sympy as sp

from stepmap.symbolic import ModelBuilder
from stepmap.symbolic.model import PhaseBuilder

E, G = 0.6, 9.81


@dataclass
class KickedBall:
    """A declaration still open for what a test adds: the builder, its flight phase and symbols."""

    builder: ModelBuilder
    flight: PhaseBuilder
    g: sp.Symbol
    mass: sp.Symbol | None
    z: sp.Symbol
    zdot: sp.Symbol


def kicked_ball_declaration(name: str, *, e: float = E, kick: float = 1.0, mass: float | None = None,
                            brake: bool = False) -> KickedBall:
    """Declare the ball on the kicking floor (not frozen: the caller adds its own codes and outputs).

    Parameters
    ----------
    name : str
        The model's name.
    e : float
        Restitution, in (0, 1).
    kick : float
        The default of the control P (m/s).
    mass : float, optional
        The ball's mass (kg), declared as parameter ``m`` only where a test needs a force.
    brake : bool
        Declare a second control, the brake B >= 0 the floor takes off at impact (default 0),
        and the free control P of a fixed point.

    Returns
    -------
    KickedBall
        The builder with the parameters, the control, the section state v, the failure code
        NO_LIFT (on entry), the flight phase to the impact and its transition v' = e v + P, the
        outputs ``flight_time`` and ``kick_energy``, and the defaults (control range, cost, S).
    """
    b = ModelBuilder(name, doc="A ball bouncing on a floor that kicks it.", thesis="test model")
    g = b.parameter("g", G, "m/s^2", (0, None), "gravity")
    m = None if mass is None else b.parameter("m", mass, "kg", (0, None), "mass")
    e_ = b.parameter("e", e, "", (0, 1), "restitution")
    P = b.control("P", kick, "m/s", (0, None), "the floor's kick (velocity added at impact)")
    B = b.control("B", 0.0, "m/s", (0, None), "the floor's brake (velocity taken at impact)") if brake else 0
    v_k = b.section_state("v", "m/s", (0, 10), "upward speed just after impact", guess=2.0)
    b.failure_code("NO_LIFT", "the ball leaves the floor too slowly to count as a bounce")
    z, zdot = sp.symbols("z zdot", real=True)
    scale = b.constant("t_scale", v_k / g + 0.01)
    b.enter({z: 0, zdot: v_k})
    b.fails_if_negative("NO_LIFT", v_k - 0.1, at="entry")
    fly = b.numeric_phase("flight", (z, zdot), "ballistic flight")
    fly.set_flow({z: zdot, zdot: -g})
    fly.event("impact", z, terminal=True, enabled=-zdot, doc="the ball lands (falling)")
    fly.grid(scale, max_duration=10.0, steps_per_scale=4)
    fly.then({v_k: -e_ * zdot + P - B})
    b.output("flight_time", sp.Symbol("T_flight", real=True), "time between impacts")
    b.output("kick_energy", (P**2 + B**2) / 2, "kinetic energy of the kick (and brake) per mass")
    b.defaults(control_ranges={"P": (0.0, 3.0), **({"B": (0.0, 3.0)} if brake else {})}, cost="kick_energy",
               S={"v": 1.0}, **({"free_controls": ("P",)} if brake else {}))
    return KickedBall(b, fly, g, m, z, zdot)
