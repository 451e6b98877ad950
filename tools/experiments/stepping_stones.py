"""``stepmap reproduce stepping-stones``: stepping-stone terrain as a spline cost and the step-level
NMPC of thesis 7.3.3-7.4.3 (Figs. 37-39): whole-terrain baseline, MPC with the surrogate and with the
exact map by the real-time planner and by the converged planner, the QP plugins of the real-time SQP,
and the closed loop with a noisy apex and the UKF over 20 seeded terrains."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from ...optim.learning.feasibility import fit_success_classifier
from ...optim.planning.planner import Planner, PlannerSettings
from ...optim.planning.planning_model import exact_model, surrogate_model
from ...optim.planning.run import Run, run_baseline, run_mpc
from ...optim.learning.surrogate import fit_planning_surrogate, fit_step_surrogate
from .surrogate import thesis_dataset
from ...optim.planning.realtime import RealTimePlanner, RealTimeSettings
from ...optim.planning.terrain import TerrainCost, random_terrain, thesis_terrain
from ...optim.studies.noisy_planning import noisy_planning_study
from ..bench import benchmark
from ..comparison import claim, compare, rows_json
from ..reproduce import Context, Report, captured_output, figure, pyplot, renders, save_figure, table, target

#: MCOT of the three runs of 7.4.3.3 (Figs. 38-39) and the reported speed-up of surrogate MPC
THESIS = {"baseline": 0.085, "mpc_exact": 0.092, "mpc_surrogate": 0.11, "speedup": "2 to 4"}
#: the QP plugins of CasADi's wheel the real-time SQP is measured with
QP_SOLVERS = ("qpoases", "osqp", "daqp", "proxqp", "qrqp", "hpipm", "fatrop")
#: the closed-loop study: apex measurement noise sigma U(-1, 1) per state (l0, sqrt(g l0)) and seeds
NOISE_SIGMA, NOISE_SEEDS = 0.01, tuple(range(20))
LABELS = {"baseline": "baseline (whole terrain, exact map)",
          "mpc_exact": "MPC, exact map (real-time SQP, prepared during the step before its apex)",
          "mpc_exact_unprepared": "MPC, exact map (real-time SQP, planned after its apex)",
          "mpc_surrogate": "MPC, surrogate (real-time SQP, prepared during the step before its apex)",
          "mpc_surrogate_unprepared": "MPC, surrogate (real-time SQP, planned after its apex)",
          "mpc_exact_converged": "MPC, exact map (converged, IPOPT)",
          "mpc_surrogate_converged": "MPC, surrogate (converged, IPOPT)",
          "mpc_surrogate_thesis_fit": "MPC, surrogate fitted on all successes (real-time SQP)",
          "mpc_surrogate_no_classifier": "MPC, surrogate without the success classifier (real-time SQP)",
          "mpc_surrogate_no_search": "MPC, surrogate (real-time SQP, falling back to IPOPT without its search)"}


#: the quick terrain's length: two planning horizons (d = 4), so that the first plan does not see
#: the goal and MPC differs from the whole-terrain baseline; about the thesis's 6 steps of Fig. 38
QUICK_LENGTH = 8.0
#: seeds of the noisy closed-loop study with --quick
QUICK_NOISE_SEEDS = 5


def quick_terrain(seed: int):
    """Two planning horizons of thesis-like stones (the thesis's terrain is three)."""
    return random_terrain(seed, length=QUICK_LENGTH, width=(0.35, 0.6), gap=(0.2, 0.45), start=(-1.0, 0.75),
                          name=f"short thesis-like stones (seed {seed})")


def surrogates(seed: int):
    """The planning fit (next apex in the data box), the thesis-style fit (all successes) and the
    success classifier, all on the 7.4.2.1 dataset."""
    data = thesis_dataset()
    return fit_planning_surrogate(data, seed), fit_step_surrogate(data, seed=seed), fit_success_classifier(data, seed=seed)[0]


def planner_config(planner: Planner) -> dict:
    """The planner's settings and the bounds it keeps (declared by hopper_nondim), by name."""
    b, problem = planner.bounds, planner.problem
    ranges = {n: (float(lo), float(hi)) for n, lo, hi in zip(problem.control_names, *b.controls)}
    box = {n: (float(lo), float(hi)) for n, lo, hi in zip(problem.state_names, *b.states)}
    settings = {k: v for k, v in dataclasses.asdict(planner.settings).items() if v is not None}
    return {**settings, **ranges, **box, "step_length": b.progress_range, "goal_tolerance": planner.goal_tolerance,
            "takeoff_speed_min": float(b.constraints[0][problem.constraint_names.index("t_rise")]),
            "time_unit": problem.time_unit}


def _ms(seconds):
    """Milliseconds of ``seconds`` for the report's tables (the data keep seconds); None stays None."""
    return None if seconds is None else 1e3 * seconds


def inner_stats(run: Run) -> dict:
    c = [c for p in run.plans for c in p.candidates]
    ok = [x for x in c if x.ok]
    return {"inner_solves": len(c), "inner_converged": len(ok),
            "inner_seconds_median": float(np.median([x.seconds for x in c])) if c else float("nan"),
            "inner_iterations_median": float(np.median([x.iterations for x in c])) if c else float("nan"),
            "realtime_plans": sum(p.solver.startswith("realtime") for p in run.plans)}


def in_flight_plans(run: Run) -> list[dict]:
    """Each in-flight plan of ``run`` (after its apex): seconds, the solver that gave it, its
    inner solves and their iterations in all (what a plan's time follows)."""
    return [{"seconds": p.seconds, "solver": p.solver, "solves": len(p.candidates),
             "iterations": sum(c.iterations for c in p.candidates)} for p in run.plans[run.initial_plans:]]


def always_faster(surrogate: list[dict], exact: list[dict]):
    """Section 7.4.3.3's "always faster", plan by plan (the k-th in-flight plan of either
    unprepared run): the row, ours = how many surrogate plans were faster.  Where some were not
    and each of those took more inner iterations (or solves) than the exact map's, that is the
    reason (with the time per iteration, which is the model's cost); otherwise there is none."""
    pairs = list(zip(surrogate, exact))
    slower = [(k, s, e) for k, (s, e) in enumerate(pairs, 1) if s["seconds"] >= e["seconds"]]
    why = None
    if slower and all(s["iterations"] > e["iterations"] or s["solves"] > e["solves"] for _, s, e in slower):
        per_it = np.median([(e["seconds"] / max(e["iterations"], 1)) / (s["seconds"] / max(s["iterations"], 1))
                            for s, e in pairs])
        why = ("the surrogate plan is slower only where it needed more inner iterations: "
               + "; ".join(f"plan {k} {1e3 * s['seconds']:.1f} ms, {s['iterations']} iterations in {s['solves']} "
                           f"solve(s) ({s['solver']}) against {1e3 * e['seconds']:.1f} ms, {e['iterations']} in "
                           f"{e['solves']} ({e['solver']})"
                           for k, s, e in slower)
               + f"; per iteration the surrogate is {per_it:.1f}x faster (median). After the first step the two runs "
                 "plan from different apexes, so the k-th plans are different problems and their iteration counts differ")
    return claim("ch7.s7.4.3.3.always_faster", bool(pairs) and not slower, len(pairs) - len(slower), why=why)


def planning_problems(run: Run) -> list[tuple]:
    """(apex state, position, distance, previous plan) of every plan of ``run`` after its first."""
    return [(s.state, s.x, p.distance, prev) for s, p, prev in zip(run.steps[1:], run.plans[1:], run.plans[:-1])]


def compare_qp_solvers(planner: Planner, run: Run, qpsols=QP_SOLVERS, **settings) -> list[dict]:
    """The real-time SQP alone (:meth:`RealTimePlanner.attempt`, no fallback) with each QP plugin
    on the planning problems of the converged run ``run`` (same apex, distance and previous plan):
    how many converged, SQP iterations and seconds per attempt, and the cost against the
    converged plan of the same problem.  ``settings``: further :class:`RealTimeSettings`."""
    rows = []
    short = planner.bounds.progress_range[0]
    for qp in qpsols:
        rt = RealTimePlanner(planner, RealTimeSettings(qpsol=qp, **settings))
        attempts, diffs, error = [], [], ""
        with captured_output() as said:               # banners (qpOASES), iteration logs (FATROP) and messages
            for (z, x, d, prev), ref in zip(planning_problems(run), run.plans[1:]):
                try:
                    plan = rt.attempt(z, x, d, prev, steps=[1] if ref.steps == 1 and d <= short else None,
                                      min_step=0.0 if d <= short else None)
                except RuntimeError as exc:             # the plugin cannot take this QP (e.g. needs OCP structure)
                    error = str(exc).splitlines()[-1][:160]
                    break
                attempts.append(plan)
                if plan.ok:
                    diffs.append(plan.cost - ref.cost)
        failures = sorted({line.strip()[:200] for line in said if "assert" in line.lower() or "exception" in line.lower()})
        if failures and not error:
            error = f"{qp} failed: " + "; ".join(failures)
        acc = [a for a in attempts if a.ok]
        iterations = [sum(c.iterations for c in a.candidates) for a in attempts]
        rows.append({"qpsol": qp, "problems": len(attempts), "converged": len(acc), "error": error,
                     "output_lines": len(said),
                     "failed": sorted({a.candidates[-1].message for a in attempts if not a.ok}),
                     "second_start": sum(len(a.candidates) > 1 and a.ok for a in attempts),
                     "iterations_median": float(np.median(iterations)) if attempts else math.nan,
                     "seconds_median": float(np.median([a.seconds for a in attempts])) if attempts else math.nan,
                     "seconds_max": float(max(a.seconds for a in attempts)) if attempts else math.nan,
                     "converged_seconds_median": float(np.median([a.seconds for a in acc])) if acc else math.nan,
                     "cost_minus_converged_max": float(max(diffs)) if diffs else math.nan,
                     "cost_minus_converged_min": float(min(diffs)) if diffs else math.nan})
    return rows


def executed(run: Run) -> dict:
    """The executed steps of ``run`` as JSON-able columns (what the figures draw)."""
    st = run.steps
    return {"x": [s.x for s in st], "state": [s.state.tolist() for s in st],
            "next_state": [s.next_state.tolist() for s in st], "controls": [s.controls.tolist() for s in st],
            "foothold": [s.foothold for s in st], "on_stone": [bool(s.on_stone) for s in st],
            "step_length": [s.step_length for s in st], "step_mcot": run.step_mcot.tolist()}


def _fig38(runs: dict[str, dict], terrain: dict, path):
    plt = pyplot()
    fig, axes = plt.subplots(len(runs), 1, figsize=(12, 2.6 * len(runs)), sharex=True)
    for ax, (key, r) in zip(np.atleast_1d(axes), runs.items()):
        e = r["executed"]
        for a, b in terrain["stones"]:
            ax.add_patch(plt.Rectangle((a, -0.12), b - a, 0.12, color="0.7"))
        xs, ys = list(e["x"]), [z[1] for z in e["state"]]
        last, after = e["step_length"][-1], e["next_state"][-1]
        if last is not None and after is not None and np.isfinite(last):   # the apex the last step reached
            xs, ys = xs + [xs[-1] + last], ys + [after[1]]
        ax.plot(xs, ys, "o--", color="C0", ms=3, lw=0.7)
        for x, z, u, xc, on in zip(e["x"], e["state"], e["controls"], e["foothold"], e["on_stone"]):
            th = u[0]
            ax.plot([xc - np.sin(th), xc], [np.cos(th), 0.0], "-", color="C1", lw=0.8)
            ax.plot(xc, 0.0, "o", color="saddlebrown" if on else "red", ms=4)
            ax.annotate(f"({z[0]:.2f}, {z[1]:.2f})", (x, z[1]), fontsize=5, xytext=(0, 4),
                        textcoords="offset points", ha="center")
        outcome = "" if r["message"] == "reached" else f" ({r['message'] or r['status']})"
        ax.set(ylim=(-0.2, 1.7), ylabel="y (l0)",
               title=f"{LABELS[key]}: MCOT {r['mcot']:.3f}, {r['steps']} steps{outcome}")
        ax.title.set_fontsize(9)
    np.atleast_1d(axes)[-1].set_xlabel("x (l0)")
    return save_figure(fig, path)


def _fig39(runs: dict[str, dict], path):
    plt = pyplot()
    fig, axes = plt.subplots(1, 4, figsize=(15, 3.2))
    for key, r in runs.items():
        e = r["executed"]
        k = np.arange(1, len(e["x"]) + 1)
        U = np.array(e["controls"])
        for ax, col, name in zip(axes[:3], (1, 2, 0), ("braking force Pb (m g)", "thrust force Pt (m g)",
                                                        "foot placement angle theta (rad)")):
            ax.plot(k, U[:, col], "o-", ms=3, label=LABELS[key])
            ax.set(xlabel="step", title=name)
        axes[3].plot(k, e["step_mcot"], "o-", ms=3, label=LABELS[key])
    axes[3].set(xlabel="step", title="MCOT per step")
    axes[0].legend(fontsize=6)
    for ax in axes:
        ax.title.set_fontsize(9)
    return save_figure(fig, path)


@target("stepping-stones", "ch. 7: terrain as a spline cost, NMPC with exact map and surrogate, baseline (Figs. 38-39)")
def compute(ctx: Context) -> dict:
    """Every number of the stepping-stones report (JSON-able): the runs (summaries, inner solves,
    executed steps), the QP plugins, the noisy closed-loop study, the terrain and the settings."""
    terrain = quick_terrain(ctx.seed) if ctx.quick else thesis_terrain(ctx.seed)
    cost = TerrainCost(terrain)
    cfg = PlannerSettings()
    plan_fit, thesis_fit, classifier = surrogates(ctx.seed)
    sur, exact = surrogate_model(plan_fit.surrogate, classifier), exact_model("hopper_nondim", classifier=classifier)
    runs: dict[str, Run] = {}
    wall = {}

    def timed(key, fn):
        t0 = time.perf_counter()
        runs[key] = fn()
        wall[key] = time.perf_counter() - t0

    timed("mpc_surrogate", lambda: run_mpc(RealTimePlanner(Planner(sur, cost, cfg)), name="mpc_surrogate"))
    timed("mpc_surrogate_unprepared", lambda: run_mpc(RealTimePlanner(Planner(sur, cost, cfg), RealTimeSettings(prepare=False)),
                                                      name="mpc_surrogate_unprepared"))
    timed("mpc_surrogate_converged", lambda: run_mpc(Planner(sur, cost, cfg), name="mpc_surrogate_converged"))
    timed("mpc_exact", lambda: run_mpc(RealTimePlanner(Planner(exact, cost, cfg)), name="mpc_exact"))
    timed("mpc_exact_unprepared", lambda: run_mpc(RealTimePlanner(Planner(exact, cost, cfg), RealTimeSettings(prepare=False)),
                                                  name="mpc_exact_unprepared"))
    if not ctx.quick:                                   # no thesis number needs it; the slowest run
        timed("mpc_exact_converged", lambda: run_mpc(Planner(exact, cost, cfg), name="mpc_exact_converged"))
    n = len(runs["mpc_exact"].steps)
    baseline_planner = Planner(exact, cost, dataclasses.replace(cfg, outer="all", max_iter=500))
    timed("baseline", lambda: run_baseline(baseline_planner, steps=[n], seeds=[runs["mpc_exact"], runs["mpc_surrogate"]],
                                           name="baseline"))
    qp_rows = compare_qp_solvers(Planner(sur, cost, cfg), runs["mpc_surrogate_converged"])
    t0 = time.perf_counter()
    seeds = NOISE_SEEDS[:QUICK_NOISE_SEEDS] if ctx.quick else NOISE_SEEDS
    noisy = noisy_planning_study(lambda t: RealTimePlanner(Planner(sur, TerrainCost(t), cfg)),
                                 quick_terrain if ctx.quick else thesis_terrain, seeds, NOISE_SIGMA)
    wall["noisy_study"] = time.perf_counter() - t0
    if not ctx.quick:
        timed("mpc_surrogate_thesis_fit",
              lambda: run_mpc(RealTimePlanner(Planner(surrogate_model(thesis_fit.surrogate, classifier), cost, cfg)),
                              name="mpc_surrogate_thesis_fit"))
        timed("mpc_surrogate_no_search", lambda: run_mpc(RealTimePlanner(Planner(sur, cost, cfg), RealTimeSettings(search=False)),
                                                         name="mpc_surrogate_no_search"))
        timed("mpc_surrogate_no_classifier",
              lambda: run_mpc(RealTimePlanner(Planner(surrogate_model(plan_fit.surrogate), cost, cfg)),
                              name="mpc_surrogate_no_classifier"))
    data = {k: {**r.as_json(), "mcot": r.mcot, "thesis_mcot": THESIS.get(k), "wall_s": wall[k], **inner_stats(r),
                "executed": executed(r)} for k, r in runs.items()}
    t = {k: data[k]["solve_seconds"] for k in ("mpc_exact_unprepared", "mpc_surrogate_unprepared")}  # after the apex
    data.update({
        "noisy_study_wall_s": wall["noisy_study"],
        "speedup_surrogate_vs_exact": t["mpc_exact_unprepared"]["median"] / t["mpc_surrogate_unprepared"]["median"],
        "speedup_surrogate_vs_exact_total": t["mpc_exact_unprepared"]["total"] / t["mpc_surrogate_unprepared"]["total"],
        "qp_solvers": qp_rows, "noisy_study": noisy,
        "mcot_ratio_surrogate_vs_baseline": runs["mpc_surrogate"].mcot / runs["baseline"].mcot,
        "terrain": terrain.as_json(), "config": planner_config(Planner(sur, cost, cfg)),
        "realtime_settings": dataclasses.asdict(RealTimeSettings()),
        "terrain_cost": {"height": cost.height, "margin": cost.margin},
        "classifier_probability": float(classifier.metadata["probability"]), "quick": bool(ctx.quick),
        "in_flight_plans": {k: in_flight_plans(runs[k]) for k in ("mpc_exact_unprepared", "mpc_surrogate_unprepared")},
        "run_sizes": {"terrain": f"{terrain.goal:g} l0 ({terrain.name}), horizon {cfg.horizon:g}",
                      "noisy closed loop": f"{len(seeds)} seeded terrains",
                      "QP plugins": f"{len(qp_rows)} on {qp_rows[0]['problems'] if qp_rows else 0} planning problems"}})
    data["comparisons"] = _rows(data)
    return data


def _rows(d: dict) -> list:
    """Section 7.4.3's printed numbers beside ours (the prepared real-time runs; plan times of
    the unprepared ones, planned after each apex)."""
    b, ex, su = d["baseline"], d["mpc_exact"], d["mpc_surrogate"]
    noisy = [r["cost_per_distance"] for r in d["noisy_study"]["rows"]
             if r.get("reached") and r.get("cost_per_distance") is not None]
    terrain_why = ("the thesis's stones (Fig. 38) are not printed: ours are random thesis-like stones "
                   f"({d['terrain']['name']}, goal x = {d['terrain']['goal']:g}); MCOT depends on the terrain: over the "
                   f"noisy study's {len(noisy)} terrains the surrogate MPC's MCOT spans "
                   + (f"{min(noisy):.3f}-{max(noisy):.3f}" if noisy else "nothing (none reached)"))
    rows = [compare("ch7.s7.4.3.3.mcot.baseline", b["mcot"], why=terrain_why),
            compare("ch7.s7.4.3.3.mcot.mpc_exact", ex["mcot"], why=terrain_why),
            compare("ch7.s7.4.3.3.mcot.mpc_surrogate", su["mcot"], why=terrain_why),
            compare("ch7.s7.4.3.3.mpc_vs_baseline", 100 * (ex["mcot"] / b["mcot"] - 1), why=terrain_why),
            compare("ch7.s7.4.3.3.surrogate_vs_exact", 100 * (su["mcot"] / ex["mcot"] - 1), why=terrain_why),
            compare("ch7.fig39.surrogate_vs_baseline", 100 * (su["mcot"] / b["mcot"] - 1), why=terrain_why)]
    rows.append(compare("ch7.s7.4.3.3.speedup", d["speedup_surrogate_vs_exact"],
                        why="the ratio compares two implementations, not the method: our surrogate is a compiled "
                            "polynomial and our exact map compiled C with derivatives by automatic differentiation "
                            "through the located events, both planned by IPOPT / SQP in C; the thesis's MATLAB with "
                            "SNOPT and the dop853 MEX adds the same per-call overheads to both, which shrinks the ratio"))
    plans = d["in_flight_plans"]
    rows.append(always_faster(plans["mpc_surrogate_unprepared"], plans["mpc_exact_unprepared"]))
    main = {"baseline": b, "mpc_exact": ex, "mpc_surrogate": su}
    steps = {k: r["steps"] for k, r in main.items()}
    rows.append(claim("ch7.fig38.same_steps", len(set(steps.values())) == 1,
                      why="steps: " + ", ".join(f"{k} {v}" for k, v in steps.items())))
    mean = {k: np.mean(np.array(r["executed"]["state"], dtype=float), axis=0) for k, r in main.items()}
    U = {k: np.mean(np.array(r["executed"]["controls"], dtype=float), axis=0) for k, r in main.items()}
    kin = (min(mean["baseline"][0], mean["mpc_exact"][0]) > mean["mpc_surrogate"][0]
           and max(mean["baseline"][1], mean["mpc_exact"][1]) < mean["mpc_surrogate"][1])
    rows.append(claim("ch7.fig38.kinematics", bool(kin), why="mean apex (xdot, y): " + ", ".join(
        f"{k} ({v[0]:.3f}, {v[1]:.3f})" for k, v in mean.items())))
    rows.append(claim("ch7.fig39.braking", bool(U["mpc_surrogate"][1] > U["baseline"][1] > U["mpc_exact"][1]),
                      why="mean Pb (m g): " + ", ".join(f"{k} {v[1]:.3f}" for k, v in U.items())))
    rows.append(claim("ch7.fig39.thrust", bool(U["baseline"][2] > U["mpc_surrogate"][2] > U["mpc_exact"][2]),
                      why="mean Pt (m g): " + ", ".join(f"{k} {v[2]:.3f}" for k, v in U.items())))
    rows.append(claim("ch7.fig39.mcot_order", bool(b["mcot"] < ex["mcot"] < su["mcot"]),
                      why="MCOT: " + ", ".join(f"{k} {r['mcot']:.4f}" for k, r in main.items())))
    return rows_json(rows)


@renders("stepping-stones")
def render(data: dict, ctx: Context) -> Report:
    """The report (figures and Markdown) from :func:`compute`'s ``data`` alone."""
    terrain, cfg, rt = data["terrain"], data["config"], data["realtime_settings"]
    runs = {k: v for k, v in data.items() if k in LABELS}
    main = {k: runs[k] for k in ("baseline", "mpc_exact", "mpc_surrogate")}
    f38 = _fig38(main, terrain, ctx.out / "fig38_footholds.png")
    f39 = _fig39(main, ctx.out / "fig39_controls.png")
    others = {k: r for k, r in runs.items() if k not in main and r["steps"]}
    f38b = _fig38(others, terrain, ctx.out / "other_runs.png") if others else None
    rows = [[LABELS[k], r["thesis_mcot"], r["mcot"], r["steps"], r["footholds_on_stones"], r["message"] or r["status"],
             _ms(r["solve_seconds"]["median"]), _ms(r["solve_seconds"]["max"]),
             *((_ms(r["preparation_seconds"]["median"]), _ms(r["preparation_seconds"]["max"]),
                f"{r['preparation_seconds']['within_step']}/{r['preparation_seconds']['prepared']}")
               if r["preparation_seconds"]["prepared"] else (None, None, None)),
             _ms(max(r["initial_plan_seconds"])) if r["initial_plan_seconds"] else None, r["wall_s"]]
            for k, r in runs.items()]
    ex = runs["mpc_exact"]
    b, noisy = runs["baseline"], data["noisy_study"]
    best_mpc = min(runs[k]["mcot"] for k in ("mpc_exact", "mpc_surrogate"))
    cost = data["terrain_cost"]
    md = [f"Terrain: {terrain['name']}, {len(terrain['stones'])} stones, goal x = {terrain['goal']:g}; terrain cost: "
          f"cubic spline of height {cost['height']:g}, zero on the stones shrunk by {cost['margin']:g} l0 per side. "
          f"Start apex (1, 1.1) at x = 0, horizon d = {cfg['horizon']:g}, step length {tuple(cfg['step_length'])}, "
          f"controls theta {tuple(cfg['theta'])}, Pb {tuple(cfg['Pb'])}, Pt {tuple(cfg['Pt'])}, apex states xdot "
          f"{tuple(cfg['xdot'])}, y {tuple(cfg['y'])}, take-off speed >= {cfg['takeoff_speed_min']:g}. The surrogate "
          f"MPC uses the polynomials fitted on the steps that stay in the data box and keeps the success "
          f"classifier's probability >= {data['classifier_probability']:g} (the polynomials alone know nothing of "
          f"where steps fail; see the run without it in the full report); the exact-map MPC and the baseline keep the "
          f"same constraint, so all runs share one feasible set. Every executed step is the exact map (eps = 0).", "",
          "Plan times: median and max over the in-flight plans (one per apex after the first), from the apex to "
          "the plan; the first plan of an MPC run is made before the run starts, with the hopper at rest at its "
          "initial apex, and is its own column. The prepared real-time runs plan each apex ahead, while the step "
          "to it is executed, from the apex the exact map predicts for that step (advanced-step NMPC), and at the "
          "apex reached correct that plan with the same SQP (with the apex measured exactly, the SQP only checks "
          "it); their preparation times are their own columns, with how many preparations finished within the "
          "step they were made in (its duration, less the time the plan before took after its apex; the steps of "
          f"the exact-map run last {1e3 * ex['step_duration_seconds']['min']:.0f}-"
          f"{1e3 * ex['step_duration_seconds']['max']:.0f} ms "
          "apex to apex, l0 = 1 m and g = 9.81 m/s^2); a preparation that did not finish within its step delays "
          "the plan at that apex by its overrun, which is in the plan's time. The unprepared runs plan after each "
          "apex.", "",
          table(["run", "thesis MCOT", "MCOT", "steps", "footholds on stones", "status", "plan median (ms)",
                 "plan max (ms)", "prepared median (ms)", "prepared max (ms)", "prepared within the step",
                 "first plan (ms)", "run (s)"], rows, 3), "",
          f"Unprepared, surrogate MPC plans are {data['speedup_surrogate_vs_exact']:.0f}x faster than exact-map MPC plans "
          f"(median; {data['speedup_surrogate_vs_exact_total']:.0f}x in total in-flight planning time; thesis: "
          f"{THESIS['speedup']}). The surrogate run's MCOT is {data['mcot_ratio_surrogate_vs_baseline']:.2f}x the "
          f"baseline's (thesis: {THESIS['mpc_surrogate'] / THESIS['baseline']:.2f}x). The baseline's cold start (N in "
          f"{b.get('cold_start_steps')}, no seed) reached cost {b.get('cold_start_cost'):.4f} "
          f"({b.get('cold_start_status')}); the chosen solution is the {b.get('chosen')} one (seeded by the MPC runs' "
          f"executed steps: the NLP is non-convex). Baseline MCOT {b['mcot']:.4f} vs best MPC {best_mpc:.4f}.", "",
          figure(f38, "Fig. 38: footholds (brown: on a stone, red: not), legs at touchdown and apex states (xdot, y)"),
          "", figure(f39, "Fig. 39: braking force, thrust force, foot placement angle and MCOT per step"), "",
          figure(f38b, "The other runs") if f38b else "", "",
          f"The real-time runs plan by a warm-started SQP of at most {rt['max_iterations']} iterations (CasADi "
          f"sqpmethod, {rt['hessian']} Hessian, QPs by {rt['qpsol']}, primal tolerance {rt['tol']:g}, dual tolerance "
          f"{rt['tol_dual'] if rt['tol_dual'] is not None else rt['tol']:g}; the exact map's values and Jacobians "
          f"are its compiled C with AD through the located events, the Hessian of the Lagrangian assembled from "
          f"forward differences of its compiled adjoint"
          f"); when no start converges to a feasible plan on the stones, they try the converged planner's starts "
          f"with the same SQP at N - 1, N + 1 and N, and only then fall back to the converged IPOPT planner; every accepted "
          f"plan comes from a converged solve. Plan times exclude building the solvers (once per N). Inner solves "
          f"of each run (all candidates, real-time attempts first):", "",
          table(["run", "inner solves", "converged", "median ms per solve", "median iterations", "real-time plans"],
                [[LABELS[k], r["inner_solves"], r["inner_converged"], _ms(r["inner_seconds_median"]),
                  r["inner_iterations_median"], r["realtime_plans"]] for k, r in runs.items()],
                2), "",
          "QP plugins of CasADi's wheel in the real-time SQP, on the planning problems of the converged surrogate "
          "run (same apex, distance and previous plan), each attempt from the shifted previous plan and, when that "
          "does not converge, from the same controls rolled out onto the stones (iterations and times of both); "
          "cost difference against the converged plan of the same problem (negative: the real-time plan is "
          "better):", "",
          table(["QP", "problems", "SQP converged", "of them from the second start", "median iterations",
                 "median ms", "max ms", "cost - converged (max)", "(min)", "error"],
                [[r["qpsol"], r["problems"], r["converged"], r.get("second_start"), r["iterations_median"],
                  _ms(r["seconds_median"]), _ms(r["seconds_max"]),
                  r["cost_minus_converged_max"], r["cost_minus_converged_min"], r["error"]]
                 for r in data["qp_solvers"]], 4), "",
          f"Closed loop beyond the thesis: the apex measured with noise {noisy['sigma']:g} U(-1, 1) per state, "
          f"estimated by the section UKF (exact map as process model), the real-time surrogate planner on "
          f"{noisy['runs']} seeded terrains ({'short' if data['quick'] else 'thesis-like'}): {noisy['reached']} "
          f"reached the goal, {noisy['footholds_on_stones']} with every foothold on a stone; MCOT median "
          f"{noisy['cost_per_distance_median']:.4f}; in-flight plan time median {1e3 * noisy['plan_seconds_median']:.1f} ms, "
          f"max {1e3 * noisy['plan_seconds_max']:.0f} ms after the apex, prepared during the step before it in "
          f"{1e3 * noisy['preparation_seconds_median']:.1f} ms (median), "
          f"{1e3 * noisy['preparation_seconds_max']:.0f} ms (max).", "",
          table(["seed", "reached", "status / error", "steps", "on stones", "MCOT", "plan median (ms)",
                 "plan max (ms)", "real-time plans", "estimate error (rms)"],
                [[r["seed"], r["reached"], r.get("message") or r["error"], r.get("steps"), r.get("footholds_on_stones"),
                  r.get("cost_per_distance"), _ms(r.get("plan_seconds_median")), _ms(r.get("plan_seconds_max")),
                  f"{r.get('realtime_plans')}/{r.get('plans')}", r["estimate_error_rms"]] for r in noisy["rows"]], 4),
          "", missed_footholds(noisy["rows"])]
    return Report("stepping-stones", "Stepping stones: terrain cost and NMPC (thesis 7.3-7.4.3)", "\n".join(md),
                  data, [f for f in (f38, f39, f38b) if f is not None])


def missed_footholds(rows: list[dict]) -> str:
    """Where the noisy runs' feet missed the stones, one clause per foothold, from the study's rows."""
    missed = [(r["seed"], m) for r in rows for m in r.get("off_stones") or []]
    unknown = [r["seed"] for r in rows if r.get("footholds_on_stones") is False and "off_stones" not in r]
    if not missed:
        return (f"Seeds {', '.join(map(str, unknown))}: a foothold off the stones (the data do not say where)."
                if unknown else "Every executed foothold of every run is on a stone.")
    clauses = [f"seed {seed}, step {m['step']}: {m['off_by']:.3f} l0 off its stone, planned "
               + (f"{m['planned_off_by']:.3f} off too" if m["planned_off_by"] > 0 else
                  f"on the stone, {abs(m['landed'] - m['planned']):.3f} from where it landed")
               for seed, m in missed]
    return ("Where the feet missed (a plan is made from the estimated apex, its step from the true one): "
            + "; ".join(clauses) + ".")


@benchmark("stepping-stones")
def bench_mpc(quick: bool) -> dict:
    """Plan times (median, max) and MCOT of the real-time planner against the converged IPOPT
    planner on the same terrain, in the same run, with the surrogate and with the exact map."""
    terrain = quick_terrain(0) if quick else thesis_terrain(0)
    cost = TerrainCost(terrain)
    fit, _, classifier = surrogates(0)
    models = {"surrogate": surrogate_model(fit.surrogate, classifier),
              "exact": exact_model("hopper_nondim", classifier=classifier)}
    out = {}
    for name, model in models.items():
        kinds = [("realtime", RealTimePlanner(Planner(model, cost))), ("converged", Planner(model, cost))]
        if kinds[0][1].prepares:                         # the apex-to-plan time without the preparation too
            kinds.insert(1, ("realtime_unprepared", RealTimePlanner(Planner(model, cost), RealTimeSettings(prepare=False))))
        for kind, planner in kinds:
            r = run_mpc(planner)
            summary = r.as_json()
            t, ahead = summary["solve_seconds"], summary["preparation_seconds"]
            out.update({f"{name}_{kind}_plan_ms_median": 1e3 * t["median"], f"{name}_{kind}_plan_ms_max": 1e3 * t["max"],
                        f"{name}_{kind}_first_plan_ms": 1e3 * r.plans[0].seconds,
                        f"{name}_{kind}_mcot": r.mcot, f"{name}_{kind}_status": str(r.status)})
            if ahead["prepared"]:
                out.update({f"{name}_{kind}_preparation_ms_median": 1e3 * ahead["median"],
                            f"{name}_{kind}_preparation_ms_max": 1e3 * ahead["max"]})
        out[f"{name}_realtime_speedup_median"] = (out[f"{name}_converged_plan_ms_median"]
                                                 / out[f"{name}_realtime_plan_ms_median"])
    return out

