"""``stepmap reproduce peer-oclf``: the published SNOPT OCLF solutions solved again by stepmap
and the OCLF solve-time benchmark (``stepmap bench``)."""

from __future__ import annotations

import statistics
import time

import numpy as np

from ...optim.control.oclf import OCLF, OCLFBounds
from .peer_solutions import MCOT_MARGIN, PeerComparison, compare_with_peer, load_peer, local_improvement, quick_rows
from ..bench import benchmark
from ..comparison import compare, rows_json
from ..reproduce import Context, Report, figure, pyplot, renders, save_figure, table, target

#: published solve times (thesis 4.4.2: 131 min for 451 solves; data/peer/README.md: 596-1700 s
#: per 105 solves)
THESIS_SOLVE_S = 17.0
PEER_SOLVE_S = (6.0, 16.0)
#: bounds inside the peer's apparent ones (angles seen 0.05-0.43 rad, forces < 2800 N): a check
#: that stepmap's lower costs do not come from wider bounds alone
PEER_LIKE = {"theta": (0.05, 0.44), "Pb": (0.0, 2800.0), "Pt": (0.0, 2800.0)}


def _rows_table(s: dict) -> str:
    rows = []
    for fp, v in s["per_fixed_point"].items():
        rows.append([f"{{{fp}}}", str(v["rows"]), str(v["peer_solved"]), str(v["stepmap_solved_where_peer_solved"]),
                     str(v["stepmap_solved"]), v["share_mcot_within_1e-3"], v["mcot_difference_min"],
                     v["mcot_difference_median"], v["mcot_difference_max"], v["median_solve_ms"], v["p90_solve_ms"]])
    rows.append(["all", str(s["rows"]), str(s["peer_solved"]), str(s["stepmap_solved_where_peer_solved"]),
                 str(s["stepmap_solved"]),
                 s["share_mcot_within_1e-3"], s["mcot_difference_min"], s["mcot_difference_median"],
                 s["mcot_difference_max"], s["median_solve_ms"], s["p90_solve_ms"]])
    return table(["fixed point", "rows", "SNOPT solved", "stepmap solved there", "stepmap solved",
                  "share MCOT <= SNOPT + 1e-3", "dMCOT min", "dMCOT median", "dMCOT max", "ms median", "ms p90"],
                 rows, 4)


def _points_json(cmp: PeerComparison) -> dict:
    """What the figures draw, per row: the start state, SNOPT's and stepmap's controls, MCOT and
    whether each solved; and the fixed points."""
    return {"state": cmp.peer.state.tolist(), "peer_controls": cmp.peer.controls.tolist(),
            "peer_solved": cmp.peer.ok.tolist(), "controls": cmp.controls.tolist(), "solved": cmp.ok.tolist(),
            "peer_mcot": cmp.peer.mcot.tolist(), "mcot": cmp.mcot.tolist(),
            "fixed_points": [list(fp) for fp in cmp.peer.fixed_points()]}


def _arr(v) -> np.ndarray:
    return np.array([[np.nan if x is None else x for x in r] if isinstance(r, list) else (np.nan if r is None else r)
                     for r in v], dtype=float)


def _control_maps(pts: dict, path):
    plt = pyplot()
    fig, ax = plt.subplots(2, 3, figsize=(13, 7), sharex=True, sharey=True)
    peer_ok, ok = np.array(pts["peer_solved"], dtype=bool), np.array(pts["solved"], dtype=bool)
    X, PU, U = _arr(pts["state"]), _arr(pts["peer_controls"]), _arr(pts["controls"])
    for j, (name, unit) in enumerate((("theta", "rad"), ("Pb", "N"), ("Pt", "N"))):
        both = np.r_[PU[peer_ok, j], U[ok, j]]
        vmin, vmax = float(np.nanmin(both)), float(np.nanmax(both))
        for i, (label, C, sel) in enumerate((("SNOPT (peer)", PU, peer_ok), ("stepmap", U, ok))):
            a = ax[i, j]
            sc = a.scatter(X[sel, 0], X[sel, 1], c=C[sel, j], s=14, cmap="viridis", vmin=vmin, vmax=vmax)
            a.scatter(X[~sel, 0], X[~sel, 1], marker="x", c="r", s=18, label="not solved")
            a.plot(*np.array(pts["fixed_points"]).T, "k+", ms=10)
            a.set_title(f"{label}: {name} ({unit})")
            if i == 1:
                a.set_xlabel("apex speed xdot (m/s)")
            if j == 0:
                a.set_ylabel("apex height y (m)")
            fig.colorbar(sc, ax=a)
    ax[0, 0].legend(loc="lower right", fontsize=7)
    return save_figure(fig, path)


def _mcot_figure(pts: dict, path):
    plt = pyplot()
    both = np.array(pts["peer_solved"], dtype=bool) & np.array(pts["solved"], dtype=bool)
    peer, ours = _arr(pts["peer_mcot"])[both], _arr(pts["mcot"])[both]
    fig, ax = plt.subplots(figsize=(5.5, 4))
    ax.plot(peer, ours, ".", ms=4)
    lim = [min(peer.min(), ours.min()), peer.max()]
    ax.plot(lim, lim, "k-", lw=0.7, label="equal")
    ax.set(xlabel="SNOPT MCOT (peer)", ylabel="stepmap MCOT", title="same start states, same problem")
    ax.legend()
    return save_figure(fig, path)


@target("peer-oclf", "OCLF trajectory optimisation against the published SNOPT solutions")
def compute(ctx: Context) -> dict:
    peer = load_peer()
    rows = quick_rows(peer, stride=5) if ctx.quick else np.arange(len(peer))
    cmp = compare_with_peer(peer, rows)
    s = cmp.summary()
    narrow = compare_with_peer(peer, rows, bounds=OCLFBounds.default(_hopper(), controls=PEER_LIKE, path_max={}))
    ms_rows = rows[::35] if ctx.quick else rows[::15]
    ms = compare_with_peer(peer, ms_rows, formulation="multiple")
    ss = compare_with_peer(peer, ms_rows)
    sm, s1 = ms.summary(), ss.summary()
    for summary, c in ((s1, ss), (sm, ms)):
        summary.update(mean_iterations=_mean(c, "iterations"), mean_attempts=_mean(c, "attempts"))
    gain = local_improvement(peer, rows)
    gain = gain[np.isfinite(gain)]
    U = cmp.controls[cmp.ok]
    hi = np.array([b for _, b in (cmp.bounds["controls"][n] for n in ("Pb", "Pt"))])
    _save_rows(ctx, cmp)
    return {**s, "quick": ctx.quick, "peer_like_bounds": narrow.summary(), "peer_like": PEER_LIKE,
            "snopt_local_improvement": {"rows": int(gain.size), "share_improved": float(np.mean(gain > 1e-4)),
                                        "median": float(np.median(gain)), "max": float(gain.max())},
            "share_force_at_upper_bound": float(np.mean(np.any(U[:, 1:] >= hi * (1 - 1e-6), axis=1))),
            "share_braking_and_thrust": float(np.mean(np.all(U[:, 1:] > 10.0, axis=1))),
            "formulations": {"single": s1, "multiple": sm}, "mcot_margin": MCOT_MARGIN,
            "thesis_solve_s": THESIS_SOLVE_S, "peer_solve_s": list(PEER_SOLVE_S), "points": _points_json(cmp),
            "run_sizes": {"peer rows": int(len(rows)), "rows solved by multiple shooting too": int(len(ms_rows))},
            "comparisons": rows_json([compare(
                "ch6.s6.6.1.solve_time", s["median_solve_ms"] / 1000,
                why="a timing, not a result of the method: the thesis's SNOPT with ode113 on a laptop of 2012 (the "
                    "peer data's runs took 6-16 s a solve), ours IPOPT on the compiled exact step map, one core")])}


@renders("peer-oclf")
def render(data: dict, ctx: Context) -> Report:
    s, sn = data, data["peer_like_bounds"]
    s1, sm = data["formulations"]["single"], data["formulations"]["multiple"]
    gain = data["snopt_local_improvement"]
    f1 = _control_maps(data["points"], ctx.out / "control_maps.png")
    f2 = _mcot_figure(data["points"], ctx.out / "mcot.png")
    b = s["bounds"]
    leg = b["path_max"].get("F_max")
    md = [f"{s['rows_compared']} peer rows ({'every 5th point of each level, --quick' if s['quick'] else 'all'}), "
          f"{len(data['points']['fixed_points'])} fixed points, S = diag(1, 1/0.3^2), alpha = 0.9, single shooting on "
          "the exact step map (IPOPT, compiled NLP), each solve warm-started from the nearest solved state.  Bounds: "
          f"{', '.join(f'{k} in [{lo:g}, {hi:g}]' for k, (lo, hi) in b['controls'].items())}, "
          f"leg force <= {leg if leg is not None else float('inf'):g} N.  dMCOT = stepmap - SNOPT.", "",
          _rows_table(s), "",
          f"**Criteria** (data/peer README): feasible wherever SNOPT was: {s['feasible_where_peer_feasible']:.3f} (needs 1); "
          f"MCOT <= SNOPT + {data['mcot_margin']:g} on {s['share_mcot_within_1e-3']:.3f} of those rows (needs >= 0.95).  "
          f"stepmap also solves {s['stepmap_solved_where_peer_failed']} of the "
          f"{s['rows'] - s['peer_solved']} rows SNOPT did not.", "",
          f"**Solve time**: median {s['median_solve_ms']:.1f} ms, p90 {s['p90_solve_ms']:.1f} ms, max "
          f"{s['max_solve_ms']:.0f} ms a solve (one core); thesis {data['thesis_solve_s']:g} s (4.4.2), peer "
          f"{data['peer_solve_s'][0]:g}-{data['peer_solve_s'][1]:g} s (data/peer/README.md).", "",
          "With bounds inside the peer's apparent ones "
          f"({', '.join(f'{k} in [{lo:g}, {hi:g}]' for k, (lo, hi) in data['peer_like'].items())}, "
          f"no leg-force bound) stepmap is feasible on {sn['feasible_where_peer_feasible']:.3f} of the SNOPT-solved rows "
          f"with MCOT <= SNOPT + {data['mcot_margin']:g} on {sn['share_mcot_within_1e-3']:.3f} (dMCOT median "
          f"{sn['mcot_difference_median']:.4f}, max {sn['mcot_difference_max']:.2e})"
          + (": the lower costs are better local optima of the same problem, not wider bounds alone."
             if sn["mcot_difference_median"] <= 0 else ".") + "  At V = 0 SNOPT stops at the "
          "passive cycle (theta*, 0, 0): there the inequality V_next <= 0 has a zero gradient, while stepmap imposes "
          "F(x*, u) = x* and moves along that curve to larger braking and thrust forces, which cost less.", "",
          f"From each of the {gain['rows']} SNOPT-solved rows, within +-0.01 rad and +-50 N of its controls, stepmap "
          f"finds a lower MCOT on {gain['share_improved']:.3f} of them (by {gain['median']:.4f} median, "
          f"{gain['max']:.4f} at most)" + (": SNOPT's solutions are not local minima." if gain["share_improved"] > 0
                                            else ".") + "  "
          f"{data['share_force_at_upper_bound']:.3f} of stepmap's solutions have Pb or Pt at its upper bound, and "
          f"{data['share_braking_and_thrust']:.3f} use braking and thrust together (above 10 N each), where the "
          "energy-switched pattern of thesis Fig. 19 and the peer data uses one at a time.", "",
          figure(f1, "Control maps: SNOPT (top) and stepmap (bottom) over the start states of all fixed points (+); "
                     "x: not solved"), "",
          figure(f2, "MCOT per row, stepmap against SNOPT (rows both solved)"), "",
          "**Formulations** on the same subset of rows "
          f"({sm['rows']} rows): single shooting solved {s1['stepmap_solved']}, median {s1['median_solve_ms']:.1f} ms; "
          f"multiple shooting (optim.shooting, exact Hessian, interpreted) solved {sm['stepmap_solved']}, median "
          f"{sm['median_solve_ms']:.0f} ms, p90 {sm['p90_solve_ms']:.0f} ms; IPOPT iterations per solve "
          f"{s1['mean_iterations']:.0f} against {sm['mean_iterations']:.0f}, NLP solves per row "
          f"{s1['mean_attempts']:.2f} against {sm['mean_attempts']:.2f}.  Multiple shooting stalls where the "
          "stance's event order (the kink ldot = 0 before or after the ydot = 0 switch) changes between start and "
          "optimum, as it does around every nominal gait, and must re-solve in the other order; single shooting "
          f"lets the exact map's event location handle the order, and is "
          f"{sm['median_solve_ms'] / s1['median_solve_ms']:.0f} times "
          + ("faster" if sm["median_solve_ms"] > s1["median_solve_ms"] else "slower (inverse)") + " here (medians)."]
    return Report("peer-oclf", "OCLF trajectory optimisation against the published SNOPT solutions", "\n".join(md),
                  data, [f1, f2, ctx.out / "rows.csv"])


def _mean(cmp: PeerComparison, what: str) -> float:
    return float(np.mean([getattr(s, what) for s in cmp.solutions]))


def _hopper():
    from ...optim.core.model import builtin_model

    return builtin_model("hopper")


def _save_rows(ctx: Context, cmp: PeerComparison) -> None:
    from ...optim.infra.store import save_table

    p = cmp.peer
    cols = {"fixed_xdot": p.fixed[:, 0], "fixed_y": p.fixed[:, 1], "level": p.level, "index": p.index,
            "xdot": p.state[:, 0], "y": p.state[:, 1], "V": p.V, "peer_exitflag": p.exitflag,
            "peer_theta": p.controls[:, 0], "peer_Pb": p.controls[:, 1], "peer_Pt": p.controls[:, 2],
            "peer_mcot": p.mcot, "status": np.array([s.status for s in cmp.solutions]),
            "theta": cmp.controls[:, 0], "Pb": cmp.controls[:, 1], "Pt": cmp.controls[:, 2],
            "V_next": np.array([s.V_next for s in cmp.solutions]), "mcot": cmp.mcot, "seconds": cmp.seconds}
    save_table(ctx.out / "rows", cols, {"what": "peer OCLF rows solved by stepmap", "bounds": cmp.bounds})


@benchmark("oclf")
def bench_oclf(quick: bool) -> dict:
    """OCLF solves on the level sets of the {5, 1.3} cycle (S0 = diag(1, 11.1), alpha = 0.9, the
    tabulation of thesis 4.4.2), in sequence with nearest-neighbour warm starts."""
    oc = OCLF([5.0, 1.3], S=[1.0, 11.1], alpha=0.9, model="hopper")
    n_levels, per = (4, 11) if quick else (10, 41)
    X = np.vstack([oc.lyapunov.level_set(c, per) for c in np.linspace(0.1, 1.0, n_levels)])
    oc.solve(X[0])                                     # compile / load the NLP
    t0 = time.perf_counter()
    sols = oc.solve_many(X)
    wall = time.perf_counter() - t0
    ms = [1e3 * s.seconds for s in sols]
    med = statistics.median(ms)
    return {"oclf_solve_ms_median": med, "oclf_solve_ms_p90": float(np.percentile(ms, 90)),
            "oclf_solves": len(sols), "oclf_solved_share": float(np.mean([s.ok for s in sols])),
            "oclf_sequence_s": wall, "oclf_thesis_solve_s": THESIS_SOLVE_S,
            "oclf_peer_solve_s_range": list(PEER_SOLVE_S), "oclf_speedup_over_thesis": THESIS_SOLVE_S * 1e3 / med}
