"""``stepmap reproduce fixed-points``: the fixed point, multipliers and outputs of every model."""

from __future__ import annotations

import numpy as np

from ...optim.core.limit_cycle import fixed_point
from ..reproduce import Context, Report, figure, pyplot, renders, save_figure, table, target

#: values printed in the thesis (section cited); every one is compared, none is used as input
THESIS = {
    "simplest_walker": {"source": "thesis 2.5 (gamma = 0.009, passive)", "theta_dot": -0.0593, "phi": -0.0532,
                        "phi_dot": -0.3397, "phi_at_strike": -0.4006, "max_multiplier": 0.5891, "A": 0.3711},
    "hopper {5, 1.3}": {"source": "thesis 4.4.1, 5.5.1 (g = 10)", "theta": 0.3465, "max_multiplier": 1.33,
                        "mcot": 0.39},
    "hopper {2, 1.3}": {"source": "thesis 5.5.2", "theta": 0.1603},
}


def _row(name: str, lc: dict) -> list:
    return [name, lc["status"], ", ".join(f"{k}={v:.4f}" for k, v in lc["state"].items()),
            ", ".join(f"{k}={v:.4f}" for k, v in lc["controls"].items()),
            ", ".join(f"{m:.4f}" for m in lc["multipliers"]), lc["residual"], lc["period"]]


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
    comparisons = [
        ("simplest_walker theta_dot0", THESIS["simplest_walker"]["theta_dot"], sw.state["theta_dot"]),
        ("simplest_walker phi0", THESIS["simplest_walker"]["phi"], sw.state["phi"]),
        ("simplest_walker phi_dot0", THESIS["simplest_walker"]["phi_dot"], sw.state["phi_dot"]),
        ("simplest_walker phi^-", THESIS["simplest_walker"]["phi_at_strike"], sw.outputs["phi_at_strike"]),
        ("simplest_walker largest multiplier modulus", THESIS["simplest_walker"]["max_multiplier"], sw.max_multiplier),
        ("simplest_walker A = d theta_dot'/d theta_dot", THESIS["simplest_walker"]["A"], float(sw.jacobian[0, 0])),
        ("hopper {5,1.3} theta*", THESIS["hopper {5, 1.3}"]["theta"], h5.controls["theta"]),
        ("hopper {5,1.3} non-unit multiplier", THESIS["hopper {5, 1.3}"]["max_multiplier"],
         float(np.abs(h5.nontrivial_multipliers()).max())),
        ("hopper {5,1.3} MCOT (Fig. 20 '+')", THESIS["hopper {5, 1.3}"]["mcot"], h5.outputs["mcot"]),
        ("hopper {2,1.3} theta*", THESIS["hopper {2, 1.3}"]["theta"], h2.controls["theta"]),
    ]
    # the hopper's family of cycles at y = 1.3
    speeds = np.linspace(1.0, 6.0, 11 if ctx.quick else 26)
    fam = [fixed_point("hopper", [float(v), 1.3], free=("theta",)) for v in speeds]
    family = [{"speed": float(v), "theta": lc.controls["theta"],
               "multiplier": float(np.abs(lc.nontrivial_multipliers()).max())} for v, lc in zip(speeds, fam) if lc.ok]
    return {**{name: lc.as_json() for name, lc in cycles.items()}, "cycles": list(cycles),
            "comparisons": [{"quantity": q, "thesis": a, "stepmap": b} for q, a, b in comparisons],
            "hopper_family": family}


@renders("fixed-points")
def render(data: dict, ctx: Context) -> Report:
    rows = [_row(n, data[n]) for n in data["cycles"]]
    md = [table(["model", "status", "section state", "controls", "multiplier moduli", "residual", "period"], rows, 4)]
    md += ["", "Thesis values beside ours (the thesis prints 4 decimals, truncated):", "",
           table(["quantity", "thesis", "stepmap", "difference"],
                 [(c["quantity"], c["thesis"], c["stepmap"], c["stepmap"] - c["thesis"]) for c in data["comparisons"]],
                 4),
           "", "The thesis's hopper MCOT of 0.39 at {5, 1.3} is read off a contour plot (Fig. 20); the exact step "
           "map gives the value above for the same cycle."]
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
