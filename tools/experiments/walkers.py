"""``stepmap reproduce walker-* / kuo-*``: the experiments of thesis ch. 2 (simplest walker) and
ch. 3 (Kuo walker), as thin reports over ``stepmap.optim.control.walker_control``,
``stepmap.optim.studies.walker_robustness`` and ``stepmap.optim.studies.basin``.

Units: hip torque and hip work in m g l (the only finite scaling as m/M -> 0; the thesis writes
M g l), push-off in M sqrt(g l) and its work in M g l, time in sqrt(l / g), lengths in l.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from ...failures import Failure
from ...optim.studies.basin import Basin, basins, slope_cycles
from ...optim.infra.parallel import executor
from ...optim.studies.robustness import rollout
from ...optim.infra.store import save_table
from ...optim.control.walker_control import (FOOT, PUSH, EigenvalueController, NominalCycle, OCLFController,
                                             PassiveController, belief_shortfall, closed_loop_multipliers,
                                             kuo_cycle_family, kuo_nominal_cycle, passive_cycle)
from ...optim.studies.walker_robustness import TERRAIN_READINGS, ControllerSettings, RobustnessStudy, robustness_study
from ..bench import benchmark
from ..comparison import claim, compare, rows_json, thesis_numbers
from ..reproduce import Context, Report, figure, fmt, pyplot, renders, save_figure, table, target

GAMMA = 0.009
CS = (0.25, 0.5, 1.0)
#: what the thesis prints (section cited); compared, never used as input
THESIS = {
    "fig5": {"source": "thesis 2.5.2 (Fig. 5a)", "oclf_0.005": 393, "oclf_0.05": 40, "passive_0.005": 4,
             "passive_0.05": 0},
    "fig6": {"source": "thesis 2.5.2 (Fig. 6a)", "oclf1_0.005": 9, "oclf1_0.025": 40},
    "fig7": {"source": "thesis 2.5.2 (Fig. 7)", "c": 0.9, "eigenvalue": 0.32, "A": 0.3711, "B": -0.4026},
    "kuo": {"source": "thesis 3.5.1 (human data, Bhounsule 2014)", "speed": 0.41, "step_length": 0.73,
            "step_time": 1.78, "k": 2.11},
}


def _c_key(c: float) -> str:
    return f"{c:g}"


def _sigmas(ctx: Context, step_ups: bool = False) -> np.ndarray:
    """The sigma grid: with --quick the sigmas the thesis prints counts at (0.005, 0.025, 0.05)
    and 0; step-ups and step-downs of the Kuo walker on 5 values."""
    if ctx.quick:
        return np.array([-0.03, -0.01, 0.0, 0.01, 0.03]) if step_ups else np.array([0.0, 0.005, 0.025, 0.05])
    return np.linspace(-0.05, 0.05, 11) if step_ups else np.linspace(0.0, 0.05, 11)


def _sizes(ctx: Context, short: bool = False) -> tuple[int, int]:
    """(terrains, steps per terrain): the thesis's 10 x 400, or 3 x 400 with --quick (the
    thesis's counts reach 393 steps); ``short``: 3 x 100 with --quick, for a study whose thesis
    statements are not counts of steps (Fig. 7)."""
    return (3, 100 if short else 400) if ctx.quick else (10, 400)


def _run_sizes(ctx: Context, step_ups: bool = False, short: bool = False) -> dict:
    n_terrains, n_steps = _sizes(ctx, short)
    return {"terrains": n_terrains, "steps per terrain": n_steps,
            "sigmas": ", ".join(f"{v:g}" for v in _sigmas(ctx, step_ups))}


def _study(ctx: Context, cycle, specs, step_ups: bool = False, tag: str = "rollouts",
           reading: str = "uniform", short: bool = False) -> dict:
    """The robustness study of ``specs`` at the target's sizes, as JSON-able data (:func:`_study_json`)."""
    n_terrains, n_steps = _sizes(ctx, short)
    if reading != "uniform":
        tag = f"{tag}-{reading}"
    with executor(ctx.workers, ctx.scheduler) as ex:
        study = robustness_study(cycle, specs, _sigmas(ctx, step_ups), n_terrains=n_terrains, n_steps=n_steps,
                                 seed=ctx.seed, step_ups=step_ups, executor=ex, directory=ctx.out / tag,
                                 resume=ctx.resume, reading=reading)
    return _study_json(study, n_terrains)


def _study_json(study: RobustnessStudy, n_terrains: int) -> dict:
    return {"labels": list(study.labels), "sigmas": study.sigmas.tolist(), "n_terrains": n_terrains,
            "n_steps": study.n_steps, "seed": study.seed, "rows": [r.as_json() for r in study.rows]}


class SavedStudy:
    """A robustness study read back from a target's data (rows as dicts; JSON null as NaN)."""

    def __init__(self, data: dict):
        self.labels, self.rows = list(data["labels"]), list(data["rows"])
        self.sigmas = np.array(data["sigmas"], dtype=float)
        self.n_terrains, self.n_steps, self.seed = data["n_terrains"], data["n_steps"], data["seed"]

    def row(self, controller: str, sigma: float) -> dict | None:
        for r in self.rows:
            if r["controller"] == controller and np.isclose(r["sigma"], sigma):
                return r
        return None

    def value(self, controller: str, sigma: float, field_name: str = "steps_to_failure") -> float | None:
        r = self.row(controller, sigma)
        return None if r is None else r[field_name]

    def series(self, controller: str, field_name: str) -> np.ndarray:
        return np.array([np.nan if (v := self.value(controller, s, field_name)) is None else v for s in self.sigmas],
                        dtype=float)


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


def _save_study(ctx: Context, study: SavedStudy, name: str, meta: dict):
    cols = {k: np.array([np.nan if r[k] is None else r[k] for r in study.rows]) for k in
            ("controller", "sigma", "steps_to_failure", "energy_per_step", "step_length", "max_torque", "hip_cot",
             "push_cot", "mean_abs_phi_minus", "mean_push")}
    return save_table(ctx.out / name, cols, {**meta, "seed": study.seed, "n_steps": study.n_steps})


def _panels(study: SavedStudy, labels, fields, path, titles, styles=None):
    plt = pyplot()
    fig, axes = plt.subplots(1, len(fields), figsize=(3.6 * len(fields), 3.2))
    for ax, f, title in zip(np.atleast_1d(axes), fields, titles):
        for lab in labels:
            ax.plot(study.sigmas, study.series(lab, f), (styles or {}).get(lab, "o-"), label=lab, ms=4)
        ax.set(xlabel="sigma (step height / l)", title=title)
        ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=7)
    return save_figure(fig, path)


def _failures(row: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in row["failures"].items())


def _oclf_settings(control: str = FOOT, **kw) -> list[ControllerSettings]:
    return [ControllerSettings("oclf", c, control=control, **kw) for c in CS]


def _mean(study: SavedStudy, label: str, field_name: str, sigmas) -> float:
    """Mean of a study field over ``sigmas`` (NaN where a row has none)."""
    vals = [study.value(label, s, field_name) for s in sigmas]
    vals = [v for v in vals if v is not None]
    return float(np.mean(vals)) if vals else math.nan


def _ordered(values: dict[str, float], order) -> bool:
    """Whether ``values`` rise along the labels ``order`` (strictly; NaN: no)."""
    v = [values[k] for k in order]
    return all(np.isfinite(v)) and all(a < b for a, b in zip(v, v[1:]))


def _fmt_by(values: dict[str, float], digits: int = 3) -> str:
    return ", ".join(f"{k} {v:.{digits}g}" for k, v in values.items())


# -- Fig. 3 ----------------------------------------------------------------------------------
BASIN_STEPS = 50


def _basin_task(task) -> list[Basin]:
    cycles, specs, n_steps, points, tol = task
    return basins(cycles, specs, n_steps=n_steps, points=points, tol=tol)


@target("walker-basin", "Fig. 3: basin of attraction vs slope, passive and OCLF c = 0.25, 0.5, 1; area ratios")
def compute_basin(ctx: Context) -> dict:
    gammas = np.linspace(0.002, 0.015, 4 if ctx.quick else 14)
    points, tol = (6, 2e-3) if ctx.quick else (8, 1e-4)
    specs = [ControllerSettings("passive")] + _oclf_settings()
    cycles = slope_cycles(gammas)
    chunks = [cycles[i::2] for i in range(2)] if len(cycles) > 1 else [cycles]
    with executor(ctx.workers, ctx.scheduler) as ex:
        parts = ex.map(_basin_task, [(ch, specs, BASIN_STEPS, points, tol) for ch in chunks], desc="basins")
    merged = []
    for k, s in enumerate(specs):
        slices = sorted((sl for part in parts for sl in part[k].slices), key=lambda sl: sl.gamma)
        merged.append(Basin(s.label, slices))
    passive = merged[0]
    return {"n_steps": BASIN_STEPS, "points": points, "tol": tol, "gammas": gammas.tolist(),
            "max_multiplier": max(abs(c.multipliers[0]) for c in cycles),
            "controllers": [b.controller for b in merged], "areas": {b.controller: b.area for b in merged},
            "ratios": {_c_key(c): b.area / passive.area for c, b in zip(CS, merged[1:])},
            "slope_range": [float(gammas.min()), float(gammas.max())],
            "slices": [{"controller": b.controller, "gamma": sl.gamma, "theta_dot_0": sl.theta_dot_0,
                        "lower": sl.lower, "upper": sl.upper, "width": sl.width} for b in merged for sl in b.slices],
            "run_sizes": {"slopes": len(gammas), "rates per side and round": points, "bracket": tol},
            "comparisons": _basin_rows(merged, gammas)}


def _basin_rows(merged: list[Basin], gammas) -> list:
    """Fig. 3's area ratios and their order, with what bounds the basins (from the slices)."""
    passive = merged[0]
    ratio = {c: b.area / passive.area for c, b in zip(CS, merged[1:])}
    at_flight = {b.controller: [sl.gamma for sl in b.slices if sl.lower <= -0.995 * math.sqrt(math.cos(sl.gamma))]
                 for b in merged[1:]}
    fastest = {b.controller: min(sl.lower for sl in b.slices if sl.gamma == max(gammas)) for b in merged[1:]}
    why = ("the OCLF basins reach the flight limit theta_dot = -sqrt(cos gamma) at mid-stance (the end of the search) "
           "at slopes " + "; ".join(f"{lab}: {', '.join(f'{g:.4f}' for g in gs) or 'none'}" for lab, gs in at_flight.items())
           + f", so the areas are set by the slope range, which the thesis does not state (ours {min(gammas):g} to "
           f"{max(gammas):g} rad); at the steepest slope the fastest rate that completes the steps is "
           + _fmt_by(fastest, 3) + " (c = 1 shrinks first, the thesis's direction)")
    rows = [compare(f"ch2.fig3.area_ratio.c{c:g}", r, why=why) for c, r in ratio.items()]
    rows.append(claim("ch2.fig3.order", _ordered({c: -r for c, r in ratio.items()}, CS),
                      why="ratios " + ", ".join(f"c = {c:g}: {r:.2f}" for c, r in ratio.items()) + "; " + why))
    return rows_json(rows)


@renders("walker-basin")
def render_basin(data: dict, ctx: Context) -> Report:
    by = {lab: [sl for sl in data["slices"] if sl["controller"] == lab] for lab in data["controllers"]}
    passive, oclf = data["controllers"][0], data["controllers"][1:]
    plt = pyplot()
    fig, axes = plt.subplots(1, len(oclf), figsize=(11, 3.4), sharey=True)
    g = [sl["gamma"] for sl in by[passive]]
    for ax, lab in zip(axes, oclf):
        ax.fill_between(g, [s["lower"] for s in by[lab]], [s["upper"] for s in by[lab]], color="0.7", label=lab)
        ax.fill_between(g, [s["lower"] for s in by[passive]], [s["upper"] for s in by[passive]], color="white",
                        edgecolor="k", lw=0.6, label="passive")
        ax.plot(g, [s["theta_dot_0"] for s in by[passive]], "r--", lw=1, label="passive cycle")
        ax.set(xlabel="slope gamma (rad)", title=lab)
    axes[0].set_ylabel("mid-stance theta_dot_k")
    axes[0].legend(fontsize=7, loc="lower left")
    fig_path = save_figure(fig, ctx.out / "basin.png")
    cols = ("controller", "gamma", "theta_dot_0", "lower", "upper", "width")
    csv = save_table(ctx.out / "basin", {k: np.array([sl[k] for sl in data["slices"]]) for k in cols},
                     {"n_steps": data["n_steps"], "points": data["points"], "tol": data["tol"], "gammas": data["gammas"]})
    areas = data["areas"]
    ratio = {lab: areas[lab] / areas[passive] for lab in data["controllers"]}
    largest, smallest = max(oclf, key=ratio.get), min(oclf, key=ratio.get)
    md = [f"Basin = the mid-stance rates from which {data['n_steps']} steps complete (swing state at mid-stance kept "
          f"at the passive cycle's), ends bracketed to {data['tol']:g} with {data['points']} rates per side and round.  "
          f"Slope range {data['slope_range'][0]:g} to {data['slope_range'][1]:g} rad ({len(data['gammas'])} slopes; the "
          f"thesis does not state its range); the passive period-one cycle's largest |multiplier| there is "
          f"{data['max_multiplier']:.3f}.", "",
          table(["controller", "area (integral of width d gamma)", "ratio to passive"],
                [(lab, areas[lab], ratio[lab]) for lab in data["controllers"]], 4),
          "", "Thesis: the OCLF basin is about an order of magnitude larger, largest for c = 0.25 and smallest "
          f"for c = 1.  Here the ratios run from {ratio[smallest]:.1f} ({smallest}) to {ratio[largest]:.1f} "
          f"({largest}): " + ("the thesis's order." if (largest, smallest) == (oclf[0], oclf[-1]) else
                              "not the thesis's order.") + "", "",
          figure(fig_path, "Fig. 3: basins (gray: OCLF, white: passive)")]
    return Report("walker-basin", "Basins of attraction of the simplest walker (Fig. 3)", "\n".join(md), data,
                  [fig_path, csv])


# -- Fig. 4 ----------------------------------------------------------------------------------
def _converge(cycle, controllers, start: float, n_steps: int) -> dict:
    """Rollouts from theta_dot = ``start`` (swing state at the cycle's): label -> trajectory of
    theta_dot_k, failure name and steps to failure."""
    out = {}
    for label, ctl in controllers.items():
        x0 = np.array([[start, cycle.state["phi"], cycle.state["phi_dot"]]])
        roll = rollout(ctl.F, ctl, x0, n_steps, parameters=ctl.parameters())
        out[label] = {"theta_dot": roll.states[0, :, 0].tolist(), "failure": Failure(int(roll.failure[0])).name,
                      "steps": int(roll.steps_to_failure[0])}
    return out


def _rates(traj, theta_dot_0: float) -> np.ndarray:
    d = np.abs(np.array([np.nan if v is None else v for v in traj], dtype=float) - theta_dot_0)
    keep = (d[:-1] > 1e-6) & np.isfinite(d[1:])
    return d[1:][keep] / d[:-1][keep]


CONVERGENCE_START, CONVERGENCE_STEPS = -0.5, 12


@target("walker-convergence", "Fig. 4: theta_dot from -0.5 at gamma = 0.009, OCLF c = 0.25, 0.5, 1 and passive")
def compute_convergence(ctx: Context) -> dict:
    cycle = passive_cycle()
    ctls = {"passive": PassiveController(cycle), **{f"oclf-{c:g}": OCLFController(cycle, c) for c in CS}}
    runs = _converge(cycle, ctls, CONVERGENCE_START, CONVERGENCE_STEPS)
    return {"gamma": GAMMA, "start": CONVERGENCE_START, "theta_dot_0": cycle.state["theta_dot"],
            "c": list(CS), "runs": runs, "run_sizes": {"steps": CONVERGENCE_STEPS},
            "comparisons": rows_json(_convergence_rows(runs, cycle.state["theta_dot"], "ch2.fig4"))}


def _steps_to(traj, theta_dot_0: float, tol: float = 1e-6) -> int | None:
    """The first step whose rate is within ``tol`` of the cycle's (None: never)."""
    return next((k for k, v in enumerate(traj) if v is not None and abs(v - theta_dot_0) < tol), None)


def _convergence_rows(runs: dict, theta_dot_0: float, prefix: str) -> list:
    """Dead-beat in one step for c = 1 (``prefix.deadbeat``) and, for ch. 2, the exponential
    decay at rate sqrt(1 - c) for c < 1, faster for larger c (``prefix.exponential``)."""
    one = _steps_to(runs["oclf-1"]["theta_dot"], theta_dot_0)
    rows = [claim(f"{prefix}.deadbeat", one == 1, one,
                  why=f"c = 1 reaches the cycle (within 1e-6) after {one} steps")]
    if prefix == "ch2.fig4":
        rates = {c: _rates(runs[f"oclf-{c:g}"]["theta_dot"], theta_dot_0) for c in CS if c < 1}
        mean = {c: float(r.mean()) if r.size else math.nan for c, r in rates.items()}
        holds = all(abs(mean[c] - math.sqrt(1 - c)) < 0.02 * math.sqrt(1 - c) for c in mean) and \
            _ordered({c: -mean[c] for c in mean}, sorted(mean))
        rows.append(claim(f"{prefix}.exponential", holds, why="measured ratios " + ", ".join(
            f"c = {c:g}: {m:.4f} (sqrt(1 - c) = {math.sqrt(1 - c):.4f})" for c, m in mean.items())))
    return rows


@renders("walker-convergence")
def render_convergence(data: dict, ctx: Context) -> Report:
    runs, thd0 = data["runs"], data["theta_dot_0"]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for label, r in runs.items():
        traj = np.array([np.nan if v is None else v for v in r["theta_dot"]], dtype=float)
        ax.plot(np.arange(traj.size), traj, "o-" if label != "passive" else "x:", ms=4, label=label)
    ax.axhline(thd0, color="k", lw=0.6)
    ax.set(xlabel="step k", ylabel="mid-stance theta_dot_k",
           title=f"gamma = {data['gamma']:g}, theta_dot_0 = {data['start']:g}")
    ax.legend(fontsize=8)
    fig_path = save_figure(fig, ctx.out / "convergence.png")
    rows = []
    for c in data["c"]:
        traj = runs[f"oclf-{c:g}"]["theta_dot"]
        r = _rates(traj, thd0)
        within = [k for k, v in enumerate(traj) if v is not None and abs(v - thd0) < 1e-6]
        rows.append((f"oclf-{c:g}", math.sqrt(1 - c), float(r.mean()) if r.size else 0.0,
                     float(r.max() - r.min()) if r.size else 0.0, str(within[0]) if within else "—"))
    pas = runs["passive"]
    csv = save_table(ctx.out / "convergence",
                     {label: np.array([np.nan if v is None else v for v in r["theta_dot"]], dtype=float)
                      for label, r in runs.items()}, {"gamma": data["gamma"], "start": data["start"]})
    md = [f"Rollouts of the controlled step map (inner loop on) from theta_dot_k = {data['start']:g}, the swing state "
          "at mid-stance at the cycle's.  Eq 2.17 asks |Delta_{k+1}| / |Delta_k| = sqrt(1 - c).", "",
          table(["controller", "sqrt(1 - c)", "mean measured ratio", "spread of the ratio", "steps to 1e-6"], rows, 6),
          "", f"Passive walker from {data['start']:g}: "
          + (f"fails ({pas['failure']}) after {pas['steps']} steps" if pas["failure"] != "NONE"
             else f"survives all {pas['steps']} steps") + ".", "",
          figure(fig_path, "Fig. 4: rate of stabilization")]
    return Report("walker-convergence", "Rate of stabilization of the OCLF (Fig. 4)", "\n".join(md), data,
                  [fig_path, csv])


# -- Figs. 5-7 -------------------------------------------------------------------------------
FIG5_FIELDS = ("steps_to_failure", "energy_per_step", "step_length", "max_torque")
FIG5_TITLES = ("(a) steps to failure", "(b) hip work per step (m g l)", "(c) step length (l)",
               "(d) max |torque| (m g l)")


@target("walker-robustness", "Fig. 5: steps to failure, energy, step length, torque on random step-downs")
def compute_robustness(ctx: Context) -> dict:
    cycle = passive_cycle()
    specs = [ControllerSettings("passive")] + _oclf_settings()
    t0 = time.perf_counter()
    readings = {r: _study(ctx, cycle, specs, reading=r) for r in TERRAIN_READINGS}
    return {"gamma": GAMMA, "thesis": THESIS["fig5"], "seconds": time.perf_counter() - t0, "readings": readings,
            "run_sizes": _run_sizes(ctx), "comparisons": _fig5_rows({r: SavedStudy(d) for r, d in readings.items()})}


def _fig5_rows(studies: dict[str, SavedStudy]) -> list:
    """Fig. 5's counts (the OCLF's mean over c) and statements, on the uniform reading; where a
    count differs, what the other readings give."""
    st = studies["uniform"]
    oclf = [lab for lab in st.labels if lab != "passive"]
    rough = [s for s in st.sigmas if s > 0]

    def steps(reading, labels, s):
        vals = [studies[reading].value(lab, s) for lab in labels]
        return float(np.mean(vals)) if all(v is not None for v in vals) else None

    def tried(labels, s, key):
        """What each terrain reading gives for a count that differs (the report's readings table)."""
        printed = thesis_numbers()[key].value
        got = {r: steps(r, labels, s) for r in studies}
        near = [r for r, v in got.items() if v is not None and compare(key, v).verdict != "differs"]
        return ("steps to failure at sigma = " + f"{s:g} ({st.n_terrains} terrains x {st.n_steps} steps) by the reading "
                "of 'random step heights of maximum height sigma': " + ", ".join(
                    f"{r} {'—' if v is None else format(v, '.1f')}" for r, v in got.items())
                + f" against the printed {printed:g}: "
                + (f"{', '.join(near)} within the row's tolerance" if near
                   else "no reading gives it"))

    rows = [compare(f"ch2.fig5a.steps.oclf.s{s:g}", steps("uniform", oclf, s),
                    why=tried(oclf, s, f"ch2.fig5a.steps.oclf.s{s:g}")) for s in (0.005, 0.05)]
    rows += [compare(f"ch2.fig5a.steps.passive.s{s:g}", steps("uniform", ["passive"], s),
                     why=tried(["passive"], s, f"ch2.fig5a.steps.passive.s{s:g}")) for s in (0.005, 0.05)]
    spread = max((max(st.value(lab, s) for lab in oclf) - min(st.value(lab, s) for lab in oclf))
                 / max(1.0, max(st.value(lab, s) for lab in oclf)) for s in rough)
    rows.append(claim("ch2.fig5a.same_for_c", spread <= 0.25, 100 * spread,
                      why=f"steps to failure differ across c by up to {100 * spread:.0f} % at a sigma"))
    energy = {lab: _mean(st, lab, "energy_per_step", rough) for lab in oclf}
    rows.append(claim("ch2.fig5b.energy_order", _ordered(energy, oclf[::-1]),
                      why="mean hip work per step over sigma > 0: " + _fmt_by(energy)))
    rises = {lab: float(np.corrcoef(st.sigmas, st.series(lab, "energy_per_step"))[0, 1]) for lab in oclf}
    rows.append(claim("ch2.fig5b.energy_rises", all(v > 0.9 for v in rises.values()),
                      why="correlation of hip work per step with sigma: " + _fmt_by(rises)))
    length = {lab: _mean(st, lab, "step_length", rough) for lab in oclf}
    rows.append(claim("ch2.fig5c.step_length_order", _ordered(length, oclf),
                      why="mean step length over sigma > 0: " + _fmt_by(length, 4)))
    torque = {lab: _mean(st, lab, "max_torque", rough) for lab in oclf}
    same = abs(torque["oclf-0.5"] - torque["oclf-1"]) <= 0.1 * torque["oclf-1"]
    rows.append(claim("ch2.fig5d.torque", same and torque["oclf-0.25"] > max(torque["oclf-0.5"], torque["oclf-1"]),
                      why="mean maximum torque over sigma > 0: " + _fmt_by(torque)))
    return rows_json(rows)


def _fig5_compared(studies: dict[str, SavedStudy], thesis: dict) -> dict[str, list[tuple]]:
    """Per reading: (controller, sigma, thesis count, stepmap count, thesis capped at the run's
    steps) at the sigmas the thesis prints (0.005 and 0.05)."""
    out = {}
    for reading, st in studies.items():
        out[reading] = [(lab, s, t, st.value(lab, s), min(t, st.n_steps)) for lab in st.labels for s in (0.005, 0.05)
                        for t in (thesis[f"{'passive' if lab == 'passive' else 'oclf'}_{s:g}"],)]
    return out


@renders("walker-robustness")
def render_robustness(data: dict, ctx: Context) -> Report:
    th = data["thesis"]
    studies = {r: SavedStudy(d) for r, d in data["readings"].items()}
    study = studies["uniform"]
    labels = study.labels
    fig_path = _panels(study, labels, FIG5_FIELDS, ctx.out / "robustness.png", FIG5_TITLES)
    csv = _save_study(ctx, study, "robustness", {"gamma": data["gamma"]})
    compared = _fig5_compared(studies, th)
    reproducing, verdict = _readings_verdict(compared, study.n_steps)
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
    md = [f"{study.n_terrains} terrains x {study.n_steps} steps per sigma (seed {study.seed}), every controller on the "
          "same terrains.  Readings of 'random step heights of maximum height sigma' (walker_robustness): "
          "uniform (h uniform on [0, sigma]), difference (terrain heights uniform on [0, sigma], h the "
          "difference of consecutive heights, so also step-ups), half_normal (h = |N(0, sigma)|).  Failure "
          "conditions (falling backwards, eq 2.10) are checked at every integration state of the step, "
          "the inner loop's included, in every reading.  A hip-torque bound is not tried: neither the "
          "thesis nor the model declares one (the largest torques are in the table).  "
          f"Sweep time {data['seconds']:.1f} s.", "",
          table(["reading", "controller", "sigma", "thesis steps to failure", "stepmap",
                 f"thesis capped at {study.n_steps}"],
                [(reading, *row) for reading, rows in compared.items() for row in rows], 3), "", verdict, "",
          table(["reading", "controller", "sigma", "steps", "hip work / step", "step length", "max torque",
                 "failures"],
                [(reading, r["controller"], r["sigma"], r["steps_to_failure"], r["energy_per_step"], r["step_length"],
                  r["max_torque"], _failures(r)) for reading, st in studies.items() for r in st.rows], 4), ""]
    nominal = [r["energy_per_step"] for r in study.rows if r["controller"] != "passive" and r["sigma"] == 0
               and r["energy_per_step"] is not None]
    if nominal and min(nominal) > 0:
        md += ["The nominal controlled step does hip work even at sigma = 0 "
               f"({min(nominal):.3g} to {max(nominal):.3g} m g l per step): the cubic swing trajectories of 2.4.3 "
               "are not the passive swing (the thesis calls the nominal cycle passive).", ""]
    md += [figure(fig_path, "Fig. 5: robustness to step-downs (uniform reading)"), "",
           figure(readings_path, "Steps to failure under each reading, the thesis's counts as stars and crosses")]
    report = Report("walker-robustness", "Robustness of the OCLF-controlled simplest walker (Fig. 5)", "\n".join(md),
                    data, [fig_path, readings_path, csv])
    return report


BELIEVED_GAMMA = 0.01


@target("walker-model-error", "Fig. 6: the OCLF believes gamma = 0.01 while the slope is 0.009")
def compute_model_error(ctx: Context) -> dict:
    cycle = passive_cycle()
    specs = _oclf_settings(belief=(("gamma", BELIEVED_GAMMA),))
    readings = {r: _study(ctx, cycle, specs, tag="rollouts-model-error", reading=r) for r in TERRAIN_READINGS}
    delta = belief_shortfall(cycle, BELIEVED_GAMMA)
    flat = _flat_ground_variants(cycle)
    return {"gamma": GAMMA, "believed_gamma": BELIEVED_GAMMA, "thesis": THESIS["fig6"], "c": list(CS),
            "theta_dot_0": cycle.state["theta_dot"], "shortfall_per_step": delta, "readings": readings,
            "flat_ground": flat, "run_sizes": _run_sizes(ctx),
            "comparisons": _fig6_rows({r: SavedStudy(d) for r, d in readings.items()}, delta, flat)}


FLAT_STEPS = 200


def _flat_ground_variants(cycle) -> dict:
    """Steps walked on flat ground (sigma = 0) from the true cycle by the OCLF with two readings of
    the model error: the energy map believing gamma = 0.01 (aiming at the true cycle's rate, as in
    the study), and the whole controller designed on the gamma = 0.01 walker (its own passive
    cycle's rate, foot placement and swing reference); the plant keeps gamma = 0.009."""
    believed = passive_cycle(parameters={"gamma": BELIEVED_GAMMA})
    x0 = np.array([[cycle.state["theta_dot"], cycle.state["phi"], cycle.state["phi_dot"]]])
    out = {}
    for c in CS:
        for name, ctl, p in (("energy map", OCLFController(cycle, c, belief={"gamma": BELIEVED_GAMMA}), {}),
                             ("believed cycle", OCLFController(believed, c), {"gamma": GAMMA})):
            roll = rollout(ctl.F, ctl, x0, FLAT_STEPS, parameters=ctl.parameters(**p))
            out.setdefault(name, {})[f"oclf-{c:g}"] = int(roll.steps_to_failure[0])
    return out


def _fig6_rows(studies: dict[str, SavedStudy], delta: float, flat: dict) -> list:
    """Fig. 6's counts for c = 1 and its statements, on the uniform reading, with the mechanism
    that orders the controllers: e_{k+1} = sqrt(1 - c) e_k + delta settles at delta / (1 - sqrt(1 - c))."""
    st = studies["uniform"]
    rough = [s for s in st.sigmas if s > 0]
    settled = ", ".join(f"c = {c:g}: {delta / (1 - math.sqrt(1 - c)):.4f}" for c in CS)
    mechanism = (f"each step falls short of the OCLF's target by delta = {delta:.4f} in theta_dot (the believed slope "
                 f"promises more energy than the step gains) and the OCLF keeps a share sqrt(1 - c) of the error, so it "
                 f"settles at delta / (1 - sqrt(1 - c)) ({settled}): the walker slows most for small c. On flat ground "
                 "(200 steps) c = 0.25 / 0.5 / 1 walk " + "; ".join(
                     f"{name}: {' / '.join(str(v) for v in by.values())}" for name, by in flat.items())
                 + " steps (the energy map believing 0.01, or the whole controller designed at 0.01)")
    rows = [compare(f"ch2.fig6a.steps.c1.s{s:g}", st.value("oclf-1", s),
                    why=f"{st.n_terrains} terrains x {st.n_steps} steps: c = 1 keeps only delta; " + mechanism)
            for s in (0.005, 0.025)]
    mean = {lab: _mean(st, lab, "steps_to_failure", rough) for lab in st.labels}
    rows.append(claim("ch2.fig6a.small_c_unchanged", mean["oclf-1"] < min(mean["oclf-0.25"], mean["oclf-0.5"]),
                      why="mean steps over sigma > 0: " + _fmt_by(mean) + "; " + mechanism))
    energy = {lab: _mean(st, lab, "energy_per_step", rough) for lab in st.labels}
    rows.append(claim("ch2.fig6b.energy_order", _ordered(energy, st.labels[::-1]),
                      why="mean hip work per step over sigma > 0: " + _fmt_by(energy)))
    torque = {lab: _mean(st, lab, "max_torque", rough) for lab in st.labels}
    same = abs(torque["oclf-0.5"] - torque["oclf-1"]) <= 0.1 * torque["oclf-1"]
    rows.append(claim("ch2.fig6c.torque", same and torque["oclf-0.25"] > max(torque["oclf-0.5"], torque["oclf-1"]),
                      why="mean maximum torque over sigma > 0: " + _fmt_by(torque)))
    return rows_json(rows)


def _half_why(st: SavedStudy, down: list) -> str:
    """Readings of 3.6 finding 4's 'hip COT for push-off control is half of that of foot placement
    control' (c = 0.25, step-downs): the mean ratio, the ratio of the hip COT above the nominal
    cycle's (the thesis's nominal swing is passive, ours tracks cubics and does hip work at sigma = 0),
    and the ratio at each step-down sigma."""
    push, foot = "push-oclf-0.25", "oclf-0.25"
    p0, f0 = (float(st.value(lab, 0.0, "hip_cot")) for lab in (push, foot))
    excess = (_mean(st, push, "hip_cot", down) - p0) / (_mean(st, foot, "hip_cot", down) - f0)
    per = ", ".join(f"{s:g}: {st.value(push, s, 'hip_cot') / st.value(foot, s, 'hip_cot'):.2f}" for s in down)
    return (f"ratio of the mean hip COT over step-downs {_mean(st, push, 'hip_cot', down):.4f} / "
            f"{_mean(st, foot, 'hip_cot', down):.4f}; readings tried: above the nominal cycle's hip COT (ours {p0:.4f} / "
            f"{f0:.4f} at sigma = 0 from the cubic swing tracking, the thesis's 0) {excess:.2f}; at each step-down sigma "
            f"{per}" + ("; the reading above the nominal gives half within the row's tolerance: the thesis's ratio is "
                        "of the hip work a disturbance adds" if compare("ch3.s3.6.finding4.hip_half", excess).verdict
                        != "differs" else ": no reading gives half"))


def _fig6_ordering(studies: dict[str, SavedStudy]) -> dict:
    """Per reading: mean steps to failure over sigma > 0 per controller, the fewest, and whether
    c = 1 falls first (the thesis's Fig. 6a)."""
    ordering = {}
    for reading, st in studies.items():
        rough = [s for s in st.sigmas if s > 0]
        mean = {lab: float(np.mean([st.value(lab, s) for s in rough])) for lab in st.labels}
        ordering[reading] = {"mean_steps": mean, "fewest": [lab for lab in st.labels if mean[lab] == min(mean.values())],
                             "thesis_order": bool(mean["oclf-1"] < min(mean["oclf-0.25"], mean["oclf-0.5"]))}
    return ordering


@renders("walker-model-error")
def render_model_error(data: dict, ctx: Context) -> Report:
    studies = {r: SavedStudy(d) for r, d in data["readings"].items()}
    study = studies["uniform"]
    labels = study.labels
    fig_path = _panels(study, labels, ("steps_to_failure", "energy_per_step", "max_torque"),
                       ctx.out / "model_error.png", (FIG5_TITLES[0], FIG5_TITLES[1], FIG5_TITLES[3]))
    csv = _save_study(ctx, study, "model_error", {"gamma": data["gamma"], "believed_gamma": data["believed_gamma"]})
    th, delta = data["thesis"], data["shortfall_per_step"]
    # e_{k+1} = sqrt(1 - c) e_k + delta near the cycle: the error settles at delta / (1 - sqrt(1 - c))
    settled = {c: delta / (1 - math.sqrt(1 - c)) for c in data["c"]}
    ordering = _fig6_ordering(studies)
    same = [r for r, o in ordering.items() if o["thesis_order"]]
    order_text = ("Readings with the thesis's ordering (oclf-1 fewest steps over sigma > 0): "
                  + (", ".join(same) if same else "none") + ".  Fewest steps per reading: "
                  + "; ".join(f"{r}: {' = '.join(o['fewest'])}" for r, o in ordering.items()) + ".")
    fastest = min(settled, key=lambda c: abs(settled[c]))
    share = (data["believed_gamma"] - data["gamma"]) / data["gamma"]
    md = [f"The controller's energy map uses gamma = {data['believed_gamma']:g} ({share:.0%} high); the walker and its "
          f"inner loop use {data['gamma']:g}.  Terrain readings as in walker-robustness.", "",
          f"The believed slope promises {'more' if delta > 0 else 'less'} energy than the step gains, so each step "
          f"{'falls short of' if delta > 0 else 'overshoots'} the OCLF's target by about delta = {delta:.5f} in "
          f"theta_dot (one dead-beat step from the fixed point, theta_dot0 = {data['theta_dot_0']:.5f}).  The OCLF "
          "keeps a share sqrt(1 - c) of the error, so the error settles near delta / (1 - sqrt(1 - c)): "
          + ", ".join(f"{v:.4f} for c = {c:g}" for c, v in settled.items())
          + f"; the smallest settled error is at c = {fastest:g}.", "",
          order_text, "",
          table(["reading", "quantity", "thesis", "stepmap"],
                [(r, "oclf-1 steps at sigma = 0.005", th["oclf1_0.005"], st.value("oclf-1", 0.005))
                 for r, st in studies.items()]
                + [(r, "oclf-1 steps at sigma = 0.025", th["oclf1_0.025"], st.value("oclf-1", 0.025))
                   for r, st in studies.items()]
                + [(r, "mean steps over sigma > 0 (" + ", ".join(labels) + ")", "c = 1 fewest",
                    ", ".join(f"{ordering[r]['mean_steps'][lab]:.1f}" for lab in labels)) for r in studies], 3), "",
          table(["reading", "controller", "sigma", "steps", "hip work / step", "max torque", "failures"],
                [(rd, r["controller"], r["sigma"], r["steps_to_failure"], r["energy_per_step"], r["max_torque"],
                  _failures(r)) for rd, st in studies.items() for r in st.rows], 4), "",
          figure(fig_path, "Fig. 6: sensitivity to the model error (uniform reading)")]
    return Report("walker-model-error", "OCLF with a model error in the slope (Fig. 6)", "\n".join(md), data,
                  [fig_path, csv])


EIGEN_LAW_GRID = (-0.6, -0.03, 58)


@target("walker-eigen", "Fig. 7: OCLF against the eigenvalue controller at c = 0.9 (both A's)")
def compute_eigen(ctx: Context) -> dict:
    cycle = passive_cycle()
    c = THESIS["fig7"]["c"]
    specs = [ControllerSettings("oclf", c), ControllerSettings("eigen", c, A="energy"),
             ControllerSettings("eigen", c, A="passive")]
    study = _study(ctx, cycle, specs, tag="rollouts-eigen", short=True)
    gains, laws = [], {"oclf-0.9": OCLFController(cycle, c)}
    for A in ("energy", "passive"):
        e = EigenvalueController(cycle, c, A=A)
        laws[f"eigen-0.9-A{A}"] = e
        gains.append({"A_variant": f"A = {A}", "A": e.A, "B": e.B, "K": e.K,
                      "closed_loop_eigenvalue": float(abs(closed_loop_multipliers(e)[0]))})
    # the control laws themselves: phi^- against the measured rate (the mechanism of Fig. 7c)
    grid = np.linspace(*EIGEN_LAW_GRID)
    X = np.c_[grid, np.full(grid.size, cycle.state["phi"]), np.full(grid.size, cycle.state["phi_dot"])]
    data = {"gamma": GAMMA, "c": c, "thesis": THESIS["fig7"], "theta_dot_0": cycle.state["theta_dot"],
            "study": study, "gains": gains, "oclf_eigenvalue": float(abs(closed_loop_multipliers(laws["oclf-0.9"])[0])),
            "laws": {"theta_dot": grid.tolist(), **{lab: ctl(X)[:, 0].tolist() for lab, ctl in laws.items()}},
            "run_sizes": _run_sizes(ctx, short=True)}
    return {**data, "comparisons": _fig7_rows(data)}


def _fig7_verdicts(data: dict) -> dict:
    """Per eigenvalue controller: whether it takes longer steps than the OCLF when fast, and the
    mean differences from the OCLF over sigma > 0 (steps, hip work, step length, torque)."""
    study = SavedStudy(data["study"])
    labels = study.labels
    grid = np.array(data["laws"]["theta_dot"])
    law = {lab: np.array(v) for lab, v in data["laws"].items() if lab != "theta_dot"}
    fast = grid < data["theta_dot_0"] - 0.1
    rough = [s for s in study.sigmas if s > 0]
    out = {}
    for lab in labels[1:]:
        diff = {f: float(np.nanmean([study.series(lab, f)[i] - study.series(labels[0], f)[i]
                                     for i, s in enumerate(study.sigmas) if s in rough])) for f in FIG5_FIELDS}
        out[lab] = {"longer_steps_when_fast": bool(np.mean(law[lab][fast] < law[labels[0]][fast]) > 0.5),
                    "longer_mean_step_on_terrain": diff["step_length"] > 0, "more_hip_work": diff["energy_per_step"] > 0,
                    "more_torque": diff["max_torque"] > 0, "steps_to_failure_difference": diff["steps_to_failure"],
                    "differences": diff}
    return out


def _fig7_rows(data: dict) -> list:
    """B and the eigenvalue (0.32), and Fig. 7's statements for the thesis's eigenvalue controller
    (A from the passive map, 0.3711); the energy-map A's controller in each reason."""
    v = _fig7_verdicts(data)
    th, other = "eigen-0.9-Apassive", "eigen-0.9-Aenergy"
    gain = next(g for g in data["gains"] if g["A_variant"] == "A = passive")
    n = SavedStudy(data["study"]).n_steps

    def why(key, text):
        d = {k: {f: round(x, 4) for f, x in w["differences"].items()} for k, w in v.items()}
        return f"{text}; eigenvalue minus OCLF, mean over sigma > 0: {th} {d[th]}, {other} {d[other]}"
    rows = [compare("ch2.s2.5.B", gain["B"]), compare("ch2.fig7.eigenvalue", data["oclf_eigenvalue"])]
    rows.append(claim("ch2.fig7a.similar_robustness", abs(v[th]["steps_to_failure_difference"]) <= 0.1 * n,
                      v[th]["steps_to_failure_difference"], why=why("a", "steps to failure differ")))
    rows.append(claim("ch2.fig7b.oclf_less_energy", v[th]["more_hip_work"], v[th]["differences"]["energy_per_step"],
                      why=why("b", "the eigenvalue controller does less hip work")))
    rows.append(claim("ch2.fig7c.longer_steps", v[th]["longer_steps_when_fast"] or v[th]["longer_mean_step_on_terrain"],
                      v[th]["differences"]["step_length"],
                      why=why("c", f"with A = {gain['A']:.4f} and K = {gain['K']:.3f} the eigenvalue law takes shorter "
                                   "steps than the OCLF's when fast (its closed-loop eigenvalue "
                                   f"{gain['closed_loop_eigenvalue']:.2f}, not 0.32); the energy-map A's law takes longer "
                                   f"ones: {v[other]['longer_steps_when_fast']}")))
    rows.append(claim("ch2.fig7d.oclf_lower_torque", v[th]["more_torque"], v[th]["differences"]["max_torque"],
                      why=why("d", "the eigenvalue controller needs less torque")))
    return rows_json(rows)


@renders("walker-eigen")
def render_eigen(data: dict, ctx: Context) -> Report:
    study, c = SavedStudy(data["study"]), data["c"]
    labels = study.labels
    fig_path = _panels(study, labels, FIG5_FIELDS, ctx.out / "eigen.png", FIG5_TITLES)
    csv = _save_study(ctx, study, "eigen", {"gamma": data["gamma"], "c": c})
    grid = np.array(data["laws"]["theta_dot"])
    law = {lab: np.array(v) for lab, v in data["laws"].items() if lab != "theta_dot"}
    verdict = {lab: {k: w[k] for k in ("longer_steps_when_fast", "longer_mean_step_on_terrain", "more_hip_work",
                                       "more_torque", "steps_to_failure_difference")}
               for lab, w in _fig7_verdicts(data).items()}
    matches = [lab for lab in labels[1:] if verdict[lab]["longer_steps_when_fast"]]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for lab, v in law.items():
        ax.plot(grid, v, label=lab)
    ax.axvline(data["theta_dot_0"], color="k", lw=0.5)
    ax.set(xlabel="measured theta_dot_k", ylabel="phi^- commanded (rad)", title=f"control laws, c = {c:g}")
    ax.legend(fontsize=7)
    law_path = save_figure(fig, ctx.out / "eigen_laws.png")
    gains = [(g["A_variant"], g["A"], g["B"], g["K"], g["closed_loop_eigenvalue"]) for g in data["gains"]]
    md = [f"c = {c:g}: the OCLF asks for |Delta_{{k+1}}| = sqrt(1 - c) |Delta_k| = {math.sqrt(1 - c):.4f} "
          f"(thesis: {data['thesis']['eigenvalue']:g}).  B = dF/dphi^- of the energy map; A either from the same energy "
          "map (the controlled walker's own linearisation) or the (0,0) entry of the full passive map (the thesis's "
          f"A = {data['thesis']['A']:g}).", "",
          table(["eigenvalue controller", "A", "B", "K", "closed-loop eigenvalue of the controlled walker"], gains, 4),
          "", f"The OCLF's own linearised eigenvalue: {data['oclf_eigenvalue']:.4f}.", "",
          table(["controller", "longer steps than the OCLF when fast", "longer mean step on terrain",
                 "more hip work", "more torque", "mean difference in steps to failure"],
                [(lab, *v.values()) for lab, v in verdict.items()], 3), "",
          "Fig. 7 (text): 'the linearization leads the eigenvalue-based controller to over correct by taking longer "
          "than ideal steps' (7c), with similar robustness, more energy and more torque.  The control law that takes "
          f"longer steps than the OCLF for fast walkers (theta_dot_k < theta_dot_0 - 0.1): {', '.join(matches) or 'neither'}"
          f".  With A from the passive map (A = {gains[1][1]:.4f}, B = {gains[1][2]:.4f}; the thesis prints "
          f"A = {data['thesis']['A']:g}, B = {data['thesis']['B']:g}) the gain is K = "
          f"{gains[1][3]:.3f}, its controlled walker's eigenvalue {gains[1][4]:.2f} (not {math.sqrt(1 - c):.2f}); with "
          f"the energy-map A = {gains[0][1]:.4f} it is K = {gains[0][3]:.3f} and the eigenvalue {gains[0][4]:.2f}.", "",
          table(["controller", "sigma", "steps", "hip work / step", "step length", "max torque"],
                [(r["controller"], r["sigma"], r["steps_to_failure"], r["energy_per_step"], r["step_length"],
                  r["max_torque"]) for r in study.rows], 4), "",
          figure(fig_path, f"Fig. 7: OCLF vs eigenvalue-based control, c = {c:g}"), "",
          figure(law_path, "The three control laws: phi^- against the measured mid-stance rate")]
    return Report("walker-eigen", "OCLF against the eigenvalue-based controller (Fig. 7)", "\n".join(md), data,
                  [fig_path, law_path, csv])


# -- ch. 3 -------------------------------------------------------------------------------------
KUO_START, KUO_STEPS = -0.7, 10
#: the longest speed step of the family's continuation
KUO_SUBSTEP = 0.004


def _kuo_cycle(speed: float) -> NominalCycle:
    """The Kuo walker's passive-swing cycle at ``speed`` (from the default guess)."""
    return kuo_nominal_cycle(speed, THESIS["kuo"]["k"])


def _kuo_row(c: NominalCycle) -> dict:
    return {"speed": c.outputs["speed"], "theta_dot0": c.state["theta_dot"], "phi0": c.state["phi"],
            "phi_dot0": c.state["phi_dot"], "P0": c.controls["P"], "phi_minus": c.controls["phi_minus"],
            "step_length": c.outputs["step_length"], "step_time": c.outputs["step_time"],
            "max_multiplier": float(abs(c.multipliers[0]))}


def _kuo_family(quick: bool, nominal: NominalCycle) -> dict:
    """The passive-swing cycles at speeds within 10 % of the nominal's (F(x, P) = x has one free
    parameter: three equations in theta_dot, phi, phi_dot, P), two ways: "continued" follows the
    nominal's branch, each member from its neighbour (:func:`kuo_cycle_family`); "fresh"
    solves each speed from the default guess, as a user calling ``kuo_nominal_cycle`` does."""
    speed0 = THESIS["kuo"]["speed"]
    speeds = speed0 * (1 + np.linspace(-0.1, 0.1, 5 if quick else 9))
    continued = kuo_cycle_family(nominal, speeds, speed=speed0, k=THESIS["kuo"]["k"], substep=KUO_SUBSTEP)
    fresh = []
    for v in speeds:
        c = nominal if np.isclose(v, speed0) else _kuo_cycle(float(v))
        if c.ok:
            fresh.append(_kuo_row(c))
    return {"continued": [_kuo_row(c) for c in continued.values()], "fresh": fresh}


@target("kuo-nominal", "3.5.1: the Kuo walker's passive-swing cycle at speed 0.41, k = 2.11 (and Fig. 9)")
def compute_kuo_nominal(ctx: Context) -> dict:
    cyc = _kuo_cycle(THESIS["kuo"]["speed"])
    if not cyc.ok:
        raise RuntimeError(f"kuo-nominal: the cycle did not converge ({cyc.status})")
    o = cyc.outputs
    ctls = {f"oclf-{c:g}": OCLFController(cyc, c) for c in CS}
    family = _kuo_family(ctx.quick, cyc)
    runs = _converge(cyc, ctls, KUO_START, KUO_STEPS)
    data = {"thesis": THESIS["kuo"], "family": family["continued"], "family_fresh": family["fresh"],
            "state": cyc.state, "controls": {"phi_minus": cyc.controls["phi_minus"], "P": cyc.controls["P"]},
            "step_length": o["step_length"], "step_time": o["step_time"], "speed": o["speed"],
            "hip_work": o["hip_work"], "push_off_work": o["push_off_work"],
            "multipliers": [abs(v) for v in cyc.multipliers], "start": KUO_START,
            "convergence": {k: v["theta_dot"] for k, v in runs.items()},
            "run_sizes": {"family members": len(family["continued"]), "convergence steps": KUO_STEPS}}
    rows = _kuo_rows(data) + _convergence_rows(runs, cyc.state["theta_dot"], "ch3.fig9")
    return {**data, "comparisons": rows_json(rows)}


def _kuo_rows(data: dict) -> list:
    """3.5.1's nominal cycle beside ours, with the family's ranges where a value differs."""
    fam = data["family"] + data["family_fresh"]
    phi = [r["phi0"] for r in fam]
    times = [r["step_time"] for r in fam]
    speeds = [r["speed"] for r in fam]
    span = f"speeds {min(speeds):.3f} to {max(speeds):.3f}"
    # 3.5.1 prints phi_0^- = -0.7802, whose step length is 2 sin(0.7802 / 2)
    printed_length = 2 * math.sin(0.7802 / 2)
    st, ctl = data["state"], data["controls"]
    return [
        compare("ch3.s3.5.1.theta_dot0", st["theta_dot"],
                why="on our branch of passive-swing cycles the rate at speed 0.41 is this one"),
        compare("ch3.s3.5.1.phi0", st["phi"],
                why=f"phi_0 lies in {min(phi):.1e} to {max(phi):.1e} over the passive-swing cycles at {span} (kuo-nominal's "
                    "family: the swing leg passes the stance leg at mid-stance); none has the thesis's +0.0063"),
        compare("ch3.s3.5.1.phi_dot0", st["phi_dot"]),
        compare("ch3.s3.5.1.P0", ctl["P"]),
        compare("ch3.s3.5.1.phi_minus0", ctl["phi_minus"]),
        compare("ch3.s3.5.1.step_length", data["step_length"],
                why=f"0.73 is the human step length the thesis starts from: its own phi_0^- = -0.7802 gives a step "
                    f"2 sin(0.7802 / 2) = {printed_length:.4f}"),
        compare("ch3.s3.5.1.step_time", data["step_time"],
                why=f"1.78 = 0.73 / 0.41 is the human step time: with k = 2.11 the passive swing sets the model's, "
                    f"{min(times):.3f} to {max(times):.3f} over the cycles at {span}")]


KUO_FAMILY_FIELDS = ("theta_dot0", "phi0", "phi_dot0", "P0", "phi_minus", "step_length", "step_time",
                     "max_multiplier")


def _kuo_family_figure(rows: list[dict], fresh: list[dict], speed0: float, path) -> Path:
    plt = pyplot()
    fig, axes = plt.subplots(1, len(KUO_FAMILY_FIELDS), figsize=(2.6 * len(KUO_FAMILY_FIELDS), 2.8))
    nom = min(rows, key=lambda r: abs(r["speed"] - speed0))
    for ax, f in zip(axes, KUO_FAMILY_FIELDS):
        ax.plot([r["speed"] for r in rows], [r[f] for r in rows], "o-", ms=3, label="continued")
        ax.plot([r["speed"] for r in fresh], [r[f] for r in fresh], "x", ms=5, label="solved fresh")
        ax.plot([nom["speed"]], [nom[f]], "r*", ms=9)
        ax.set(xlabel="speed", title=f)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6)
    return save_figure(fig, path)


def _family_text(rows: list[dict], fresh: list[dict], nominal_phi: float, thesis: dict) -> str:
    """What selects the nominal member, and where the fresh solves leave its branch, from the data."""
    phi = np.array([r["phi0"] for r in rows])
    text = (f"F(x, P) = x alone has a one-parameter family of solutions ({len(rows)} members shown, followed from the "
            f"nominal by continuation, speeds {min(r['speed'] for r in rows):.4f} to {max(r['speed'] for r in rows):.4f})"
            f"; the condition speed = {thesis['speed']} selects the nominal member.")
    if np.abs(phi).max() < 1e-8:
        text += (f"  phi0 vanishes along the whole branch (largest |phi0| {np.abs(phi).max():.1e}): the swing leg "
                 "passes the stance leg at mid-stance in every member, so within the branch phi0 = 0 selects nothing.")
    else:
        text += (f"  phi0 varies along the branch ({phi.min():.2e} to {phi.max():.2e}); the nominal's is "
                 f"{nominal_phi:.2e}.")
    mult = np.array([r["max_multiplier"] for r in rows])
    worst = rows[int(np.argmax(mult))]
    text += (f"  Along the branch the largest |multiplier| runs from {mult.min():.4f} to {mult.max():.4f} (at speed "
             f"{worst['speed']:.4f})")
    cross = [k for k in range(len(rows) - 1) if (mult[k] - 1) * (mult[k + 1] - 1) < 0]
    if cross:
        k = cross[0]
        v = rows[k]["speed"] + (1 - mult[k]) * (rows[k + 1]["speed"] - rows[k]["speed"]) / (mult[k + 1] - mult[k])
        text += (f"; it crosses 1 between speeds {rows[k]['speed']:.4f} and {rows[k + 1]['speed']:.4f} (near {v:.4f} by "
                 "linear interpolation): the branch is stable on the slower side only.")
    else:
        text += "; every member is " + ("stable." if mult.max() < 1 else "unstable.")
    by_speed = {round(r["speed"], 9): r for r in rows}
    off = [(f, by_speed[round(f["speed"], 9)]) for f in fresh if round(f["speed"], 9) in by_speed
           and abs(f["phi0"] - by_speed[round(f["speed"], 9)]["phi0"]) > 1e-6]
    if off:
        text += ("  Solved fresh from the default guess, " + ", ".join(f"speed {f['speed']:.4f}" for f, _ in off)
                 + " land on a second cycle at the same speed (phi0 " + ", ".join(f"{f['phi0']:.2e}" for f, _ in off)
                 + ", largest |multiplier| " + ", ".join(f"{f['max_multiplier']:.4f}" for f, _ in off)
                 + ", against " + ", ".join(f"{c['max_multiplier']:.4f}" for _, c in off)
                 + " on the nominal's branch): two branches of period-one cycles cross near there, and a sweep that "
                   "solves each speed from scratch switches between them.")
        if all(f["max_multiplier"] < 1 < c["max_multiplier"] for f, c in off):
            text += ("  Past the crossing the second branch is the stable one: the branches exchange stability (a "
                     "transcritical branch point, not a fold; both branches go on through it), so phi0 = 0 is what "
                     "tells the nominal's branch from the other.")
    else:
        text += "  Solved fresh from the default guess, every speed lands on the same branch."
    lengths = [r["step_length"] for r in rows]
    text += (f"  Step length runs from {min(lengths):.4f} to {max(lengths):.4f} over these members (the thesis's human "
             f"value {thesis['step_length']} is "
             + ("inside" if min(lengths) <= thesis["step_length"] <= max(lengths) else "outside")
             + " that range).")
    return text


@renders("kuo-nominal")
def render_kuo_nominal(data: dict, ctx: Context) -> Report:
    th = data["thesis"]
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for label, traj in data["convergence"].items():
        ax.plot(np.arange(len(traj)), [np.nan if v is None else v for v in traj], "o-", ms=4, label=label)
    ax.axhline(data["state"]["theta_dot"], color="k", lw=0.6)
    ax.set(xlabel="step k", ylabel="mid-stance theta_dot_k", title=f"Kuo walker, foot placement, from {data['start']:g}")
    ax.legend(fontsize=8)
    fig_path = save_figure(fig, ctx.out / "kuo_convergence.png")
    values = {"theta_dot": data["state"]["theta_dot"], "phi": data["state"]["phi"], "phi_dot": data["state"]["phi_dot"],
              "phi_minus": data["controls"]["phi_minus"], "P": data["controls"]["P"],
              "step_length": data["step_length"], "step_time": data["step_time"], "speed": data["speed"]}
    csv = save_table(ctx.out / "kuo_nominal", {"quantity": np.array(list(values)), "value": np.array(list(values.values()))},
                     {"k": th["k"]})
    rows = data["family"]
    family_path = _kuo_family_figure(rows, data["family_fresh"], th["speed"], ctx.out / "kuo_family.png")
    md = [f"Passive leg swing (hip torque off), hip spring k = {th['k']}, solved for (theta_dot, phi, phi_dot, P) with "
          f"F(x, P) = x and speed = step length / step time = {th['speed']} (mid-stance to mid-stance).", "",
          _family_text(rows, data["family_fresh"], data["state"]["phi"], th), "",
          table(["speed", "theta_dot0", "phi0", "phi_dot0", "P0", "phi^-", "step length", "step time",
                 "largest |multiplier|"], [tuple(r.values()) for r in rows], 6), "",
          "Each speed solved fresh from the default guess:", "",
          table(["speed", "theta_dot0", "phi0", "phi_dot0", "P0", "phi^-", "step length", "step time",
                 "largest |multiplier|"], [tuple(r.values()) for r in data["family_fresh"]], 6), "",
          figure(family_path, "The family of passive-swing cycles near the nominal (star): continued (line) and "
                              "solved fresh (crosses)"), "",
          table(["quantity", "stepmap"],
                [("speed (condition)", data["speed"]), ("hip work per step (passive swing)", data["hip_work"]),
                 ("push-off work per step P^2/2 (M g l)", data["push_off_work"]),
                 ("largest |multiplier|", data["multipliers"][0])], 4), "",
          f"The thesis quotes the human step length {th['step_length']} and time {th['step_time']} "
          f"(= {th['step_length']} / {th['speed']}); the model's cycle at that speed has the step length and time above.",
          "", figure(fig_path, f"Fig. 9: foot-placement OCLF from theta_dot = {data['start']:g}")]
    return Report("kuo-nominal", "Nominal cycle of the Kuo walker (3.5.1)", "\n".join(md), data,
                  [fig_path, family_path, csv])


def _nominal_hip_cot(study: SavedStudy) -> str:
    """What the hip COT is at sigma = 0, from the study."""
    at0 = [r["hip_cot"] for r in study.rows if r["sigma"] == 0 and r["hip_cot"] is not None]
    if not at0:
        return ""
    if max(at0) > 0:
        return (f"Here the hip COT at sigma = 0 is {min(at0):.3g} to {max(at0):.3g}: the cubic swing trajectories do hip "
                "work even on the nominal cycle.")
    return "Here the hip COT at sigma = 0 is zero as well."


@target("kuo-robustness", "Figs. 10-13: foot placement vs push-off OCLF on step-ups and step-downs")
def compute_kuo_robustness(ctx: Context) -> dict:
    cyc = _kuo_cycle(THESIS["kuo"]["speed"])
    if not cyc.ok:
        raise RuntimeError(f"kuo-robustness: the nominal cycle did not converge ({cyc.status})")
    specs = _oclf_settings(FOOT) + _oclf_settings(PUSH)
    data = {"k": THESIS["kuo"]["k"], "speed": THESIS["kuo"]["speed"], "nominal": cyc.as_json(),
            "foot": [s.label for s in specs[:len(CS)]], "push": [s.label for s in specs[len(CS):]],
            "study": _study(ctx, cyc, specs, step_ups=True, tag="rollouts-kuo"),
            "run_sizes": _run_sizes(ctx, step_ups=True)}
    return {**data, "comparisons": _kuo_robustness_rows(data)}


def _kuo_robustness_rows(data: dict) -> list:
    """Figs. 10-13 and the findings of 3.6 on the study's rows."""
    st = SavedStudy(data["study"])
    foot, push = data["foot"], data["push"]
    down, up = [s for s in st.sigmas if s > 0], [s for s in st.sigmas if s < 0]
    steps = {lab: {"down": _mean(st, lab, "steps_to_failure", down), "up": _mean(st, lab, "steps_to_failure", up)}
             for lab in foot + push}
    spread_down = max(max(steps[lab]["down"] for lab in labs) - min(steps[lab]["down"] for lab in labs)
                      for labs in (foot, push))
    fmt_steps = "; ".join(f"{lab} {v['down']:.0f} down, {v['up']:.0f} up" for lab, v in steps.items())
    rows = [claim("ch3.fig10.c_step_down", spread_down <= 0.1 * st.n_steps, spread_down,
                  why="mean steps to failure: " + fmt_steps),
            claim("ch3.fig10.asymmetry", all(v["down"] >= v["up"] for v in steps.values())
                  and any(v["down"] > v["up"] for v in steps.values()), why="mean steps to failure: " + fmt_steps)]
    same = max(abs(steps[f]["down"] - steps[p]["down"]) + abs(steps[f]["up"] - steps[p]["up"]) for f, p in zip(foot, push))
    rows.append(claim("ch3.s3.6.finding1", same <= 0.1 * st.n_steps, same, why="mean steps to failure: " + fmt_steps))
    phi = st.series("oclf-1", "mean_abs_phi_minus")
    rows.append(claim("ch3.s3.6.finding3.foot", bool(np.all(np.diff(phi) > 0)),
                      why="mean |phi^-| of c = 1 over sigma " + ", ".join(f"{v:.4f}" for v in phi)))
    pushes = st.series("push-oclf-1", "mean_push")
    i0 = int(np.argmin(np.abs(st.sigmas)))
    flat_up = np.ptp(pushes[:i0 + 1]) <= 0.05 * pushes[i0]
    falls_down = bool(np.all(np.diff(pushes[i0:]) < 0))
    lengths = st.series("push-oclf-1", "step_length")
    rows.append(claim("ch3.s3.6.finding3.push", flat_up and falls_down,
                      why=f"with the foot placement held, the step-up's early foot-strike shortens the step only a "
                          f"little (step length {lengths[0]:.4f} at sigma = {st.sigmas[0]:g} against {lengths[i0]:.4f} at "
                          "0), so the smaller collision loss does not make up the height climbed and the dead-beat "
                          "push-off rises for step-ups: " + ", ".join(f"{v:.4f}" for v in pushes) + " over sigma"))
    at0 = [r["hip_cot"] for r in st.rows if r["sigma"] == 0 and r["hip_cot"] is not None]
    rows.append(compare("ch3.fig12.hip_cot_nominal", max(at0) if at0 else None,
                        why="the nominal cycle's swing is passive (kuo-nominal: hip work 0 with the inner loop off), but "
                            "the inner loop of 3.4.5 tracks the two cubic swing trajectories of 2.4.3, which are not the "
                            "passive swing and do hip work on the nominal cycle too"))
    hip = {lab: st.series(lab, "hip_cot") for lab in foot + push}
    rises = all(np.all(np.delete(v, i0) > v[i0]) for v in hip.values())
    rows.append(claim("ch3.fig12.hip_cot_rises", rises))
    pcot = {lab: {"down": _mean(st, lab, "push_cot", down), "up": _mean(st, lab, "push_cot", up),
                  "zero": float(st.value(lab, 0.0, "push_cot"))} for lab in foot + push}
    pc_text = "; ".join(f"{lab} {v['up']:.4f} up, {v['zero']:.4f} at 0, {v['down']:.4f} down" for lab, v in pcot.items())
    general = sum(v["down"] < v["zero"] < v["up"] for v in pcot.values())
    exceptions = (f"it holds for {general} of the {len(pcot)} controllers (mean push-off COT: {pc_text}): the dead-beat "
                  "ones; at c < 1 the OCLF dissipates a step-down's energy slowly with shorter steps (the thesis's own "
                  "exception at c = 0.25, 3.5.3.3), so a push-off per shorter step costs more per distance")
    rows.append(claim("ch3.fig13.push_cot", general > len(pcot) / 2, why=exceptions))
    half = _mean(st, "push-oclf-0.25", "hip_cot", down) / _mean(st, "oclf-0.25", "hip_cot", down)
    rows.append(compare("ch3.s3.6.finding4.hip_half", half, why=_half_why(st, down)))
    ankle = sum(v["down"] < v["up"] for v in pcot.values())
    rows.append(claim("ch3.s3.6.finding4.ankle", ankle > len(pcot) / 2, why=exceptions))
    hcot = {lab: {"down": _mean(st, lab, "hip_cot", down), "up": _mean(st, lab, "hip_cot", up)} for lab in foot + push}
    hc_text = "; ".join(f"{lab} {v['up']:.3f} up, {v['down']:.3f} down" for lab, v in hcot.items())
    rows.append(claim("ch3.s3.6.finding4.hip", all(v["up"] < v["down"] for v in hcot.values()),
                      why="mean hip COT: " + hc_text))
    allsig = [s for s in st.sigmas if s != 0]
    cheaper = all(_mean(st, labs[-1], f, allsig) < min(_mean(st, lab, f, allsig) for lab in labs[:-1])
                  for labs in (foot, push) for f in ("hip_cot", "push_cot"))
    rows.append(claim("ch3.s3.6.finding5", cheaper, why="c = 1 has the lowest hip COT with both strategies ("
                      + _fmt_by({lab: _mean(st, lab, "hip_cot", allsig) for lab in foot + push})
                      + " over sigma != 0) but not the lowest push-off COT (" + _fmt_by(
                          {lab: _mean(st, lab, "push_cot", allsig) for lab in foot + push})
                      + "): restoring the speed within one step takes the larger push-offs on step-ups above"))
    return rows_json(rows)


@renders("kuo-robustness")
def render_kuo_robustness(data: dict, ctx: Context) -> Report:
    study = SavedStudy(data["study"])
    foot, push = data["foot"], data["push"]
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
    csv = _save_study(ctx, study, "kuo_robustness", {"k": data["k"], "speed": data["speed"]})
    md = [f"{study.n_terrains} terrains x {study.n_steps} steps per sigma (seed {study.seed}); h uniform on [0, sigma] "
          "for sigma > 0 (step-downs) and [sigma, 0] for sigma < 0 (step-ups), one sign per run as in 3.6.", "",
          table(["controller", "sigma", "steps", "mean |phi^-|", "mean P", "hip COT", "push COT", "failures"],
                [(r["controller"], r["sigma"], r["steps_to_failure"], r["mean_abs_phi_minus"], r["mean_push"],
                  r["hip_cot"], r["push_cot"], _failures(r)) for r in study.rows], 4), "",
          "Thesis (3.5.3): similar steps to failure for both strategies and all c (no actuator limits); a steeper "
          "drop for step-ups than step-downs; hip COT zero at sigma = 0 (the nominal swing is passive).  "
          + _nominal_hip_cot(study), ""] + \
        [figure(p, cap) for p, cap in zip(paths, ("Fig. 10: steps to failure", "Fig. 11: control actions",
                                                 "Fig. 12: hip cost of transport", "Fig. 13: push-off cost of transport"))]
    return Report("kuo-robustness", "Foot placement and push-off control of the Kuo walker (Figs. 10-13)",
                  "\n".join(md), data, paths + [csv])


# -- benchmarks --------------------------------------------------------------------------------
@benchmark("fig5-sweep")
def bench_fig5_sweep(quick: bool) -> dict:
    """The Fig. 5 sweep (10 terrains x 400 steps x 11 sigmas x 4 controllers; --quick: 3 x 100)."""
    cycle = passive_cycle()
    specs = [ControllerSettings("passive")] + _oclf_settings()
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


@benchmark("controlled-walker-step")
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

