"""Compass gait walker (Goswami, Thuilot and Espiau 1998), the parent of thesis ch. 2-3 models.

Hip mass M, two legs of length l with mass m at distance a from the foot (b = l - a from the
hip), slope gamma, hip torque tau between the legs.  Coordinates as in the thesis (Fig. 2):
theta is the stance-leg angle from the slope normal (theta_dot < 0 walks forward), phi the
swing-leg angle relative to the stance leg, so the swing leg's absolute angle is theta - phi.
The equations of motion come from the Lagrangian; the foot-strike map from conservation of
angular momentum of the whole walker about the new contact point and of the trailing leg about
the hip, followed by the leg relabelling (theta, phi) -> (theta - phi, -phi).

:func:`derive` is shared with ``simplest_walker`` (its limit m/M -> 0, a = 0) and
``kuo_walker`` (with a hip spring and push-off).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ..mechanics import Conservation, PointMass, lagrange_accelerations, lagrangian, relabel, velocity, impact_velocities
from ..model import ModelBuilder, Model

theta, phi, theta_dot, phi_dot = sp.symbols("theta phi theta_dot phi_dot", real=True)


@dataclass(frozen=True)
class BipedEquations:
    """Derived compass-gait family equations (expressions in theta, phi and their rates)."""

    theta_ddot: sp.Expr
    phi_ddot: sp.Expr
    theta_dot_plus: sp.Expr   #: after foot-strike, in pre-impact variables
    phi_dot_plus: sp.Expr
    foot_height: sp.Expr      #: swing-foot height above the stance foot's level, over l


def _positions(th, ph, origin, leg, a):
    """Hip, stance-leg mass, swing-leg mass and swing foot, stance foot at ``origin``."""
    e_st = sp.Matrix([-sp.sin(th), sp.cos(th)])          # from stance foot to hip
    hip = origin + leg * e_st
    alpha = th - ph                                       # swing leg from the downward normal
    e_sw = sp.Matrix([sp.sin(alpha), -sp.cos(alpha)])     # from hip to swing foot
    return hip, origin + a * e_st, hip + (leg - a) * e_sw, hip + leg * e_sw


def draw(b: ModelBuilder, leg, a, gamma, leg_masses: bool, units: dict | None = None) -> None:
    """The bipeds' drawing: two legs from the hip on the slope, the stance foot at the origin of
    the slope frame, rotated by ``gamma`` so that the world's x is horizontal; ``units`` of length
    and time (default m and s)."""
    hip, p_st, p_sw, foot = _positions(theta, phi, sp.zeros(2, 1), leg, a)
    c, s = sp.cos(gamma), sp.sin(gamma)

    def world(v):
        return (v[0] * c + v[1] * s, -v[0] * s + v[1] * c)

    points = {"stance_foot": (0, 0), "hip": world(hip), "swing_foot": world(foot),
              "ground_ahead": world(sp.Matrix([leg, 0]))}
    masses = ["hip"]
    if leg_masses:
        points.update(stance_mass=world(p_st), swing_mass=world(p_sw))
        masses += ["stance_mass", "swing_mass"]
    b.draw(points, links=[("stance_foot", "hip"), ("hip", "swing_foot")], masses=masses,
           ground=("stance_foot", "ground_ahead"), anchor="hip", units=units)


def derive(M, m, leg, a, g, gamma, tau, spring, push_off) -> BipedEquations:
    """Equations of motion and foot-strike map of the compass gait family.

    ``tau`` is the hip torque on the swing leg (reaction on the stance leg), ``spring`` a hip
    spring constant (torque -spring * phi), ``push_off`` an impulse along the trailing leg applied
    at the instant of foot-strike (Kuo 2002); all dimensional.
    """
    origin = sp.zeros(2, 1)
    hip, p_st, p_sw, foot = _positions(theta, phi, origin, leg, a)
    masses = [PointMass(M, hip), PointMass(m, p_st), PointMass(m, p_sw)]
    gravity = g * sp.Matrix([sp.sin(gamma), -sp.cos(gamma)])   # x down the slope, y normal
    L = lagrangian(masses, gravity, [theta, phi], [theta_dot, phi_dot])
    # tau does work on the relative angle phi only
    thdd, phdd = lagrange_accelerations(L, [theta, phi], [theta_dot, phi_dot], [0, tau - spring * phi])

    # foot-strike: the new stance foot is the old swing foot
    th_new, ph_new = sp.symbols("theta_new phi_new", real=True)
    thd_new, phd_new = sp.symbols("theta_dot_new phi_dot_new", real=True)
    hip2, p_st2, p_sw2, _ = _positions(th_new, ph_new, foot, leg, a)
    vel_before = [velocity(pm.position, [theta, phi], [theta_dot, phi_dot]) for pm in masses]
    # the same physical masses after relabelling: the old swing leg is the new stance leg
    after = [PointMass(M, hip2), PointMass(m, p_sw2), PointMass(m, p_st2)]
    impulse = push_off * (hip - origin) / leg
    laws = [Conservation(foot, foot, (0, 1, 2), ((origin, impulse),)),   # whole walker about new contact
            Conservation(hip, hip2, (1,), ())]                           # trailing leg about the hip
    vel_after = impact_velocities(masses, vel_before, after, [th_new, ph_new], [thd_new, phd_new], laws)
    th_r, ph_r = relabel(theta, phi)
    vel_after = [v.xreplace({th_new: th_r, ph_new: ph_r}) for v in vel_after]
    return BipedEquations(thdd, phdd, vel_after[0], vel_after[1], sp.simplify(foot[1] / leg))


def declare_step(b: ModelBuilder, eq: BipedEquations, section, leg, g) -> None:
    """Declare the compass gait's step on builder ``b``: entry at foot-strike (phi = 2 theta),
    the swing phase with equations ``eq`` up to the next foot-strike, the leg relabelling, and the
    outputs ``step_time`` and ``step_length``.

    Parameters
    ----------
    b : ModelBuilder
        The builder, with the parameters, controls and ``section`` states declared.
    eq : BipedEquations
        From :func:`derive` (any torque, spring or push-off).
    section : tuple of sympy.Symbol
        The section symbols (theta_k, theta_dot_k, phi_dot_k).
    leg, g : sympy.Symbol
        Leg length l and gravity (the integration time scale is sqrt(l / g)).
    """
    th_k, thd_k, phd_k = section
    states = (theta, phi, theta_dot, phi_dot)
    b.enter({theta: th_k, phi: 2 * th_k, theta_dot: thd_k, phi_dot: phd_k})
    b.fails_if_negative("FELL_BACKWARDS", -thd_k, "walker must move forward", at="entry")
    swing = b.numeric_phase("swing", states, "single stance from foot-strike to foot-strike")
    swing.set_flow({theta: theta_dot, phi: phi_dot, theta_dot: eq.theta_ddot, phi_dot: eq.phi_ddot})
    swing.event("foot_strike", eq.foot_height, terminal=True, enabled=sp.sin(theta - phi) - sp.sin(theta),
                doc="swing foot reaches the slope from above, ahead of the stance foot")
    swing.fails_if_negative("FELL_BACKWARDS", -theta_dot, "stance leg rotates backwards", at="path")
    swing.grid(sp.sqrt(leg / g), max_duration=12.0, steps_per_scale=10, timeout_failure="NO_FOOT_STRIKE")
    th_r, ph_r = relabel(theta, phi)
    swing.then({th_k: th_r, thd_k: eq.theta_dot_plus, phd_k: eq.phi_dot_plus})
    T = sp.Symbol("T_swing", real=True)
    b.output("step_time", T, "time between foot-strikes (s)")
    b.output("step_length", 2 * leg * sp.sin(-theta), "distance between the feet at foot-strike (m)")


def build() -> Model:
    b = ModelBuilder(
        "compass_gait",
        doc="Compass gait walker with finite leg masses; Poincare section just after foot-strike, "
            "where both feet are on the slope (phi = 2 theta).  Defaults are Drake's CompassGait example.",
        thesis="ch. 2 (2.1), Goswami et al. 1998")
    M = b.parameter("M", 10.0, "kg", (0, None), "hip mass")
    m = b.parameter("m", 5.0, "kg", (0, None), "mass of each leg")
    leg = b.parameter("l", 1.0, "m", (0, None), "leg length")
    a = b.parameter("a", 0.5, "m", (0, None), "leg mass distance from the foot (b = l - a from the hip)")
    g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
    gamma = b.parameter("gamma", 0.0525, "rad", (-0.5, 0.5), "slope")
    tau = b.control("tau", 0.0, "N m", (None, None), "constant hip torque on the swing leg during the step")
    th_k = b.section_state("theta", "rad", (0, 1.5), "stance-leg angle from the slope normal just after foot-strike",
                           guess=0.25)
    thd_k = b.section_state("theta_dot", "rad/s", (None, 0), "stance-leg rate (negative walks forward)", guess=-1.2)
    phd_k = b.section_state("phi_dot", "rad/s", (None, None), "swing-leg rate relative to the stance leg", guess=-1.0)
    b.section("just after foot-strike; phi = 2 theta there (both feet on the slope)")

    declare_step(b, derive(M, m, leg, a, g, gamma, tau, 0, 0), (th_k, thd_k, phd_k), leg, g)
    draw(b, leg, a, gamma, leg_masses=True)
    return b.freeze()
