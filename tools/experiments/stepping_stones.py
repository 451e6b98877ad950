"""``stepmap reproduce stepping-stones``: stepping-stone terrain as a spline cost and the step-level
NMPC of thesis 7.3.3-7.4.3 (Figs. 37-39): whole-terrain baseline, MPC with the surrogate and with the
exact map by the real-time planner and by the converged planner, the QP plugins of the real-time SQP,
and the closed loop with a noisy apex and the UKF over 20 seeded terrains."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ...optim.learning.dataset import step_dataset, thesis_grid
from ...optim.learning.feasibility import fit_success_classifier
from ...optim.core.step_map import step_map
from ...optim.planning.mpc import Planner, PlannerConfig, Run, run_baseline, run_mpc
from ...optim.planning.planning_model import exact_model, surrogate_model
from ...optim.learning.surrogate import fit_planning_surrogate, fit_step_surrogate
from ...optim.planning.realtime import RealTimePlanner, RealTimeSettings
from ...optim.planning.terrain import TerrainCost, random_terrain, thesis_terrain
from ...optim.studies.noisy_planning import noisy_planning_study
from ..bench import EXTRA
from ..reproduce import Context, Report, figure, pyplot, save_figure, table, target

#: MCOT of the three runs of 7.4.3.3 (Figs. 38-39) and the reported speed-up of surrogate MPC
THESIS = {"baseline": 0.085, "mpc_exact": 0.092, "mpc_surrogate": 0.11, "speedup": "2 to 4"}
#: the QP plugins of CasADi's wheel the real-time SQP is measured with
QP_SOLVERS = ("qpoases", "osqp", "daqp", "proxqp", "qrqp", "hpipm", "fatrop")
#: the closed-loop study: apex measurement noise sigma U(-1, 1) per state (l0, sqrt(g l0)) and seeds
NOISE_SIGMA, NOISE_SEEDS = 0.01, tuple(range(20))
LABELS = {"baseline": "baseline (whole terrain, exact map)", "mpc_exact": "MPC, exact map (real-time SQP)",
          "mpc_surrogate": "MPC, surrogate (real-time SQP)", "mpc_exact_converged": "MPC, exact map (converged, IPOPT)",
          "mpc_surrogate_converged": "MPC, surrogate (converged, IPOPT)",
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
            "inner_iterations_median": float(np.median([x.iterations for x in c])) if c else float("nan"),
            "realtime_plans": sum(p.solver.startswith("realtime") for p in run.plans)}


def planning_problems(run: Run) -> list[tuple]:
    """(apex state, position, distance, previous plan) of every plan of ``run`` after its first."""
    return [(s.state, s.x, p.distance, prev) for s, p, prev in zip(run.steps[1:], run.plans[1:], run.plans[:-1])]


def compare_qp_solvers(planner: Planner, run: Run, qpsols=QP_SOLVERS) -> list[dict]:
    """The real-time planner with each QP plugin on the planning problems of the converged run
    ``run`` (same apex, distance and previous plan): how many real-time plans converged (the rest
    fall back), SQP iterations and milliseconds of the real-time attempt, and the cost against the
    converged plan of the same problem."""
    rows = []
    for qp in qpsols:
        rt = RealTimePlanner(planner, RealTimeSettings(qpsol=qp))
        attempts, diffs, error = [], [], ""
        for (z, x, d, prev), ref in zip(planning_problems(run), run.plans[1:]):
            try:
                plan = rt.plan(z, x, d, warm=prev, steps=[1] if ref.steps == 1 and d <= planner.config.step_length[0]
                               else None, min_step=0.0 if d <= planner.config.step_length[0] else None)
            except RuntimeError as exc:                 # the plugin cannot take this QP (e.g. needs OCP structure)
                error = str(exc).splitlines()[-1][:160]
                break
            c = plan.candidates[0]
            attempts.append(c)
            if plan.solver.startswith("realtime"):
                diffs.append(plan.cost - ref.cost)
        acc = [c for c in attempts if c.success]
        rows.append({"qpsol": qp, "problems": len(attempts), "converged": len(acc), "error": error,
                     "iterations_median": float(np.median([c.iterations for c in attempts])) if attempts else math.nan,
                     "ms_median": float(np.median([1e3 * c.seconds for c in attempts])) if attempts else math.nan,
                     "ms_max": float(max(1e3 * c.seconds for c in attempts)) if attempts else math.nan,
                     "cost_minus_converged_max": float(max(diffs)) if diffs else math.nan,
                     "cost_minus_converged_min": float(min(diffs)) if diffs else math.nan})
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
    cfg = PlannerConfig.from_model(step_map("hopper_nondim").model)
    plan_fit, thesis_fit, classifier = surrogates(ctx.seed)
    sur, exact = surrogate_model(plan_fit.surrogate, classifier), exact_model(classifier=classifier)
    runs: dict[str, Run] = {}
    wall = {}

    def timed(key, fn):
        t0 = time.perf_counter()
        runs[key] = fn()
        wall[key] = time.perf_counter() - t0

    timed("mpc_surrogate", lambda: run_mpc(RealTimePlanner(Planner(sur, cost, cfg)), name="mpc_surrogate"))
    timed("mpc_surrogate_converged", lambda: run_mpc(Planner(sur, cost, cfg), name="mpc_surrogate_converged"))
    timed("mpc_exact", lambda: run_mpc(RealTimePlanner(Planner(exact, cost, cfg)), name="mpc_exact"))
    timed("mpc_exact_converged", lambda: run_mpc(Planner(exact, cost, cfg), name="mpc_exact_converged"))
    n = len(runs["mpc_exact"].steps)
    baseline_planner = Planner(exact, cost, dataclasses.replace(cfg, outer="all", max_iter=500))
    timed("baseline", lambda: run_baseline(baseline_planner, steps=[n], seeds=[runs["mpc_exact"], runs["mpc_surrogate"]],
                                           name="baseline"))
    qp_rows = compare_qp_solvers(Planner(sur, cost, cfg), runs["mpc_surrogate_converged"])
    t0 = time.perf_counter()
    noisy = noisy_planning_study(lambda t: RealTimePlanner(Planner(sur, TerrainCost(t), cfg)),
                                 quick_terrain if ctx.quick else thesis_terrain, NOISE_SEEDS, NOISE_SIGMA)
    wall["noisy_study"] = time.perf_counter() - t0
    if not ctx.quick:
        timed("mpc_surrogate_thesis_fit",
              lambda: run_mpc(RealTimePlanner(Planner(surrogate_model(thesis_fit.surrogate, classifier), cost, cfg)),
                              name="mpc_surrogate_thesis_fit"))
        timed("mpc_surrogate_no_classifier",
              lambda: run_mpc(RealTimePlanner(Planner(surrogate_model(plan_fit.surrogate), cost, cfg)),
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
          "The real-time runs plan by a bounded, warm-started SQP (CasADi sqpmethod, exact Hessian, QPs by "
          f"{RealTimeSettings().qpsol}) and fall back to the converged IPOPT planner when it does not converge to a "
          "feasible plan on the stones; every accepted plan comes from a converged solve. Plan times exclude "
          "building the solvers (once per N). Inner solves of each run (all candidates, real-time attempts "
          "first):", "",
          table(["run", "inner solves", "converged", "median ms per solve", "median iterations", "real-time plans"],
                [[LABELS[k], *inner_stats(runs[k]).values()] for k in runs], 2), "",
          "QP plugins of CasADi's wheel in the real-time SQP, on the planning problems of the converged surrogate "
          "run (same apex, distance and previous plan); cost difference against the converged plan of the same "
          "problem (negative: the real-time plan is better):", "",
          table(["QP", "problems", "SQP converged", "median iterations", "median ms", "max ms",
                 "cost - converged (max)", "(min)", "error"],
                [[r["qpsol"], r["problems"], r["converged"], r["iterations_median"], r["ms_median"], r["ms_max"],
                  r["cost_minus_converged_max"], r["cost_minus_converged_min"], r["error"]] for r in qp_rows], 4), "",
          f"Closed loop beyond the thesis: the apex measured with noise {NOISE_SIGMA:g} U(-1, 1) per state, "
          f"estimated by the section UKF (exact map as process model), the real-time surrogate planner on "
          f"{noisy['runs']} seeded terrains ({'short' if ctx.quick else 'thesis-like'}): {noisy['reached']} reached "
          f"the goal, {noisy['footholds_on_stones']} with every foothold on a stone; MCOT median "
          f"{noisy['mcot_median']:.4f}; plan time median {noisy['plan_ms_median']:.1f} ms, max "
          f"{noisy['plan_ms_max']:.0f} ms.", "",
          table(["seed", "reached", "status / error", "steps", "on stones", "MCOT", "plan median (ms)",
                 "plan max (ms)", "real-time plans", "estimate error (rms)"],
                [[r["seed"], r["reached"], r.get("status") or r["error"], r.get("steps"), r.get("footholds_on_stones"),
                  r.get("mcot"), r.get("plan_ms_median"), r.get("plan_ms_max"),
                  f"{r.get('realtime_plans')}/{r.get('plans')}", r["estimate_error_rms"]] for r in noisy["rows"]], 4)]
    data = {k: {**r.summary(), "thesis_mcot": THESIS.get(k), "wall_s": wall[k], **inner_stats(r)} for k, r in runs.items()}
    data["noisy_study_wall_s"] = wall["noisy_study"]
    data["speedup_surrogate_vs_exact"] = t_exact / t_sur
    data["speedup_surrogate_vs_exact_total"] = total_ratio
    data["qp_solvers"] = qp_rows
    data["noisy_study"] = noisy
    data["mcot_ratio_surrogate_vs_baseline"] = runs["mpc_surrogate"].mcot / b.mcot
    data["terrain"] = terrain.as_json()
    data["config"] = dataclasses.asdict(cfg)
    return Report("stepping-stones", "Stepping stones: terrain cost and NMPC (thesis 7.3-7.4.3)", "\n".join(md),
                  data, [f for f in (f38, f39, f38b) if f is not None])


def bench_mpc(quick: bool) -> dict:
    """Plan times (median, max) and MCOT of the real-time planner against the converged IPOPT
    planner on the same terrain, in the same run: surrogate, and (full bench only) the exact map."""
    terrain = quick_terrain(0) if quick else thesis_terrain(0)
    cost = TerrainCost(terrain)
    fit, _, classifier = surrogates(0)
    models = {"surrogate": surrogate_model(fit.surrogate, classifier)}
    if not quick:
        models["exact"] = exact_model(classifier=classifier)
    out = {}
    for name, model in models.items():
        for kind, planner in (("realtime", RealTimePlanner(Planner(model, cost))), ("converged", Planner(model, cost))):
            r = run_mpc(planner)
            t = r.summary()["solve_time_ms"]
            out.update({f"{name}_{kind}_plan_ms_median": t["median"], f"{name}_{kind}_plan_ms_max": t["max"],
                        f"{name}_{kind}_mcot": r.mcot, f"{name}_{kind}_status": r.status})
        out[f"{name}_realtime_speedup_median"] = (out[f"{name}_converged_plan_ms_median"]
                                                 / out[f"{name}_realtime_plan_ms_median"])
    return out


EXTRA.append(bench_mpc)
