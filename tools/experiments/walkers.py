"""``stepmap reproduce walker-* / kuo-*``: the experiments of thesis ch. 2 (simplest walker) and
ch. 3 (Kuo walker), as thin reports over ``stepmap.optim.control.walker_control``,
``stepmap.optim.studies.walker_robustness`` and ``stepmap.optim.studies.basin``.

Units: hip torque and hip work in m g l (the only finite scaling as m/M -> 0; the thesis writes
M g l), push-off in M sqrt(g l) and its work in M g l, time in sqrt(l / g), lengths in l.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ...optim.studies.basin import Basin, basins, slope_cycles
from ...optim.infra.parallel import executor
from ...optim.studies.robustness import rollout
from ...optim.infra.store import save_table
from ...optim.control.walker_control import (FOOT, PUSH, EigenvalueController, OCLFController, PassiveController,
                                     belief_shortfall, closed_loop_multipliers, kuo_nominal_cycle, passive_cycle)
from ...optim.studies.walker_robustness import TERRAIN_READINGS, ControllerSpec, RobustnessStudy, robustness_study
from .. import bench
from ..reproduce import Context, Report, figure, fmt, pyplot, save_figure, table, target

GAMMA = 0.009
CS = (0.25, 0.5, 1.0)
#: what the thesis prints (section cited); compared, never used as input
THESIS = {
    "fig5": {"source": "thesis 2.5.2 (Fig. 5a)", "oclf_0.005": 393, "oclf_0.05": 40, "passive_0.005": 4,
             "passive_0.05": 0},
    "fig6": {"source": "thesis 2.5.2 (Fig. 6a)", "oclf1_0.005": 9, "oclf1_0.025": 40},
    "fig7": {"source": "thesis 2.5.2 (Fig. 7)", "c": 0.9, "eigenvalue": 0.32},
    "kuo": {"source": "thesis 3.5.1 (human data, Bhounsule 2014)", "speed": 0.41, "step_length": 0.73,
            "step_time": 1.78, "k": 2.11},
}


def _c_key(c: float) -> str:
    return f"{c:g}"


def _sigmas(ctx: Context, step_ups: bool = False) -> np.ndarray:
    if ctx.quick:
        return np.array([-0.03, -0.01, 0.0, 0.01, 0.03]) if step_ups else np.array([0.0, 0.005, 0.02, 0.05])
    return np.linspace(-0.05, 0.05, 11) if step_ups else np.linspace(0.0, 0.05, 11)


def _sizes(ctx: Context) -> tuple[int, int]:
    """(terrains, steps per terrain): the thesis's 10 x 400, or 3 x 100 with --quick."""
    return (3, 100) if ctx.quick else (10, 400)


def _study(ctx: Context, cycle, specs, step_ups: bool = False, tag: str = "rollouts",
           reading: str = "uniform") -> RobustnessStudy:
    n_terrains, n_steps = _sizes(ctx)
    if reading != "uniform":
        tag = f"{tag}-{reading}"
    with executor(ctx.workers, ctx.scheduler) as ex:
        return robustness_study(cycle, specs, _sigmas(ctx, step_ups), n_terrains=n_terrains, n_steps=n_steps,
                                seed=ctx.seed, step_ups=step_ups, executor=ex, directory=ctx.out / tag,
                                resume=ctx.resume, reading=reading)


#: a count read off a thesis figure is matched within this share of it, or FIG_STEPS steps
FIG_SHARE, FIG_STEPS = 0.25, 5


def _matches(thesis: float, got: float | None) -> bool:
    return got is not None and abs(got - thesis) <= max(FIG_SHARE * thesis, FIG_STEPS)


def _readings_verdict(per_reading: dict[str, list[tuple]], n_steps: int) -> tuple[list[str], str]:
    """(readings whose every compared count matches the thesis, sentence saying so from the data);
    rows are (label, sigma, thesis, stepmap, thesis capped at the run's ``n_steps``)."""
    worst = {r: max(abs(g - t) if g is not None else math.inf for *_, g, t in rows)
             for r, rows in per_reading.items()}
    ok = [r for r, rows in per_reading.items() if all(_matches(t, g) for *_, g, t in rows)]
    closest = min(worst, key=worst.get)
    if ok:
        text = f"Readings that reproduce every compared count (within {FIG_SHARE:.0%} or {FIG_STEPS} steps; the " \
               f"thesis's counts capped at {n_steps} steps): {', '.join(ok)}."
    else:
        misses = [f"{lab} at sigma = {s:g}: {fmt(g)} against {t:g}" for lab, s, _, g, t in per_reading[closest]
                  if not _matches(t, g)]
        text = (f"No reading reproduces every compared count (within {FIG_SHARE:.0%} or {FIG_STEPS} steps; the thesis's "
                f"counts capped at {n_steps} steps). The "
                f"closest is {closest} (largest difference {worst[closest]:.0f} steps); it misses "
                + "; ".join(misses) + ".")
    return ok, text


def _save_study(ctx: Context, study: RobustnessStudy, name: str, meta: dict):
    cols = {k: np.array([getattr(r, k) for r in study.rows]) for k in
            ("controller", "sigma", "steps_to_failure", "energy_per_step", "step_length", "max_torque", "hip_cot",
             "push_cot", "mean_abs_phi_minus", "mean_push")}
    return save_table(ctx.out / name, cols, {**meta, "seed": study.seed, "n_steps": study.n_steps})


def _panels(study: RobustnessStudy, labels, fields, path, titles, styles=None):
    plt = pyplot()
    fig, axes = plt.subplots(1, len(fields), figsize=(3.6 * len(fields), 3.2))
    for ax, f, title in zip(np.atleast_1d(axes), fields, titles):
        for lab in labels:
            ax.plot(study.sigmas, study.series(lab, f), (styles or {}).get(lab, "o-"), label=lab, ms=4)
        ax.set(xlabel="sigma (step height / l)", title=title)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=7)
    return save_figure(fig, path)


def _rows_json(study: RobustnessStudy, extra: dict | None = None) -> list[dict]:
    keys = ("controller", "sigma", "steps_to_failure", "energy_per_step", "step_length", "max_torque")
    out = []
    for r in study.rows:
        d = {k: getattr(r, k) for k in keys}
        if extra:
            d.update({k: getattr(r, k) for k in extra})
        d["failures"] = r.failures
        out.append(d)
    return out


def _oclf_specs(control: str = FOOT, **kw) -> list[ControllerSpec]:
    return [ControllerSpec("oclf", c, control=control, **kw) for c in CS]


# -- Fig. 3 ----------------------------------------------------------------------------------
def _basin_task(task) -> list[Basin]:
    cycles, specs, n_steps, points, tol = task
    return basins(cycles, specs, n_steps=n_steps, points=points, tol=tol)


@target("walker-basin", "Fig. 3: basin of attraction vs slope, passive and OCLF c = 0.25, 0.5, 1; area ratios")
def run_basin(ctx: Context) -> Report:
    gammas = np.linspace(0.002, 0.015, 4 if ctx.quick else 14)
    points, tol = (6, 2e-3) if ctx.quick else (8, 1e-4)
    specs = [ControllerSpec("passive")] + _oclf_specs()
    cycles = slope_cycles(gammas)
    chunks = [cycles[i::2] for i in range(2)] if len(cycles) > 1 else [cycles]
    with executor(ctx.workers, ctx.scheduler) as ex:
        parts = ex.map(_basin_task, [(ch, specs, 50, points, tol) for ch in chunks], desc="basins")
    merged = []
    for k, s in enumerate(specs):
        slices = sorted((sl for part in parts for sl in part[k].slices), key=lambda sl: sl.gamma)
        merged.append(Basin(s.label, slices))
    passive = merged[0]
    ratios = {_c_key(c): b.area / passive.area for c, b in zip(CS, merged[1:])}

    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.4), sharey=True)
    g = passive.gammas
    for ax, c, b in zip(axes, CS, merged[1:]):
        ax.fill_between(g, [s.lower for s in b.slices], [s.upper for s in b.slices], color="0.7", label=f"OCLF c={c:g}")
        ax.fill_between(g, [s.lower for s in passive.slices], [s.upper for s in passive.slices], color="white",
                        edgecolor="k", lw=0.6, label="passive")
        ax.plot(g, [s.theta_dot_0 for s in passive.slices], "r--", lw=1, label="passive cycle")
        ax.set(xlabel="slope gamma (rad)", title=f"c = {c:g}")
    axes[0].set_ylabel("mid-stance theta_dot_k")
    axes[0].legend(fontsize=7, loc="lower left")
    fig_path = save_figure(fig, ctx.out / "basin.png")
    rows = [(b.controller, sl.gamma, sl.theta_dot_0, sl.lower, sl.upper, sl.width) for b in merged for sl in b.slices]
    csv = save_table(ctx.out / "basin", {"controller": np.array([r[0] for r in rows]),
                                          **{k: np.array([r[i + 1] for r in rows]) for i, k in
                                             enumerate(("gamma", "theta_dot_0", "lower", "upper", "width"))}},
                     {"n_steps": 50, "points": points, "tol": tol, "gammas": gammas.tolist()})
    md = [f"Basin = the mid-stance rates from which {50} steps complete (swing state at mid-stance kept at the "
          f"passive cycle's), ends bracketed to {tol:g} with {points} rates per side and round.  Slope range "
          f"{gammas.min():g} to {gammas.max():g} rad ({gammas.size} slopes; the thesis does not state its range); "
          f"the passive period-one cycle's largest |multiplier| there is {max(abs(c.multipliers[0]) for c in cycles):.3f}.",
          "",
          table(["controller", "area (integral of width d gamma)", "ratio to passive", "thesis"],
                [(b.controller, b.area, b.area / passive.area, "withheld; 'an order of magnitude'" if i else "—")
                 for i, b in enumerate(merged)], 4),
          "", "Thesis: the OCLF basin is about an order of magnitude larger, largest for c = 0.25 and smallest "
          "for c = 1.", "", figure(fig_path, "Fig. 3: basins (gray: OCLF, white: passive)")]
    data = {"ratios": ratios, "areas": {b.controller: b.area for b in merged},
            "slope_range": [float(gammas.min()), float(gammas.max())],
            "slices": [{"controller": r[0], "gamma": r[1], "theta_dot_0": r[2], "lower": r[3], "upper": r[4]}
                       for r in rows]}
    return Report("walker-basin", "Basins of attraction of the simplest walker (Fig. 3)", "\n".join(md), data,
                  [fig_path, csv])


# -- Fig. 4 ----------------------------------------------------------------------------------
def _converge(cycle, controllers, start: float, n_steps: int):
    out = {}
    for label, ctl in controllers.items():
        x0 = np.array([[start, cycle.state["phi"], cycle.state["phi_dot"]]])
        roll = rollout(ctl.F, ctl, x0, n_steps, parameters=ctl.parameters())
        out[label] = (roll.states[0, :, 0], roll.failure[0], roll.steps_to_failure[0])
    return out


def _rates(traj: np.ndarray, theta_dot_0: float) -> np.ndarray:
    d = np.abs(traj - theta_dot_0)
    keep = (d[:-1] > 1e-6) & np.isfinite(d[1:])
    return d[1:][keep] / d[:-1][keep]


@target("walker-convergence", "Fig. 4: theta_dot from -0.5 at gamma = 0.009, OCLF c = 0.25, 0.5, 1 and passive")
def run_convergence(ctx: Context) -> Report:
    cycle = passive_cycle()
    n = 12
    ctls = {"passive": PassiveController(cycle), **{f"oclf-{c:g}": OCLFController(cycle, c) for c in CS}}
    res = _converge(cycle, ctls, -0.5, n)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for label, (traj, fail, steps) in res.items():
        ax.plot(np.arange(traj.size), traj, "o-" if label != "passive" else "x:", ms=4, label=label)
    ax.axhline(cycle.state["theta_dot"], color="k", lw=0.6)
    ax.set(xlabel="step k", ylabel="mid-stance theta_dot_k", title="gamma = 0.009, theta_dot_0 = -0.5")
    ax.legend(fontsize=8)
    fig_path = save_figure(fig, ctx.out / "convergence.png")
    rows, ratios = [], {}
    for c in CS:
        r = _rates(res[f"oclf-{c:g}"][0], cycle.state["theta_dot"])
        ratios[_c_key(c)] = float(r.mean()) if r.size else 0.0
        first = res[f"oclf-{c:g}"][0]
        within = np.nonzero(np.abs(first - cycle.state["theta_dot"]) < 1e-6)[0]
        rows.append((f"oclf-{c:g}", math.sqrt(1 - c), ratios[_c_key(c)], float(r.max() - r.min()) if r.size else 0.0,
                     str(int(within[0])) if within.size else "—"))
    pas = res["passive"]
    csv = save_table(ctx.out / "convergence", {label: traj for label, (traj, _, _) in res.items()},
                     {"gamma": GAMMA, "start": -0.5})
    md = ["Rollouts of the controlled step map (inner loop on) from theta_dot_k = -0.5, the swing state at "
          "mid-stance at the cycle's.  Eq 2.17 asks |Delta_{k+1}| / |Delta_k| = sqrt(1 - c).", "",
          table(["controller", "sqrt(1 - c)", "mean measured ratio", "spread of the ratio", "steps to 1e-6"], rows, 6),
          "", f"Passive walker from -0.5: {'fails' if pas[1] else 'survives'} after {pas[2]} steps "
          "(its basin at this slope is much narrower, Fig. 3).", "", figure(fig_path, "Fig. 4: rate of stabilization")]
    data = {"trajectories": {k: v[0].tolist() for k, v in res.items()}, "ratios": ratios,
            "passive_steps": int(pas[2])}
    return Report("walker-convergence", "Rate of stabilization of the OCLF (Fig. 4)", "\n".join(md), data,
                  [fig_path, csv])


# -- Figs. 5-7 -------------------------------------------------------------------------------
FIG5_FIELDS = ("steps_to_failure", "energy_per_step", "step_length", "max_torque")
FIG5_TITLES = ("(a) steps to failure", "(b) hip work per step (m g l)", "(c) step length (l)",
               "(d) max |torque| (m g l)")


def _at(study, label, sigma, field="steps_to_failure"):
    try:
        return getattr(study.row(label, sigma), field)
    except ValueError:
        return None


@target("walker-robustness", "Fig. 5: steps to failure, energy, step length, torque on random step-downs")
def run_robustness(ctx: Context) -> Report:
    cycle = passive_cycle()
    specs = [ControllerSpec("passive")] + _oclf_specs()
    labels = [s.label for s in specs]
    th = THESIS["fig5"]
    t0 = time.perf_counter()
    studies = {r: _study(ctx, cycle, specs, reading=r) for r in TERRAIN_READINGS}
    seconds = time.perf_counter() - t0
    study = studies["uniform"]
    fig_path = _panels(study, labels, FIG5_FIELDS, ctx.out / "robustness.png", FIG5_TITLES)
    csv = _save_study(ctx, study, "robustness", {"gamma": GAMMA})
    n_terrains, n_steps = _sizes(ctx)
    compared = {}
    for reading, st in studies.items():
        thesis = {(lab, s): th[f"{'passive' if lab == 'passive' else 'oclf'}_{s:g}"] for lab in labels for s in (0.005, 0.05)}
        compared[reading] = [(lab, s, t, _at(st, lab, s), min(t, n_steps)) for (lab, s), t in thesis.items()]
    reproducing, verdict = _readings_verdict(compared, n_steps)
    plt = pyplot()
    fig, axes = plt.subplots(1, len(studies), figsize=(3.6 * len(studies), 3.2), sharey=True)
    for ax, (reading, st) in zip(np.atleast_1d(axes), studies.items()):
        for lab in labels:
            ax.plot(st.sigmas, st.series(lab, "steps_to_failure"), "o-", ms=4, label=lab)
        ax.plot([0.005, 0.05], [th["oclf_0.005"], th["oclf_0.05"]], "k*", ms=9, label="thesis OCLF")
        ax.plot([0.005, 0.05], [th["passive_0.005"], th["passive_0.05"]], "kx", ms=8, label="thesis passive")
        ax.set(xlabel="sigma", title=f"steps to failure: {reading}")
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=7)
    readings_path = save_figure(fig, ctx.out / "robustness_readings.png")
    fails = lambda r: ", ".join(f"{k} {v}" for k, v in r.failures.items())
    md = [f"{n_terrains} terrains x {n_steps} steps per sigma (seed {ctx.seed}), every controller on the same "
          "terrains.  Readings of 'random step heights of maximum height sigma' (walker_robustness): "
          "uniform (h uniform on [0, sigma]), difference (terrain heights uniform on [0, sigma], h the "
          "difference of consecutive heights, so also step-ups), half_normal (h = |N(0, sigma)|).  Failure "
          "conditions (falling backwards, eq 2.10) are checked at every integration state of the step, "
          "the inner loop's included, in every reading.  A hip-torque bound is not tried: neither the "
          "thesis nor the model declares one (the largest torques are in the table).  "
          f"Sweep time {seconds:.1f} s.", "",
          table(["reading", "controller", "sigma", "thesis steps to failure", "stepmap", f"thesis capped at {n_steps}"],
                [(reading, *row) for reading, rows in compared.items() for row in rows], 3), "", verdict, "",
          table(["reading", "controller", "sigma", "steps", "hip work / step", "step length", "max torque",
                 "failures"],
                [(reading, r.controller, r.sigma, r.steps_to_failure, r.energy_per_step, r.step_length,
                  r.max_torque, fails(r)) for reading, st in studies.items() for r in st.rows], 4), ""]
    nominal = [r.energy_per_step for r in study.rows if r.controller != "passive" and r.sigma == 0]
    if nominal and min(nominal) > 0:
        md += ["The nominal controlled step does hip work even at sigma = 0 "
               f"({min(nominal):.3g} to {max(nominal):.3g} m g l per step): the cubic swing trajectories of 2.4.3 "
               "are not the passive swing (the thesis calls the nominal cycle passive).", ""]
    md += [figure(fig_path, "Fig. 5: robustness to step-downs (uniform reading)"), "",
           figure(readings_path, "Steps to failure under each reading, the thesis's counts as stars and crosses")]
    data = {"rows": _rows_json(study), "seconds": seconds, "thesis": th,
            "readings": {r: _rows_json(st) for r, st in studies.items()},
            "compared": {r: [list(row) for row in rows] for r, rows in compared.items()},
            "reproducing_readings": reproducing}
    return Report("walker-robustness", "Robustness of the OCLF-controlled simplest walker (Fig. 5)", "\n".join(md),
                  data, [fig_path, readings_path, csv])


@target("walker-model-error", "Fig. 6: the OCLF believes gamma = 0.01 while the slope is 0.009")
def run_model_error(ctx: Context) -> Report:
    cycle = passive_cycle()
    specs = _oclf_specs(belief=(("gamma", 0.01),))
    labels = [s.label for s in specs]
    studies = {r: _study(ctx, cycle, specs, tag="rollouts-model-error", reading=r) for r in TERRAIN_READINGS}
    study = studies["uniform"]
    fig_path = _panels(study, labels, ("steps_to_failure", "energy_per_step", "max_torque"),
                       ctx.out / "model_error.png", (FIG5_TITLES[0], FIG5_TITLES[1], FIG5_TITLES[3]))
    csv = _save_study(ctx, study, "model_error", {"gamma": GAMMA, "believed_gamma": 0.01})
    th = THESIS["fig6"]
    delta = belief_shortfall(cycle, 0.01)
    # e_{k+1} = sqrt(1 - c) e_k + delta near the cycle: the error settles at delta / (1 - sqrt(1 - c))
    settled = {c: delta / (1 - math.sqrt(1 - c)) for c in CS}
    # the thesis's ordering: dead-beat (c = 1) falls far sooner than c = 0.25, 0.5 (Fig. 6a)
    rough = [s for s in study.sigmas if s > 0]
    ordering = {}
    for reading, st in studies.items():
        mean = {lab: float(np.mean([st.row(lab, s).steps_to_failure for s in rough])) for lab in labels}
        ordering[reading] = {"mean_steps": mean, "fewest": [lab for lab in labels if mean[lab] == min(mean.values())],
                             "thesis_order": bool(mean["oclf-1"] < min(mean["oclf-0.25"], mean["oclf-0.5"]))}
    same = [r for r, o in ordering.items() if o["thesis_order"]]
    order_text = ("Readings with the thesis's ordering (oclf-1 fewest steps over sigma > 0): "
                  + (", ".join(same) if same else "none") + ".  Fewest steps per reading: "
                  + "; ".join(f"{r}: {' = '.join(o['fewest'])}" for r, o in ordering.items()) + ".")
    fastest = min(settled, key=settled.get)
    md = ["The controller's energy map uses gamma = 0.01 (10 % high); the walker and its inner loop use 0.009.  "
          "Terrain readings as in walker-robustness.", "",
          f"The believed slope promises more energy than the step gains, so each step falls short of the OCLF's "
          f"target by about delta = {delta:.5f} in theta_dot (one dead-beat step from the fixed point, theta_dot0 = "
          f"{cycle.state['theta_dot']:.5f}).  The OCLF keeps a share sqrt(1 - c) of the error, so the error settles "
          "near delta / (1 - sqrt(1 - c)): " + ", ".join(f"{v:.4f} for c = {c:g}" for c, v in settled.items())
          + f"; the smallest settled error is at c = {fastest:g}.", "",
          order_text, "",
          table(["reading", "quantity", "thesis", "stepmap"],
                [(r, "oclf-1 steps at sigma = 0.005", th["oclf1_0.005"], _at(st, "oclf-1", 0.005))
                 for r, st in studies.items()]
                + [(r, "oclf-1 steps at sigma = 0.025", th["oclf1_0.025"], _at(st, "oclf-1", 0.025))
                   for r, st in studies.items()]
                + [(r, "mean steps over sigma > 0 (oclf-0.25, oclf-0.5, oclf-1)", "c = 1 fewest",
                    ", ".join(f"{ordering[r]['mean_steps'][lab]:.1f}" for lab in labels)) for r in studies], 3), "",
          table(["reading", "controller", "sigma", "steps", "hip work / step", "max torque", "failures"],
                [(rd, r.controller, r.sigma, r.steps_to_failure, r.energy_per_step, r.max_torque,
                  ", ".join(f"{k} {v}" for k, v in r.failures.items())) for rd, st in studies.items() for r in st.rows],
                4), "",
          figure(fig_path, "Fig. 6: sensitivity to the model error (uniform reading)")]
    data = {"rows": _rows_json(study), "believed_gamma": 0.01, "gamma": GAMMA, "thesis": th,
            "shortfall_per_step": delta, "settled_error": {f"{c:g}": v for c, v in settled.items()},
            "readings": {r: _rows_json(st) for r, st in studies.items()}, "ordering": ordering}
    return Report("walker-model-error", "OCLF with a model error in the slope (Fig. 6)", "\n".join(md), data,
                  [fig_path, csv])


@target("walker-eigen", "Fig. 7: OCLF against the eigenvalue controller at c = 0.9 (both A's)")
def run_eigen(ctx: Context) -> Report:
    cycle = passive_cycle()
    c = THESIS["fig7"]["c"]
    specs = [ControllerSpec("oclf", c), ControllerSpec("eigen", c, A="energy"), ControllerSpec("eigen", c, A="passive")]
    study = _study(ctx, cycle, specs, tag="rollouts-eigen")
    labels = [s.label for s in specs]
    fig_path = _panels(study, labels, FIG5_FIELDS, ctx.out / "eigen.png", FIG5_TITLES)
    csv = _save_study(ctx, study, "eigen", {"gamma": GAMMA, "c": c})
    gains, laws = [], {"oclf-0.9": OCLFController(cycle, c)}
    for A in ("energy", "passive"):
        e = EigenvalueController(cycle, c, A=A)
        laws[f"eigen-0.9-A{A}"] = e
        gains.append((f"A = {A}", e.A, e.B, e.K, abs(closed_loop_multipliers(e)[0])))
    oclf_mult = abs(closed_loop_multipliers(laws["oclf-0.9"])[0])
    # the control laws themselves: phi^- against the measured rate (the mechanism of Fig. 7c)
    grid = np.linspace(-0.6, -0.03, 58)
    X = np.c_[grid, np.full(grid.size, cycle.state["phi"]), np.full(grid.size, cycle.state["phi_dot"])]
    law = {lab: ctl(X)[:, 0] for lab, ctl in laws.items()}
    fast = grid < cycle.state["theta_dot"] - 0.1
    longer = {lab: bool(np.mean(law[lab][fast] < law["oclf-0.9"][fast]) > 0.5) for lab in labels[1:]}
    rough = [s for s in study.sigmas if s > 0]
    verdict = {}
    for lab in labels[1:]:
        diff = {f: np.nanmean([getattr(study.row(lab, s), f) - getattr(study.row(labels[0], s), f) for s in rough])
                for f in FIG5_FIELDS}
        verdict[lab] = {"longer_steps_when_fast": longer[lab], "longer_mean_step_on_terrain": bool(diff["step_length"] > 0),
                        "more_hip_work": bool(diff["energy_per_step"] > 0), "more_torque": bool(diff["max_torque"] > 0),
                        "steps_to_failure_difference": float(diff["steps_to_failure"])}
    matches = [lab for lab in labels[1:] if longer[lab]]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for lab, v in law.items():
        ax.plot(grid, v, label=lab)
    ax.axvline(cycle.state["theta_dot"], color="k", lw=0.5)
    ax.set(xlabel="measured theta_dot_k", ylabel="phi^- commanded (rad)", title="control laws, c = 0.9")
    ax.legend(fontsize=7)
    law_path = save_figure(fig, ctx.out / "eigen_laws.png")
    md = [f"c = {c:g}: the OCLF asks for |Delta_{{k+1}}| = sqrt(1 - c) |Delta_k| = {math.sqrt(1 - c):.4f} "
          f"(thesis: 0.32).  B = dF/dphi^- of the energy map; A either from the same energy map (the controlled "
          "walker's own linearisation) or the (0,0) entry of the full passive map (the thesis's A = 0.3711).", "",
          table(["eigenvalue controller", "A", "B", "K", "closed-loop eigenvalue of the controlled walker"], gains, 4),
          "", f"The OCLF's own linearised eigenvalue: {oclf_mult:.4f}.", "",
          table(["controller", "longer steps than the OCLF when fast", "longer mean step on terrain",
                 "more hip work", "more torque", "mean difference in steps to failure"],
                [(lab, *v.values()) for lab, v in verdict.items()], 3), "",
          "Fig. 7 (text): 'the linearization leads the eigenvalue-based controller to over correct by taking longer "
          "than ideal steps' (7c), with similar robustness, more energy and more torque.  The control law that takes "
          f"longer steps than the OCLF for fast walkers (theta_dot_k < theta_dot_0 - 0.1): {', '.join(matches) or 'neither'}"
          f".  With the thesis's printed A = 0.3711 and B = -0.4026 the gain is K = {gains[1][3]:.3f}, its controlled "
          f"walker's eigenvalue {gains[1][4]:.2f} (not {math.sqrt(1 - c):.2f}); with the energy-map A = "
          f"{gains[0][1]:.4f} it is K = {gains[0][3]:.3f} and the eigenvalue {gains[0][4]:.2f}.", "",
          table(["controller", "sigma", "steps", "hip work / step", "step length", "max torque"],
                [(r.controller, r.sigma, r.steps_to_failure, r.energy_per_step, r.step_length, r.max_torque)
                 for r in study.rows], 4), "", figure(fig_path, "Fig. 7: OCLF vs eigenvalue-based control, c = 0.9"),
          "", figure(law_path, "The three control laws: phi^- against the measured mid-stance rate")]
    data = {"rows": _rows_json(study), "gains": [{"A_variant": g[0], "A": g[1], "B": g[2], "K": g[3],
                                                   "closed_loop_eigenvalue": g[4]} for g in gains],
            "oclf_eigenvalue": oclf_mult, "fig7_checks": verdict, "fig7_matches": matches,
            "laws": {"theta_dot": grid.tolist(), **{k: v.tolist() for k, v in law.items()}}}
    return Report("walker-eigen", "OCLF against the eigenvalue-based controller (Fig. 7)", "\n".join(md), data,
                  [fig_path, law_path, csv])


# -- ch. 3 -------------------------------------------------------------------------------------
@target("kuo-nominal", "3.5.1: the Kuo walker's passive-swing cycle at speed 0.41, k = 2.11 (and Fig. 9)")
def run_kuo_nominal(ctx: Context) -> Report:
    cyc = kuo_nominal_cycle(THESIS["kuo"]["speed"], THESIS["kuo"]["k"])
    if not cyc.converged:
        raise RuntimeError(f"kuo-nominal: the cycle did not converge ({cyc.status})")
    o = cyc.outputs
    th = THESIS["kuo"]
    ctls = {f"oclf-{c:g}": OCLFController(cyc, c) for c in CS}
    res = _converge(cyc, ctls, -0.7, 10)
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for label, (traj, _, _) in res.items():
        ax.plot(np.arange(traj.size), traj, "o-", ms=4, label=label)
    ax.axhline(cyc.state["theta_dot"], color="k", lw=0.6)
    ax.set(xlabel="step k", ylabel="mid-stance theta_dot_k", title="Kuo walker, foot placement, from -0.7")
    ax.legend(fontsize=8)
    fig_path = save_figure(fig, ctx.out / "kuo_convergence.png")
    csv = save_table(ctx.out / "kuo_nominal", {"quantity": np.array(["theta_dot", "phi", "phi_dot", "phi_minus", "P",
                                                                     "step_length", "step_time", "speed"]),
                                               "value": np.array([cyc.state["theta_dot"], cyc.state["phi"],
                                                                  cyc.state["phi_dot"], cyc.controls["phi_minus"],
                                                                  cyc.controls["P"], o["step_length"], o["step_time"],
                                                                  o["speed"]])}, {"k": th["k"]})
    family_rows, family_path = _kuo_family(ctx, cyc)
    md = ["Passive leg swing (hip torque off), hip spring k = 2.11, solved for (theta_dot, phi, phi_dot, P) with "
          "F(x, P) = x and speed = step length / step time = 0.41 (mid-stance to mid-stance).", "",
          _family_text(family_rows, cyc), "",
          table(["speed", "theta_dot0", "phi0", "phi_dot0", "P0", "phi^-", "step length", "step time",
                 "largest |multiplier|"], [tuple(r.values()) for r in family_rows], 6), "",
          figure(family_path, "The family of passive-swing cycles near the nominal (star)"), "",
          table(["quantity", "thesis", "stepmap"],
                [("mid-stance theta_dot_0", "withheld", cyc.state["theta_dot"]),
                 ("mid-stance phi_0", "withheld", cyc.state["phi"]),
                 ("mid-stance phi_dot_0", "withheld", cyc.state["phi_dot"]),
                 ("push-off P_0 (M sqrt(g l))", "withheld", cyc.controls["P"]),
                 ("foot placement phi_0^- (rad)", "withheld", cyc.controls["phi_minus"]),
                 ("speed", th["speed"], o["speed"]), ("step length (l)", th["step_length"], o["step_length"]),
                 ("step time (sqrt(l/g))", th["step_time"], o["step_time"]),
                 ("hip work per step", "0 (passive swing)", o["hip_work"]),
                 ("push-off work per step P^2/2 (M g l)", "—", o["push_off_work"]),
                 ("largest |multiplier|", "—", abs(cyc.multipliers[0]))], 4), "",
          "The thesis quotes the human step length 0.73 and time 1.78 (= 0.73 / 0.41); the model's cycle at that "
          "speed has the step length and time above.", "",
          figure(fig_path, "Fig. 9: foot-placement OCLF from theta_dot = -0.7")]
    data = {"family": family_rows,
            "state": cyc.state, "controls": {"phi_minus": cyc.controls["phi_minus"], "P": cyc.controls["P"]},
            "step_length": o["step_length"], "step_time": o["step_time"], "speed": o["speed"],
            "hip_work": o["hip_work"], "multipliers": [abs(v) for v in cyc.multipliers], "thesis": th,
            "convergence": {k: v[0].tolist() for k, v in res.items()}}
    return Report("kuo-nominal", "Nominal cycle of the Kuo walker (3.5.1)", "\n".join(md), data,
                  [fig_path, family_path, csv])


KUO_FAMILY_FIELDS = ("theta_dot0", "phi0", "phi_dot0", "P0", "phi_minus", "step_length", "step_time")


def _kuo_family(ctx: Context, nominal) -> tuple[list[dict], object]:
    """The passive-swing cycles at speeds within 10 % of the nominal's (F(x, P) = x has one free
    parameter: three equations in theta_dot, phi, phi_dot, P), as rows and a figure."""
    speed0 = THESIS["kuo"]["speed"]
    rows = []
    for v in speed0 * (1 + np.linspace(-0.1, 0.1, 5 if ctx.quick else 9)):
        c = nominal if np.isclose(v, speed0) else kuo_nominal_cycle(float(v), THESIS["kuo"]["k"])
        if not c.converged:
            continue
        rows.append({"speed": c.outputs["speed"], "theta_dot0": c.state["theta_dot"], "phi0": c.state["phi"],
                     "phi_dot0": c.state["phi_dot"], "P0": c.controls["P"], "phi_minus": c.controls["phi_minus"],
                     "step_length": c.outputs["step_length"], "step_time": c.outputs["step_time"],
                     "max_multiplier": float(abs(c.multipliers[0]))})
    plt = pyplot()
    fig, axes = plt.subplots(1, len(KUO_FAMILY_FIELDS), figsize=(2.6 * len(KUO_FAMILY_FIELDS), 2.8))
    v = [r["speed"] for r in rows]
    nom = min(rows, key=lambda r: abs(r["speed"] - speed0))
    for ax, f in zip(axes, KUO_FAMILY_FIELDS):
        ax.plot(v, [r[f] for r in rows], "o-", ms=3)
        ax.plot([nom["speed"]], [nom[f]], "r*", ms=9)
        ax.set(xlabel="speed", title=f)
        ax.grid(alpha=0.3)
    return rows, save_figure(fig, ctx.out / "kuo_family.png")


def _family_text(rows: list[dict], nominal) -> str:
    """What selects the nominal member, from the family's numbers."""
    phi = np.array([r["phi0"] for r in rows])
    text = (f"F(x, P) = x alone has a one-parameter family of solutions ({len(rows)} members shown, speeds "
            f"{min(r['speed'] for r in rows):.3f} to {max(r['speed'] for r in rows):.3f}); the condition speed = "
            f"{THESIS['kuo']['speed']} selects the nominal member.")
    if np.abs(phi).max() < 1e-8:
        text += (f"  phi0 vanishes along the whole family (largest |phi0| {np.abs(phi).max():.1e}): the swing leg "
                 "passes the stance leg at mid-stance in every member, so phi0 = 0 selects nothing.")
    else:
        text += (f"  phi0 varies along the family ({phi.min():.2e} to {phi.max():.2e}); the nominal's is "
                 f"{nominal.state['phi']:.2e}.")
    lengths = [r["step_length"] for r in rows]
    text += (f"  Step length runs from {min(lengths):.4f} to {max(lengths):.4f} over these members (the thesis's human "
             f"value {THESIS['kuo']['step_length']} is "
             + ("inside" if min(lengths) <= THESIS["kuo"]["step_length"] <= max(lengths) else "outside")
             + " that range).")
    return text


def _nominal_hip_cot(study: RobustnessStudy) -> str:
    """What the hip COT is at sigma = 0, from the study."""
    at0 = [r.hip_cot for r in study.rows if r.sigma == 0]
    if not at0:
        return ""
    if max(at0) > 0:
        return (f"Here the hip COT at sigma = 0 is {min(at0):.3g} to {max(at0):.3g}: the cubic swing trajectories do hip "
                "work even on the nominal cycle.")
    return "Here the hip COT at sigma = 0 is zero as well."


@target("kuo-robustness", "Figs. 10-13: foot placement vs push-off OCLF on step-ups and step-downs")
def run_kuo_robustness(ctx: Context) -> Report:
    cyc = kuo_nominal_cycle(THESIS["kuo"]["speed"], THESIS["kuo"]["k"])
    if not cyc.converged:
        raise RuntimeError(f"kuo-robustness: the nominal cycle did not converge ({cyc.status})")
    specs = _oclf_specs(FOOT) + _oclf_specs(PUSH)
    study = _study(ctx, cyc, specs, step_ups=True, tag="rollouts-kuo")
    foot = [s.label for s in specs[:3]]
    push = [s.label for s in specs[3:]]
    paths = []
    for name, field, title in (("fig10_steps", "steps_to_failure", "steps to failure"),
                               ("fig12_hip_cot", "hip_cot", "hip COT (hip work / distance)"),
                               ("fig13_push_cot", "push_cot", "push-off COT (P^2/2 / distance)")):
        plt = pyplot()
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.3), sharey=True)
        for ax, labs, strat in ((axes[0], foot, "foot placement, P = P_0"), (axes[1], push, "push-off, phi^- = phi_0^-")):
            for lab in labs:
                ax.plot(study.sigmas, study.series(lab, field), "o-", ms=4, label=lab)
            ax.set(xlabel="sigma (< 0: step up)", title=f"{title}: {strat}")
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
        paths.append(save_figure(fig, ctx.out / f"{name}.png"))
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.3))
    for lab in foot:
        axes[0].plot(study.sigmas, study.series(lab, "mean_abs_phi_minus"), "o-", ms=4, label=lab)
    for lab in push:
        axes[1].plot(study.sigmas, study.series(lab, "mean_push"), "o-", ms=4, label=lab)
    axes[0].set(xlabel="sigma", title="mean |phi^-| (foot placement)")
    axes[1].set(xlabel="sigma", title="mean P (push-off)")
    for ax in axes:
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    paths.insert(1, save_figure(fig, ctx.out / "fig11_controls.png"))
    csv = _save_study(ctx, study, "kuo_robustness", {"k": THESIS["kuo"]["k"], "speed": THESIS["kuo"]["speed"]})
    n_terrains, n_steps = _sizes(ctx)
    md = [f"{n_terrains} terrains x {n_steps} steps per sigma (seed {ctx.seed}); h uniform on [0, sigma] for "
          "sigma > 0 (step-downs) and [sigma, 0] for sigma < 0 (step-ups), one sign per run as in 3.6.", "",
          table(["controller", "sigma", "steps", "mean |phi^-|", "mean P", "hip COT", "push COT", "failures"],
                [(r.controller, r.sigma, r.steps_to_failure, r.mean_abs_phi_minus, r.mean_push, r.hip_cot, r.push_cot,
                  ", ".join(f"{k} {v}" for k, v in r.failures.items())) for r in study.rows], 4), "",
          "Thesis (3.5.3): similar steps to failure for both strategies and all c (no actuator limits); a steeper "
          "drop for step-ups than step-downs; hip COT zero at sigma = 0 (the nominal swing is passive).  "
          + _nominal_hip_cot(study), ""] + \
        [figure(p, cap) for p, cap in zip(paths, ("Fig. 10: steps to failure", "Fig. 11: control actions",
                                                 "Fig. 12: hip cost of transport", "Fig. 13: push-off cost of transport"))]
    extra = ("mean_abs_phi_minus", "mean_push", "hip_cot", "push_cot")
    data = {"rows": _rows_json(study, extra), "nominal": cyc.as_json()}
    return Report("kuo-robustness", "Foot placement and push-off control of the Kuo walker (Figs. 10-13)",
                  "\n".join(md), data, paths + [csv])


# -- benchmarks --------------------------------------------------------------------------------
def bench_fig5_sweep(quick: bool) -> dict:
    """The Fig. 5 sweep (10 terrains x 400 steps x 11 sigmas x 4 controllers; --quick: 3 x 100)."""
    cycle = passive_cycle()
    specs = [ControllerSpec("passive")] + _oclf_specs()
    n_terrains, n_steps = (3, 100) if quick else (10, 400)
    sig = np.linspace(0, 0.05, 11)
    robustness_study(cycle, specs[:1], sig[:1], n_terrains=1, n_steps=2)          # warm up / compile
    t0 = time.perf_counter()
    with executor() as ex:
        robustness_study(cycle, specs, sig, n_terrains=n_terrains, n_steps=n_steps, seed=0, executor=ex)
    par = time.perf_counter() - t0
    t0 = time.perf_counter()
    st = robustness_study(cycle, specs, sig, n_terrains=n_terrains, n_steps=n_steps, seed=0,
                          controllers_per_task=len(specs))
    one = time.perf_counter() - t0
    steps = int(st.episodes["steps"].sum())
    return {"fig5_sweep_size": f"{n_terrains}x{n_steps}x{sig.size}x{len(specs)}", "fig5_sweep_s_executor": par,
            "fig5_sweep_s_one_batch": one, "fig5_sweep_steps_taken": steps}


def bench_controlled_step(quick: bool) -> dict:
    """One controlled simplest-walker step (inner loop on) beside the same step with solve_ivp."""
    from ...optim.core import reference

    cycle = passive_cycle()
    ctl = OCLFController(cycle, 0.5)
    x = np.array([-0.2, cycle.state["phi"], cycle.state["phi_dot"]])
    u = ctl(x[None, :])[0]
    p = ctl.parameters(h=0.01)
    ctl.F(x, u, p)
    n = 300 if quick else 2000
    t0 = time.perf_counter()
    for _ in range(n):
        ctl.F(x, u, p)
    single = n / (time.perf_counter() - t0)
    n_ref = 10 if quick else 40
    t0 = time.perf_counter()
    for _ in range(n_ref):
        reference.controlled_walker_step(*x, u[0], cycle.state["phi"], cycle.state["phi_dot"], h=0.01,
                                         rtol=1e-10, atol=1e-12)
    ref = n_ref / (time.perf_counter() - t0)
    return {"controlled_walker_steps_per_s": single, "scipy_controlled_walker_steps_per_s": ref,
            "controlled_walker_over_scipy": single / ref}


bench.EXTRA.extend([bench_fig5_sweep, bench_controlled_step])
