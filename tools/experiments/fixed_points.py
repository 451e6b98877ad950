"""``stepmap reproduce fixed-points``: the fixed point, multipliers and outputs of every model."""

from __future__ import annotations

import numpy as np

from ...optim.control.oclf import OCLF
from ...optim.core.limit_cycle import fixed_point
from ..comparison import compare, rows_json
from ..reproduce import Context, Report, figure, pyplot, renders, save_figure, table, target


#: ch. 4's Lyapunov weight S_0 (4.4.1); at the fixed point (V = 0) it does not enter
S0_CH4 = (1.0, 11.1)


def _row(name: str, lc: dict) -> list:
    return [name, lc["status"], ", ".join(f"{k}={v:.4f}" for k, v in lc["state"].items()),
            ", ".join(f"{k}={v:.4f}" for k, v in lc["controls"].items()),
            ", ".join(f"{m:.4f}" for m in lc["multipliers"]), lc["residual"], lc["period"]]


def _mcot_variants(h5, h2) -> dict:
    """Readings of Fig. 20's MCOT at {5, 1.3} (0.39 printed): the cycle with ch. 4's g = 9.81,
    the weight m g D with 9.81 on the g = 10 cycle, and Table I's MCOT_i at {2, 1.3} (same
    definition, printed 0.7533) as the check that ours is the thesis's eq 4.12; the OCLF at the
    fixed point under force bounds (:func:`_oclf_at_fixed_point`)."""
    g981 = fixed_point("hopper", [5.0, 1.3], free=("theta",), parameters={"g": 9.81})
    o = h5.outputs
    return {"g_9.81": g981.outputs["mcot"], "weight_9.81": o["mcot"] * 10.0 / 9.81,
            "table_i_cycle": h2.outputs["mcot"], "oclf_at_fixed_point": _oclf_at_fixed_point(h5)}


#: the force bounds (N, on P^b and P^t alike) of the OCLF solved at Fig. 20's fixed point itself
FORCE_BOUNDS = (0.0, 500.0, 1000.0, 1500.0, 2000.0, 2500.0, 3000.0)


def _oclf_at_fixed_point(h5, bounds=FORCE_BOUNDS) -> list[dict]:
    """Eq 4.8 solved at the fixed point {5, 1.3} itself (V = 0, so the next apex must be the
    fixed point) with P^b, P^t <= each of ``bounds``: three controls and two states leave a
    family of period-one steps, the passive cycle (bound 0) among them; its cheapest member per
    bound (what the tabulated OCLF of Fig. 20 holds at the + sign)."""
    x = dict(h5.state)
    out = []
    for P in bounds:
        ranges = {"theta": (0.0, 0.6), "Pb": (0.0, P), "Pt": (0.0, P)}
        sol = OCLF(x, u_star=dict(h5.controls), model="hopper", S=S0_CH4, alpha=0.9, controls=ranges).solve(x)
        out.append({"force_bound": P, "status": str(sol.status), "mcot": sol.cost,
                    **{n: float(sol.controls[n]) for n in ("theta", "Pb", "Pt")}})
    return out


def _bound_for(family: list[dict], lo: float, hi: float) -> tuple[float, float] | None:
    """The force bounds (linear between the solved ones) whose cheapest MCOT is in [lo, hi)."""
    P = np.array([r["force_bound"] for r in family if r["status"] == "solved"])
    c = np.array([r["mcot"] for r in family if r["status"] == "solved"])
    if len(P) < 2 or not (c.min() <= hi and c.max() >= lo) or np.any(np.diff(c) > 0):
        return None
    grid = np.linspace(P[0], P[-1], 3001)
    cg = np.interp(grid, P, c)
    inside = grid[(cg >= lo) & (cg < hi)]
    return (float(inside.min()), float(inside.max())) if len(inside) else None


def _comparisons(sw, h5, h2, variants: dict) -> list:
    fam = variants["oclf_at_fixed_point"]
    band = _bound_for(fam, 0.385, 0.395)
    curve = ", ".join(f"{r['mcot']:.4f} ({r['force_bound']:.0f} N)" for r in fam if r["status"] == "solved")
    mcot_why = (f"0.39 is not eq 4.12's MCOT of the passive cycle: with ch. 4's g = 9.81 it is "
                f"{variants['g_9.81']:.4f}, the g = 10 cycle over a weight m 9.81 D {variants['weight_9.81']:.4f}; the "
                f"same definition at Table I's cycle {{2, 1.3}} gives {variants['table_i_cycle']:.4f} (printed 0.7533), "
                "and the authors' published code (data/peer) steps as ours to 1e-8. Fig. 20 plots the tabulated OCLF, "
                "and eq 4.8 at the fixed point itself (V = 0) has a family of period-one steps, P^b = P^t at the force "
                f"bound with a smaller theta, whose MCOT falls with the bound: {curve}"
                + (f"; 0.39 is that family at a bound of {band[0]:.0f}-{band[1]:.0f} N" if band else "")
                + ". The thesis prints no ch. 4 force bound, so this is the method's number at an unknown bound, "
                  "and the authors' SNOPT solutions at their own fixed points (data/peer) are the passive ones")
    return rows_json([
        compare("ch2.s2.5.theta_dot0", sw.state["theta_dot"]),
        compare("ch2.s2.5.phi0", sw.state["phi"]),
        compare("ch2.s2.5.phi_dot0", sw.state["phi_dot"]),
        compare("ch2.s2.5.phi_minus", sw.outputs["phi_at_strike"]),
        compare("ch2.s2.5.A", float(sw.jacobian[0, 0])),
        compare("ch2.s2.5.max_eigenvalue", sw.max_multiplier),
        compare("ch4.s4.4.1.theta0", h5.controls["theta"]),
        compare("ch4.fig20.mcot_fixed_point", h5.outputs["mcot"], why=mcot_why)])


@target("fixed-points", "fixed point, Floquet multipliers and step outputs of every model")
def compute(ctx: Context) -> dict:
    cycles = {
        "compass_gait": fixed_point("compass_gait"),
        "simplest_walker": fixed_point("simplest_walker"),
        "hopper {5, 1.3}": fixed_point("hopper", [5.0, 1.3], free=("theta",)),
        "hopper {2, 1.3}": fixed_point("hopper", [2.0, 1.3], free=("theta",)),
        "hopper_nondim {1, 1.1}": fixed_point("hopper_nondim", [1.0, 1.1], free=("theta",)),
    }
    sw = cycles["simplest_walker"]
    h5, h2 = cycles["hopper {5, 1.3}"], cycles["hopper {2, 1.3}"]
    variants = _mcot_variants(h5, h2)
    # the hopper's family of cycles at y = 1.3
    speeds = np.linspace(1.0, 6.0, 11 if ctx.quick else 26)
    fam = [fixed_point("hopper", [float(v), 1.3], free=("theta",)) for v in speeds]
    family = [{"speed": float(v), "theta": lc.controls["theta"],
               "multiplier": float(np.abs(lc.nontrivial_multipliers()).max())} for v, lc in zip(speeds, fam) if lc.ok]
    return {**{name: lc.as_json() for name, lc in cycles.items()}, "cycles": list(cycles),
            "comparisons": _comparisons(sw, h5, h2, variants), "mcot_variants": variants,
            "run_sizes": {"hopper cycles at y = 1.3": len(speeds)}, "hopper_family": family}


@renders("fixed-points")
def render(data: dict, ctx: Context) -> Report:
    rows = [_row(n, data[n]) for n in data["cycles"]]
    md = [table(["model", "status", "section state", "controls", "multiplier moduli", "residual", "period"], rows, 4)]
    v = data["mcot_variants"]
    md += ["", (f"Fig. 20's MCOT at {{5, 1.3}} (0.39 printed) under other readings: the cycle with g = 9.81 "
                f"{v['g_9.81']:.4f}; the g = 10 cycle over a weight m 9.81 D {v['weight_9.81']:.4f}; the same "
                f"definition at Table I's cycle {{2, 1.3}} {v['table_i_cycle']:.4f} (printed 0.7533)."),
           "", "The OCLF of eq 4.8 solved at the fixed point {5, 1.3} itself (V = 0: the next apex must be the "
               "fixed point) with P^b, P^t up to a force bound: the cheapest period-one step per bound "
               "(bound 0: the passive cycle):", "",
           table(["force bound (N)", "status", "theta", "P^b (N)", "P^t (N)", "MCOT"],
                 [[r["force_bound"], r["status"], r["theta"], r["Pb"], r["Pt"], r["mcot"]]
                  for r in v["oclf_at_fixed_point"]], 4)]
    fam = data["hopper_family"]
    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    ax[0].plot([r["speed"] for r in fam], [r["theta"] for r in fam], "o-")
    ax[0].set(xlabel="apex speed xdot* (m/s)", ylabel="theta* (rad)", title="hopper cycles at y* = 1.3 m")
    ax[1].plot([r["speed"] for r in fam], [r["multiplier"] for r in fam], "o-")
    ax[1].axhline(1, color="k", lw=0.5)
    ax[1].set(xlabel="apex speed xdot* (m/s)", ylabel="non-unit multiplier", title="stability (<1 stable)")
    path = save_figure(fig, ctx.out / "hopper_family.png")
    md += ["", figure(path, "Hopper limit cycles through apex height 1.3 m: foot placement and multiplier")]
    return Report("fixed-points", "Fixed points and Floquet multipliers of every model", "\n".join(md), data, [path])
