"""``stepmap reproduce stepping-stones``: stepping-stone terrain as a spline cost and the step-level
NMPC of thesis 7.3.3-7.4.3 (Figs. 37-39): whole-terrain baseline, MPC with the exact map, MPC with
the surrogate (IPOPT and SQP-OSQP)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ...optim.learning.dataset import step_dataset, thesis_grid
from ...optim.learning.feasibility import fit_success_classifier
from ...optim.planning.mpc import Planner, PlannerConfig, Run, run_baseline, run_mpc
from ...optim.planning.planning_model import exact_model, surrogate_model
from ...optim.learning.surrogate import fit_planning_surrogate, fit_step_surrogate
from ...optim.planning.terrain import TerrainCost, random_terrain, thesis_terrain
from ..bench import EXTRA
from ..reproduce import Context, Report, figure, pyplot, save_figure, table, target

#: MCOT of the three runs of 7.4.3.3 (Figs. 38-39) and the reported speed-up of surrogate MPC
THESIS = {"baseline": 0.085, "mpc_exact": 0.092, "mpc_surrogate": 0.11, "speedup": "2 to 4"}
LABELS = {"baseline": "baseline (whole terrain, exact map)", "mpc_exact": "MPC, exact map",
          "mpc_surrogate": "MPC, surrogate (IPOPT)", "mpc_surrogate_sqp": "MPC, surrogate (SQP, QPs by OSQP)",
          "mpc_surrogate_thesis_fit": "MPC, surrogate fitted on all successes (IPOPT)",
          "mpc_surrogate_no_classifier": "MPC, surrogate without the success classifier (IPOPT)"}


def quick_terrain(seed: int):
    """One planning horizon of thesis-like stones (the exact-map runs are slow)."""
    return random_terrain(seed, length=4.0, width=(0.35, 0.6), gap=(0.2, 0.45), start=(-1.0, 0.75),
                          name=f"short thesis-like stones (seed {seed})")


def surrogates(seed: int):
    """The planning fit (next apex in the data box), the thesis-style fit (all successes) and the
    success classifier, all on the 7.4.2.1 dataset."""
    data = step_dataset(thesis_grid().points())
    return fit_planning_surrogate(data, seed), fit_step_surrogate(data, seed=seed), fit_success_classifier(data, seed=seed)[0]


def inner_stats(run: Run) -> dict:
    c = [c for p in run.plans for c in p.candidates]
    ok = [x for x in c if x.success]
    return {"inner_solves": len(c), "inner_converged": len(ok),
            "inner_ms_median": float(np.median([1e3 * x.seconds for x in c])) if c else float("nan"),
            "inner_iterations_median": float(np.median([x.iterations for x in c])) if c else float("nan")}


def compare_solvers(ipopt: Planner, sqp: Planner, run: Run, plans: int) -> list[dict]:
    """The first ``plans`` planning problems of ``run`` (same apex, distance and warm start) solved
    by both planners."""
    rows, warm = [], None
    for step, plan in list(zip(run.steps, run.plans))[:plans]:
        row = {"x": step.x}
        for name, planner in (("ipopt", ipopt), ("sqp", sqp)):
            p = planner.plan(step.state, step.x, plan.distance, warm=warm)
            row[name] = {"status": p.status, "cost": p.cost, "steps": p.steps, "ms": 1e3 * p.seconds,
                         "inner_converged": sum(c.success for c in p.candidates), "inner": len(p.candidates)}
        rows.append(row)
        warm = plan
    return rows


def _fig38(runs: dict[str, Run], terrain, path):
    plt = pyplot()
    fig, axes = plt.subplots(len(runs), 1, figsize=(12, 2.6 * len(runs)), sharex=True)
    for ax, (key, run) in zip(np.atleast_1d(axes), runs.items()):
        for s in terrain.stones:
            ax.add_patch(plt.Rectangle((s.start, -0.12), s.end - s.start, 0.12, color="0.7"))
        xs = [s.x for s in run.steps] + [run.steps[-1].x + run.steps[-1].step_length]
        ys = [s.state[1] for s in run.steps] + [run.steps[-1].next_state[1]]
        ax.plot(xs, ys, "o--", color="C0", ms=3, lw=0.7)
        for s in run.steps:
            th = s.controls[0]
            ax.plot([s.foothold - np.sin(th), s.foothold], [np.cos(th), 0.0], "-", color="C1", lw=0.8)
            ax.plot(s.foothold, 0.0, "o", color="saddlebrown" if s.on_stone else "red", ms=4)
            ax.annotate(f"({s.state[0]:.2f}, {s.state[1]:.2f})", (s.x, s.state[1]), fontsize=5,
                        xytext=(0, 4), textcoords="offset points", ha="center")
        ax.set(ylim=(-0.2, 1.7), ylabel="y (l0)",
               title=f"{LABELS[key]}: MCOT {run.mcot:.3f}, {len(run.steps)} steps")
        ax.title.set_fontsize(9)
    np.atleast_1d(axes)[-1].set_xlabel("x (l0)")
    return save_figure(fig, path)


def _fig39(runs: dict[str, Run], path):
    plt = pyplot()
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.2))
    for key, run in runs.items():
        k = np.arange(1, len(run.steps) + 1)
        U = np.array([s.controls for s in run.steps])
        for ax, col, name in zip(axes[:3], (1, 2, 0), ("braking force Pb (m g)", "thrust force Pt (m g)",
                                                        "foot placement angle theta (rad)")):
            ax.plot(k, U[:, col], "o-", ms=3, label=LABELS[key])
            ax.set(xlabel="step", title=name)
        axes[3].plot(k, run.step_mcot, "o-", ms=3, label=LABELS[key])
    axes[3].set(xlabel="step", title="MCOT per step")
    axes[0].legend(fontsize=6)
    for ax in axes:
        ax.title.set_fontsize(9)
    return save_figure(fig, path)


@target("stepping-stones", "ch. 7: terrain as a spline cost, NMPC with exact map and surrogate, baseline (Figs. 38-39)")
def run(ctx: Context) -> Report:
    terrain = quick_terrain(ctx.seed) if ctx.quick else thesis_terrain(ctx.seed)
    cost = TerrainCost(terrain)
    cfg = PlannerConfig()
    plan_fit, thesis_fit, classifier = surrogates(ctx.seed)
    sur, exact = surrogate_model(plan_fit.surrogate, classifier), exact_model(classifier=classifier)
    runs: dict[str, Run] = {}
    wall = {}

    def timed(key, fn):
        t0 = time.perf_counter()
        runs[key] = fn()
        wall[key] = time.perf_counter() - t0

    timed("mpc_surrogate", lambda: run_mpc(Planner(sur, cost, cfg), name="mpc_surrogate"))
    timed("mpc_exact", lambda: run_mpc(Planner(exact, cost, cfg), name="mpc_exact"))
    n = len(runs["mpc_exact"].steps)
    baseline_planner = Planner(exact, cost, dataclasses.replace(cfg, outer="all", max_iter=500))
    timed("baseline", lambda: run_baseline(baseline_planner, steps=[n], seeds=[runs["mpc_exact"], runs["mpc_surrogate"]],
                                           name="baseline"))
    sqp_planner = Planner(sur, cost, dataclasses.replace(cfg, solver="sqp"))
    if ctx.quick:
        comparison = compare_solvers(Planner(sur, cost, cfg), sqp_planner, runs["mpc_surrogate"], 2)
    else:
        timed("mpc_surrogate_sqp", lambda: run_mpc(sqp_planner, name="mpc_surrogate_sqp"))
        comparison = compare_solvers(Planner(sur, cost, cfg), sqp_planner, runs["mpc_surrogate"], 6)
        timed("mpc_surrogate_thesis_fit",
              lambda: run_mpc(Planner(surrogate_model(thesis_fit.surrogate, classifier), cost, cfg),
                              name="mpc_surrogate_thesis_fit"))
        timed("mpc_surrogate_no_classifier", lambda: run_mpc(Planner(surrogate_model(plan_fit.surrogate), cost, cfg),
                                                             name="mpc_surrogate_no_classifier"))
    main = {k: runs[k] for k in ("baseline", "mpc_exact", "mpc_surrogate")}
    f38 = _fig38(main, terrain, ctx.out / "fig38_footholds.png")
    f39 = _fig39(main, ctx.out / "fig39_controls.png")
    others = {k: runs[k] for k in runs if k not in main and runs[k].steps}
    f38b = _fig38(others, terrain, ctx.out / "other_runs.png") if others else None

    t_exact = runs["mpc_exact"].summary()["solve_time_ms"]["median"]
    t_sur = runs["mpc_surrogate"].summary()["solve_time_ms"]["median"]
    total_ratio = (runs["mpc_exact"].summary()["solve_time_ms"]["total"]
                   / runs["mpc_surrogate"].summary()["solve_time_ms"]["total"])
    rows = []
    for key, r in runs.items():
        s = r.summary()
        rows.append([LABELS[key], THESIS.get(key), r.mcot, len(r.steps), r.footholds_on_stones, r.status,
                     s["solve_time_ms"]["median"], s["solve_time_ms"]["max"], wall[key]])
    b = runs["baseline"]
    best_mpc = min(runs[k].mcot for k in ("mpc_exact", "mpc_surrogate"))
    md = [f"Terrain: {terrain.name}, {len(terrain.stones)} stones, goal x = {terrain.goal:g}; terrain cost: cubic "
          f"spline of height {cost.height:g}, zero on the stones shrunk by {cost.margin:g} l0 per side. Start apex "
          f"(1, 1.1) at x = 0, horizon d = {cfg.horizon:g}, step length {cfg.step_length}, controls theta "
          f"{cfg.theta}, Pb {cfg.Pb}, Pt {cfg.Pt}, apex states xdot {cfg.xdot}, y {cfg.y}, take-off speed >= "
          f"{cfg.takeoff_speed_min:g}. The surrogate MPC uses the polynomials fitted on the steps that stay in "
          f"the data box and keeps the success classifier's probability >= {classifier.metadata['probability']:g} "
          f"(the polynomials alone know nothing of where steps fail; see the run without it in the full report); "
          f"the exact-map MPC and the baseline keep the same constraint, so all runs share one feasible set. "
          f"Every executed step is the exact map (eps = 0).", "",
          table(["run", "thesis MCOT", "MCOT", "steps", "footholds on stones", "status", "plan median (ms)",
                 "plan max (ms)", "run (s)"], rows, 3), "",
          f"Surrogate MPC plans are {t_exact / t_sur:.0f}x faster than exact-map MPC plans (median; "
          f"{total_ratio:.0f}x in total planning time; thesis: {THESIS['speedup']}). The baseline's cold start (N in {b.extra.get('cold_start_steps')}, no seed) "
          f"reached cost {b.extra.get('cold_start_cost'):.4f} ({b.extra.get('cold_start_status')}); the chosen "
          f"solution is the {b.extra.get('chosen')} one (seeded by the MPC runs' executed steps: the NLP is "
          f"non-convex). Baseline MCOT {b.mcot:.4f} vs best MPC {best_mpc:.4f}.", "",
          figure(f38, "Fig. 38: footholds (brown: on a stone, red: not), legs at touchdown and apex states (xdot, y)"),
          "", figure(f39, "Fig. 39: braking force, thrust force, foot placement angle and MCOT per step"), "",
          figure(f38b, "The other runs") if f38b else "", "",
          "Inner solves of each run (all outer-loop candidates and starts):", "",
          table(["run", "inner solves", "converged", "median ms per solve", "median iterations"],
                [[LABELS[k], *inner_stats(runs[k]).values()] for k in runs], 2), "",
          "The same planning problems (apex, distance, warm start of the surrogate IPOPT run) solved by IPOPT "
          "and by the SQP whose QPs go to OSQP:", "",
          table(["x", "IPOPT status", "IPOPT cost", "IPOPT N", "IPOPT ms", "SQP status", "SQP cost", "SQP N", "SQP ms",
                 "SQP inner converged"],
                [[r["x"], r["ipopt"]["status"], r["ipopt"]["cost"], r["ipopt"]["steps"], r["ipopt"]["ms"],
                  r["sqp"]["status"], r["sqp"]["cost"], r["sqp"]["steps"], r["sqp"]["ms"],
                  f"{r['sqp']['inner_converged']}/{r['sqp']['inner']}"] for r in comparison], 4)]
    data = {k: {**r.summary(), "thesis_mcot": THESIS.get(k), "wall_s": wall[k], **inner_stats(r)} for k, r in runs.items()}
    data["speedup_surrogate_vs_exact"] = t_exact / t_sur
    data["speedup_surrogate_vs_exact_total"] = total_ratio
    data["solver_comparison"] = comparison
    data["terrain"] = terrain.as_json()
    data["config"] = dataclasses.asdict(cfg)
    return Report("stepping-stones", "Stepping stones: terrain cost and NMPC (thesis 7.3-7.4.3)", "\n".join(md),
                  data, [f for f in (f38, f39, f38b) if f is not None])


def bench_mpc(quick: bool) -> dict:
    """Surrogate-MPC plan times (median) and exact-map MPC plan times on the same terrain."""
    terrain = quick_terrain(0) if quick else thesis_terrain(0)
    cost = TerrainCost(terrain)
    fit, _, classifier = surrogates(0)
    sur = run_mpc(Planner(surrogate_model(fit.surrogate, classifier), cost, PlannerConfig()))
    exact = run_mpc(Planner(exact_model(classifier=classifier), cost, PlannerConfig()))
    ts, te = sur.summary()["solve_time_ms"], exact.summary()["solve_time_ms"]
    return {"surrogate_mpc_plan_ms_median": ts["median"], "surrogate_mpc_plan_ms_max": ts["max"],
            "exact_mpc_plan_ms_median": te["median"], "surrogate_vs_exact_mpc_speedup": te["median"] / ts["median"],
            "surrogate_vs_exact_mpc_total_speedup": te["total"] / ts["total"]}


EXTRA.append(bench_mpc)
