"""Derived equations against the thesis's printed ones (DESIGN 'Models': derive, do not transcribe)."""

import numpy as np
import pytest
import sympy as sp

from stepmap.symbolic.models import MODELS
from stepmap.symbolic.models.compass_gait import derive, phi, phi_dot, theta, theta_dot
from stepmap.symbolic.models.midstance_walker import P_hat, gamma_s, k_hat, point_foot_limit, tau_hat


def _zero(expr):
    return sp.simplify(sp.expand_trig(sp.expand(expr))) == 0


@pytest.fixture(scope="module")
def slope():
    return point_foot_limit(level_ground=False)


@pytest.fixture(scope="module")
def level():
    return point_foot_limit(level_ground=True)


def test_simplest_walker_stance_equations_2_3_and_2_4(slope):
    g = gamma_s
    assert _zero(slope.theta_ddot - sp.sin(theta - g))                                   # eq 2.3
    eq24 = sp.sin(theta - g) + (theta_dot**2 - sp.cos(theta - g)) * sp.sin(phi) + tau_hat - k_hat * phi
    assert _zero(slope.phi_ddot - eq24)                                                  # eq 2.4 (+ spring)


def test_simplest_walker_foot_strike_2_8_and_2_9(slope):
    assert _zero(slope.theta_dot_plus.subs(P_hat, 0) - theta_dot * sp.cos(phi))                     # eq 2.8
    assert _zero(slope.phi_dot_plus.subs(P_hat, 0) - theta_dot * sp.cos(phi) * (1 - sp.cos(phi)))   # eq 2.9


def test_kuo_walker_equations_3_1_3_2_3_5_3_6(level):
    assert _zero(level.theta_ddot - sp.sin(theta))                                                        # 3.1
    assert _zero(level.phi_ddot - (sp.sin(theta) + (theta_dot**2 - sp.cos(theta)) * sp.sin(phi) - k_hat * phi + tau_hat))  # 3.2
    assert _zero(level.theta_dot_plus - (theta_dot * sp.cos(phi) + P_hat * sp.sin(phi)))                 # 3.5
    assert _zero(level.phi_dot_plus - (1 - sp.cos(phi)) * (P_hat * sp.sin(phi) + theta_dot * sp.cos(phi)))  # 3.6


def test_relabelling_2_6_2_7_and_collision_event_2_5():
    model = MODELS["simplest_walker"]()
    first = model.phases[0]
    theta_p, phi_p = first.transition[0], first.transition[1]
    assert theta_p == theta - phi and phi_p == -phi                                          # eqs 2.6, 2.7
    h = sp.Symbol("h", real=True)
    guard = next(e for e in first.events if e.terminal).guard
    assert _zero(guard - (sp.cos(theta) - sp.cos(phi - theta) + h))                         # eq 2.5, foot height + h
    # with h = 0 the kuo relabelling equals eq 3.3 at foot-strike (phi^- = 2 theta^-)
    assert sp.simplify(theta_p.subs(phi, 2 * theta) + theta) == 0


def test_hopper_equations_4_10_4_11():
    model = MODELS["hopper"]()
    fall, stance = model.phases[0], model.phases[1]
    x, xdot, y, ydot, xc, sw = stance.states[:6]
    m, l0, k, g, c_v = (sp.Symbol(n, real=True) for n in ("m", "l0", "k", "g", "c_v"))
    Pb, Pt = sp.Symbol("Pb", real=True), sp.Symbol("Pt", real=True)
    leg = sp.sqrt((x - xc)**2 + y**2)
    F = Pb * (1 - sw) + Pt * sw + k * (l0 - leg) - c_v * ((x - xc) * xdot + y * ydot) / leg
    flow = dict(zip(stance.states, stance.flow))
    assert sp.simplify(flow[xdot] - F * (x - xc) / (m * leg)) == 0                            # eq 4.11
    assert sp.simplify(flow[ydot] - (F * y / (m * leg) - g)) == 0
    # ballistic flight, eq 4.10, and touchdown at y = l0 cos(theta)
    T = model.duration_symbol("fall")
    end = dict(zip(fall.states, fall.end_state))
    assert sp.simplify(end[y].subs(T, fall.duration) - l0 * sp.cos(sp.Symbol("theta", real=True))).subs(
        {fall.states[3]: 0}) == 0


def test_hopper_nondim_equations_7_5():
    model = MODELS["hopper_nondim"]()
    stance = model.phases[1]
    leg, psi, ld, psid = stance.states[:4]
    flow = dict(zip(stance.states, stance.flow))
    beta = sp.Symbol("beta", real=True)
    sw = stance.states[5]
    P = sp.Symbol("Pb", real=True) * (1 - sw) + sp.Symbol("Pt", real=True) * sw
    assert sp.simplify(flow[ld] - (leg * psid**2 - sp.cos(psi) + beta * (1 - leg) + P)) == 0
    assert sp.simplify(leg * flow[psid] - (-2 * ld * psid + sp.sin(psi))) == 0


def test_compass_gait_conserves_energy_in_swing():
    """Certificate: with no torque the swing phase conserves T + V (Lagrangian mechanics)."""
    M, m, leg, a, g, gam = 10.0, 5.0, 1.0, 0.5, 9.81, 0.0525
    eq = derive(M, m, leg, a, g, gam, 0, 0, 0)
    f = sp.lambdify((theta, phi, theta_dot, phi_dot), [eq.theta_ddot, eq.phi_ddot], "numpy")
    from scipy.integrate import solve_ivp

    def energy(th, ph, thd, phd):
        b = leg - a
        hip = np.array([-leg * np.sin(th), leg * np.cos(th)])
        vh = leg * thd * np.array([-np.cos(th), -np.sin(th)])
        p1, v1 = a / leg * hip, a / leg * vh
        al, ald = th - ph, thd - phd
        p2 = hip + b * np.array([np.sin(al), -np.cos(al)])
        v2 = vh + b * ald * np.array([np.cos(al), np.sin(al)])
        G = g * np.array([np.sin(gam), -np.cos(gam)])
        T = 0.5 * (M * vh @ vh + m * v1 @ v1 + m * v2 @ v2)
        V = -(M * G @ hip + m * G @ p1 + m * G @ p2)
        return T + V

    sol = solve_ivp(lambda t, z: [z[2], z[3], *f(*z)], (0, 0.6), [0.25, 0.5, -1.2, -1.0], rtol=1e-11, atol=1e-12,
                    dense_output=True)
    e = [energy(*sol.sol(tt)) for tt in np.linspace(0, 0.6, 7)]
    assert np.ptp(e) < 1e-8 * abs(e[0]) + 1e-9
