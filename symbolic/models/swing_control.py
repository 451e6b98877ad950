"""Inner-loop swing-leg control of the mid-stance walkers (thesis 2.4.3, 3.4.5).

Two third-order, time-based swing trajectories per step (mid-stance -> foot-strike and
foot-strike -> mid-stance), each fixed by the position and velocity at its two ends and its
duration.  The durations are the stance-leg pendulum times of eqs 2.19-2.20, evaluated by
Gauss-Legendre quadrature.  The hip torque is computed-torque tracking of the trajectory with a
PD term; after the predicted time it holds the final swing angle (the PD "takes over"; the
second trajectory, which ends at the nominal mid-stance rate, goes on at that rate).

The switch from tracking to holding is a phase-state flag (0 tracking, 1 holding) set by an
internal event at the predicted time, not a ``Piecewise`` in time: the flow is then smooth inside
every integration step, and the switch is located exactly like any other event (with h = 0 it
coincides with foot-strike, because eq 2.19 is the exact stance time to phi^-/2).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import sympy as sp
from sympy.integrals.quadrature import gauss_legendre

#: 32 nodes: the integrand is nearly singular where the mid-stance speed is small; the time is
#: then within 1e-12 for a mid-stance speed of 0.03 and 3e-10 for 0.02 (16 nodes: 4e-7, 3e-5)
GAUSS_NODES = 32


@functools.cache
def _gauss_legendre() -> tuple[list, list]:
    """The :data:`GAUSS_NODES` Gauss-Legendre nodes and weights to 20 digits, computed on first
    use, not at every import of the built-in models (a user's model that reuses one of their
    derivations imports them all): SymPy isolates the Legendre polynomial's roots, 3 s CPU."""
    return gauss_legendre(GAUSS_NODES, 20)


def pendulum_time(theta_a: sp.Expr, theta_b: sp.Expr, speed_a: sp.Expr, gamma: sp.Expr) -> sp.Expr:
    """Time for theta'' = sin(theta - gamma) to go from theta_a (speed |theta_dot| = speed_a)
    to theta_b: integral of d theta / sqrt(speed_a^2 + 2 (cos(theta_a - gamma) - cos(theta - gamma)))
    (eqs 2.19-2.20; 3.4.5 with gamma = 0).  32-point Gauss-Legendre on the straight path; the
    radicand is floored at 1e-12 so that an unreachable end gives a long but finite time."""
    total = sp.Integer(0)
    span = theta_b - theta_a
    for x, w in zip(*_gauss_legendre()):
        s = (sp.Float(x) + 1) / 2
        th = theta_a + span * s
        radicand = speed_a**2 + 2 * (sp.cos(theta_a - gamma) - sp.cos(th - gamma))
        total += sp.Float(w) / 2 / sp.sqrt(sp.Max(radicand, sp.Float(1e-12)))
    return sp.Abs(span) * total


@dataclass(frozen=True)
class Cubic:
    """p(t) with p(0) = q0, p'(0) = v0, p(T) = q1, p'(T) = v1; once ``held`` = 1 (after T) it goes
    on at the end rate, q1 + v1 (t - T): the first trajectory (v1 = 0) holds phi^-, the second
    (v1 = the nominal mid-stance rate) does not ask for a jump in the swing rate."""

    q0: sp.Expr
    v0: sp.Expr
    q1: sp.Expr
    v1: sp.Expr
    T: sp.Expr

    def coefficients(self) -> tuple[sp.Expr, sp.Expr, sp.Expr, sp.Expr]:
        """(a0, a1, a2, a3) of p(t) = a0 + a1 t + a2 t^2 + a3 t^3."""
        q0, v0, q1, v1, T = self.q0, self.v0, self.q1, self.v1, self.T
        c2 = (3 * (q1 - q0) - (2 * v0 + v1) * T) / T**2
        c3 = (2 * (q0 - q1) + (v0 + v1) * T) / T**3
        return q0, v0, c2, c3

    def desired(self, t: sp.Symbol, held: sp.Expr) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
        """Desired (position, velocity, acceleration): the cubic while ``held`` = 0, then
        (q1 + v1 (t - T), v1, 0)."""
        a0, a1, a2, a3 = self.coefficients()
        track = 1 - held
        after = self.q1 + self.v1 * (t - self.T)
        pos = after + track * (a0 + a1 * t + a2 * t**2 + a3 * t**3 - after)
        vel = self.v1 + track * (a1 + 2 * a2 * t + 3 * a3 * t**2 - self.v1)
        acc = track * (2 * a2 + 6 * a3 * t)
        return pos, vel, acc


@dataclass(frozen=True)
class SwingTorque:
    """The inner-loop hip torque and the smooth stand-ins for its kinks.

    On the tracked trajectory the tracking error is zero (the trajectory starts at the measured
    swing state), so ``tau`` equals ``feedforward`` and phi_dot equals ``rate``; their zeros are the
    kinks of |tau phi_dot| (both zero without the inner loop, actuated = 0: no kinks).  Located
    through them, the event rates do not involve the PD gains, which would make the Henon step
    stiff (d tau/dt changes by kp kd per unit tracking error)."""

    tau: sp.Expr
    feedforward: sp.Expr
    rate: sp.Expr


def hip_torque(traj: Cubic, t: sp.Symbol, held: sp.Expr, phi: sp.Expr, phi_dot: sp.Expr,
               passive_phi_ddot: sp.Expr, actuated: sp.Expr, kp: sp.Expr, kd: sp.Expr) -> SwingTorque:
    """tau = actuated * (phi_ddot_des - passive phi_ddot + kp (phi_des - phi) + kd (phi_dot_des - phi_dot))."""
    pos, vel, acc = traj.desired(t, held)
    feedforward = actuated * (acc - passive_phi_ddot)
    return SwingTorque(feedforward + actuated * (kp * (pos - phi) + kd * (vel - phi_dot)), feedforward, actuated * vel)
