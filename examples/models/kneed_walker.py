"""McGeer's passive kneed walker with point feet, declared as a user would (McGeer 1990).

Three links: a straight stance leg, and a swing leg of a thigh and a shank joined by a free knee
(McGeer, "Passive walking with knees", IEEE ICRA 1990).  Point masses: ``mh`` at the hip, ``mt``
on each thigh at ``b2`` below the hip (``a2`` above the knee), ``ms`` on each shank at ``b1``
below the knee (``a1`` above the foot); leg length L = a1 + b1 + a2 + b2.  The defaults are the
point-foot parameters of V. F. Hsu Chen, "Passive dynamic walking with knees: a point foot
model", MIT S.M. thesis, 2007 (a1 = 0.375, b1 = 0.125, a2 = 0.175, b2 = 0.325 m, mh = 0.5,
mt = 0.5, ms = 0.05 kg, slope 0.0504 rad).

A step, from just after heel strike to just after the next:

1. ``unlocked``: three degrees of freedom (stance angle, thigh and shank angles), the knee free,
   until the shank catches up with the thigh (knee strike);
2. knee strike: a plastic impact that locks the knee (angular momentum of the whole walker about
   the stance foot and of the swing leg about the hip are conserved); the phase after it has
   two degrees of freedom, so the phase *changes dimension* (six states to four);
3. ``locked``: a compass gait with a two-segment swing leg until the swing foot reaches the
   slope ahead of the stance foot (heel strike);
4. heel strike: a plastic impact about the new contact with the trailing leg rigid (Goswami et
   al. 1998), the legs swap, and the new swing knee is released.

Angles are absolute, from the slope normal: the stance leg's ``theta`` as in the compass gait
(``theta_dot < 0`` walks forward, x points down the slope), the swing thigh's and shank's from the
downward normal (positive ahead).  The section just after heel strike is (theta, theta_dot,
swing_dot): both feet are on the slope, so the swing leg is at -theta, straight, with one rate.

The outputs hold the energy in every phase (in the stance foot's frame) so that a step can be
certified: energy is conserved within each phase, the impacts lose it, and the slope's work
makes up for them over a cycle.
"""

from __future__ import annotations

import sympy as sp

from typing import NamedTuple

from stepmap.symbolic.mechanics import Conservation, PointMass, adjugate_solve, impact_velocities, velocity
from stepmap.symbolic.model import ModelBuilder, Model

theta, thigh, shank = sp.symbols("theta thigh shank", real=True)
theta_dot, thigh_dot, shank_dot = sp.symbols("theta_dot thigh_dot shank_dot", real=True)
# the locked phase's own symbols, so that outputs can name the end of each phase
theta_l, thigh_l, theta_dot_l, thigh_dot_l = sp.symbols("theta_l thigh_l theta_dot_l thigh_dot_l", real=True)


def _unit(angle):
    """Unit vector from the slope normal pointing downwards, rotated by ``angle`` (ahead > 0)."""
    return sp.Matrix([sp.sin(angle), -sp.cos(angle)])


def _bodies(th, a_thigh, a_shank, origin, P):
    """Positions (hip, stance shank, stance thigh, swing thigh, swing shank masses) and the swing
    foot, with the stance foot at ``origin``."""
    a1, b1, a2, b2 = P["a1"], P["b1"], P["a2"], P["b2"]
    L, lt = a1 + b1 + a2 + b2, a2 + b2
    e_st = -_unit(th)                                   # stance foot -> hip: (-sin, cos)
    hip = origin + L * e_st
    knee = hip + lt * _unit(a_thigh)
    foot = knee + (a1 + b1) * _unit(a_shank)
    return [hip, origin + a1 * e_st, origin + (a1 + b1 + a2) * e_st, hip + b2 * _unit(a_thigh),
            knee + b1 * _unit(a_shank)], foot


def _masses(positions, P):
    return [PointMass(m, r) for m, r in zip((P["mh"], P["ms"], P["mt"], P["mt"], P["ms"]), positions)]


class Dynamics(NamedTuple):
    """M(q) qdd = b(q, qd) of point masses in gravity solved for qdd, and the energy T + V."""

    accelerations: list
    energy: sp.Expr


def _dynamics(masses, q, qd, gravity) -> Dynamics:
    """The Euler-Lagrange equations in mass-matrix form: M = sum m J^T J (each entry a few
    cosines once trig-simplified), b = dL/dq - (dM/dt) qd, solved by the adjugate of M (its
    minors shared, nothing expanded): the same accelerations as
    ``mechanics.lagrange_accelerations``, which simplifies the expanded equations and takes minutes
    for three degrees of freedom."""
    n = len(q)
    qv = sp.Matrix(qd)
    M = sp.zeros(n, n)
    for pm in masses:
        Jp = pm.position.jacobian(sp.Matrix(q))
        M += pm.mass * Jp.T * Jp
    M = M.applyfunc(sp.trigsimp)
    T = (qv.T * M * qv)[0] / 2
    V = -sum(pm.mass * (gravity.T * pm.position)[0] for pm in masses)
    Mdot = sum((M.diff(qk) * qdk for qk, qdk in zip(q, qd)), sp.zeros(n, n))
    b = sp.Matrix([sp.diff(T - V, qk) for qk in q]) - Mdot * qv
    return Dynamics(adjugate_solve(M, b), T + V)


def build() -> Model:
    """The kneed walker, frozen."""
    b = ModelBuilder("kneed_walker", doc="McGeer's passive kneed walker with point feet; section just after "
                     "heel strike (both feet on the slope, swing leg straight).",
                     thesis="McGeer 1990; parameters of Hsu Chen 2007")
    P = {"a1": b.parameter("a1", 0.375, "m", (0, None), "shank mass above the foot"),
         "b1": b.parameter("b1", 0.125, "m", (0, None), "shank mass below the knee"),
         "a2": b.parameter("a2", 0.175, "m", (0, None), "thigh mass above the knee"),
         "b2": b.parameter("b2", 0.325, "m", (0, None), "thigh mass below the hip"),
         "mh": b.parameter("mh", 0.5, "kg", (0, None), "hip mass"),
         "mt": b.parameter("mt", 0.5, "kg", (0, None), "thigh mass"),
         "ms": b.parameter("ms", 0.05, "kg", (0, None), "shank mass")}
    g = b.parameter("g", 9.81, "m/s^2", (0, None), "gravity")
    gamma = b.parameter("gamma", 0.0504, "rad", (-0.3, 0.3), "slope")
    th_k = b.section_state("theta", "rad", (0, 1.2), "stance-leg angle from the slope normal just after heel strike",
                           guess=0.24)
    thd_k = b.section_state("theta_dot", "rad/s", (None, 0), "stance-leg rate (negative walks forward)", guess=-1.1)
    swd_k = b.section_state("swing_dot", "rad/s", (None, None), "swing-leg rate (thigh and shank together)",
                            guess=-0.06)
    b.section("just after heel strike; swing leg straight at -theta (both feet on the slope)")
    L = P["a1"] + P["b1"] + P["a2"] + P["b2"]
    gravity = g * sp.Matrix([sp.sin(gamma), -sp.cos(gamma)])
    origin = sp.zeros(2, 1)

    # -- unlocked: three degrees of freedom ----------------------------------------------------
    q3, qd3 = [theta, thigh, shank], [theta_dot, thigh_dot, shank_dot]
    pos3, _ = _bodies(theta, thigh, shank, origin, P)
    m3 = _masses(pos3, P)
    dyn3 = _dynamics(m3, q3, qd3, gravity)
    acc3, E3 = dyn3.accelerations, dyn3.energy

    # -- knee strike: lock the knee (thigh = shank at the impact) -------------------------------
    th2, al2 = sp.symbols("theta_after alpha_after", real=True)
    thd2, ald2 = sp.symbols("theta_dot_after alpha_dot_after", real=True)
    pos_lock, _ = _bodies(th2, al2, al2, origin, P)
    v3 = [velocity(r, q3, qd3) for r in pos3]
    knee_laws = [Conservation(origin, origin, (0, 1, 2, 3, 4)), Conservation(pos3[0], pos_lock[0], (3, 4))]
    knee_plus = impact_velocities(m3, v3, _masses(pos_lock, P), [th2, al2], [thd2, ald2], knee_laws, simplify=False)
    knee_plus = [e.xreplace({th2: theta, al2: thigh}) for e in knee_plus]

    # -- locked: two degrees of freedom ---------------------------------------------------------
    q2, qd2 = [theta_l, thigh_l], [theta_dot_l, thigh_dot_l]
    pos2, foot2 = _bodies(theta_l, thigh_l, thigh_l, origin, P)
    m2 = _masses(pos2, P)
    dyn2 = _dynamics(m2, q2, qd2, gravity)
    acc2, E2 = dyn2.accelerations, dyn2.energy

    # -- heel strike: the swing foot becomes the stance foot, the trailing leg rigid ------------
    pos_new, _ = _bodies(th2, al2, al2, foot2, P)
    # the same physical masses in the new labels: old stance shank/thigh = new swing shank/thigh
    after = _masses([pos_new[0], pos_new[4], pos_new[3], pos_new[2], pos_new[1]], P)
    v2 = [velocity(r, q2, qd2) for r in pos2]
    heel_laws = [Conservation(foot2, foot2, (0, 1, 2, 3, 4)), Conservation(pos2[0], pos_new[0], (1, 2))]
    heel_plus = impact_velocities(m2, v2, after, [th2, al2], [thd2, ald2], heel_laws, simplify=False)
    heel_plus = [e.xreplace({th2: thigh_l, al2: theta_l}) for e in heel_plus]

    b.enter({theta: th_k, thigh: -th_k, shank: -th_k, theta_dot: thd_k, thigh_dot: swd_k, shank_dot: swd_k})
    b.fails_if_negative("FELL_BACKWARDS", -thd_k, "walker must move forward", at="entry")
    scale = sp.sqrt(L / g)
    unlocked = b.numeric_phase("unlocked", q3 + qd3, "knee free, from heel strike to knee strike")
    unlocked.set_flow({theta: theta_dot, thigh: thigh_dot, shank: shank_dot,
                       theta_dot: acc3[0], thigh_dot: acc3[1], shank_dot: acc3[2]})
    unlocked.event("knee_strike", thigh - shank, terminal=True, enabled=shank_dot - thigh_dot,
                   doc="the shank catches up with the thigh while the knee extends")
    unlocked.fails_if_negative("FELL_BACKWARDS", -theta_dot, "stance leg rotates backwards", at="path")
    unlocked.grid(scale, max_duration=8.0, steps_per_scale=10)
    unlocked.then({theta_l: theta, thigh_l: thigh, theta_dot_l: knee_plus[0], thigh_dot_l: knee_plus[1]})

    locked = b.numeric_phase("locked", q2 + qd2, "knee locked, from knee strike to heel strike")
    locked.set_flow({theta_l: theta_dot_l, thigh_l: thigh_dot_l, theta_dot_l: acc2[0], thigh_dot_l: acc2[1]})
    locked.event("heel_strike", sp.cos(theta_l) - sp.cos(thigh_l), terminal=True,
                 enabled=sp.sin(thigh_l) - sp.sin(theta_l), doc="swing foot reaches the slope ahead of the stance foot")
    locked.fails_if_negative("FELL_BACKWARDS", -theta_dot_l, "stance leg rotates backwards", at="path")
    locked.grid(scale, max_duration=8.0, steps_per_scale=10, timeout_failure="NO_FOOT_STRIKE")
    locked.then({th_k: thigh_l, thd_k: heel_plus[0], swd_k: heel_plus[1]})

    at_section = {theta: th_k, thigh: -th_k, shank: -th_k, theta_dot: thd_k, thigh_dot: swd_k, shank_dot: swd_k}
    def E2_at(th_, al_, thd_, ald_):
        return E2.xreplace({theta_l: th_, thigh_l: al_, theta_dot_l: thd_, thigh_dot_l: ald_})
    M = P["mh"] + 2 * P["mt"] + 2 * P["ms"]
    slope_work = M * (gravity.T * foot2)[0]              # gravity's work as the stance foot moves to foot2
    b.output("energy", E3.xreplace(at_section), "energy just after heel strike, stance foot frame (J)")
    b.output("energy_before_knee_strike", E3, "energy at the end of the unlocked phase (J)")
    b.output("energy_after_knee_strike", E2_at(theta, thigh, knee_plus[0], knee_plus[1]),
             "energy just after knee strike (J)")
    b.output("energy_before_heel_strike", E2_at(theta_l, thigh_l, theta_dot_l, thigh_dot_l),
             "energy at the end of the locked phase (J)")
    b.output("energy_after_heel_strike", E2_at(thigh_l, theta_l, heel_plus[0], heel_plus[1]) - slope_work,
             "energy just after heel strike, in the old stance foot's frame (J)")
    b.output("slope_work", slope_work, "work of gravity as the stance foot moves to the new contact (J)")
    b.output("step_length", foot2[0], "distance between the feet at heel strike, along the slope (m)")
    b.output("step_time", sp.Symbol("T_unlocked", real=True) + sp.Symbol("T_locked", real=True), "step period (s)")
    b.output("knee_strike_time", sp.Symbol("T_unlocked", real=True), "time from heel strike to knee strike (s)")
    return b.freeze()
