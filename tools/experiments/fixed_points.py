"""``stepmap reproduce fixed-points``: the fixed point, multipliers and outputs of every model."""

from __future__ import annotations

import numpy as np

from ...optim.core.limit_cycle import LimitCycle, fixed_point
from ..reproduce import Context, Report, figure, pyplot, save_figure, table, target

#: values printed in the thesis (section cited); every one is compared, none is used as input
THESIS = {
    "simplest_walker": {"source": "thesis 2.5 (gamma = 0.009, passive)", "theta_dot": -0.0593, "phi": -0.0532,
                        "phi_dot": -0.3397, "phi_at_strike": -0.4006, "max_multiplier": 0.5891, "A": 0.3711},
    "hopper {5, 1.3}": {"source": "thesis 4.4.1, 5.5.1 (g = 10)", "theta": 0.3465, "max_multiplier": 1.33,
                        "mcot": 0.39},
    "hopper {2, 1.3}": {"source": "thesis 5.5.2", "theta": 0.1603},
}


def _row(name: str, lc: LimitCycle) -> list:
    return [name, lc.status, ", ".join(f"{k}={v:.4f}" for k, v in lc.state.items()),
            ", ".join(f"{k}={v:.4f}" for k, v in lc.controls.items()),
            ", ".join(f"{abs(m):.4f}" for m in lc.multipliers), lc.residual, lc.period]


@target("fixed-points", "fixed point, Floquet multipliers and step outputs of every model")
def run(ctx: Context) -> Report:
    cycles = {
        "compass_gait": fixed_point("compass_gait"),
        "simplest_walker": fixed_point("simplest_walker"),
        "hopper {5, 1.3}": fixed_point("hopper", [5.0, 1.3], free=("theta",)),
        "hopper {2, 1.3}": fixed_point("hopper", [2.0, 1.3], free=("theta",)),
        "hopper_nondim {1, 1.1}": fixed_point("hopper_nondim", [1.0, 1.1], free=("theta",)),
    }
    rows = [_row(n, lc) for n, lc in cycles.items()]
    md = [table(["model", "status", "section state", "controls", "multiplier moduli", "residual", "period"], rows, 4)]

    sw = cycles["simplest_walker"]
    comparisons = [
        ("simplest_walker theta_dot0", THESIS["simplest_walker"]["theta_dot"], sw.state["theta_dot"]),
        ("simplest_walker phi0", THESIS["simplest_walker"]["phi"], sw.state["phi"]),
        ("simplest_walker phi_dot0", THESIS["simplest_walker"]["phi_dot"], sw.state["phi_dot"]),
        ("simplest_walker phi^-", THESIS["simplest_walker"]["phi_at_strike"], sw.outputs["phi_at_strike"]),
        ("simplest_walker largest multiplier modulus", THESIS["simplest_walker"]["max_multiplier"], sw.max_multiplier),
        ("simplest_walker A = d theta_dot'/d theta_dot", THESIS["simplest_walker"]["A"], float(sw.jacobian[0, 0])),
        ("hopper {5,1.3} theta*", THESIS["hopper {5, 1.3}"]["theta"], cycles["hopper {5, 1.3}"].controls["theta"]),
        ("hopper {5,1.3} non-unit multiplier", THESIS["hopper {5, 1.3}"]["max_multiplier"],
         float(np.abs(cycles["hopper {5, 1.3}"].nontrivial_multipliers()).max())),
        ("hopper {5,1.3} MCOT (Fig. 20 '+')", THESIS["hopper {5, 1.3}"]["mcot"], cycles["hopper {5, 1.3}"].outputs["mcot"]),
        ("hopper {2,1.3} theta*", THESIS["hopper {2, 1.3}"]["theta"], cycles["hopper {2, 1.3}"].controls["theta"]),
    ]
    md += ["", "Thesis values beside ours (the thesis prints 4 decimals, truncated):", "",
           table(["quantity", "thesis", "stepmap", "difference"], [(q, a, b, b - a) for q, a, b in comparisons], 4),
           "", "The thesis's hopper MCOT of 0.39 at {5, 1.3} is read off a contour plot (Fig. 20); the exact step "
           "map gives the value above for the same cycle."]

    # the hopper's family of cycles at y = 1.3
    speeds = np.linspace(1.0, 6.0, 11 if ctx.quick else 26)
    fam = [fixed_point("hopper", [float(v), 1.3], free=("theta",)) for v in speeds]
    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.5))
    ok = [lc.ok for lc in fam]
    ax[0].plot(speeds[ok], [lc.controls["theta"] for lc, o in zip(fam, ok) if o], "o-")
    ax[0].set(xlabel="apex speed xdot* (m/s)", ylabel="theta* (rad)", title="hopper cycles at y* = 1.3 m")
    ax[1].plot(speeds[ok], [float(np.abs(lc.nontrivial_multipliers()).max()) for lc, o in zip(fam, ok) if o], "o-")
    ax[1].axhline(1, color="k", lw=0.5)
    ax[1].set(xlabel="apex speed xdot* (m/s)", ylabel="non-unit multiplier", title="stability (<1 stable)")
    path = save_figure(fig, ctx.out / "hopper_family.png")
    md += ["", figure(path, "Hopper limit cycles through apex height 1.3 m: foot placement and multiplier")]

    data = {name: lc.as_json() for name, lc in cycles.items()}
    data["comparisons"] = [{"quantity": q, "thesis": a, "stepmap": b} for q, a, b in comparisons]
    return Report("fixed-points", "Fixed points and Floquet multipliers of every model", "\n".join(md), data, [path])
