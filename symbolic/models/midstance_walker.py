"""A mid-stance-to-mid-stance step of the point-foot walkers of thesis ch. 2-3.

Shared by ``simplest_walker`` (slope, eqs 2.2-2.10) and ``kuo_walker`` (level ground, hip spring,
push-off, eqs 3.1-3.8).  The equations come from :func:`compass_gait.derive` in the limit
m/M -> 0 with the foot masses at the feet (a = 0), taken symbolically, time in units of
sqrt(l/g).  Hip torque and spring constant are scaled by m g l: only then do they stay finite in
the limit (the thesis writes M g l; with that scaling the limit of a non-zero torque is undefined).

Step: mid-stance (theta = 0, eq 2.2) -> swing with the stance leg falling until foot-strike
(eq 2.5, step-down h) -> impact and relabelling (eqs 2.6-2.9 / 3.3-3.6) -> swing until the next
mid-stance.  The section state is (theta_dot, phi, phi_dot) at theta = 0; the control is the swing
angle at foot-strike phi_minus (through the inner-loop hip torque of ``swing_control``, active when
``actuated`` = 1) and, for the Kuo walker, the push-off impulse P.

The step constants include the controller's model of the step, the stance-leg energy map of eqs
2.12-2.13 (3.10-3.11 with push-off): the predicted theta_dot^2 just before foot-strike and at the
next mid-stance, assuming level contact (h = 0, so phi^- = 2 theta^-).  The stance dynamics do not
depend on the swing leg, so with h = 0 and exact tracking the step map's theta_dot equals it.
"""

from __future__ import annotations

import math

import sympy as sp

from ..mechanics import relabel, symbolic_limit, velocity
from ..model import Model, ModelBuilder, ModelError, t
from .compass_gait import BipedEquations, derive, draw, phi, phi_dot, theta, theta_dot
from .swing_control import Cubic, hip_torque, pendulum_time

tau_hat, k_hat, P_hat, gamma_s = sp.symbols("tau_hat k_hat P_hat gamma_s", real=True)


def point_foot_limit(level_ground: bool) -> BipedEquations:
    """The compass gait with masses at the feet, m = mu M, mu -> 0 (Garcia et al. 1998).

    Returns the equations in nondimensional form (l = g = 1) in terms of ``tau_hat``
    (torque / m g l), ``k_hat`` (spring / m g l), ``P_hat`` (push-off / M sqrt(g l)) and ``gamma_s``.
    """
    M, mu = sp.symbols("M mu", positive=True)
    leg = g = sp.Integer(1)
    gamma = sp.Integer(0) if level_ground else gamma_s
    eq = derive(M, mu * M, leg, 0, g, gamma, mu * M * g * leg * tau_hat, mu * M * g * leg * k_hat, M * sp.sqrt(g * leg) * P_hat)
    return BipedEquations(
        theta_ddot=symbolic_limit(eq.theta_ddot, mu),
        phi_ddot=symbolic_limit(eq.phi_ddot, mu),
        theta_dot_plus=symbolic_limit(eq.theta_dot_plus, mu),
        phi_dot_plus=sp.factor(symbolic_limit(eq.phi_dot_plus, mu)),
        foot_height=eq.foot_height)


def stance_energy(th: sp.Expr, thd: sp.Expr, gamma: sp.Expr) -> sp.Expr:
    """theta_dot^2 / 2 + cos(theta - gamma): the first integral of eq 2.3 (3.1 with gamma = 0)."""
    return thd**2 / 2 + sp.cos(th - gamma)


def energy_map(eq: BipedEquations, subs: dict, thd_k: sp.Expr, phi_minus: sp.Expr,
               gamma: sp.Expr) -> tuple[sp.Expr, sp.Expr]:
    """(theta_dot^-^2, theta_dot_{k+1}^2) predicted by eqs 2.12-2.13 (3.10-3.11) for contact at
    phi^- = 2 theta^- (h = 0): energy balance to foot-strike, the derived impact map, energy
    balance from theta^+ = -phi^-/2 to the next mid-stance."""
    th_dd = eq.theta_ddot.xreplace(subs)
    drift = sp.simplify(sp.diff(stance_energy(theta, theta_dot, gamma), theta) * theta_dot
                        + sp.diff(stance_energy(theta, theta_dot, gamma), theta_dot) * th_dd)
    if drift != 0:
        raise ModelError(f"stance_energy is not a first integral of theta_ddot = {th_dd} (drift {drift})")
    th_m = phi_minus / 2
    thd_m_sq = 2 * (stance_energy(0, thd_k, gamma) - sp.cos(th_m - gamma))            # eq 2.12
    plus = eq.theta_dot_plus.xreplace(subs)
    if phi_dot in plus.free_symbols:
        raise ModelError("the energy map needs theta_dot^+ free of the swing rate")
    thd_p = plus.xreplace({theta: th_m, phi: phi_minus, theta_dot: -sp.sqrt(sp.Max(thd_m_sq, 0))})
    th_p, _ = relabel(th_m, phi_minus)
    thd_next_sq = 2 * (stance_energy(th_p, thd_p, gamma) - sp.cos(-gamma))              # eq 2.13
    return thd_m_sq, thd_next_sq


def push_off_work(push: sp.Expr) -> sp.Expr:
    """Work of the impulse ``push`` along the stance leg on the unit hip mass just before
    foot-strike (Kuo 2002): the change of the hip's kinetic energy, in units of M g l."""
    hip = sp.Matrix([-sp.sin(theta), sp.cos(theta)])          # stance foot at the origin, l = 1
    v = velocity(hip, [theta], [theta_dot])
    after = v + push * hip
    return sp.simplify(((after.T * after)[0] - (v.T * v)[0]) / 2)


def build(name: str, doc: str, thesis: str, level_ground: bool, scuffing: bool = False) -> Model:
    """The walker; ``scuffing=True`` takes any zero of the foot height for foot-strike, also the
    swing foot passing under the ground in mid-swing (by default only once it is ahead of the hip)."""
    b = ModelBuilder(name, doc, thesis)
    b.option("scuffing", scuffing)
    if level_ground:
        gamma = sp.Integer(0)
        k = b.parameter("k", 2.11, "m g l / rad", (0, None), "hip spring constant (3.5.1: human swing frequency)")
    else:
        gamma = b.parameter("gamma", 0.009, "rad", (-0.5, 0.5), "ramp slope (2.5)")
        k = sp.Integer(0)
    h = b.parameter("h", 0.0, "l", (-0.5, 0.5), "step down at the next foot-strike (eq 2.5); negative steps up")
    actuated = b.parameter("actuated", 0.0, "", (0, 1), "1: hip torque realises phi_minus (2.4.3); 0: passive swing")
    # critically damped at 5 rad per unit time: on the plan the tracking error is zero and the PD
    # only holds phi^- after the predicted time; stiffer gains cost RK8 accuracy at h = 1/8
    kp = b.parameter("Kp", 25.0, "1/time^2", (0, None), "swing PD stiffness (the thesis gives no value)")
    kd = b.parameter("Kd", 10.0, "1/time", (0, None), "swing PD damping (the thesis gives no value)")
    phi_ref = b.parameter("phi_ref", 0.0, "rad", (-1.5, 1.5), "swing angle the second trajectory ends at (mid-stance)")
    phi_dot_ref = b.parameter("phi_dot_ref", 0.0, "rad/time", (None, None), "swing rate at mid-stance")
    phi_minus = b.control("phi_minus", -0.4, "rad", (-1.5, 0), "swing-leg angle at foot-strike (foot placement)")
    push = b.control("P", 0.0, "M sqrt(g l)", (0, None), "impulsive push-off just before foot-strike (3.3.1)") \
        if level_ground else sp.Integer(0)
    thd_k = b.section_state("theta_dot", "rad/time", (None, 0), "stance-leg rate at mid-stance (negative walks forward)",
                            guess=-0.1)
    ph_k = b.section_state("phi", "rad", (-1.5, 1.5), "swing angle relative to the stance leg at mid-stance", guess=-0.1)
    phd_k = b.section_state("phi_dot", "rad/time", (None, None), "swing rate at mid-stance", guess=-0.4)
    b.section("mid-stance, theta = 0 (stance leg normal to the ground, eqs 2.2, 3.7)")

    eq = point_foot_limit(level_ground)
    subs = {gamma_s: gamma, k_hat: k, P_hat: push}
    th_dd = eq.theta_ddot.xreplace(subs)
    passive = eq.phi_ddot.xreplace({**subs, tau_hat: 0})

    hip_work = b.quadrature("hip_work")
    T1 = b.constant("T_mid_fs", pendulum_time(0, phi_minus / 2, thd_k, gamma))   # eq 2.19
    phi_start = b.constant("phi_start", ph_k)
    phi_dot_start = b.constant("phi_dot_start", phd_k)
    thd_m_sq, thd_next_sq = energy_map(eq, subs, thd_k, phi_minus, gamma)
    b.constant("theta_dot_minus_sq_energy", thd_m_sq)
    thd_next_sq = b.constant("theta_dot_next_sq_energy", thd_next_sq)
    held_1, held_2 = sp.symbols("held_1 held_2", real=True)
    stance = (theta, phi, theta_dot, phi_dot)
    phi_s, phi_dot_s, T2, d_step, thd_m, ph_m = sp.symbols(
        "phi_s phi_dot_s T_fs_mid step_length_s theta_dot_minus_s phi_minus_s", real=True)
    tau_max_1, tau_max_2 = sp.symbols("tau_max_1 tau_max_2", real=True)

    def swing_phase(ph, traj: Cubic, T_end, held, tau_max):
        torque = hip_torque(traj, t, held, phi, phi_dot, passive, actuated, kp, kd)
        tau = torque.tau
        flow = {theta: theta_dot, phi: phi_dot, theta_dot: th_dd, phi_dot: passive + tau}
        ph.set_flow(flow)
        ph.integrands({hip_work: sp.Abs(tau * phi_dot)})
        ph.event("trajectory_end", T_end - t, reset={held: 1},
                 doc="predicted time reached: the trajectory switches to holding its end (angle, rate)")
        ph.kink("torque_zero", torque.feedforward, "|tau phi_dot| kink (tau = its feed-forward part when tracking)")
        ph.kink("swing_rate_zero", torque.rate, "|tau phi_dot| kink (phi_dot = the desired rate when tracking)")
        ph.fails_if_negative("FELL_BACKWARDS", -theta_dot, "falling backwards: theta_dot >= 0 (2.3.2)", at="path")
        ph.fails_if_negative("FLIGHT_PHASE", sp.cos(theta - gamma) - theta_dot**2, "R_y <= 0 (eq 2.10)", at="path")
        ph.track(tau_max, "max", sp.Abs(tau))
        return ph

    b.enter({theta: 0, phi: ph_k, theta_dot: thd_k, phi_dot: phd_k, held_1: 0})
    b.fails_if_negative("FELL_BACKWARDS", -thd_k, "theta_dot must be negative", at="entry")
    b.fails_if_negative("FLIGHT_PHASE", sp.cos(gamma) - thd_k**2, "eq 2.10 at mid-stance", at="entry")
    first = swing_phase(b.numeric_phase("to_strike", stance + (held_1,), "mid-stance to foot-strike"),
                        Cubic(phi_start, phi_dot_start, phi_minus, 0, T1), T1, held_1, tau_max_1)
    # the point foot passes under the ground in mid-swing (between the feet passing and the foot
    # passing the hip), which Garcia et al. (1998) and the thesis ignore: strike only once the
    # swing foot is ahead of the hip; ahead of the stance foot (the compass gait's condition) is not
    # enough here, since with h = 0 the foot height and that condition vanish together
    ahead = None if scuffing else sp.sin(theta - phi)
    first.event("foot_strike", eq.foot_height + h, terminal=True, enabled=ahead,
                doc="swing foot reaches the ground h below the stance foot (eq 2.5)"
                    + ("" if scuffing else ", ahead of the hip"))
    first.grid(1, max_duration=12.0, steps_per_scale=10, timeout_failure="NO_FOOT_STRIKE")
    th_p, ph_p = relabel(theta, phi)
    thd_p = eq.theta_dot_plus.xreplace(subs)
    phd_p = eq.phi_dot_plus.xreplace(subs)
    second_states = stance + (phi_s, phi_dot_s, T2, d_step, thd_m, ph_m, held_2)
    first.then({theta: th_p, phi: ph_p, theta_dot: thd_p, phi_dot: phd_p, phi_s: ph_p, phi_dot_s: phd_p,
                T2: pendulum_time(th_p, 0, thd_p, gamma),                                    # eq 2.20
                d_step: sp.sin(theta - phi) - sp.sin(theta), thd_m: theta_dot, ph_m: phi, held_2: 0})
    second = swing_phase(b.numeric_phase("from_strike", second_states, "foot-strike to mid-stance"),
                         Cubic(phi_s, phi_dot_s, phi_ref, phi_dot_ref, T2), T2, held_2, tau_max_2)
    second.event("mid_stance", theta, terminal=True, doc="theta = 0 (eq 2.2)")
    second.grid(1, max_duration=12.0, steps_per_scale=10, timeout_failure="EVENT_NOT_FOUND")
    second.then({thd_k: theta_dot, ph_k: phi, phd_k: phi_dot})

    draw(b, 1, 0, gamma, leg_masses=False, units={"length": "l", "time": "√(l/g)"})
    Ta, Tb = sp.Symbol("T_to_strike", real=True), sp.Symbol("T_from_strike", real=True)
    b.output("step_time", Ta + Tb, "mid-stance to mid-stance time (units of sqrt(l/g))")
    b.output("step_length", d_step, "distance along the ground from the stance foot to the new contact (units of l)")
    b.output("speed", d_step / (Ta + Tb), "step length / step time")
    b.output("hip_work", hip_work, "integral of |tau phi_dot| (units of m g l)")
    b.output("tau_max", sp.Max(tau_max_1, tau_max_2), "largest |tau| over the step")
    b.output("t_to_strike", Ta, "mid-stance to foot-strike time")
    b.output("phi_at_strike", ph_m, "swing angle at foot-strike (phi^-)")
    b.output("theta_dot_minus", thd_m, "stance rate just before foot-strike")
    b.output("T_mid_fs", T1, "predicted mid-stance to foot-strike time (eq 2.19)")
    b.output("theta_dot_energy_map", -sp.sqrt(sp.Max(thd_next_sq, 0)),
             "next mid-stance rate predicted by the energy map (eqs 2.12-2.13 / 3.10-3.11, h = 0)")
    if level_ground:
        b.output("push_off_work", push_off_work(push), "work of the push-off impulse (units of M g l)")
        b.output("actuator_work", hip_work + push_off_work(push), "hip work plus push-off work (units of M g l)")
        declare_planning(b)
        b.defaults(state_ranges=STEPPING_STATES, control_ranges=STEPPING_CONTROLS)
    return b.freeze()


#: the level-ground walker's region of stepping (actuated swing): section states and controls of
#: its plans, and the region its datasets sample by default (``defaults``)
STEPPING_STATES = {"theta_dot": (-0.6, -0.2), "phi": (-0.05, 0.05), "phi_dot": (-1.5, -1.0)}
STEPPING_CONTROLS = {"phi_minus": (-0.87, -0.69), "P": (0.0, 0.5)}


def declare_planning(b: ModelBuilder) -> None:
    """The level-ground walker's stepping stones: with the swing actuated (``actuated`` = 1) the
    hip torque lands the swing foot at phi_minus, so that the step length is 2 sin(-phi_minus / 2)
    from any mid-stance state (0.68 to 0.84 for phi_minus -0.69 to -0.87), and the push-off P
    sets the next mid-stance rate; the swing is brought to mid-stance at the passive cycle's rate
    (``phi_dot_ref`` = -1.25, speed 0.41 of 3.5.1), where it costs least hip work.  The new foot
    lands a step length ahead of the stance foot, which is under the hip at mid-stance: foothold
    and progress are the step length.  The run starts on the passive cycle of 3.5.1 (P = 0.22,
    phi_minus = -0.78).  Time in sqrt(l / g), l = 1 m, g = 9.81 m/s^2."""
    b.planning(progress="step_length", progress_range=(0.68, 0.84), foothold="step_length", placement="phi_minus",
               cost="actuator_work", controls=STEPPING_CONTROLS, states=STEPPING_STATES,
               duration="step_time", time_unit=1 / math.sqrt(9.81), parameters={"actuated": 1.0, "phi_dot_ref": -1.25},
               start={"theta_dot": -0.36608, "phi": 0.0, "phi_dot": -1.24952}, guesses=({"P": 0.22},))
