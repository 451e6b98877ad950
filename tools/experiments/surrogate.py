"""``stepmap reproduce surrogate``: the 100,000-step dataset and the polynomial surrogates of
thesis 7.4.2 (failure counts per rule of 7.4.1, rule variants, fit accuracy beside the thesis)."""

from __future__ import annotations

import time

import numpy as np

from ...errors import InputError
from ...failures import Failure
from ...optim.core import reference
from ...optim.learning.dataset import FailureRules, Grid, StepDataset, dataset_grid, rule_variants, step_dataset, step_rows
from ...optim.learning.feasibility import fit_success_classifier
from ...optim.infra.parallel import executor
from ...optim.learning.surrogate import fit_planning_surrogate, fit_step_surrogate
from ..bench import benchmark
from ..comparison import compare, rows_json
from ..reproduce import Context, Report, figure, pyplot, save_figure, table, renders, rounded, target

# -- the hopper's dataset of 7.4.2.1 and its readings of the rules of 7.4.1 ---------------------
MODEL = "hopper_nondim"
#: the input ranges of 7.4.2.1 (apex speed, apex height, theta in rad, Pb and Pt in m g)
THESIS_RANGES = {"xdot": (0.5, 2.0), "y": (1.01, 1.5), "theta": (0.035, 0.7854), "Pb": (0.0, 7.0), "Pt": (0.0, 7.0)}
#: the outputs recorded beside the next apex (7.4.2.1): energy, apex to touchdown, stance, take-off
#: to apex, step length
OUTPUTS = ("energy", "t_fall", "t_stance", "t_rise", "step_length")
#: the failure codes a hopper step can end with: the four rules of 7.4.1 and two more
RULES = {
    "FELL_BACKWARDS": "rule (1): xdot < 0",
    "BELOW_GROUND": "rule (2): body below the ground",
    "TOOK_OFF_DOWNWARDS": "rule (3): ydot < 0 at take-off",
    "APEX_BELOW_LEG_LENGTH": "rule (4): next apex below l0",
    "NO_TOUCHDOWN": "apex below the touchdown height cos(theta)",
    "EVENT_NOT_FOUND": "no take-off within the stance time limit",
    "NON_FINITE_INPUT": "NaN or inf input",
}
#: shares of test points within 90% accuracy printed in 7.4.2.2
THESIS_WITHIN_90 = {"next_xdot": 0.942, "next_y": 0.961, "energy": 0.931, "t_fall": 0.97, "t_stance": 0.932,
                    "t_rise": 0.92, "step_length": 0.937}


def thesis_grid(counts: int = 10) -> Grid:
    """The 7.4.2.1 grid: ten values of each input (100,000 points)."""
    return dataset_grid(MODEL, THESIS_RANGES, counts)


def literal_increment_grid() -> Grid:
    """7.4.2.1 read literally for the height: 1.01 in 0.05 increments (ten values end at 1.46, not
    1.5; the other printed increments equal (upper - lower) / 9)."""
    g = thesis_grid()
    axes = list(g.axes)
    axes[1] = tuple(float(v) for v in 1.01 + 0.05 * np.arange(10))
    return Grid(g.names, tuple(axes))


def thesis_dataset(points=None, rules: FailureRules | None = None, **kw) -> StepDataset:
    """The dataset of 7.4.2.1 (``hopper_nondim``, the recorded outputs :data:`OUTPUTS`) on
    ``points`` (default: :func:`thesis_grid`) under ``rules`` (default: as generated); ``kw`` as
    :func:`step_dataset`."""
    return step_dataset(MODEL, thesis_grid().points() if points is None else points, rules or FailureRules(),
                        outputs=OUTPUTS, **kw)


def reading(switch: str = "ydot", backwards: str = "stance", stance_limit: float = 1.0) -> FailureRules:
    """A reading of 7.4.1: the compression/restitution switch at ydot = 0 or l' = 0; rule (1)
    checked at every stance state or on the next apex speed only; the stance time limit's multiple."""
    if backwards not in ("stance", "apex"):
        raise InputError(f"backwards must be 'stance' or 'apex', got {backwards!r}")
    return FailureRules(options={} if switch == "ydot" else {"switch": switch},
                        at_exit={"FELL_BACKWARDS": "xdot"} if backwards == "apex" else {}, time_limit=stance_limit)


def reading_label(rules: FailureRules) -> str:
    parts = [f"switch {dict(rules.options).get('switch', 'ydot')}",
             f"rule (1) {'at apex' if rules.at_exit else 'in stance'}"]
    if rules.time_limit != 1.0:
        parts.append(f"stance limit x{rules.time_limit:g}")
    return ", ".join(parts)


#: readings of 7.4.1 examined for their failure counts
RULE_VARIANTS = (reading(), reading(backwards="apex"), reading(stance_limit=4.0),
                 reading(backwards="apex", stance_limit=4.0), reading(switch="ldot"),
                 reading(switch="ldot", backwards="apex", stance_limit=4.0))


def scipy_sample(points: np.ndarray, n: int, seed: int, rtol: float = 1e-10) -> dict:
    """Step ``n`` random rows with the scipy DOP853 reference (rtol 1e-10: the exact map's accuracy):
    its rate and its agreement with the exact map."""
    rng = np.random.default_rng(seed)
    rows = points[rng.choice(len(points), n, replace=False)]
    t0 = time.perf_counter()
    refs = [reference.hopper_nondim_step(*r, rtol=rtol, atol=rtol * 1e-2) for r in rows]
    seconds = time.perf_counter() - t0
    ours = step_rows(MODEL, rows, reading(backwards="apex"), outputs=())   # the reference checks rule (1) nowhere in stance
    ok = (ours["failure"] == 0) & np.array([r.failure == Failure.NONE for r in refs])
    err = [np.max(np.abs(np.array([ours["next_xdot"][i], ours["next_y"][i]]) - refs[i].next_state))
           for i in np.flatnonzero(ok)]
    ref_codes = np.array([int(r.failure) for r in refs])
    comparable = ours["failure"] != int(Failure.FELL_BACKWARDS)
    return {"n": n, "seconds": seconds, "steps_per_s": n / seconds, "both_ok": int(ok.sum()),
            "max_state_error": float(max(err)) if err else float("nan"),
            "failure_agreement": float(np.mean(ref_codes[comparable] == ours["failure"][comparable]))}


@target("surrogate", "ch. 7: 100,000-step dataset (7.4.2.1), failures per rule, polynomial surrogates (7.4.2.2)")
def compute(ctx: Context) -> dict:
    """The dataset, its failures per rule and under other readings of the rules, the fits, the
    success classifier and the scipy check: numbers only (the datasets and fits are saved beside)."""
    grid = thesis_grid()
    points = grid.points()
    t0 = time.perf_counter()
    with executor(workers=ctx.workers, scheduler=ctx.scheduler) as ex:
        data = thesis_dataset(points, executor=ex, directory=ctx.out / "chunks", resume=ctx.resume,
                              desc="surrogate dataset")
    dataset_s = time.perf_counter() - t0
    inprocess_s = None
    if not ctx.quick:                                        # the same steps in this process (threads)
        t0 = time.perf_counter()
        step_rows(MODEL, points, outputs=OUTPUTS)
        inprocess_s = time.perf_counter() - t0
    data.save(ctx.out / "dataset")
    sp = scipy_sample(points, 40 if ctx.quick else 300, ctx.seed)
    sp_loose = scipy_sample(points, 40 if ctx.quick else 300, ctx.seed, rtol=1e-6)

    variants = rule_variants(MODEL, {"thesis grid": points},
                             RULE_VARIANTS[1:3] + RULE_VARIANTS[4:5] if ctx.quick else RULE_VARIANTS[1:])
    variants += rule_variants(MODEL, {"y in 0.05 steps": literal_increment_grid().points()}, RULE_VARIANTS[:1])

    fit = fit_step_surrogate(data, seed=ctx.seed)
    box = fit_planning_surrogate(data, seed=ctx.seed)
    fit.surrogate.save(ctx.out / "surrogate_thesis")
    box.surrogate.save(ctx.out / "surrogate_box")
    classifier, cq_ = fit_success_classifier(data, seed=ctx.seed)
    classifier.save(ctx.out / "success_classifier")
    constrained = None if ctx.quick else fit_step_surrogate(data, seed=ctx.seed,
                                                            min_values={"energy": 0.0, "t_rise": 0.0})
    # which reading of the rules moves the map's accuracy toward the thesis's?
    readings = []
    for rules in (() if ctx.quick else (reading(switch="ldot"), reading(backwards="apex"))):
        alt = thesis_dataset(points, rules)
        qa = fit_step_surrogate(alt, seed=ctx.seed).quality
        readings.append({"reading": reading_label(rules), "successes": int(alt.ok.sum()),
                         "within_90pct": {n: qa[n].within_90pct for n in NAMES}})
    q = fit.quality
    subsets = _subset_fits(data, ctx.seed)
    result = {"grid": {"size": int(grid.size), "names": list(grid.names)}, "seed": ctx.seed,
            "failures": {"total": int((~data.ok).sum()), "per_rule": data.failure_counts()},
            "successes": int(data.ok.sum()),
            "within_90pct": {n: q[n].within_90pct for n in NAMES}, "thesis_within_90pct": THESIS_WITHIN_90,
            "rms": {n: q[n].rms for n in NAMES}, "max_abs_error": {n: q[n].max_abs for n in NAMES},
            "degree": {n: fit.surrogate.polynomials[n].degree for n in NAMES},
            "terms": {n: len(fit.surrogate.polynomials[n].exponents) for n in NAMES},
            "box_fit_within_90pct": {n: box.quality[n].within_90pct for n in NAMES},
            "test_points": {n: {"exact": rounded(fit.test_true[n]), "polynomial": rounded(fit.test_predicted[n])}
                            for n in NAMES},
            "classifier": {"accuracy": cq_.accuracy, "accepted": cq_.accepted, "accepted_failing": cq_.accepted_failing,
                           "probability": classifier.metadata["probability"]},
            "readings": readings,
            "constrained_within_90pct": None if constrained is None else
            {n: constrained.quality[n].within_90pct for n in ("energy", "t_rise")},
            "variants": [{"input_set": v.grid, "reading": reading_label(v.rules), "failures": v.failures,
                          "successes": v.successes,
                          "per_rule": v.counts} for v in variants],
            "timing": {"dataset_s": dataset_s, "dataset_inprocess_s": inprocess_s, "executor": type(ex).__name__,
                       "steps": len(points), "scipy_steps_per_s": sp["steps_per_s"],
                       "scipy_100k_two_cores_s_estimate": len(points) / sp["steps_per_s"] / 2,
                       "scipy_rtol1e-6_steps_per_s": sp_loose["steps_per_s"],
                       "scipy_rtol1e-6_100k_two_cores_s_estimate": len(points) / sp_loose["steps_per_s"] / 2,
                       "scipy_rtol1e-6_max_state_error": sp_loose["max_state_error"]},
            "scipy_check": sp, "subset_fits": subsets,
            "train_test": {"train": len(fit.train), "test": len(fit.test)},
            "run_sizes": {"dataset": f"{grid.size:,} steps (the thesis's grid)",
                          "scipy check": f"{sp['n']} rows", "rule readings": len(variants)}}
    result["comparisons"] = _rows(result)
    return result


def _subset_fits(data, seed: int) -> dict:
    """The thesis-style fit on subsets of the successful steps (which steps are fitted moves the
    accuracy shares): all, those whose three phases each last at most one time unit sqrt(l0/g)
    (an integrator span of one time unit per phase), the next apex at most 1.5 l0 high, the next
    apex inside the data box."""
    o, ok = data.outputs, data.ok
    sel = {"all successes": ok,
           "each phase <= 1 time unit": ok & (o["t_fall"] <= 1) & (o["t_stance"] <= 1) & (o["t_rise"] <= 1),
           "next apex y <= 1.5": ok & (o["next_y"] <= 1.5),
           "next apex in the data box": ok & (o["next_xdot"] >= 0.5) & (o["next_xdot"] <= 2.0) & (o["next_y"] >= 1.01)
           & (o["next_y"] <= 1.5)}
    out = {}
    for name, mask in sel.items():
        q = fit_step_surrogate(data, seed=seed, select=mask).quality
        out[name] = {"successes": int(mask.sum()), "within_90pct": {n: q[n].within_90pct for n in NAMES}}
    return out


def _rows(d: dict) -> list:
    """Section 7.4.2's printed numbers beside ours."""
    readings = ", ".join(f"{v['input_set']}, {v['reading']}: {v['failures']:,}" for v in d["variants"])
    sp = d["scipy_check"]
    count_why = (f"the count depends on how the rules of 7.4.1 are read, not on the integration: our steps agree with an "
                 f"independent scipy DOP853 integration (next apex to {sp['max_state_error']:.0e}, failure codes on "
                 f"{100 * sp['failure_agreement']:.1f} % of the rows it judges), and the readings tried give {readings} "
                 "failures; the thesis's code is not published, so its reading cannot be recovered")
    split = d["train_test"]
    rows = [compare("ch7.s7.4.2.1.failed", d["failures"]["total"], why=count_why),
            compare("ch7.s7.4.2.1.successful", d["successes"], why=count_why),
            compare("ch7.s7.4.2.1.training", split["train"], why="75 % of our successful steps (their count differs)"),
            compare("ch7.s7.4.2.1.testing", split["test"], why="25 % of our successful steps (their count differs)"),
            compare("ch7.s7.4.2.2.terms", d["terms"]["next_xdot"])]
    sub = d["subset_fits"]
    for k in NAMES:
        why = ("the share depends on which successful steps are fitted: " + "; ".join(
            f"{name} ({v['successes']:,}): {100 * v['within_90pct'][k]:.1f} %" for name, v in sub.items())
            + f"; the thesis fitted its {31740:,} successes, another set (its failure count differs)")
        rows.append(compare(f"ch7.s7.4.2.2.within_90.{k}", 100 * d["within_90pct"][k], why=why))
    return rows_json(rows)


#: the fitted outputs, in the report's order
NAMES = ("next_xdot", "next_y") + OUTPUTS


@renders("surrogate")
def render(data: dict, ctx: Context) -> Report:
    """Figures and Markdown from ``compute``'s data alone."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 4, figsize=(15, 7))
    within, thesis = data["within_90pct"], data["thesis_within_90pct"]
    for ax, n in zip(axes.flat, NAMES):
        t, pr = np.asarray(data["test_points"][n]["exact"]), np.asarray(data["test_points"][n]["polynomial"])
        ax.plot(t, pr, ".", ms=1, alpha=0.3)
        lim = [min(t.min(), pr.min()), max(t.max(), pr.max())]
        ax.plot(lim, lim, "k-", lw=0.6)
        ax.plot(lim, [v * 1.1 for v in lim], "r--", lw=0.5)
        ax.plot(lim, [v * 0.9 for v in lim], "r--", lw=0.5)
        ax.set(title=f"{n}: {100 * within[n]:.1f}% within 10% (thesis {100 * thesis[n]:.1f}%)",
               xlabel="exact map", ylabel="polynomial")
        ax.title.set_fontsize(8)
    axes.flat[-1].axis("off")
    fq = save_figure(fig, ctx.out / "fit_quality.png")
    counts, variants = data["failures"]["per_rule"], data["variants"]
    failures, successes = data["failures"]["total"], data["successes"]
    fig, ax = plt.subplots(figsize=(10, 4))
    rule_names = [r for r in RULES if r != "NON_FINITE_INPUT"]
    base_row = [counts[r] for r in rule_names]
    all_rows = [base_row] + [[v["per_rule"].get(r, 0) for r in rule_names] for v in variants]
    all_labels = ["thesis grid: as generated"] + [f"{v['input_set']}: {v['reading']}" for v in variants]
    width = 0.8 / len(all_rows)
    for k, row in enumerate(all_rows):
        ax.bar(np.arange(len(rule_names)) + k * width, row, width, label=all_labels[k])
    ax.set_xticks(np.arange(len(rule_names)) + 0.4, rule_names, rotation=15, fontsize=7)
    ax.set(ylabel=f"failed steps (of {data['grid']['size']:,})", title="failures per rule of 7.4.1 under readings of the rules")
    ax.legend(fontsize=6)
    ff = save_figure(fig, ctx.out / "failures.png")

    grid, tm, sp, cl = data["grid"], data["timing"], data["scipy_check"], data["classifier"]
    md = [f"Dataset: {grid['size']:,} inputs (ten values each of {', '.join(grid['names'])}), `hopper_nondim` "
          f"(beta = 40, eps = 0), rules of 7.4.1 as generated (switch ydot = 0, rule 1 checked at every stance state).",
          "", table(["", "count"], [["failed", failures], ["successful", successes]]
                    + [[f"{n} ({RULES[n]})", counts[n]] for n in RULES]), "",
          "Readings of the rules (failed and successful steps of the same 100,000 inputs):", "",
          table(["input set", "reading", "failed", "successful", *rule_names],
                [["thesis grid", "as generated", failures, successes, *base_row]]
                + [[v["input_set"], v["reading"], v["failures"], v["successes"],
                    *[v["per_rule"].get(r, 0) for r in rule_names]] for v in variants]),
          "", figure(ff, "Failures per rule under each reading"), "",
          f"Time: {tm['dataset_s']:.1f} s for the dataset through the executor ({tm['executor']}, chunked, checkpointed)"
          + (f" and {tm['dataset_inprocess_s']:.1f} s in one process (threads)" if tm["dataset_inprocess_s"] else "")
          + "; scipy DOP853 at the same accuracy: "
          + f"{tm['scipy_steps_per_s']:.0f} steps/s on one core (n = {sp['n']}), i.e. about "
          f"{tm['scipy_100k_two_cores_s_estimate']:.0f} s for {tm['steps']:,} steps on two cores. On the scipy sample the "
          f"next apex states agree to {sp['max_state_error']:.1e} where both succeed and the failure codes agree on "
          f"{100 * sp['failure_agreement']:.1f}% of the rows the reference can judge. At rtol 1e-6 scipy steps "
          f"{tm['scipy_rtol1e-6_steps_per_s']:.0f}/s (about {tm['scipy_rtol1e-6_100k_two_cores_s_estimate']:.0f} s on two "
          f"cores) with next-apex errors up to {tm['scipy_rtol1e-6_max_state_error']:.1e}.", "",
          "Fits (75/25 split, seed %d; share of test points within 90%% accuracy):" % data["seed"], "",
          table(["output", "degree", "terms", "thesis", "stepmap", "RMS", "worst |error|", "box-fit share"],
                [[n, data["degree"][n], data["terms"][n], thesis[n], within[n], data["rms"][n],
                  data["max_abs_error"][n], data["box_fit_within_90pct"][n]] for n in NAMES], 4), "",
          "The box fit uses only the successful steps whose next apex stays in the data box (0.5 <= xdot <= 2, "
          "1.01 <= y <= 1.5), where the planner keeps every apex; the stepping-stone MPC uses it.", "",
          figure(fq, "Polynomial vs exact map on the test points (dashed: 10% band)")]
    md += ["", f"Success classifier (cubic logistic regression on all {grid['size']:,} rows, for the planner): "
           f"{100 * cl['accuracy']:.2f}% of the test rows classified correctly; of the {cl['accepted']} test rows it "
           f"accepts at P >= {cl['probability']:g}, {100 * cl['accepted_failing']:.2f}% fail."]
    if data["readings"]:
        md += ["", "Accuracy of the thesis-style fit under other readings of the rules:", "",
               table(["reading", "successful", *NAMES], [["as generated", successes] + [within[n] for n in NAMES]]
                     + [[r["reading"], r["successes"]] + [r["within_90pct"][n] for n in NAMES] for r in data["readings"]], 3)]
    if data["constrained_within_90pct"] is not None:
        cq = data["constrained_within_90pct"]
        md += ["", "Least squares with cvxpy constraints energy >= 0, t_rise >= 0 at every training input: "
               + ", ".join(f"{n} {100 * cq[n]:.1f}% (unconstrained {100 * within[n]:.1f}%)" for n in ("energy", "t_rise"))]
    files = [ctx.out / f for f in ("dataset.npz", "surrogate_thesis.npz", "surrogate_box.npz", "success_classifier.npz")]
    return Report("surrogate", "Surrogate step map: dataset, failures and polynomial fits (thesis 7.4.2)",
                  "\n".join(md), data, [f for f in files if f.exists()] + [fq, ff])


@benchmark("dataset")
def bench_dataset(quick: bool) -> dict:
    """The 100,000-step dataset through two local processes vs scipy on a sample."""
    import tempfile
    from pathlib import Path

    points = thesis_grid().points()
    step_rows(MODEL, points[:512], outputs=OUTPUTS)           # compile / warm up
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        with executor(workers=2) as ex:
            thesis_dataset(points, executor=ex, directory=Path(tmp) / "chunks")
        dataset_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    step_rows(MODEL, points, outputs=OUTPUTS)
    inprocess_s = time.perf_counter() - t0
    sp = scipy_sample(points, 30 if quick else 200, 1)
    loose = scipy_sample(points, 30 if quick else 200, 1, rtol=1e-6)
    est = len(points) / sp["steps_per_s"] / 2
    return {"dataset_100k_two_processes_s": dataset_s, "dataset_100k_in_process_s": inprocess_s,
            "scipy_dataset_steps_per_s": sp["steps_per_s"], "scipy_100k_two_cores_s_estimate": est,
            "scipy_rtol1e-6_100k_two_cores_s_estimate": len(points) / loose["steps_per_s"] / 2,
            "scipy_rtol1e-6_max_state_error": loose["max_state_error"],
            "dataset_speedup_vs_scipy": est / dataset_s}
