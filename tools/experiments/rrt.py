"""``stepmap reproduce hopper-rrt``: the policy over fixed points and RRT feedback motion planning
(thesis ch. 6: 6.6.1-6.6.4, Algorithm 2, Figs. 31-33), an RRT* variant compared with the plain
RRT over many seeds, and the RRT benchmark of ``stepmap bench``."""

from __future__ import annotations

import time

import numpy as np

from ...optim.control.cycle_policy import CyclePolicy, train_cycle_policy, verify_policy
from ...optim.core.lyapunov import QuadraticLyapunov
from ...optim.infra.parallel import executor
from ...optim.agility.rrt import PlanTask, RRTSettings, plan_rrt, run_plans, summarise_plans
from ...optim.control.oclf import OCLFProblem
from ...optim.control.tabulation import level_set_samples, tabulate
from ..bench import benchmark
from ..reproduce import Context, Report, figure, pyplot, save_figure, table, target

#: 6.6: s1 = 1, s2 = 0.3, alpha = 0.9; the seven training cycles of 6.6.1 (the peer data's)
S = (1.0, 1 / 0.09)
TRAINING = ((2, 1.3), (2, 1.6), (3, 1.5), (4, 1.4), (4, 1.6), (5, 1.4), (5, 1.6))
#: 6.6.3 / Fig. 31: test cycles (only the first inside the training range) and the thesis's claim
TESTS = ((3.5, 1.3), (2.0, 1.7), (7.0, 1.3))
THESIS_V1 = 0.3
#: Figs. 32-33 (start, goal); the published planner (pab47/HopperRRT) uses these four, and the
#: thesis reports 5, 5, 5 and 6 steps, counted there as the path's edges plus one
SCENARIOS = {"speed up": ((2.0, 1.3), (5.0, 1.3)), "slow down": ((5.0, 1.3), (2.0, 1.3)),
             "speed and height up": ((2.0, 1.3), (4.0, 1.6)), "slow down, height up": ((5.0, 1.3), (2.0, 1.6))}
THESIS_STEPS = {"speed up": 5, "slow down": 5, "speed and height up": 5, "slow down, height up": 6}
PLANNERS = ((None, "RRT"), ("steps", "RRT* (steps)"), ("energy", "RRT* (energy)"))


def _key(fp) -> str:
    return "{%g, %g}" % tuple(fp)


def _histograms(checks: dict, path):
    plt = pyplot()
    fig, ax = plt.subplots(1, len(TESTS), figsize=(13, 3.6), sharey=True)
    for a, fp in zip(ax, TESTS):
        for k, (label, chk) in enumerate(checks[fp].items()):
            edges, pct = chk.histogram()
            a.bar(np.arange(len(pct)) + 0.4 * k - 0.2, pct, width=0.4, label=label, hatch="//" if k else None,
                  alpha=0.8)
            a.set_xticks(range(len(pct)))
            a.set_xticklabels([f"<{e:g}" for e in edges[1:]], fontsize=7)
        a.axvline(2.5, color="k", lw=0.7, ls="--")
        a.set(title=f"cycle {_key(fp)}", xlabel="V after one step")
    ax[0].set_ylabel("% of 451 start states")
    ax[0].legend(fontsize=7)
    return save_figure(fig, path)


def _scenario_figure(plans: dict, settings: RRTSettings, path):
    plt = pyplot()
    fig, ax = plt.subplots(2, len(plans), figsize=(4.2 * len(plans), 7))
    for j, (name, plan) in enumerate(plans.items()):
        a = ax[0, j]
        for i, p in enumerate(plan.parents):
            if p >= 0:
                a.plot(*np.array([plan.tree[p], plan.tree[i]]).T, color="0.8", lw=0.5)
        for s in plan.path:
            e = QuadraticLyapunov(np.array(s.fixed_point), settings.S).level_set(1.0, 100)
            a.plot(e[:, 0], e[:, 1], color="C0", lw=0.6)
        g = QuadraticLyapunov(np.array(plan.goal), settings.S).level_set(settings.goal_V, 100)
        a.fill(g[:, 0], g[:, 1], color="C2", alpha=0.3)
        X = plan.states
        a.plot(X[:, 0], X[:, 1], "o-", color="C3", ms=4)
        a.plot(*plan.start, "kx", ms=9, mew=2)
        a.plot(*plan.goal, "ko", ms=7)
        a.set(title=f"{name}: {plan.steps} steps", xlabel="xdot (m/s)", ylabel="y (m)")
        U = plan.controls
        b = ax[1, j]
        b.plot(U[:, 0], "o-", label="theta (rad)")
        b.plot(U[:, 1] / 1000, "s-", label="Pb / 1000 (N)")
        b.plot(U[:, 2] / 1000, "^-", label="Pt / 1000 (N)")
        b.set(xlabel="step", title="controls")
        b.legend(fontsize=7)
    return save_figure(fig, path)


def _stats(rows: dict, sel: np.ndarray) -> dict:
    """Success and cost statistics of the plan summaries ``rows`` selected by ``sel``."""
    ok = sel & rows["reached"]
    steps, energy = rows["steps"][ok], rows["energy"][ok]
    any_ = bool(ok.any())
    return {"runs": int(sel.sum()), "reached": int(ok.sum()), "share_reached": float(ok.sum() / sel.sum()),
            "median_steps": float(np.median(steps)) if any_ else None, "mean_steps": float(np.mean(steps)) if any_ else None,
            "min_steps": int(steps.min()) if any_ else None, "max_steps": int(steps.max()) if any_ else None,
            "median_energy": float(np.median(energy)) if any_ else None,
            "mean_nodes": float(np.mean(rows["nodes"][sel]))}


@target("hopper-rrt", "policy over fixed points and RRT feedback motion planning (thesis ch. 6, Figs. 31-33)")
def run(ctx: Context) -> Report:
    points, restarts, nfev = (11, 1, 500) if ctx.quick else (21, 3, 2000)
    n_seeds, star_nodes = (4, 200) if ctx.quick else (20, 600)
    spec = OCLFProblem(model="hopper", S=S, alpha=0.9, energy_switch=True)
    samples = level_set_samples(TRAINING, S, levels=5, points=points)
    md, data, files = [], {}, []
    t0 = time.perf_counter()
    with executor(ctx.workers, ctx.scheduler) as ex:
        tab = tabulate(spec, samples, directory=ctx.out / "tabulation", executor=ex, resume=ctx.resume)
        tab_s = time.perf_counter() - t0
        fits = {inputs: train_cycle_policy(tab, seed=ctx.seed, restarts=restarts, inputs=inputs, max_nfev=nfev)
                for inputs in ("relative", "absolute")}
        policy = fits["relative"].policy
        for inputs, fit in fits.items():
            files.append(fit.policy.save(ctx.out / f"policy_{inputs}", {"training": fit.as_json()}))
        rng = np.random.default_rng(ctx.seed)
        checks = {fp: {inputs: verify_policy(fit.policy, fp, S, 451, rng) for inputs, fit in fits.items()}
                  for fp in TESTS}
        settings = RRTSettings()
        star = RRTSettings(max_nodes=star_nodes)
        shown = {name: plan_rrt(policy, s, g, np.random.default_rng(ctx.seed), settings)
                 for name, (s, g) in SCENARIOS.items()}
        seeds = range(ctx.seed, ctx.seed + n_seeds)
        tasks = [PlanTask(policy, s, g, seed, obj, settings if obj is None else star)
                 for name, (s, g) in SCENARIOS.items() for obj, _ in PLANNERS for seed in seeds]
        t1 = time.perf_counter()
        runs = summarise_plans(tasks, ctx.out / "plans", ex, resume=ctx.resume)
        plan_s = time.perf_counter() - t1

    # -- tabulation and training ------------------------------------------------------------
    counts = tab.status_counts()
    md += ["## Training data and policy (6.6.1-6.6.2)", "",
           f"{len(tab)} OCLF solves ({len(TRAINING)} cycles x 5 levels V = 0..1 x {points} points; S = diag(1, 1/0.3^2), "
           f"alpha = 0.9, energy-switched forces, default bounds) in {tab_s:.1f} s: {counts}.  Networks: one hidden "
           "layer of 12 (tanh), Levenberg-Marquardt, one per control; P^b trained where TE > TE_i, P^t where TE < TE_i.",
           "", table(["inputs", "network", "rows", "RMSE"],
                     [[inputs, n, str(v["rows"]), v["rmse"]] for inputs, fit in fits.items()
                      for n, v in fit.as_json().items()], 4), "",
           "*relative*: (x_k - x_i, x_i) -> (theta - theta_i, P^b, P^t), anchored so that u(x_i, x_i) = {theta_i, 0, 0}; "
           "*absolute*: the thesis's (x_k, x_i) -> u.", ""]
    data["training"] = {"samples": len(tab), "status_counts": counts, "seconds": tab_s,
                        "fits": {k: f.as_json() for k, f in fits.items()}}

    # -- generalisation (6.6.3, Fig. 31) ----------------------------------------------------
    rows, gen = [], {}
    for fp in TESTS:
        gen[_key(fp)] = {}
        for inputs, chk in checks[fp].items():
            j = chk.as_json()
            late = np.nanmax(chk.V[:, -1])
            rows.append([_key(fp), inputs, j["share_V1_below_0.3"], j["max_V1"], str(j["runs_with_increase"]),
                         str(j["failed"]), late])
            gen[_key(fp)][inputs] = dict(j, max_V_after_5_steps=float(late))
        gen[_key(fp)]["share_V1_below_0.3"] = gen[_key(fp)]["relative"]["share_V1_below_0.3"]
    files.append(_histograms(checks, ctx.out / "generalisation.png"))
    md += ["## Generalisation to other cycles (6.6.3, Fig. 31)", "",
           f"451 random start states inside V_i <= 1 (seed {ctx.seed}) per test cycle, one step of the policy, then 4 "
           f"more.  Thesis: every start state below V = {THESIS_V1} after one step for all three cycles (only "
           "{3.5, 1.3} inside the training range), and no increase of V afterwards.", "",
           table(["cycle", "inputs", "share V_1 < 0.3", "max V_1", "runs where V rises after step 1",
                  "failed steps", "max V_5"], rows, 4), "",
           figure(files[-1], "Share of start states per level of V after one step: relative inputs (plain), the "
                             "thesis's absolute inputs (hatched); dashed: V = 0.3"), ""]
    data["generalisation"] = gen

    # -- scenarios (6.6.4, Figs. 32-33) -------------------------------------------------------
    files.append(_scenario_figure(shown, settings, ctx.out / "scenarios.png"))
    md += ["## Feedback motion planning (6.6.4, Algorithm 2, Figs. 32-33)", "",
           f"Random states in {settings.region[0]} m/s x {settings.region[1]} m (the published planner's box), new "
           f"fixed points one ellipse axis ({settings.axes[0]:g} m/s, {settings.axes[1]:g} m) from the nearest node, "
           f"stop at V_goal < {settings.goal_V:g}.  Steps = exact steps on the path; the thesis's count (published "
           "planner) is edges + 1.", "",
           table(["scenario", "start", "goal", "reached", "steps", "steps + 1", "thesis", "energy (J)", "nodes"],
                 [[n, _key(SCENARIOS[n][0]), _key(SCENARIOS[n][1]), p.reached, str(p.steps), str(p.steps + 1),
                   str(THESIS_STEPS[n]), p.energy, str(p.nodes)] for n, p in shown.items()], 1), "",
           figure(files[-1], f"Seed {ctx.seed}: tree (grey), path (red), the ROA (V = 1) of each fixed point used "
                             "(blue), goal region V < 0.1 (green); controls per step below"), ""]

    # -- RRT against RRT* over seeds ----------------------------------------------------------
    name_of = np.array([next(n for n, sg in SCENARIOS.items() if sg == (t.start, t.goal)) for t in tasks])
    objective = np.array([str(t.objective) for t in tasks])
    seed = np.array([t.seed for t in tasks])
    crow, scen = [], []
    for name in SCENARIOS:
        entry = {"name": name, "reached": shown[name].reached, "steps": shown[name].steps,
                 "energy": shown[name].energy, "thesis_steps": THESIS_STEPS[name]}
        for obj, label in PLANNERS:
            st = _stats(runs, (name_of == name) & (objective == str(obj)))
            crow.append([name, label, f"{st['reached']}/{st['runs']}", st["median_steps"], st["mean_steps"],
                         f"{st['min_steps']}-{st['max_steps']}", st["median_energy"], st["mean_nodes"]])
            entry[{"steps": "rrt_star_steps", "energy": "rrt_star_energy", None: "rrt_over_seeds"}[obj]] = st
        i = int(np.flatnonzero((name_of == name) & (objective == "energy") & (seed == ctx.seed))[0])
        entry["rrt_star"] = {"objective": "energy", "reached": bool(runs["reached"][i]), "steps": int(runs["steps"][i]),
                             "energy": float(runs["energy"][i]), "nodes": int(runs["nodes"][i])}
        scen.append(entry)
    md += ["## RRT* against RRT (beyond the thesis, 8.2)", "",
           f"{n_seeds} seeds per scenario and planner ({plan_s:.1f} s on the executor).  RRT stops at the first path "
           f"(at most {settings.max_nodes} nodes); RRT* grows {star_nodes} nodes, choosing as parent the cheapest node "
           f"within {star.radius:g} of the random state, and keeps the cheapest path (cost: steps, or actuator work).", "",
           table(["scenario", "planner", "reached", "median steps", "mean steps", "range", "median energy (J)",
                  "mean nodes"], crow, 1), ""]
    data["scenarios"] = scen
    return Report("hopper-rrt", "Policy over fixed points and RRT motion planning (thesis ch. 6)", "\n".join(md), data,
                  files)


@benchmark("rrt")
def bench_rrt(quick: bool) -> dict:
    """One RRT plan (speed up, Fig. 32) and one RRT* plan, with a policy trained on a small table
    (the plan's cost does not depend on the training set's size)."""
    spec = OCLFProblem(model="hopper", S=S, alpha=0.9, energy_switch=True)
    tab = tabulate(spec, level_set_samples([(2, 1.3), (3, 1.5), (4, 1.4), (5, 1.4)], S, levels=3, points=9),
                   workers=1)
    policy: CyclePolicy = train_cycle_policy(tab, restarts=1, max_nfev=300).policy
    start, goal = SCENARIOS["speed up"]
    times, star_times = [], []
    for seed in range(3 if quick else 10):
        t0 = time.perf_counter()
        plan_rrt(policy, start, goal, np.random.default_rng(seed))
        times.append(time.perf_counter() - t0)
    for seed in range(1 if quick else 3):
        t0 = time.perf_counter()
        run_plans([PlanTask(policy, start, goal, seed, "steps", RRTSettings(max_nodes=600))])
        star_times.append(time.perf_counter() - t0)
    return {"rrt_plan_s_median": float(np.median(times)), "rrt_plan_s_max": float(max(times)),
            "rrt_star_600_nodes_s": float(np.median(star_times))}
