"""Compass gait with an impulsive push-off and a hip torque (Goswami et al. 1998; Kuo 2002).

The compass gait of ``stepmap.symbolic.models.compass_gait`` (hip mass M, legs of mass m at
distance a from the foot, slope gamma) with two controls held over a step: a constant hip torque
``tau`` on the swing leg, and an impulse ``P`` along the trailing leg applied at the instant of
foot-strike (Kuo 2002), which lets the walker gain the energy that foot-strike loses -- on level
ground too.  The equations come from the package's compass-gait derivation with its push-off
term; everything else (section, events, outputs) is declared here, as a user would.

Section: just after foot-strike, state (theta, theta_dot, phi_dot) with phi = 2 theta.
"""

import sympy as sp

from stepmap.symbolic import ModelBuilder
from stepmap.symbolic.mechanics import relabel
from stepmap.symbolic.model import Failure
from stepmap.symbolic.models.compass_gait import derive


def build():
    b = ModelBuilder("compass_push_off",
                     doc="Compass gait with a hip torque and an impulsive push-off at foot-strike; section just "
                         "after foot-strike.",
                     thesis="Goswami et al. 1998; Kuo 2002")
    M = b.parameter("M", 10.0, "kg", (0, None), "hip mass")
    m = b.parameter("m", 5.0, "kg", (0, None), "mass of each leg")
    l = b.parameter("l", 1.0, "m", (0, None), "leg length")
    a = b.parameter("a", 0.5, "m", (0, None), "leg mass distance from the foot")
    g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
    gamma = b.parameter("gamma", 0.0, "rad", (-0.5, 0.5), "slope (0: level ground)")
    tau = b.control("tau", 0.0, "N m", (-20, 20), "constant hip torque on the swing leg")
    P = b.control("P", 0.0, "N s", (0, None), "push-off impulse along the trailing leg at foot-strike")
    th_k = b.section_state("theta", "rad", (0, 1.5), "stance-leg angle just after foot-strike", guess=0.2)
    thd_k = b.section_state("theta_dot", "rad/s", (None, 0), "stance-leg rate (negative walks forward)",
                            guess=-1.0)
    phd_k = b.section_state("phi_dot", "rad/s", (None, None), "swing-leg rate relative to the stance leg",
                            guess=-0.5)
    b.section_doc = "just after foot-strike; phi = 2 theta there"

    theta, phi, theta_dot, phi_dot = sp.symbols("theta phi theta_dot phi_dot", real=True)
    eq = derive(M, m, l, a, g, gamma, tau, 0, P)
    b.enter({theta: th_k, phi: 2 * th_k, theta_dot: thd_k, phi_dot: phd_k},
            failures=[Failure("FELL_BACKWARDS", -thd_k, "the walker must move forward")])
    swing = b.numeric_phase("swing", (theta, phi, theta_dot, phi_dot), "single stance, foot-strike to foot-strike")
    swing.set_flow({theta: theta_dot, phi: phi_dot, theta_dot: eq.theta_ddot, phi_dot: eq.phi_ddot})
    swing.event("foot_strike", eq.foot_height, terminal=True, enabled=sp.sin(theta - phi) - sp.sin(theta),
                doc="the swing foot reaches the ground ahead of the stance foot")
    swing.fail_if_negative("FELL_BACKWARDS", -theta_dot, "the stance leg rotates backwards")
    swing.integration(sp.sqrt(l / g), max_duration=12.0, steps_per_scale=10, timeout_failure="NO_FOOT_STRIKE")
    th_r, _ = relabel(theta, phi)
    swing.then({th_k: th_r, thd_k: eq.theta_dot_plus, phd_k: eq.phi_dot_plus})

    T = sp.Symbol("T_swing", real=True)
    b.output("step_time", T, "time between foot-strikes (s)")
    b.output("step_length", 2 * l * sp.sin(-theta), "distance between the feet at foot-strike (m)")
    b.output("effort", (tau**2 * T + P**2 / (M + 2 * m)) / ((M + 2 * m) * g * l),
             "hip-torque squared times time plus push-off energy scale, per weight times leg length")
    b.defaults(control_ranges={"tau": (-5.0, 5.0), "P": (0.0, 5.0)}, cost="effort",
               S={"theta": 10.0, "theta_dot": 1.0, "phi_dot": 1.0})
    return b.freeze()
