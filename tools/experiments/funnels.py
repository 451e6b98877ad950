"""``stepmap reproduce hopper-funnels``: ROA estimates, the Table II library and funnel transitions
between limit cycles (thesis ch. 5: 5.4.3, Algorithm 1, examples 1-3, Tables I-III), and the
funnel benchmarks of ``stepmap bench``."""

from __future__ import annotations

import shutil
import time

import numpy as np

from ...optim.agility.compose import FunnelPlan, funnel_transition
from ...optim.control.energy_switch import EnergySwitch
from ...optim.agility.library import (TABLE_II, UNBOUNDED_CONTROLS, UNBOUNDED_PATH, CycleLibrary, leg_force_bound)
from ...optim.core.model import builtin_model
from ...optim.infra.parallel import executor
from ...optim.agility.roa import ROASettings, certify_by_sampling
from ..bench import benchmark
from ..reproduce import Context, Report, figure, pyplot, save_figure, table, target

#: numbers printed in the thesis (section cited); compared, never used as inputs
THESIS = {
    "example_1": {"source": "5.5.1", "start": (4.20, 1.48), "goal": (5.0, 1.3), "S": (1.0, 11.1), "theta": 0.3465,
                  "max_eigenvalue": 1.33, "V": (1.0, 0.1, 0.01)},
    "example_2": {"source": "5.5.2, Table I", "start": (1.957, 1.5085), "goal": (2.0, 1.3), "theta": 0.1603},
    "example_3": {"source": "5.5.3, Tables II-III", "start": (2.0, 1.2), "goal": (5.0, 2.0),
                  "S": ((1, 25), (1, 6.25), (1, 2.7778), (1, 1.5625), (1, 1)), "steps_unbounded": 7,
                  "steps_bounded": 9},
}
#: stop within DELTA of the goal (Algorithm 1; the thesis's delta is not printed)
DELTA = 0.01
#: decay rates tried where the bounded OCLF has none at alpha = 0.9
RELAX = (0.75, 0.5, 0.25, 0.1)
ROW_HEADERS = ["k", "i", "x_k", "theta", "Pb", "Pt", "E^k - E_i^k", "E^b", "E^t", "MCOT", "V_i(x_k)", "F_max",
               "alpha"]


def _library(fixed_points, settings=None, cache=None, path_max=None) -> CycleLibrary:
    lib = CycleLibrary(controls=UNBOUNDED_CONTROLS, path_max=path_max or UNBOUNDED_PATH, roa=settings, cache=cache)
    lib.extend(fixed_points)
    return lib


def _rows_md(plan: FunnelPlan) -> str:
    rows = [[str(r["k"]), str(r["cycle"]), "{" + ", ".join(f"{v:.4f}" for v in r["x"]) + "}", r["theta"], r["Pb"], r["Pt"],
             r["dE_k"], r["E_b"], r["E_t"], r["mcot"], r["V"], r["F_max"], r["alpha"]] for r in plan.rows()]
    end = "{" + ", ".join(f"{v:.4f}" for v in plan.final_state) + "}"
    rows.append([str(plan.n_steps), "", end] + [""] * (len(ROW_HEADERS) - 3))
    return table(ROW_HEADERS, rows, 4)


def _phase_plane(ax, lib: CycleLibrary, plans, labels, goal, title):
    m = builtin_model("hopper")
    for cyc in lib.cycles:
        pts = cyc.lyapunov.level_set(cyc.c, 200)
        ax.fill(pts[:, 0], pts[:, 1], alpha=0.15, color="C0")
        ax.plot(pts[:, 0], pts[:, 1], color="C0", lw=0.6)
        ax.plot(*cyc.fixed_point, "k+", ms=9)
    xlim, ylim = ax.get_xlim(), ax.get_ylim()
    sw = EnergySwitch.for_model(m, goal, m.parameter_vector())
    v = np.linspace(*xlim, 100)
    ax.plot(v, (sw.TE0 - 0.5 * sw.m * v ** 2) / (sw.m * sw.g), "k--", lw=0.8, label="TE of the goal cycle")
    ax.set_xlim(*xlim)
    ax.set_ylim(min(ylim[0], 0.95), ylim[1])
    for plan, lab, col in zip(plans, labels, ("C3", "C2", "C1")):
        X = plan.states
        ax.plot(X[:, 0], X[:, 1], "o-", color=col, ms=4, lw=0.8, label=f"{lab}: {plan.n_steps} steps ({plan.status})")
        for k, x in enumerate(X):
            ax.annotate(str(k), x, textcoords="offset points", xytext=(3, 3), fontsize=7, color=col)
    ax.axhline(1.0, color="0.5", lw=0.6)
    ax.set(xlabel="apex speed xdot (m/s)", ylabel="apex height y (m)", title=title)
    ax.legend(fontsize=7, loc="best")


def _controls_figure(plans, labels, path):
    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    for plan, lab, mk in zip(plans, labels, ("o-", "s--", "^:")):
        U = plan.controls
        k = np.arange(len(U))
        ax[0].plot(k, U[:, 0], mk, label=lab)
        ax[1].plot(k, U[:, 1], mk, label=f"Pb, {lab}")
        ax[1].plot(k, U[:, 2], mk, label=f"Pt, {lab}")
    ax[0].set(xlabel="step k", ylabel="theta (rad)", title="foot placement")
    ax[1].set(xlabel="step k", ylabel="force (N)", title="constant forces")
    for a in ax:
        a.legend(fontsize=7)
    return save_figure(fig, path)


def _structure_summary(plan: FunnelPlan, box: float) -> dict:
    U = plan.controls
    return {"steps": plan.n_steps, "status": plan.status, "energy": plan.energy,
            "mean_mcot": float(np.mean([s.outputs["mcot"] for s in plan.steps])),
            "max_F_max": float(max(s.outputs["F_max"] for s in plan.steps)),
            "steps_both_forces": int(np.sum(np.all(U[:, 1:] > 10.0, axis=1))),
            "steps_force_at_box": int(np.sum(np.any(U[:, 1:] >= box * (1 - 1e-6), axis=1)))}


@target("hopper-funnels", "ROA estimates, Table II cycles and funnel transitions (thesis ch. 5, Tables I-III)")
def run(ctx: Context) -> Report:
    settings = ROASettings(points=12, tol=0.04) if ctx.quick else ROASettings()
    cache = ctx.out / "roa-cache"
    if not ctx.resume and cache.exists():
        shutil.rmtree(cache)
    rng = np.random.default_rng(ctx.seed)
    n_cert = 8 if ctx.quick else 40
    bound = leg_force_bound()
    box = UNBOUNDED_CONTROLS["Pt"][1]
    md, data, files = [], {}, []

    t0 = time.perf_counter()
    with executor(ctx.workers, ctx.scheduler) as ex:
        lib = _library(TABLE_II, settings=settings, cache=cache)
        lib.estimate_roas(ex)
        lib1 = _library([THESIS["example_1"]["goal"]], settings=settings, cache=cache)
        lib1.estimate_roas(ex)
        lib2 = _library([THESIS["example_2"]["goal"]], settings=settings, cache=cache)
        lib2.estimate_roas(ex)
        roa_s = time.perf_counter() - t0
        certs = [certify_by_sampling(c.problem, c.c, n_cert, rng, ex) for c in lib.cycles]
        under_bound = None
        if not ctx.quick:
            under_bound = _library(TABLE_II, settings=settings, cache=cache, path_max=bound)
            under_bound.estimate_roas(ex)

    # -- Table II ----------------------------------------------------------------------------
    rows = []
    for cyc, S_thesis, cert in zip(lib.cycles, THESIS["example_3"]["S"], certs):
        r = cyc.summary()
        rows.append([str(lib.index(cyc)), "{%g, %g}" % r.fixed_point, r.max_eigenvalue, r.theta,
                     "{%g, %.4f}" % r.S, "{%g, %g}" % S_thesis, r.E_k, r.mcot, r.c,
                     "—" if cyc.roa.bracket[1] is None else f"{cyc.roa.bracket[1]:.4f}", str(cyc.roa.n_solves),
                     f"{int(cert.holds.sum())}/{len(cert.holds)}"])
    md += ["## Table II: the limit cycles of example 3 and their ROA estimates", "",
           f"Limit cycles u_i = {{theta_i, 0, 0}} (eq 5.2); S_i from the ellipse touching y = l0 (5.4.3); ROA level c_i: "
           f"the largest c <= 1 with an OCLF control (alpha = 0.9, energy-switched forces, no leg-force bound, forces "
           f"in [0, {box:g}] N, theta in [0, 0.6]) at every sample of the level sets up to c: {settings.levels} grid "
           f"levels and bisection to {settings.tol:g}, {settings.points} points a level; {roa_s:.1f} s for all ROAs "
           f"here.  The thesis prints only S_i; theta, the eigenvalue, E_i^k, MCOT and c_i are withheld there and "
           f"computed here.  Certified: random states inside V_i <= c_i (seed {ctx.seed}) solved and re-simulated.", "",
           table(["i", "x_i", "max eigenvalue", "theta_i", "S_i", "S_i (thesis)", "E_i^k (J)", "MCOT_i", "c_i",
                  "first infeasible level", "solves", "certified"], rows, 4), ""]
    infeas = {"{%g, %g}" % c.problem.fixed_point: c.roa.infeasible_states.round(3).tolist()
              for c in lib.cycles if c.roa.bracket[1] is not None}
    if infeas:
        md += ["Samples without an OCLF control (they bound c_i): " +
               "; ".join(f"{k}: {v}" for k, v in infeas.items()) + ".", ""]
    data["table_ii"] = [dict(c.summary().as_json(), bracket=list(c.roa.bracket), n_solves=c.roa.n_solves,
                             certified=cert.certified, certificate_samples=len(cert.holds))
                        for c, cert in zip(lib.cycles, certs)]

    # -- example 1 ---------------------------------------------------------------------------
    e1 = THESIS["example_1"]
    p1 = funnel_transition(lib1, e1["start"], e1["goal"], delta=DELTA)
    c1 = lib1.cycles[0]
    V1 = [s.V for s in p1.steps] + [p1.steps[-1].V_next]
    md += ["## Example 1 (5.5.1): exponential stabilisation", "",
           table(["quantity", "thesis", "stepmap"],
                 [["theta* at {5, 1.3}", e1["theta"], c1.summary().theta],
                  ["maximum eigenvalue", e1["max_eigenvalue"], c1.summary().max_eigenvalue],
                  ["S* (5.4.3)", "diag(1, 11.1)", "diag(%g, %.4f)" % c1.summary().S],
                  ["ROA level c", "—", c1.c]] +
                 [[f"V(x_{k})", e1["V"][k] if k < len(e1["V"]) else "—", v] for k, v in enumerate(V1)], 4), "",
           _rows_md(p1), ""]
    data["example_1"] = {"V": V1, "thesis_V": list(e1["V"]), "plan": p1.as_json()}

    # -- example 2 (Table I) -----------------------------------------------------------------
    e2 = THESIS["example_2"]
    p2 = funnel_transition(lib2, e2["start"], e2["goal"], delta=DELTA)
    p2f = funnel_transition(lib2.with_structure(False), e2["start"], e2["goal"], delta=DELTA)
    c2 = lib2.cycles[0].summary()
    md += ["## Example 2 (5.5.2, Table I): a 0.2 m ditch", "",
           f"Target cycle {{2, 1.3}}: theta* = {c2.theta:.4f} (thesis {e2['theta']}), E_i^k = {c2.E_k:.2f} J, "
           f"MCOT_i = {c2.mcot:.4f} (withheld in the thesis), S = diag(1, {c2.S[1]:.4f}), c = {lib2.cycles[0].c:.4f}.  "
           "Thesis: at step 0 TE > TE*, energy is removed by P^b; then the state is on the TE* line and mostly foot "
           "placement acts.", "", _rows_md(p2), ""]
    data["table_i"] = p2.rows()

    # -- example 3 (Table III) ---------------------------------------------------------------
    e3 = THESIS["example_3"]
    pa = funnel_transition(lib, e3["start"], e3["goal"], delta=DELTA)
    pb = funnel_transition(lib, e3["start"], e3["goal"], delta=DELTA, path_max=bound, relax=RELAX)
    md += ["## Example 3 (5.5.3, Table III): {2, 1.2} to {5, 2}", "",
           f"Stop within delta = {DELTA} of the goal (Euclidean, (m/s, m)).  Steps: without actuator bounds "
           f"**{pa.n_steps}** (thesis {e3['steps_unbounded']}), with the leg force <= 12 m g = {bound['F_max']:g} N "
           f"**{pb.n_steps}** (thesis {e3['steps_bounded']}).", "", "(a) no actuator bounds", "", _rows_md(pa), "",
           "(b) leg force <= 12 m g", "", _rows_md(pb), ""]
    active = [s.k for s in pb.steps if s.outputs["F_max"] >= bound["F_max"] * (1 - 1e-6)]
    md += [f"Steps where the bound is active in (b): {active or 'none'}; largest leg force in (a): "
           f"{max(s.outputs['F_max'] for s in pa.steps):.0f} N.  With the energy-switched forces the unbounded funnel "
           "never exceeds 12 m g, so (b) repeats (a); the thesis's (b) departs from (a) after step 2, so its unbounded "
           "solutions must have exceeded the bound.", ""]
    if under_bound is not None:
        pu = funnel_transition(under_bound, e3["start"], e3["goal"], delta=DELTA)
        md += [f"Variant: ROAs estimated under the bound too: c_i = "
               f"{', '.join(f'{c.c:.3f}' for c in under_bound.cycles)}; the funnel then ends **{pu.status}** after "
               f"{pu.n_steps} steps at {{{pu.final_state[0]:.3f}, {pu.final_state[1]:.3f}}} (the fixed points no longer "
               "lie in the next cycle's ROA: above the goal cycle's energy the braking force adds to a spring force "
               "already near 12 m g).", ""]
        data["roa_under_bound"] = {"c": [c.c for c in under_bound.cycles], "status": pu.status, "steps": pu.n_steps}
    data["table_iii_a"], data["table_iii_b"] = pa.rows(), pb.rows()
    data["steps"] = {"unbounded": pa.n_steps, "bounded": pb.n_steps, "thesis_unbounded": e3["steps_unbounded"],
                     "thesis_bounded": e3["steps_bounded"], "status_unbounded": pa.status, "status_bounded": pb.status}

    # -- the force structure -----------------------------------------------------------------
    lib_free = lib.with_structure(False)
    fa = funnel_transition(lib_free, e3["start"], e3["goal"], delta=DELTA)
    fb = funnel_transition(lib_free, e3["start"], e3["goal"], delta=DELTA, path_max=bound, relax=RELAX)
    p1f = funnel_transition(lib1.with_structure(False), e1["start"], e1["goal"], delta=DELTA)
    comp = {"example 1": (p1, p1f), "example 2": (p2, p2f), "example 3 (a)": (pa, fa), "example 3 (b)": (pb, fb)}
    srows, sdata = [], {}
    for name, (pe, pf) in comp.items():
        se, sf = _structure_summary(pe, box), _structure_summary(pf, box)
        sdata[name] = {"energy_switched": se, "free": sf}
        for lab, s in (("energy-switched", se), ("free", sf)):
            srows.append([name, lab, str(s["steps"]), s["energy"], s["mean_mcot"], s["max_F_max"],
                          str(s["steps_both_forces"]), str(s["steps_force_at_box"])])
    md += ["## The force structure", "",
           "Chosen: the energy-switched forces (Pb only above the cycle's TE, Pt only below; thesis Fig. 19), which "
           "the thesis's results clearly have (Table I's text: braking at step 0 because TE > TE*; 5.5.3: only thrust "
           "in the first 4 steps).  With both forces free the OCLF optimum brakes and thrusts together, often at the "
           f"{box:g} N box, and exceeds 12 m g.  The free runs switch on the same ROA estimates (valid for them: every "
           "energy-switched control is feasible for the free problem).", "",
           table(["run", "forces", "steps", "actuator work (J)", "mean MCOT", "max leg force (N)",
                  "steps braking and thrusting", "steps with a force at the box"], srows, 4), "",
           "(b) with free forces:", "", _rows_md(fb), ""]
    data["structure"] = sdata

    # -- figures -----------------------------------------------------------------------------
    plt = pyplot()
    fig, ax = plt.subplots(1, 3, figsize=(16, 4.8))
    _phase_plane(ax[0], lib1, [p1, p1f], ["energy-switched", "free forces"], e1["goal"], "Example 1 (5.5.1)")
    _phase_plane(ax[1], lib2, [p2, p2f], ["energy-switched", "free forces"], e2["goal"], "Example 2 (Fig. 26)")
    _phase_plane(ax[2], lib, [pa, pb, fb], ["(a) no bound", "(b) 12 m g", "(b), free forces"], e3["goal"],
                 "Example 3 (Fig. 27)")
    files.append(save_figure(fig, ctx.out / "phase_planes.png"))
    files.append(_controls_figure([pa, pb, fb], ["(a)", "(b)", "(b) free"], ctx.out / "example3_controls.png"))
    md += [figure(files[0], "Apex states step by step over the ROA ellipses V_i = c_i (shaded), fixed points (+) and "
                            "the goal cycle's total-energy line (dashed); y = l0 in grey"), "",
           figure(files[1], "Example 3: controls per step")]
    return Report("hopper-funnels", "Funnels between hopper limit cycles (thesis ch. 5)", "\n".join(md), data, files)


@benchmark("funnels")
def bench_funnels(quick: bool) -> dict:
    """Table II's cycles with their ROA estimates on 2 workers, and one funnel transition plan
    (example 3, no bounds; controllers already built)."""
    t0 = time.perf_counter()
    with executor(2) as ex:
        lib = _library(TABLE_II)
        lib.estimate_roas(ex)
    table_s = time.perf_counter() - t0
    funnel_transition(lib, (2.0, 1.2), (5.0, 2.0))            # builds the controllers in this process
    t0 = time.perf_counter()
    plan = funnel_transition(lib, (2.0, 1.2), (5.0, 2.0))
    return {"table_ii_roa_s": table_s, "table_ii_roa_solves": sum(c.roa.n_solves for c in lib.cycles),
            "funnel_plan_s": time.perf_counter() - t0, "funnel_plan_steps": plan.n_steps}
