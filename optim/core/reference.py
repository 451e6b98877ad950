"""Independent reference steps with scipy's adaptive DOP853 and event location.

These are written by hand from the thesis's printed equations (not from the generated
functions), for the tests of the exact step map and as the baseline of ``stepmap bench``:

* :func:`hopper_step`: eqs 4.10-4.12 (Cartesian stance), the ydot = 0 or ldot = 0 switch;
* :func:`hopper_nondim_step`: eqs 7.4-7.5 (polar stance);
* :func:`walker_step`: eqs 2.3-2.9 (simplest walker) or 3.1-3.6 (Kuo walker), passive swing;
* :func:`compass_gait_step`: the compass gait of Goswami et al. (1998), equations of motion and
  foot-strike map written out in absolute leg angles, every guard crossing recorded on a dense
  grid (``max_step``), so that a dip of the swing foot below the slope shorter than a step of the
  step map is still seen.

The integration is split at every event and at the zeros of ldot, so that the absolute values
in the work integrals are integrated piecewise smoothly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from ...failures import Failure
# the hybrid systems' convention, one definition with the step map's integrator: see first_enabled_crossing
from .integrate import ENABLE_TOL


@dataclass(frozen=True)
class ReferenceStep:
    next_state: np.ndarray
    failure: Failure
    outputs: dict


def _segment(f, t0, z0, events, rtol, atol, t_max, dense=False):
    """Integrate until the first of ``events`` (callables with .direction); returns (t, z, index).
    ``dense``: also return the dense solution (for path maxima) and ignore events at t0 (a segment
    that starts on the previous guard)."""
    fns = []
    for ev, direction in events:
        g = (lambda ev: (lambda t, z: ev(t, z)))(ev)
        g.terminal, g.direction = True, direction
        fns.append(g)
    sol = solve_ivp(f, (t0, t0 + t_max), z0, method="DOP853", rtol=rtol, atol=atol, events=fns, dense_output=dense)
    hits = [(te[0], i) for i, te in enumerate(sol.t_events) if len(te) and not (dense and te[0] <= t0)]
    if not hits:
        return None
    t, i = min(hits)
    return (t, sol.y_events[i][0], i, sol.sol) if dense else (t, sol.y_events[i][0], i)




@dataclass(frozen=True)
class Crossing:
    """The first enabled downward zero of a guard on a dense integration, and what the guard did
    around it."""

    t: float
    z: np.ndarray
    #: earlier downward zeros that were not enabled (e.g. the scuff where the feet pass)
    disabled_before: int
    #: how long the guard stayed below zero after each of them
    disabled_dips: tuple[float, ...]
    #: time the guard stays below zero after ``t`` if the motion went on (the dip of a graze;
    #: inf when it does not come back within the horizon)
    time_below: float


def first_enabled_crossing(f, z0, guard, enabled, t_max, max_step, rtol=1e-12, atol=1e-12,
                           chunk=0.5) -> Crossing | None:
    """Integrate dz/dt = f(t, z) from t = 0 with steps of at most ``max_step`` until the first
    downward zero of ``guard(z)`` at which ``enabled(z) > 0``.

    Every sign change of the guard between two of the (dense) steps is located, so a dip below
    zero longer than about ``max_step`` is never missed.  A zero where ``enabled`` is at most
    ENABLE_TOL coincides with the enabling switch (the guard was never above zero while enabled):
    it is not the crossing.  Returns None if there is none before ``t_max``."""

    def event(direction):
        def g(t, z):
            return guard(z)
        g.terminal, g.direction = False, direction
        return g

    t0, z, skipped, ups, found = 0.0, np.asarray(z0, dtype=float), [], [], None
    while t0 < t_max and found is None:
        t1 = min(t0 + chunk, t_max)
        sol = solve_ivp(f, (t0, t1), z, method="DOP853", rtol=rtol, atol=atol, max_step=max_step,
                        events=[event(-1), event(1)])
        ups += [t for t in sol.t_events[1] if t > t0]
        for te, ze in zip(sol.t_events[0], sol.y_events[0]):
            if te <= t0:
                continue                    # found at the end of the previous chunk already
            if enabled(ze) > ENABLE_TOL:
                found = (te, ze)
                break
            skipped.append(te)
        t0, z = t1, sol.y[:, -1]
    if found is None:
        return None
    dips = tuple(min((u for u in ups if u > t), default=np.inf) - t for t in skipped)
    te, ze = found
    sol = solve_ivp(f, (te, te + chunk), ze, method="DOP853", rtol=rtol, atol=atol, max_step=max_step,
                    events=[event(1)])
    ups = [t for t in sol.t_events[0] if t > te + 1e-12]
    return Crossing(float(te), np.asarray(ze), len(skipped), dips, float(ups[0] - te) if ups else float("inf"))


def _stance(f, z, Pb, Pt, takeoff, pending, rtol, atol, t_max):
    """Integrate f(t, z, P, sw) from touchdown to take-off, splitting at the switch (P: Pb -> Pt)
    and at the kink; returns (t_takeoff, z_takeoff, t_switch) or None."""
    pending = dict(pending)
    t, sw, t_switch = 0.0, 0, None
    while True:
        P = Pt if sw else Pb
        names = ["takeoff"] + list(pending)
        events = [(takeoff, -1)] + [pending[n] for n in pending]
        seg = _segment(lambda t, z: f(t, z, P, sw), t, z, events, rtol, atol, t_max)
        if seg is None:
            return None
        t, z, i = seg
        if names[i] == "takeoff":
            return t, z, t_switch
        del pending[names[i]]
        if names[i] == "switch":
            sw, t_switch = 1, t


def hopper_step(xdot, y, theta, Pb, Pt, m=80.0, l0=1.0, k=32000.0, g=10.0, eps=0.01, c_v=0.0,
                switch="ydot", rtol=1e-12, atol=1e-12) -> ReferenceStep:
    """One apex-to-apex step of the ch. 4 hopper (eqs 4.10-4.12)."""
    if y < l0 * np.cos(theta):
        return ReferenceStep(np.full(2, np.nan), Failure.NO_TOUCHDOWN, {})
    t_fall = np.sqrt(2 * (y - l0 * np.cos(theta)) / g)
    xc = t_fall * xdot + l0 * np.sin(theta)

    def f(t, z, P, sw):
        x, xd, yy, yd = z[:4]
        dx = x - xc
        leg = np.hypot(dx, yy)
        ld = (dx * xd + yy * yd) / leg
        F = P + k * (l0 - leg) - c_v * ld
        def sa(a):
            return np.sqrt(a * a + eps * eps)
        return [xd, F * dx / (m * leg), yd, F * yy / (m * leg) - g,
                sa(k * (l0 - leg) * ld), (1 - sw) * sa(P * ld), sw * sa(P * ld)]

    def ldot(t, z):
        return (z[0] - xc) * z[1] + z[2] * z[3]
    z = np.array([xdot * t_fall, xdot, l0 * np.cos(theta), -g * t_fall, 0.0, 0.0, 0.0])
    switch_guard = (lambda t, z: z[3]) if switch == "ydot" else ldot
    pending = {"switch": (switch_guard, 1)}
    if switch == "ydot":
        pending["kink"] = (ldot, 0)                      # zero of ldot: kink of |F ldot|
    def takeoff(t, z):
        return l0 - np.hypot(z[0] - xc, z[2])
    seg = _stance(f, z, Pb, Pt, takeoff, pending, rtol, atol, 2.0)
    if seg is None:
        return ReferenceStep(np.full(2, np.nan), Failure.EVENT_NOT_FOUND, {})
    t, z, t_switch = seg
    if z[3] < 0:
        return ReferenceStep(np.full(2, np.nan), Failure.TOOK_OFF_DOWNWARDS, {})
    t_rise = z[3] / g
    x_apex = z[0] + z[1] * t_rise
    y_apex = z[2] + z[3] ** 2 / (2 * g)
    E = z[4] + z[5] + z[6]
    out = {"E_k": z[4], "E_b": z[5], "E_t": z[6], "step_length": x_apex, "mcot": E / (m * g * x_apex),
           "t_fall": t_fall, "t_compression": t_switch, "t_restitution": t - t_switch, "t_rise": t_rise}
    fail = Failure.APEX_BELOW_LEG_LENGTH if y_apex < l0 else Failure.NONE
    return ReferenceStep(np.array([z[1], y_apex]), fail, out)


def hopper_nondim_step(xdot, y, theta, Pb, Pt, beta=40.0, eps=0.0, rtol=1e-12, atol=1e-12) -> ReferenceStep:
    """One apex-to-apex step of the ch. 7 hopper (eqs 7.4-7.5, polar stance, ydot = 0 switch)."""
    if y < np.cos(theta):
        return ReferenceStep(np.full(2, np.nan), Failure.NO_TOUCHDOWN, {})
    t_fall = np.sqrt(2 * (y - np.cos(theta)))
    xdt, ydt = xdot, -t_fall

    def f(t, z, P, sw):
        leg, psi, ld, psid = z[:4]
        F = beta * (1 - leg) + P
        def sa(a):
            return np.sqrt(a * a + eps * eps)
        return [ld, psid, leg * psid**2 - np.cos(psi) + F, (-2 * ld * psid + np.sin(psi)) / leg,
                sa(beta * (1 - leg) * ld), (1 - sw) * sa(P * ld), sw * sa(P * ld)]

    def vy(z):
        return z[2] * np.cos(z[1]) - z[0] * z[3] * np.sin(z[1])
    X, Y = -np.sin(theta), np.cos(theta)
    z = np.array([1.0, -theta, X * xdt + Y * ydt, Y * xdt - X * ydt, 0, 0, 0])
    pending = {"switch": (lambda t, z: vy(z), 1), "kink": (lambda t, z: z[2], 0)}
    seg = _stance(f, z, Pb, Pt, lambda t, z: 1 - z[0], pending, rtol, atol, 20.0)
    if seg is None:
        return ReferenceStep(np.full(2, np.nan), Failure.EVENT_NOT_FOUND, {})
    t, z, t_switch = seg
    leg, psi, ld, psid = z[:4]
    vx = ld * np.sin(psi) + leg * psid * np.cos(psi)
    vyv = vy(z)
    x_to = xdot * t_fall + np.sin(theta) + leg * np.sin(psi)
    t_rise = vyv
    x_apex = x_to + vx * t_rise
    y_apex = leg * np.cos(psi) + vyv**2 / 2
    E = z[4] + z[5] + z[6]
    out = {"energy": E, "step_length": x_apex, "t_fall": t_fall, "t_stance": t, "t_rise": t_rise}
    fail = Failure.TOOK_OFF_DOWNWARDS if vyv < 0 else (Failure.APEX_BELOW_LEG_LENGTH if y_apex < 1 else Failure.NONE)
    return ReferenceStep(np.array([vx, y_apex]), fail, out)


def walker_step(theta_dot, phi, phi_dot, gamma=0.009, h=0.0, k=0.0, P=0.0, scuffing=False, max_step=np.inf,
                rtol=1e-12, atol=1e-12) -> ReferenceStep:
    """Mid-stance to mid-stance with a passive swing: eqs 2.3-2.9 (k = P = 0) or 3.1-3.6 (gamma = 0).

    Foot-strike is the first zero of eq 2.5 (foot height + h) with the swing foot ahead of the hip,
    sin(theta - phi) > 0: the swing foot passing under the ground in mid-swing (the scuff, which
    Garcia et al. 1998 ignore) is no strike; ``scuffing=True`` takes the first zero whatever the
    foot's position.  ``max_step`` bounds the steps (every zero between two is found)."""

    def f(t, z):
        th, ph, thd, phd = z
        return [thd, phd, np.sin(th - gamma), np.sin(th - gamma) + (thd**2 - np.cos(th - gamma)) * np.sin(ph) - k * ph]

    def strike(z):  # eq 2.5: foot height + h
        return np.cos(z[0]) - np.cos(z[1] - z[0]) + h
    ahead = (lambda z: 1.0) if scuffing else (lambda z: np.sin(z[0] - z[1]))
    hit = first_enabled_crossing(f, np.array([0.0, phi, theta_dot, phi_dot]), strike, ahead, 12.0, max_step,
                                 rtol, atol, chunk=3.0)
    if hit is None:
        return ReferenceStep(np.full(3, np.nan), Failure.NO_FOOT_STRIKE, {})
    t1, z = hit.t, hit.z
    th, ph, thd, phd = z
    thd_p = thd * np.cos(ph) + P * np.sin(ph)                             # eqs 2.8 / 3.5
    z2 = np.array([th - ph, -ph, thd_p, thd_p * (1 - np.cos(ph))])        # eqs 2.6, 2.7, 2.9 / 3.6
    seg = _segment(f, 0.0, z2, [(lambda t, z: z[0], -1)], rtol, atol, 12.0)
    if seg is None:
        return ReferenceStep(np.full(3, np.nan), Failure.EVENT_NOT_FOUND, {})
    t2, z, _ = seg
    out = {"step_time": t1 + t2, "t_to_strike": t1, "phi_at_strike": ph, "theta_dot_minus": thd,
           "step_length": np.sin(th - ph) - np.sin(th), "time_below": hit.time_below,
           "disabled_zeros": hit.disabled_before}
    return ReferenceStep(np.array([z[2], z[1], z[3]]), Failure.NONE, out)


def _pendulum_time(theta_a, theta_b, speed_a, gamma):
    """Eqs 2.19-2.20 by adaptive quadrature: time for theta'' = sin(theta - gamma) from theta_a
    (speed speed_a) to theta_b; 1e6 where the stance leg cannot get there (the generated model's
    floored radicand gives a similarly long time: the trajectory then barely moves)."""
    from scipy.integrate import quad

    def rad(th):
        return speed_a**2 + 2 * (np.cos(theta_a - gamma) - np.cos(th - gamma))
    lo, hi = sorted((theta_a, theta_b))
    if min(rad(th) for th in np.linspace(lo, hi, 201)) <= 0:
        return 1e6
    return quad(lambda th: 1 / np.sqrt(rad(th)), lo, hi, epsabs=1e-14, epsrel=1e-13, limit=200)[0]


def _cubic(q0, v0, q1, v1, T):
    """The swing trajectory of thesis 2.4.3: (pos, vel, acc) at t; once held, q1 + v1 (t - T)."""
    c2 = (3 * (q1 - q0) - (2 * v0 + v1) * T) / T**2
    c3 = (2 * (q0 - q1) + (v0 + v1) * T) / T**3

    def desired(t, held):
        if held:
            return q1 + v1 * (t - T), v1, 0.0
        return q0 + v0 * t + c2 * t * t + c3 * t**3, v0 + 2 * c2 * t + 3 * c3 * t * t, 2 * c2 + 6 * c3 * t
    return desired


def controlled_walker_step(theta_dot, phi, phi_dot, phi_minus, phi_ref, phi_dot_ref, gamma=0.009, h=0.0, k=0.0,
                           P=0.0, Kp=25.0, Kd=10.0, rtol=1e-12, atol=1e-12) -> ReferenceStep:
    """Mid-stance to mid-stance with the inner loop of 2.4.3 / 3.4.5: two cubic swing trajectories
    (durations eqs 2.19-2.20 by adaptive quadrature), computed torque + PD, holding after the
    predicted time; hip work = integral |tau phi_dot|.  Eqs 2.3-2.10 (k = P = 0) or 3.1-3.8."""

    def passive(z):
        th, ph, thd, _ = z[:4]
        return np.sin(th - gamma) + (thd**2 - np.cos(th - gamma)) * np.sin(ph) - k * ph

    def torque(t, z, desired, held):
        pos, vel, acc = desired(t, held)
        return acc - passive(z) + Kp * (pos - z[1]) + Kd * (vel - z[3])

    def flow(desired, held):
        def f(t, z):
            tau = torque(t, z, desired, held)
            return [z[2], z[3], np.sin(z[0] - gamma), passive(z) + tau, abs(tau * z[3])]
        return f

    fails = [(lambda t, z: z[2], 1), (lambda t, z: np.cos(z[0] - gamma) - z[2]**2, -1)]
    codes = [Failure.FELL_BACKWARDS, Failure.FLIGHT_PHASE]
    if theta_dot >= 0:
        return ReferenceStep(np.full(3, np.nan), Failure.FELL_BACKWARDS, {})
    if np.cos(gamma) - theta_dot**2 <= 0:
        return ReferenceStep(np.full(3, np.nan), Failure.FLIGHT_PHASE, {})

    def phase(z, desired, T_end, end_event, timeout):
        """Integrate to end_event, switching to holding at T_end; (t, z, tau_max) or a Failure."""
        t, held, tau_max = 0.0, False, 0.0
        while True:
            f = flow(desired, held)
            events = [end_event] + fails + ([] if held else [(lambda t, z: T_end - t, -1)])
            seg = _segment(f, t, z, events, rtol, atol, 12.0 - t, dense=True)
            if seg is None:
                return timeout
            t_new, z_new, i, sol = seg
            ts = np.linspace(t, t_new, 200)
            tau_max = max(tau_max, max(abs(torque(s, zs, desired, held)) for s, zs in zip(ts, sol(ts).T)))
            t, z = t_new, z_new
            if i == 0:
                return t, z, tau_max
            if i <= len(fails):
                return codes[i - 1]
            held = True
            if abs(end_event[0](t, z)) < 1e-10:        # the end coincides with the switch (h = 0)
                return t, z, tau_max

    T1 = _pendulum_time(0.0, phi_minus / 2, theta_dot, gamma)
    strike = (lambda t, z: np.cos(z[0]) - np.cos(z[0] - z[1]) + h, -1)               # eq 2.5
    first = phase(np.array([0.0, phi, theta_dot, phi_dot, 0.0]), _cubic(phi, phi_dot, phi_minus, 0.0, T1), T1,
                  strike, Failure.NO_FOOT_STRIKE)
    if isinstance(first, Failure):
        return ReferenceStep(np.full(3, np.nan), first, {})
    t1, z, tau1 = first
    th, ph, thd, phd, work = z
    thd_p = thd * np.cos(ph) + P * np.sin(ph)                                          # eqs 2.8 / 3.5
    z2 = np.array([th - ph, -ph, thd_p, thd_p * (1 - np.cos(ph)), work])              # eqs 2.6, 2.7, 2.9 / 3.6
    T2 = _pendulum_time(th - ph, 0.0, thd_p, gamma)
    second = phase(z2, _cubic(-ph, z2[3], phi_ref, phi_dot_ref, T2), T2, (lambda t, z: z[0], -1),
                   Failure.EVENT_NOT_FOUND)
    if isinstance(second, Failure):
        return ReferenceStep(np.full(3, np.nan), second, {})
    t2, z_end, tau2 = second
    out = {"step_time": t1 + t2, "t_to_strike": t1, "phi_at_strike": ph, "theta_dot_minus": thd,
           "step_length": np.sin(th - ph) - np.sin(th), "hip_work": z_end[4], "tau_max": max(tau1, tau2),
           "T_mid_fs": T1}
    return ReferenceStep(np.array([z_end[2], z_end[1], z_end[3]]), Failure.NONE, out)




def compass_gait_step(theta, theta_dot, phi_dot, M=10.0, m=5.0, l=1.0, a=0.5, g=9.81, gamma=0.0525,  # noqa: E741 (the model parameter l)
                      max_step=1e-3, rtol=1e-12, atol=1e-12) -> ReferenceStep:
    """Foot-strike to foot-strike of the passive compass gait (Goswami, Thuilot and Espiau 1998).

    Absolute leg angles: theta (stance leg from the slope normal) and alpha = theta - phi (swing
    leg, pointing from the hip down to its foot); b = l - a.  Kinetic energy
    (M l^2 + m a^2 + m l^2) theta_dot^2 / 2 + m b^2 alpha_dot^2 / 2 - m l b cos(theta - alpha)
    theta_dot alpha_dot, potential g [(M l + m a + m l) cos(theta - gamma) - m b cos(alpha - gamma)].
    Foot-strike: the first zero of the swing foot's height cos(theta) - cos(alpha) (over l) with
    the foot ahead of the stance foot (sin(alpha) > sin(theta)), on a grid of at most ``max_step``;
    the impact conserves the walker's angular momentum about the new contact and the trailing
    leg's about the hip, and the legs swap.  The section state is just after foot-strike
    (phi = 2 theta); outputs: step time, the swing foot's time below the slope had it gone on
    (``time_below``: a graze when short) and the count of disabled zeros passed on the way."""
    b = l - a
    I11 = M * l**2 + m * (a**2 + l**2)
    G1, G2 = g * (M * l + m * a + m * l), g * m * b

    def f(t, z):
        th, al, thd, ald = z
        c, sn = m * l * b * np.cos(th - al), m * l * b * np.sin(th - al)
        H = np.array([[I11, -c], [-c, m * b**2]])
        rhs = np.array([sn * ald**2 + G1 * np.sin(th - gamma), -sn * thd**2 - G2 * np.sin(al - gamma)])
        return np.r_[thd, ald, np.linalg.solve(H, rhs)]

    z0 = np.array([theta, theta - 2 * theta, theta_dot, theta_dot - phi_dot])
    hit = first_enabled_crossing(f, z0, lambda z: np.cos(z[0]) - np.cos(z[1]),
                                 lambda z: np.sin(z[1]) - np.sin(z[0]), 12.0 * np.sqrt(l / g), max_step, rtol, atol)
    if hit is None:
        return ReferenceStep(np.full(3, np.nan), Failure.NO_FOOT_STRIKE, {})
    th, al, thd, ald = hit.z
    def e(q):  # from a foot up its leg
        return np.array([-np.sin(q), np.cos(q)])
    def de(q):  # d e / dq
        return np.array([-np.cos(q), -np.sin(q)])
    def cross(r, v):
        return r[0] * v[1] - r[1] * v[0]
    foot = l * e(th) - l * e(al)                           # the swing foot (stance foot at the origin)
    hip = l * e(th)

    def momenta(points, vels):
        """(walker about the new contact, trailing leg's mass about the hip)."""
        whole = sum(mass * cross(r - foot, v) for mass, r, v in zip((M, m, m), points, vels))
        return np.array([whole, m * cross(points[1] - hip, vels[1])])

    before_pts = (hip, a * e(th), hip - b * e(al))
    before_vel = (l * thd * de(th), a * thd * de(th), l * thd * de(th) - b * ald * de(al))
    # after: stance foot at the old swing foot, stance angle al, swing angle th; the masses in the
    # same order (hip, old stance leg = new swing leg, old swing leg = new stance leg)
    def after(w):
        thd2, ald2 = w
        v_hip = l * thd2 * de(al)
        return (v_hip, v_hip - b * ald2 * de(th), a * thd2 * de(al))
    A = np.column_stack([momenta(before_pts, after(w)) for w in ((1.0, 0.0), (0.0, 1.0))])
    thd2, ald2 = np.linalg.solve(A, momenta(before_pts, before_vel))
    out = {"step_time": hit.t, "time_below": hit.time_below, "disabled_zeros": hit.disabled_before,
           "disabled_dips": hit.disabled_dips, "step_length": 2 * l * np.sin(-th)}
    return ReferenceStep(np.array([al, thd2, thd2 - ald2]), Failure.NONE, out)
