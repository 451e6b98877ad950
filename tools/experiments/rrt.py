"""``stepmap reproduce hopper-rrt``: the policy over fixed points and RRT feedback motion planning
(thesis ch. 6: 6.6.1-6.6.4, Algorithm 2, Figs. 31-33), an RRT* variant compared with the plain
RRT over many seeds, and the RRT benchmark of ``stepmap bench``."""

from __future__ import annotations

import time

import numpy as np

from ...optim.control.cycle_policy import CyclePolicy, train_cycle_policy, verify_policy
from ...optim.core.lyapunov import QuadraticLyapunov
from ...optim.infra.parallel import executor
from ...optim.agility.rrt import PlanTask, RRTPlan, RRTSettings, plan_rrt, run_plans, summarise_plans
from ...optim.control.oclf import OCLFProblem
from ...optim.control.tabulation import level_set_samples, tabulate
from ..bench import benchmark
from ..comparison import claim, compare, rows_json, thesis_numbers
from ..reproduce import Context, Report, figure, pyplot, renders, rounded, save_figure, table, target

#: 6.6: s1 = 1, s2 = 0.3, alpha = 0.9; the seven training cycles of 6.6.1 (the peer data's)
S = (1.0, 1 / 0.09)
TRAINING = ((2, 1.3), (2, 1.6), (3, 1.5), (4, 1.4), (4, 1.6), (5, 1.4), (5, 1.6))
#: 6.6.3 / Fig. 31: test cycles (only the first inside the training range) and the thesis's claim
TESTS = ((3.5, 1.3), (2.0, 1.7), (7.0, 1.3))
THESIS_V1 = 0.3
#: the published planner's box of random states and fixed points (xdot in m/s, y in m) and the ROA's
#: semi-axes (s1, s2) sqrt(c) = (1, 0.3) of 6.6
REGION = ((0.0, 6.0), (1.0, 2.0))
AXES = (1.0, 0.3)
#: the step output whose sum is a plan's actuator work (J)
WORK = "energy"
#: Figs. 32-33 (start, goal); the published planner (pab47/HopperRRT) uses these four, and the
#: thesis reports 5, 5, 5 and 6 steps, counted there as the path's edges plus one
SCENARIOS = {"speed up": ((2.0, 1.3), (5.0, 1.3)), "slow down": ((5.0, 1.3), (2.0, 1.3)),
             "speed and height up": ((2.0, 1.3), (4.0, 1.6)), "slow down, height up": ((5.0, 1.3), (2.0, 1.6))}
THESIS_STEPS = {"speed up": 5, "slow down": 5, "speed and height up": 5, "slow down, height up": 6}
PLANNERS = ((None, "RRT"), ("steps", "RRT* (steps)"), ("energy", "RRT* (energy)"))


def _key(fp) -> str:
    return "{%g, %g}" % tuple(fp)


def _plan_figure_data(plan: RRTPlan, settings: RRTSettings) -> dict:
    """What the scenario figure draws of one plan: the tree (nodes and parents), the path's
    apex states and controls, the ROA ellipse V = 1 of each fixed point on the path and the goal
    region V_goal < goal_V."""
    def ellipse(fp, c):
        return rounded(QuadraticLyapunov(np.array(fp, dtype=float), settings.S).level_set(c, 100))
    return {"tree": rounded(plan.tree), "parents": plan.parents.astype(int).tolist(),
            "states": rounded(plan.states), "controls": rounded(plan.controls),
            "start": list(plan.start), "goal": list(plan.goal),
            "roa": [ellipse(s.fixed_point, 1.0) for s in plan.path], "goal_region": ellipse(plan.goal, settings.goal_V)}


def _histograms(gen: dict, inputs: list, n: int, path):
    plt = pyplot()
    fig, ax = plt.subplots(1, len(gen), figsize=(13, 3.6), sharey=True)
    for a, (key, g) in zip(ax, gen.items()):
        for k, label in enumerate(inputs):
            edges = [np.inf if e is None else e for e in g[label]["histogram_edges"]]   # JSON holds inf as null
            pct = g[label]["histogram_percent"]
            a.bar(np.arange(len(pct)) + 0.4 * k - 0.2, pct, width=0.4, label=label, hatch="//" if k else None,
                  alpha=0.8)
            a.set_xticks(range(len(pct)))
            a.set_xticklabels([f"<{e:g}" for e in edges[1:]], fontsize=7)
        a.axvline(2.5, color="k", lw=0.7, ls="--")
        a.set(title=f"cycle {key}", xlabel="V after one step")
    ax[0].set_ylabel(f"% of {n} start states")
    ax[0].legend(fontsize=7)
    return save_figure(fig, path)


def _scenario_figure(scenarios: list, path):
    plt = pyplot()
    fig, ax = plt.subplots(2, len(scenarios), figsize=(4.2 * len(scenarios), 7))
    for j, s in enumerate(scenarios):
        d = s["figure"]
        a = ax[0, j]
        tree = np.array(d["tree"], dtype=float)
        for i, p in enumerate(d["parents"]):
            if p >= 0:
                a.plot(*tree[[p, i]].T, color="0.8", lw=0.5)
        for e in d["roa"]:
            e = np.array(e, dtype=float)
            a.plot(e[:, 0], e[:, 1], color="C0", lw=0.6)
        g = np.array(d["goal_region"], dtype=float)
        a.fill(g[:, 0], g[:, 1], color="C2", alpha=0.3)
        X = np.array(d["states"], dtype=float)
        a.plot(X[:, 0], X[:, 1], "o-", color="C3", ms=4)
        a.plot(*d["start"], "kx", ms=9, mew=2)
        a.plot(*d["goal"], "ko", ms=7)
        a.set(title=f"{s['name']}: {s['steps']} steps", xlabel="xdot (m/s)", ylabel="y (m)")
        U = np.array(d["controls"], dtype=float).reshape(-1, 3)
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
    steps, energy = rows["steps"][ok], rows[f"total_{WORK}"][ok]
    any_ = bool(ok.any())
    return {"runs": int(sel.sum()), "reached": int(ok.sum()), "share_reached": float(ok.sum() / sel.sum()),
            "median_steps": float(np.median(steps)) if any_ else None, "mean_steps": float(np.mean(steps)) if any_ else None,
            "min_steps": int(steps.min()) if any_ else None, "max_steps": int(steps.max()) if any_ else None,
            "median_energy": float(np.median(energy)) if any_ else None,
            "mean_nodes": float(np.mean(rows["nodes"][sel]))}


#: the key of each planner's statistics over seeds in a scenario's data
PLANNER_KEYS = {None: "rrt_over_seeds", "steps": "rrt_star_steps", "energy": "rrt_star_energy"}


@target("hopper-rrt", "policy over fixed points and RRT feedback motion planning (thesis ch. 6, Figs. 31-33)")
def compute(ctx: Context) -> dict:
    points, restarts, nfev = (11, 1, 500) if ctx.quick else (21, 3, 2000)
    n_seeds, star_nodes = (4, 200) if ctx.quick else (20, 600)
    n_verify = 451
    spec = OCLFProblem(model="hopper", S=S, alpha=0.9, control_switch=True)
    samples = level_set_samples(TRAINING, S, levels=5, points=points)
    t0 = time.perf_counter()
    with executor(ctx.workers, ctx.scheduler) as ex:
        tab = tabulate(spec, samples, directory=ctx.out / "tabulation", executor=ex, resume=ctx.resume)
        tab_s = time.perf_counter() - t0
        fits = {inputs: train_cycle_policy(tab, seed=ctx.seed, restarts=restarts, inputs=inputs, max_nfev=nfev)
                for inputs in ("relative", "absolute")}
        policy = fits["relative"].policy
        saved = [fit.policy.save(ctx.out / f"policy_{inputs}", {"training": fit.as_json()}).name
                 for inputs, fit in fits.items()]
        rng = np.random.default_rng(ctx.seed)
        checks = {fp: {inputs: verify_policy(fit.policy, fp, S, n_verify, rng) for inputs, fit in fits.items()}
                  for fp in TESTS}
        settings = RRTSettings(REGION, AXES)
        star = RRTSettings(REGION, AXES, max_nodes=star_nodes)
        shown = {name: plan_rrt(policy, s, g, np.random.default_rng(ctx.seed), settings)
                 for name, (s, g) in SCENARIOS.items()}
        seeds = range(ctx.seed, ctx.seed + n_seeds)
        tasks = [PlanTask(policy, s, g, seed, obj, settings if obj is None else star)
                 for name, (s, g) in SCENARIOS.items() for obj, _ in PLANNERS for seed in seeds]
        t1 = time.perf_counter()
        runs = summarise_plans(tasks, ctx.out / "plans", ex, resume=ctx.resume, totals=(WORK,))
        plan_s = time.perf_counter() - t1

    gen = {}
    for fp in TESTS:
        gen[_key(fp)] = {inputs: dict(chk.as_json(), max_V_after_5_steps=float(np.nanmax(chk.V[:, -1])))
                         for inputs, chk in checks[fp].items()}
        gen[_key(fp)]["share_V1_below_0.3"] = gen[_key(fp)]["relative"]["share_V1_below_0.3"]

    name_of = np.array([next(n for n, sg in SCENARIOS.items() if sg == (t.start, t.goal)) for t in tasks])
    objective = np.array([str(t.objective) for t in tasks])
    seed = np.array([t.seed for t in tasks])
    scen = []
    for name, plan in shown.items():
        entry = {"name": name, "start": list(SCENARIOS[name][0]), "goal": list(SCENARIOS[name][1]),
                 "reached": plan.reached, "steps": plan.steps, "energy": plan.total(WORK), "nodes": plan.nodes,
                 "thesis_steps": THESIS_STEPS[name], "figure": _plan_figure_data(plan, settings)}
        for obj, _ in PLANNERS:
            entry[PLANNER_KEYS[obj]] = _stats(runs, (name_of == name) & (objective == str(obj)))
        i = int(np.flatnonzero((name_of == name) & (objective == "energy") & (seed == ctx.seed))[0])
        entry["rrt_star"] = {"objective": "energy", "reached": bool(runs["reached"][i]), "steps": int(runs["steps"][i]),
                             "energy": float(runs[f"total_{WORK}"][i]), "nodes": int(runs["nodes"][i])}
        scen.append(entry)
    data = {"seed": ctx.seed, "points": points, "levels": 5, "training_cycles": len(TRAINING),
            "verify_n": n_verify, "inputs": list(fits), "policy_files": saved,
            "training": {"samples": len(tab), "status_counts": tab.status_counts(), "seconds": tab_s,
                         "fits": {k: f.as_json() for k, f in fits.items()}},
            "generalisation": gen,
            "rrt": {"region": [list(r) for r in settings.region], "axes": list(settings.axes),
                    "goal_V": settings.goal_V, "max_nodes": settings.max_nodes, "star_nodes": star_nodes,
                    "star_radius": star.radius, "seeds": n_seeds, "seconds": plan_s},
            "scenarios": scen,
            "run_sizes": {"training": f"{len(TRAINING)} cycles x 5 levels x {points} points", "network restarts": restarts,
                          "LM evaluations": nfev, "seeds per scenario": n_seeds, "RRT* nodes": star_nodes}}
    return {**data, "comparisons": _rows(data)}


#: the thesis's keys of the four scenarios of Figs. 32-33
SCENARIO_KEYS = {"speed up": "ch6.fig32.steps.speed_up", "slow down": "ch6.fig32.steps.slow_down",
                 "speed and height up": "ch6.fig33.steps.speed_height_up",
                 "slow down, height up": "ch6.fig33.steps.slow_down_height_up"}


def _steps_why(scenario: dict, printed: int) -> str | None:
    """Why a scenario's step count differs from the printed one: the seeds' spread of the plain
    RRT when it holds the printed count, else RRT* minimising the steps on the same seeds when it
    reaches the printed count (a path that short exists in our model; the plain tree's first path
    is not the shortest); None when neither does."""
    def span(st):
        return st["reached"] and (st["min_steps"] + 1, st["max_steps"] + 1)

    rrt, star = span(scenario["rrt_over_seeds"]), span(scenario.get("rrt_star_steps", {"reached": 0}))
    runs = scenario["rrt_over_seeds"]["runs"]
    if rrt and rrt[0] <= printed <= rrt[1]:
        return f"a random tree: over {runs} seeds {rrt[0]}-{rrt[1]} steps (edges + 1), the printed count among them"
    if rrt and star and star[0] <= printed <= star[1]:
        return (f"a random tree's first path is not the shortest: over {runs} seeds the plain RRT takes {rrt[0]}-{rrt[1]} "
                f"steps, RRT* minimising the step count on the same seeds {star[0]}-{star[1]}, the printed count among them")
    return None


def _rows(data: dict) -> list:
    """Chapter 6's printed numbers beside ours (the policy with relative inputs, seed ``seed``)."""
    gen = data["generalisation"]
    rows = []
    for key, fp in (("3.5_1.3", "{3.5, 1.3}"), ("2_1.7", "{2, 1.7}"), ("7_1.3", "{7, 1.3}")):
        g = gen[fp]
        rows.append(compare(f"ch6.fig31.below_0.3.{key}", 100 * g["relative"]["share_V1_below_0.3"],
                            why=f"the largest V after one step is {g['relative']['max_V1']:.3f} (outside the training "
                                "cycles' range); with the thesis's absolute inputs "
                                f"{100 * g['absolute']['share_V1_below_0.3']:.0f} %"))
    rises = {fp: g["relative"]["runs_with_increase"] for fp, g in gen.items()}
    outside = [fp for fp, n in rises.items() if n and fp != "{3.5, 1.3}"]
    rows.append(claim("ch6.s6.6.3.no_increase", not any(rises.values()), sum(rises.values()),
                      why="start states whose V rises after step 1: " + ", ".join(f"{fp} {n}" for fp, n in rises.items())
                          + f": at {', '.join(outside)}, outside the training cycles' speeds (2-5 m/s), the network "
                            "extrapolates" if outside and not rises["{3.5, 1.3}"] else None))
    scen = {s["name"]: s for s in data["scenarios"]}
    for name, key in SCENARIO_KEYS.items():
        s = scen[name]
        printed = int(thesis_numbers()[key].value)
        rows.append(compare(key, s["steps"] + 1 if s["reached"] else None, why=_steps_why(s, printed)))
    U = {n: np.array(s["figure"]["controls"], dtype=float).reshape(-1, 3) for n, s in scen.items()}
    X = {n: np.array(s["figure"]["states"], dtype=float) for n, s in scen.items()}
    up, down = U["speed up"], U["slow down"]
    overshoot = (f"the seed's paths overshoot the goal's speed (speed up: xdot up to {X['speed up'][:, 0].max():.2f} for "
                 f"a goal of 5; slow down: down to {X['slow down'][:, 0].min():.2f} for 2) and their last steps correct "
                 "it with the other force and a foot placement back")
    rows.append(claim("ch6.fig32.forces", bool(np.all(up[:, 1] < 10) and np.any(up[:, 2] > 10) and np.all(down[:, 2] < 10)
                                               and np.any(down[:, 1] > 10)), why=overshoot))
    rows.append(claim("ch6.fig32.theta", bool(np.all(np.diff(up[:, 0]) > -0.005)),
                      why=overshoot + "; foot placement along the speed-up path: " + ", ".join(f"{v:.3f}" for v in up[:, 0])))
    y = X["speed up"][:, 1]
    rows.append(claim("ch6.fig32.height", bool(len(y) > 2 and np.all(y[1:-1] < y[0])),
                      why="apex heights along the speed-up path: " + ", ".join(f"{v:.3f}" for v in y)))
    a, b = U["speed and height up"][:, 0], U["slow down, height up"][:, 0]
    rows.append(claim("ch6.fig33.theta", bool(a[-1] > a[0] and b[-1] < b[0]),
                      why="foot placement, first and last step: speed and height up "
                          f"{a[0]:.3f} -> {a[-1]:.3f}, slow down and height up {b[0]:.3f} -> {b[-1]:.3f}"))
    return rows_json(rows)


@renders("hopper-rrt")
def render(data: dict, ctx: Context) -> Report:
    md, files = [], [ctx.out / name for name in data["policy_files"]]
    tr, rrt, seed = data["training"], data["rrt"], data["seed"]
    # -- tabulation and training ------------------------------------------------------------
    md += ["## Training data and policy (6.6.1-6.6.2)", "",
           f"{tr['samples']} OCLF solves ({data['training_cycles']} cycles x {data['levels']} levels V = 0..1 x "
           f"{data['points']} points; S = diag(1, 1/0.3^2), alpha = 0.9, energy-switched forces, default bounds) in "
           f"{tr['seconds']:.1f} s: {tr['status_counts']}.  Networks: one hidden layer of 12 (tanh), "
           "Levenberg-Marquardt, one per control; P^b trained where TE > TE_i, P^t where TE < TE_i.",
           "", table(["inputs", "network", "rows", "RMSE"],
                     [[inputs, n, str(v["rows"]), v["rmse"]] for inputs, fit in tr["fits"].items()
                      for n, v in fit.items()], 4), "",
           "*relative*: (x_k - x_i, x_i) -> (theta - theta_i, P^b, P^t), anchored so that u(x_i, x_i) = {theta_i, 0, 0}; "
           "*absolute*: the thesis's (x_k, x_i) -> u.", ""]

    # -- generalisation (6.6.3, Fig. 31) ----------------------------------------------------
    gen = data["generalisation"]
    rows = [[key, inputs, j["share_V1_below_0.3"], j["max_V1"], str(j["runs_with_increase"]), str(j["failed"]),
             j["max_V_after_5_steps"]] for key, g in gen.items() for inputs, j in ((i, g[i]) for i in data["inputs"])]
    files.append(_histograms(gen, data["inputs"], data["verify_n"], ctx.out / "generalisation.png"))
    md += ["## Generalisation to other cycles (6.6.3, Fig. 31)", "",
           f"{data['verify_n']} random start states inside V_i <= 1 (seed {seed}) per test cycle, one step of the "
           f"policy, then 4 more.  Thesis: every start state below V = {THESIS_V1} after one step for all three cycles "
           "(only {3.5, 1.3} inside the training range), and no increase of V afterwards.", "",
           table(["cycle", "inputs", "share V_1 < 0.3", "max V_1", "runs where V rises after step 1",
                  "failed steps", "max V_5"], rows, 4), "",
           figure(files[-1], "Share of start states per level of V after one step: relative inputs (plain), the "
                             "thesis's absolute inputs (hatched); dashed: V = 0.3"), ""]

    # -- scenarios (6.6.4, Figs. 32-33) -------------------------------------------------------
    scen = data["scenarios"]
    files.append(_scenario_figure(scen, ctx.out / "scenarios.png"))
    md += ["## Feedback motion planning (6.6.4, Algorithm 2, Figs. 32-33)", "",
           f"Random states in {tuple(rrt['region'][0])} m/s x {tuple(rrt['region'][1])} m (the published planner's "
           f"box), new fixed points one ellipse axis ({rrt['axes'][0]:g} m/s, {rrt['axes'][1]:g} m) from the nearest "
           f"node, stop at V_goal < {rrt['goal_V']:g}.  Steps = exact steps on the path; the thesis's count "
           "(published planner) is edges + 1.", "",
           table(["scenario", "start", "goal", "reached", "steps", "steps + 1", "thesis", "energy (J)", "nodes"],
                 [[s["name"], _key(s["start"]), _key(s["goal"]), s["reached"], str(s["steps"]), str(s["steps"] + 1),
                   str(s["thesis_steps"]), s["energy"], str(s["nodes"])] for s in scen], 1), "",
           figure(files[-1], f"Seed {seed}: tree (grey), path (red), the ROA (V = 1) of each fixed point used "
                             f"(blue), goal region V < {rrt['goal_V']:g} (green); controls per step below"), ""]

    # -- RRT against RRT* over seeds ----------------------------------------------------------
    crow = [[s["name"], label, f"{st['reached']}/{st['runs']}", st["median_steps"], st["mean_steps"],
             f"{st['min_steps']}-{st['max_steps']}", st["median_energy"], st["mean_nodes"]]
            for s in scen for obj, label in PLANNERS for st in (s[PLANNER_KEYS[obj]],)]
    md += ["## RRT* against RRT (beyond the thesis, 8.2)", "",
           f"{rrt['seeds']} seeds per scenario and planner ({rrt['seconds']:.1f} s on the executor).  RRT stops at the "
           f"first path (at most {rrt['max_nodes']} nodes); RRT* grows {rrt['star_nodes']} nodes, choosing as parent "
           f"the cheapest node within {rrt['star_radius']:g} of the random state, and keeps the cheapest path (cost: "
           "steps, or actuator work).", "",
           table(["scenario", "planner", "reached", "median steps", "mean steps", "range", "median energy (J)",
                  "mean nodes"], crow, 1), ""]
    return Report("hopper-rrt", "Policy over fixed points and RRT motion planning (thesis ch. 6)", "\n".join(md), data,
                  files)


@benchmark("rrt")
def bench_rrt(quick: bool) -> dict:
    """One RRT plan (speed up, Fig. 32) and one RRT* plan, with a policy trained on a small table
    (the plan's cost does not depend on the training set's size)."""
    spec = OCLFProblem(model="hopper", S=S, alpha=0.9, control_switch=True)
    tab = tabulate(spec, level_set_samples([(2, 1.3), (3, 1.5), (4, 1.4), (5, 1.4)], S, levels=3, points=9),
                   workers=1)
    policy: CyclePolicy = train_cycle_policy(tab, restarts=1, max_nfev=300).policy
    start, goal = SCENARIOS["speed up"]
    times, star_times = [], []
    for seed in range(3 if quick else 10):
        t0 = time.perf_counter()
        plan_rrt(policy, start, goal, np.random.default_rng(seed), RRTSettings(REGION, AXES))
        times.append(time.perf_counter() - t0)
    for seed in range(1 if quick else 3):
        t0 = time.perf_counter()
        run_plans([PlanTask(policy, start, goal, seed, "steps", RRTSettings(REGION, AXES, max_nodes=600))])
        star_times.append(time.perf_counter() - t0)
    return {"rrt_plan_s_median": float(np.median(times)), "rrt_plan_s_max": float(max(times)),
            "rrt_star_600_nodes_s": float(np.median(star_times))}
