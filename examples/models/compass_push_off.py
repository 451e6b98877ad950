"""Compass gait with an impulsive push-off and a hip torque (Goswami et al. 1998; Kuo 2002).

The compass gait of ``stepmap.symbolic.models.compass_gait`` (hip mass M, legs of mass m at
distance a from the foot, slope gamma) with two controls held over a step: a constant hip torque
``tau`` on the swing leg, and an impulse ``P`` along the trailing leg applied at the instant of
foot-strike (Kuo 2002), which lets the walker gain the energy that foot-strike loses -- on level
ground too.  The equations come from the package's compass-gait derivation with its push-off
term and the package's declaration of the compass gait's step (``declare_step``); the controls,
parameters, the extra outputs (``effort``, ``speed``), a failure code of its own (``SCUFFED``: a foot-strike
near mid-swing) and the defaults (including the region its datasets sample) are declared here, as a
user extending a model would.

Section: just after foot-strike, state (theta, theta_dot, phi_dot) with phi = 2 theta.
"""

import sympy as sp

from stepmap.symbolic import ModelBuilder
from stepmap.symbolic.models.compass_gait import declare_step, derive, theta


def build():
    b = ModelBuilder("compass_push_off",
                     doc="Compass gait with a hip torque and an impulsive push-off at foot-strike; section just "
                         "after foot-strike.",
                     thesis="Goswami et al. 1998; Kuo 2002")
    M = b.parameter("M", 10.0, "kg", (0, None), "hip mass")
    m = b.parameter("m", 5.0, "kg", (0, None), "mass of each leg")
    leg = b.parameter("l", 1.0, "m", (0, None), "leg length")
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
    b.section("just after foot-strike; phi = 2 theta there")

    eq = derive(M, m, leg, a, g, gamma, tau, 0, P)      # the compass gait's equations with the push-off term
    # its step: swing to foot-strike, relabelling, outputs; the swing foot's dip under the ground
    # at the legs' crossing is ignored (Goswami et al. 1998), this walker's own SCUFFED rule below
    # judges the step at foot-strike instead
    declare_step(b, eq, (th_k, thd_k, phd_k), leg, g, under_slope="ignore")
    b.failure_code("SCUFFED", "the swing foot met the ground near mid-swing: a step shorter than 0.1 leg lengths")
    b.fails_if_negative("SCUFFED", th_k - 0.05, "foot-strike with the legs 0.1 rad apart or more", at="exit")
    T = sp.Symbol("T_swing", real=True)
    b.output("effort", (tau**2 * T + P**2 / (M + 2 * m)) / ((M + 2 * m) * g * leg),
             "hip-torque squared times time plus push-off energy scale, per weight times leg length")
    b.output("speed", 2 * leg * sp.sin(-theta) / T, "step length over step time (m/s)")
    b.defaults(control_ranges={"tau": (-2.0, 2.0), "P": (0.0, 4.0)}, cost="effort",
               S={"theta": 10.0, "theta_dot": 1.0, "phi_dot": 1.0},
               state_ranges={"theta": (0.1, 0.2), "theta_dot": (-1.0, -0.5), "phi_dot": (-0.2, 0.0)})
    declare_planning(b, th_k, leg)
    return b.freeze()


def declare_planning(b: ModelBuilder, th_k, leg) -> None:
    """Stepping stones: the hip torque ``tau`` sets where the swing foot lands (a stronger forward
    torque swings the leg through sooner: a shorter step; at the P = 2 N s gait 0.19 to 0.42 m for
    tau = 1 to -2 N m), the push-off ``P`` the next step's speed.  At the section (just after
    foot-strike) the hip is l sin(theta_k) behind the new stance foot; the next foot lands a step
    length ahead of that foot, and the hip is then half a step length behind it."""
    step = 2 * leg * sp.sin(-theta)                       # theta: the stance angle at the next foot-strike
    b.output("progress", leg * sp.sin(th_k) + step / 2, "horizontal hip travel from section to section (m)")
    b.output("foothold", leg * sp.sin(th_k) + step, "where the new foot lands, from the hip at the section (m)")
    b.planning(progress="progress", progress_range=(0.2, 0.4), foothold="foothold", placement="tau", cost="effort",
               controls={"tau": (-1.5, 1.0), "P": (0.0, 4.0)},
               states={"theta": (0.05, 0.3), "theta_dot": (-1.2, -0.4), "phi_dot": (-0.6, 0.4)},
               duration="step_time", time_unit=1.0,
               start={"theta": 0.14072725, "theta_dot": -0.71291011, "phi_dot": -0.05610252}, guesses=({"P": 2.0},))
