"""Inner-loop swing-leg control of the mid-stance walkers (thesis 2.4.3, 3.4.5).

Two third-order, time-based swing trajectories per step (mid-stance -> foot-strike and
foot-strike -> mid-stance), each fixed by the position and velocity at its two ends and its
duration.  The durations are the stance-leg pendulum times of eqs 2.19-2.20, evaluated by
Gauss-Legendre quadrature.  The hip torque is computed-torque tracking of the trajectory with a
PD term; after the predicted time it holds the final swing angle (the PD "takes over").
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp
from sympy.integrals.quadrature import gauss_legendre

_NODES, _WEIGHTS = gauss_legendre(16, 20)


def pendulum_time(theta_a: sp.Expr, theta_b: sp.Expr, speed_a: sp.Expr, gamma: sp.Expr) -> sp.Expr:
    """Time for theta'' = sin(theta - gamma) to go from theta_a (speed |theta_dot| = speed_a)
    to theta_b: integral of d theta / sqrt(speed_a^2 + 2 (cos(theta_a - gamma) - cos(theta - gamma)))
    (eqs 2.19-2.20; 3.4.5 with gamma = 0).  16-point Gauss-Legendre on the straight path; the
    radicand is floored at 1e-12 so that an unreachable end gives a long but finite time."""
    total = sp.Integer(0)
    span = theta_b - theta_a
    for x, w in zip(_NODES, _WEIGHTS):
        s = (sp.Float(x) + 1) / 2
        th = theta_a + span * s
        radicand = speed_a**2 + 2 * (sp.cos(theta_a - gamma) - sp.cos(th - gamma))
        total += sp.Float(w) / 2 / sp.sqrt(sp.Max(radicand, sp.Float(1e-12)))
    return sp.Abs(span) * total


@dataclass(frozen=True)
class Cubic:
    """p(t) with p(0) = q0, p'(0) = v0, p(T) = q1, p'(T) = v1; held at (q1, 0) for t >= T."""

    q0: sp.Expr
    v0: sp.Expr
    q1: sp.Expr
    v1: sp.Expr
    T: sp.Expr

    def desired(self, t: sp.Symbol) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
        q0, v0, q1, v1, T = self.q0, self.v0, self.q1, self.v1, self.T
        c2 = (3 * (q1 - q0) - (2 * v0 + v1) * T) / T**2
        c3 = (2 * (q0 - q1) + (v0 + v1) * T) / T**3
        on = t < T
        pos = sp.Piecewise((q0 + v0 * t + c2 * t**2 + c3 * t**3, on), (q1, True))
        vel = sp.Piecewise((v0 + 2 * c2 * t + 3 * c3 * t**2, on), (0, True))
        acc = sp.Piecewise((2 * c2 + 6 * c3 * t, on), (0, True))
        return pos, vel, acc


def hip_torque(traj: Cubic, t: sp.Symbol, phi: sp.Expr, phi_dot: sp.Expr, passive_phi_ddot: sp.Expr,
               actuated: sp.Expr, kp: sp.Expr, kd: sp.Expr) -> sp.Expr:
    """tau = actuated * (phi_ddot_des - passive phi_ddot + kp (phi_des - phi) + kd (phi_dot_des - phi_dot))."""
    pos, vel, acc = traj.desired(t)
    return actuated * (acc - passive_phi_ddot + kp * (pos - phi) + kd * (vel - phi_dot))
