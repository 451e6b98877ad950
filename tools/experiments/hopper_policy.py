"""``stepmap reproduce hopper-policy``: thesis chapter 4: the OCLF tabulation on
level sets, the linear / quadratic / network policies with the energy-switched structure, their
one-step verification (Fig. 21), robustness (Figs. 22-24) and the UKF noisy-sensor estimator; the
energy-switched structure checked against the published SNOPT solutions; and the benchmarks of
tabulation and policy evaluation (``stepmap bench``).  Numbers come from stepmap.optim; this
module only chooses sizes, draws figures and writes the report."""

from __future__ import annotations

import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...optim.studies.disturbances import (ControlNoise, Factor, SensorNoise, StepHeight, damping_study,
                                           noise_study)
from ...optim.studies.estimation import DEFAULT_Q, filtered_sensor
from .peer_solutions import compare_with_peer, load_peer, quick_rows
from ...optim.control.policy import POLICY_KINDS, Policy, fit_policy, verification_states, verify
from ...optim.core.step_map import step_map
from ...optim.control.oclf import OCLFProblem
from ...optim.control.tabulation import Tabulation, level_set_samples, tabulate
from ..bench import benchmark
from ..comparison import claim, compare, rows_json
from ..reproduce import Context, Report, figure, fmt, pyplot, renders, rounded, save_figure, table, target

FIXED = (5.0, 1.3)                 # thesis 4.4.1
S0 = (1.0, 11.1)
ALPHA = 0.9
#: published values (thesis 4.4.1-4.4.3.5); "~" values are read off the text as printed
THESIS = {
    "samples": 451, "solve_s": 17.0, "total_min": 131, "theta0": 0.3465, "mcot_fixed_point": 0.39,
    "params": {"linear": 9, "quadratic": 18, "network": 484},
    "share_below_0.1": {"linear": 0.52, "quadratic": 0.73, "network": 0.84},
    "almost_all_below": {"quadratic": 0.3, "network": 0.2},          # "almost 99%"
    "damping": {100.0: 0.1, 200.0: 0.3},                               # all within V <= . after 2 steps
    "damping_energy_drop": {100.0: 0.06, 200.0: 0.10},
    "threshold": {"theta": 0.04, "P": 800.0, "xdot": 0.4, "y": 0.12, "h": 0.01},   # h: "below 1 cm"
    "fig24_sigmas": {"theta": np.deg2rad([1.0, 2.0, 3.0]).tolist(), "P": [500.0, 1000.0, 1500.0],
                     "xdot": [0.1, 0.25, 0.5], "y": [0.05, 0.10, 0.20], "h": [0.02, 0.05, 0.08]},
}
#: sigma grids of the noise studies (quick, full); the quick grids hold the thesis's thresholds
#: (0.04 rad, 800 N, 0.4 m/s, 0.12 m, 0.01 m) and the values either side of them
SIGMAS = {
    "theta": (np.array([0.0, 0.02, 0.04, 0.06, 0.08, 0.1]), np.arange(0.0, 0.1001, 0.005)),
    "P": (np.array([0.0, 400.0, 800.0, 1600.0, 3200.0, 6000.0]), np.arange(0.0, 6001.0, 250.0)),
    "xdot": (np.array([0.0, 0.2, 0.4, 0.6, 0.8, 1.0]), np.arange(0.0, 1.501, 0.05)),
    "y": (np.array([0.0, 0.06, 0.12, 0.24, 0.36, 0.48]), np.arange(0.0, 0.601, 0.02)),
    "h": (np.array([0.0, 0.005, 0.01, 0.02, 0.04, 0.08, 0.16]), np.arange(0.0, 0.2001, 0.01)),
}
SENSOR = ("xdot", "y")
#: the hopper's stance forces (braking, thrust), whose bounds the tabulation reports
FORCES = ("Pb", "Pt")


@dataclass(frozen=True)
class Sizes:
    levels: int
    points: int
    peer_stride: int | None          # None: every peer row
    verify_n: int
    damping_n: int
    restarts: int
    grid: int                        # 0: quick sigma grids, 1: full

    @classmethod
    def of(cls, quick: bool) -> "Sizes":
        return cls(5, 21, 10, 1500, 1414, 1, 0) if quick else cls(11, 41, None, 1500, 1414, 3, 1)


def hopper_factors(state_names, control_names) -> dict[str, Factor]:
    """The five factors of thesis 4.4.3.5, each varied alone: foot placement angle (theta + sigma
    U(-1, 1)), stance forces (Pb and Pt each + sigma U(0, 1)), apex speed and apex height sensors
    (+ sigma U(-1, 1)), step height at touchdown (sigma U(-1, 1))."""
    S, C = tuple(state_names), tuple(control_names)
    return {
        "theta": Factor("theta", "foot placement angle", "rad", lambda s: ControlNoise(C, ["theta"], s)),
        "P": Factor("P", "stance forces", "N", lambda s: ControlNoise(C, ["Pb", "Pt"], s, 0.0, 1.0)),
        "xdot": Factor("xdot", "apex speed sensor", "m/s", lambda s: SensorNoise(S, ["xdot"], s)),
        "y": Factor("y", "apex height sensor", "m", lambda s: SensorNoise(S, ["y"], s)),
        "h": Factor("h", "step height at touchdown", "m", lambda s: StepHeight(S, s, "y")),
    }


# -- numbers -------------------------------------------------------------------------------------
def _tabulate(ctx: Context, sz: Sizes, control_switch: bool) -> Tabulation:
    spec = OCLFProblem(model="hopper", S=S0, alpha=ALPHA, control_switch=control_switch)
    samples = level_set_samples([FIXED], S0, levels=sz.levels, points=sz.points)
    tag = "structured" if control_switch else "unstructured"
    tab = tabulate(spec, samples, directory=ctx.out / f"chunks-{tag}", workers=ctx.workers,
                   scheduler=ctx.scheduler, resume=ctx.resume)
    tab.save(ctx.out / f"table-{tag}")
    return tab


def _peer(sz: Sizes) -> dict:
    peer = load_peer()
    rows = quick_rows(peer, sz.peer_stride) if sz.peer_stride else np.arange(len(peer))
    out = {}
    for sw in (True, False):
        cmp = compare_with_peer(peer, rows, control_switch=sw)
        s = cmp.summary()
        U = cmp.controls[cmp.ok]
        hi = np.array([cmp.bounds["controls"][n][1] for n in ("Pb", "Pt")])
        s["share_force_at_upper_bound"] = float(np.mean(np.any(U[:, 1:] >= hi * (1 - 1e-6), axis=1)))
        s["share_braking_and_thrust"] = float(np.mean(np.all(U[:, 1:] > 10.0, axis=1)))
        s.pop("per_fixed_point")
        out["structured" if sw else "unstructured"] = s
    return out


def _robustness(F, pol: Policy, sz: Sizes) -> dict:
    ctx = pol.context
    ly, x0 = ctx.lyapunov, ctx.x_star
    factors = hopper_factors(F.model.state_names, F.model.control_names)
    u_star = pol.batch(x0[None])[0]
    starts = ly.sample_inside(sz.damping_n, np.random.default_rng(11))
    damp = damping_study(F, pol.batch, starts, "c_v", [100.0, 200.0], ly, u_star, pol.switch.measure,
                         parameters=ctx.parameters)
    studies = {k: noise_study(F, pol.batch, x0, k, SIGMAS[k][sz.grid], f.make, ly, parameters=ctx.parameters, seed=100)
               for k, f in factors.items()}
    fig24 = {k: noise_study(F, pol.batch, x0, k, THESIS["fig24_sigmas"][k], f.make, ly, runs=1, n_steps=30,
                            parameters=ctx.parameters, seed=200) for k, f in factors.items()}
    ukf = {k: noise_study(F, pol.batch, x0, k, SIGMAS[k][sz.grid],
                          lambda s, k=k: filtered_sensor(F, [k], s, parameters=ctx.parameters), ly,
                          parameters=ctx.parameters, seed=100) for k in SENSOR}
    return {"damping": damp, "noise": studies, "fig24": fig24, "ukf": ukf}


# -- figure data ---------------------------------------------------------------------------------
def _figure_data(tab: Tabulation, pol: Policy, fig24: dict) -> dict:
    """What the figures draw beyond the study summaries: the tabulated controls over the start
    states (Figs. 19-20), the ellipses V = 1 and V = 0.1 and the line TE = TE0 of the quadratic
    policy's cycle, and the apex states of the Fig. 24 runs."""
    ly, sw = pol.context.lyapunov, pol.switch
    p = dict(zip(pol.context.load_model().parameter_names, pol.context.parameters))
    return {"tabulation": {"states": rounded(tab.states[:, :2]), "ok": tab.ok.tolist(),
                           **{n: rounded(tab[n]) for n in ("theta", "Pb", "Pt", "mcot")}},
            "ellipses": {"1": rounded(ly.level_set(1.0, 200)), "0.1": rounded(ly.level_set(0.1, 200))},
            "TE0": sw.level, "m": p["m"], "g": p["g"],
            "fig24": {k: {"sigmas": st.sigmas.tolist(), "states": rounded(st.states[:, 0, :, :2]),
                          "steps": st.steps[:, 0].astype(int).tolist(), "n_steps": st.n_steps}
                      for k, st in fig24.items()}}


# -- figures -------------------------------------------------------------------------------------
def _ellipse(ax, points, **kw):
    X = np.array(points, dtype=float)
    ax.plot(X[:, 0], X[:, 1], **kw)


def _te_line(ax, g: dict, lo=3.5, hi=6.5):
    xd = np.linspace(lo, hi, 100)
    ax.plot(xd, (g["TE0"] - 0.5 * g["m"] * xd ** 2) / (g["m"] * g["g"]), "k--", lw=0.8, label="TE = TE0")


def _fig19(g: dict, path):
    plt = pyplot()
    fig, axes = plt.subplots(1, 4, figsize=(17, 4), sharey=True)
    t = g["tabulation"]
    ok, X = np.array(t["ok"], dtype=bool), np.array(t["states"], dtype=float)
    for a, (name, unit) in zip(axes, (("theta", "rad"), ("Pb", "N"), ("Pt", "N"), ("mcot", ""))):
        sc = a.scatter(X[ok, 0], X[ok, 1], c=np.array(t[name], dtype=float)[ok], s=12, cmap="viridis")
        a.scatter(X[~ok, 0], X[~ok, 1], marker="x", c="r", s=18)
        _ellipse(a, g["ellipses"]["1"], color="0.6", lw=0.8)
        _te_line(a, g)
        a.set(xlim=(3.8, 6.2), ylim=(0.95, 1.65), xlabel="apex speed xdot (m/s)",
              title=f"{name} ({unit})" if unit else "MCOT")
        fig.colorbar(sc, ax=a)
    axes[0].set_ylabel("apex height y (m)")
    axes[0].legend(loc="upper right", fontsize=7)
    return save_figure(fig, path)


def _fig21(ver: dict, path):
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8), sharey=True)
    for a, kind in zip(axes, POLICY_KINDS):
        h = ver[kind]["histogram"]
        edges, shares = np.array(h["edges"]), np.array(h["shares"]) * 100
        a.bar(edges[:-1], shares, width=np.diff(edges), align="edge", edgecolor="k")
        for e, s in zip(edges[:-1], shares):
            if s >= 0.5:
                a.text(e + 0.05, s + 1, f"{s:.0f}%", ha="center", fontsize=7)
        a.set(xlabel="V(x_{k+1})", title=f"{kind}: {100 * ver[kind]['share_below_0.1']:.0f}% below 0.1 "
                                        f"(thesis {100 * THESIS['share_below_0.1'][kind]:.0f}%)")
    axes[0].set_ylabel("% of start states")
    return save_figure(fig, path)


def _fig22(damp: dict, path):
    plt = pyplot()
    fig, axes = plt.subplots(1, len(damp["values"]), figsize=(10, 3.6), sharey=True)
    for a, v, mean, peak in zip(axes, damp["values"], damp["mean_V"], damp["max_V"]):
        steps = np.arange(len(mean))
        a.plot(steps, np.array(mean, dtype=float), "o-", label="mean")
        a.plot(steps, np.array(peak, dtype=float), "s--", label="max")
        a.axhline(THESIS["damping"][v], color="0.5", lw=0.8, label=f"thesis: all <= {THESIS['damping'][v]} at step 2")
        a.set(yscale="log", xlabel="step n", title=f"c_v = {v:g} N s/m ({damp['starts']} starts)")
        a.legend(fontsize=7)
    axes[0].set_ylabel("V(x_{i+n})")
    return save_figure(fig, path)


def _fig23(noise: dict, path):
    plt = pyplot()
    fig, axes = plt.subplots(len(noise), 3, figsize=(13, 2.6 * len(noise)))
    for row, (k, st) in zip(axes, noise.items()):
        sig, mc = st["sigmas"], st["mean_controls"]
        row[0].plot(sig, st["mean_steps"], "o-")
        row[0].axvline(THESIS["threshold"][k], color="r", lw=0.8, label="thesis threshold")
        row[0].set(ylabel="steps (mean of 10)", xlabel=f"sigma_{k}", ylim=(0, 105))
        row[0].legend(fontsize=7)
        row[1].plot(sig, np.array(mc["theta"], dtype=float), "o-")
        row[1].set(ylabel="mean theta (rad)", xlabel=f"sigma_{k}")
        row[2].plot(sig, np.array(mc["Pb"], dtype=float), "o-", label="Pb")
        row[2].plot(sig, np.array(mc["Pt"], dtype=float), "s-", label="Pt")
        row[2].set(ylabel="mean force (N)", xlabel=f"sigma_{k}")
        row[2].legend(fontsize=7)
    return save_figure(fig, path)


def _fig24(g: dict, path):
    plt = pyplot()
    fig24 = g["fig24"]
    fig, axes = plt.subplots(len(fig24), 3, figsize=(11, 3.2 * len(fig24)))
    for row, (k, st) in zip(axes, fig24.items()):
        for a, s, X, n in zip(row, st["sigmas"], st["states"], st["steps"]):
            X = np.array(X, dtype=float)
            _ellipse(a, g["ellipses"]["1"], color="0.75", lw=3)
            _ellipse(a, g["ellipses"]["0.1"], color="0.45", lw=2)
            a.plot(X[:, 0], X[:, 1], ".-", ms=4, lw=0.4)
            a.set_title(f"sigma_{k} = {s:.3g} ({n} of {st['n_steps']} steps)", fontsize=9)
    for a in axes[-1]:
        a.set_xlabel("xdot (m/s)")
    for a in axes[:, 0]:
        a.set_ylabel("y (m)")
    return save_figure(fig, path)


def _fig_ukf(raw: dict, ukf: dict, path):
    plt = pyplot()
    fig, axes = plt.subplots(1, len(SENSOR), figsize=(10, 3.6))
    for a, k in zip(axes, SENSOR):
        a.plot(raw[k]["sigmas"], raw[k]["mean_steps"], "o-", label="raw measurement")
        a.plot(ukf[k]["sigmas"], ukf[k]["mean_steps"], "s-", label="UKF estimate")
        a.axvline(THESIS["threshold"][k], color="r", lw=0.8, label="thesis threshold (raw)")
        a.set(xlabel=f"sigma_{k} ({'m/s' if k == 'xdot' else 'm'})", ylabel="steps (mean of 10)", ylim=(0, 105),
              title=f"{k} sensor noise, quadratic policy")
        a.legend(fontsize=7)
    return save_figure(fig, path)


# -- the target ----------------------------------------------------------------------------------
@target("hopper-policy", "OCLF tabulation, fitted policies, verification and robustness (thesis ch. 4)")
def compute(ctx: Context) -> dict:
    sz = Sizes.of(ctx.quick)
    F = step_map("hopper")
    t0 = time.perf_counter()
    tab = _tabulate(ctx, sz, control_switch=True)
    t_tab = time.perf_counter() - t0
    free = _tabulate(ctx, sz, control_switch=False)
    peer = _peer(sz)
    policies = {k: fit_policy(tab, k, **({"restarts": sz.restarts} if k == "network" else {})) for k in POLICY_KINDS}
    for k, p in policies.items():
        p.save(ctx.out / f"policy_{k}")
        p.generate_c(ctx.out / f"policy_{k}.c")
    X = verification_states(policies["linear"].context, sz.verify_n, seed=ctx.seed)
    ver = {k: verify(p, X) for k, p in policies.items()}
    rob = _robustness(F, policies["quadratic"], sz)
    data = {**_data(tab, free, t_tab, peer, policies, ver, rob), "quick": ctx.quick, "seed": ctx.seed,
            "sizes": {"levels": sz.levels, "points": sz.points, "verify_n": sz.verify_n},
            "figures": _figure_data(tab, policies["quadratic"], rob["fig24"]),
            "fig24_within_roa": _within_roa(rob["fig24"]),
            "run_sizes": {"start states": f"{sz.levels} levels x {sz.points} points", "verification states": sz.verify_n,
                          "damping starts": sz.damping_n, "network restarts": sz.restarts,
                          "noise runs": "10 x 100 steps per sigma"}}
    return {**data, "comparisons": _rows(data, tab)}


def _within_roa(fig24: dict) -> dict:
    """Per factor and sigma of Fig. 24: whether the run took all its steps and its largest V."""
    return {k: [{"sigma": float(s), "survived": bool(st.steps[i, 0] == st.n_steps),
                 "max_V": float(np.nanmax(st.V[i, 0]))} for i, s in enumerate(st.sigmas)] for k, st in fig24.items()}


def _rows(d: dict, tab: Tabulation) -> list:
    """Chapter 4's printed numbers beside ours."""
    T, V, damp = d["tabulation"], d["verification_details"], d["damping"]
    timing = ("a timing, not a result of the method: the thesis's SNOPT with ode113 on a laptop of 2012, ours IPOPT on "
              f"the compiled exact step map ({T['executor']})")
    ok = tab.ok
    X, mcot = tab.states[ok], tab["mcot"][ok]
    corr = {n: float(np.corrcoef(X[:, j], mcot)[0, 1]) for j, n in enumerate(("xdot", "y"))}
    rows = [compare("ch4.s4.4.2.total_time", T["seconds"] / T["samples"] * THESIS["samples"] / 60, why=timing),
            compare("ch4.s4.4.2.solve_time", T["median_solve_ms"] / 1000, why=timing),
            claim("ch4.fig20.mcot_along_y", corr["y"] > 0.8 and abs(corr["xdot"]) < 0.5, corr["y"],
                  why=f"correlation of the tabulated MCOT with y {corr['y']:.2f}, with xdot {corr['xdot']:.2f}")]
    rows += [compare(f"ch4.s4.4.3.params.{k}", d["policies"][k]["n_params"],
                     why="one 2-12-1 tanh network per control (147 weights): the thesis's '12 hidden layers' with 484 "
                         "parameters matches no layout of three networks on two inputs we found" if k == "network" else None)
             for k in POLICY_KINDS]
    rows += [compare(f"ch4.fig21.below_0.1.{k}", 100 * V[k]["share_below_0.1"]) for k in POLICY_KINDS]
    rows += [compare("ch4.fig21.below_0.3.quadratic", 100 * V["quadratic"]["share_below_0.3"]),
             compare("ch4.fig21.below_0.2.network", 100 * V["network"]["share_below_0.2"])]
    for key, v, bound in (("ch4.fig22.c_v100", 100.0, 0.1), ("ch4.fig22.c_v200", 200.0, 0.3)):
        i = damp["values"].index(v)
        peak = max(damp["max_V"][i][2:])
        rows.append(claim(key, peak <= bound and not damp["failures"][i], peak))
    rows += [compare(f"ch4.s4.4.3.5.energy_drop.c_v{v:g}", 100 * damp["energy_drop"][i])
             for i, v in enumerate(damp["values"])]
    for k in ("theta", "P", "xdot", "y"):
        rows.append(compare(f"ch4.fig23.threshold.{k}", d["thresholds"][k]))
    h24 = [r for r in d["fig24_within_roa"]["h"] if r["survived"]]
    rows.append(compare("ch4.fig23.threshold.h", d["thresholds"]["h"],
                        why="the thesis's own Fig. 24 runs step heights of sigma_h = 2, 5 and 8 cm inside the region of "
                            "attraction (here " + ", ".join(f"{100 * r['sigma']:g} cm" for r in h24) + " survive 30 steps "
                            "too), against its text's threshold below 1 cm"))
    runs = [r for rs in d["fig24_within_roa"].values() for r in rs]
    inside = sum(r["survived"] and r["max_V"] <= 1.0 for r in runs)
    rows.append(claim("ch4.fig24.within_roa", inside == len(runs), inside,
                      why=f"{inside} of {len(runs)} runs stay inside V <= 1; the others leave it: " + ", ".join(
                          f"{k} {r['sigma']:g} (max V {r['max_V']:.2f})" for k, rs in d["fig24_within_roa"].items()
                          for r in rs if not (r["survived"] and r["max_V"] <= 1.0))))
    return rows_json(rows)


@renders("hopper-policy")
def render(data: dict, ctx: Context) -> Report:
    files = [_fig19(data["figures"], ctx.out / "fig19_controls.png"),
             _fig21(data["verification_details"], ctx.out / "fig21_verification.png"),
             _fig22(data["damping"], ctx.out / "fig22_damping.png"),
             _fig23(data["noise"], ctx.out / "fig23_noise.png"),
             _fig24(data["figures"], ctx.out / "fig24_lyapunov.png"),
             _fig_ukf(data["noise"], data["ukf"], ctx.out / "ukf_sensor.png")]
    return Report("hopper-policy", "Hopper: tabulated OCLF control, fitted policies, verification and robustness "
                  "(thesis ch. 4)", _markdown(data, files), data,
                  files + [ctx.out / "table-structured.csv", ctx.out / "table-unstructured.csv"])


def _at_fixed_point(tab: Tabulation) -> float:
    sel = tab.ok & (tab["V"] == 0.0)
    return float(np.median(tab["mcot"][sel])) if sel.any() else float("nan")


def _data(tab, free, t_tab, peer, policies, ver, rob) -> dict:
    damp, noise, ukf = rob["damping"], rob["noise"], rob["ukf"]
    theta0 = float(tab["theta"][tab.ok & (tab["V"] == 0.0)][0]) if np.any(tab.ok & (tab["V"] == 0.0)) else float("nan")
    return {
        "tabulation": {"samples": len(tab), "status_counts": tab.status_counts(), "seconds": t_tab,
                       "median_solve_ms": 1e3 * float(np.median(tab["seconds"])), "theta_at_fixed_point": theta0,
                       "mcot_at_fixed_point": _at_fixed_point(tab), "bound_activity": tab.bound_activity(FORCES, all_above=10.0),
                       "executor": tab.metadata["executor"]},
        "tabulation_unstructured": {"status_counts": free.status_counts(), "mcot_at_fixed_point": _at_fixed_point(free),
                                    "median_mcot": float(np.median(free["mcot"][free.ok])),
                                    "bound_activity": free.bound_activity(FORCES, all_above=10.0)},
        "median_mcot": float(np.median(tab["mcot"][tab.ok])),
        "peer": peer,
        "policies": {k: p.as_json() for k, p in policies.items()},
        "verification": {k: v.share_below(0.1) for k, v in ver.items()},
        "verification_details": {k: v.summary() for k, v in ver.items()},
        "damping": damp.summary(),
        "noise": {k: st.summary() for k, st in noise.items()},
        "ukf": {k: st.summary() for k, st in ukf.items()}, "ukf_Q": DEFAULT_Q,
        "thresholds": {k: st.threshold() for k, st in noise.items()},
        "thresholds_ukf": {k: st.threshold() for k, st in ukf.items()},
        "ukf_failures": {k: {"first_step": int(np.sum(st.steps == 0)),
                             "later": int(np.sum((st.steps > 0) & (st.steps < st.n_steps)))} for k, st in ukf.items()},
        "thesis": THESIS,
    }


def _markdown(d: dict, files) -> str:
    T = d["tabulation"]
    pu, ps = d["peer"]["unstructured"], d["peer"]["structured"]
    ba, bu = T["bound_activity"], d["tabulation_unstructured"]["bound_activity"]
    V = d["verification_details"]
    sz = d["sizes"]
    lines = [
        f"Fixed point {{{FIXED[0]:g}, {FIXED[1]:g}}}, S0 = diag({S0[0]:g}, {S0[1]:g}), alpha = {ALPHA}; "
        f"{'--quick: ' if d['quick'] else ''}{sz['levels']} level sets V = c (c = 0 ... 1) x {sz['points']} points = "
        f"{T['samples']} start states (thesis 4.4.2: 451 = 11 x 41).  OCLF solves: single shooting on the exact "
        "step map (IPOPT), energy-switched structure (Pt = 0 above TE0, Pb = 0 below, both 0 at TE0), bounds "
        "theta in [0, 0.6] rad, Pb, Pt in [0, 3000] N, leg force <= 10 kN.", "",
        "## Summary beside the thesis", "",
        table(["quantity", "stepmap", "thesis"], [
            ["start states tabulated / solved", f"{T['samples']} / {T['status_counts']['solved']}", "451 / 451"],
            ["tabulation wall time", f"{T['seconds']:.1f} s ({T['executor']})", f"{THESIS['total_min']} min"],
            ["median OCLF solve", f"{T['median_solve_ms']:.1f} ms", f"{THESIS['solve_s']:g} s"],
            ["theta at the fixed point (rad)", T["theta_at_fixed_point"], THESIS["theta0"]],
            ["MCOT at the fixed point", T["mcot_at_fixed_point"], THESIS["mcot_fixed_point"]],
            *[[f"V(x_k+1) < 0.1, {k} policy", d["verification"][k], THESIS["share_below_0.1"][k]] for k in POLICY_KINDS],
            ["V(x_k+1) < 0.3, quadratic", V["quadratic"]["share_below_0.3"], "~0.99"],
            ["V(x_k+1) < 0.2, network", V["network"]["share_below_0.2"], "~0.99"],
            *[[f"damping c_v = {v:g}: max V after 2 steps (after 5)",
               f"{d['damping']['max_V'][i][2]:.3f} ({d['damping']['max_V'][i][-1]:.3f})", f"<= {THESIS['damping'][v]}"]
              for i, v in enumerate(d["damping"]["values"])],
            *[[f"damping c_v = {v:g}: energy lost in the cycle's step", d["damping"]["energy_drop"][i],
               THESIS["damping_energy_drop"][v]] for i, v in enumerate(d["damping"]["values"])],
            *[[f"largest sigma_{k} with all runs at 100 steps (raw)", d["thresholds"][k],
               ("< " if k == "h" else "~") + fmt(THESIS["threshold"][k], 3)] for k in d["thresholds"]],
            *[[f"largest sigma_{k} with all runs at 100 steps (UKF estimate)", d["thresholds_ukf"][k], "—"]
              for k in d["thresholds_ukf"]],
        ], 3), "",
        "A threshold equal to the grid's last sigma means no run failed anywhere on the grid "
        f"({', '.join(k + ' up to ' + format(st['sigmas'][-1], 'g') for k, st in d['noise'].items())}).", "",
        "## Energy-switched structure", "",
        "Without the structure the OCLF optimum uses braking and thrust together and runs into the force bounds; "
        "the published SNOPT solutions (data/peer) never do.  The same peer problems (S = diag(1, 1/0.3^2)) solved "
        f"both ways ({ps['rows_compared']} rows):", "",
        table(["formulation", "feasible where SNOPT was", "MCOT <= SNOPT + 1e-3", "dMCOT median", "dMCOT max",
               "Pb or Pt at its bound", "Pb and Pt both > 10 N", "median ms"],
              [[name, s["feasible_where_peer_feasible"], s["share_mcot_within_1e-3"], s["mcot_difference_median"],
                s["mcot_difference_max"], s["share_force_at_upper_bound"], s["share_braking_and_thrust"],
                s["median_solve_ms"]] for name, s in (("structured", ps), ("unstructured", pu))], 4), "",
        f"On this tabulation: structured, a force at its upper bound on {ba['share_any_at_upper_bound']:.3f} of the "
        f"solved rows (Pb {ba['share_Pb_at_upper_bound']:.3f}, Pt {ba['share_Pt_at_upper_bound']:.3f}), the leg-force "
        f"bound active on {ba.get('share_F_max_at_bound', 0):.3f}, both forces on {ba['share_all_above']:.3f}; "
        f"unstructured: {bu['share_any_at_upper_bound']:.3f}, {bu.get('share_F_max_at_bound', 0):.3f} and "
        f"{bu['share_all_above']:.3f}; median MCOT {d['median_mcot']:.4f} structured, "
        f"{d['tabulation_unstructured']['median_mcot']:.4f} unstructured (MCOT at the fixed point "
        f"{T['mcot_at_fixed_point']:.4f} against {d['tabulation_unstructured']['mcot_at_fixed_point']:.4f}: there the "
        "unstructured optimum brakes and pushes at the bounds along F(x*, u) = x*).  Tables: "
        "`table-structured.csv`, `table-unstructured.csv`.", "",
        figure(files[0], "Tabulated controls and MCOT (structured) over the start states (thesis Figs. 19-20); "
                         "dashed: TE = TE0, grey: V = 1"), "",
        "## Policies (4.4.3)", "",
        table(["policy", "parameters", "thesis", "theta rmse (rad)", "Pb rmse (N)", "Pt rmse (N)", "force fits"],
              [[k, str(p["n_params"]), str(THESIS["params"][k]), *[_rmse(p["fit"][n]) for n in ("theta", "Pb", "Pt")],
                ", ".join(sorted({str(p['fit'][n].get('method', 'LM')) for n in ('Pb', 'Pt')}))]
               for k, p in d["policies"].items()], 4), "",
        "Each network: 2 inputs, 12 tanh hidden units, 1 output, Levenberg-Marquardt (the thesis's '12 hidden "
        "layers' read as 12 hidden neurons; its 484 parameters are not reproduced by any layout we found).  "
        "Policies are saved as `policy_<kind>.npz/.json` and printed as C (`policy_<kind>.c`).", "",
        "## Verification (Fig. 21)", "",
        f"{sz['verify_n']} start states uniformly inside V <= 1 (seed {d['seed']}), one exact step with each policy.", "",
        table(["policy", "V < 0.1", "thesis", "V < 0.2", "V < 0.3", "V decreased", "failed", "V_next max"],
              [[k, V[k]["share_below_0.1"], THESIS["share_below_0.1"][k], V[k]["share_below_0.2"],
                V[k]["share_below_0.3"], V[k]["share_decreased"], str(V[k]["failed"]), V[k]["V_next_max"]]
               for k in POLICY_KINDS], 3), "",
        figure(files[1], "Histogram of V after one step per policy (thesis Fig. 21)"), "",
        "## Robustness of the quadratic policy (4.4.3.5)", "",
        f"Leg damping F_v = -c_v ldot from {d['damping']['starts']} random start states inside V <= 1, 5 steps:", "",
        table(["c_v (N s/m)", *[f"mean V step {i}" for i in range(6)], "max V step 2", "max V step 5", "failed"],
              [[f"{v:g}", *d["damping"]["mean_V"][i], d["damping"]["max_V"][i][2], d["damping"]["max_V"][i][-1],
                str(d["damping"]["failures"][i])] for i, v in enumerate(d["damping"]["values"])], 3), "",
        figure(files[2], "Lyapunov function over 5 steps with leg damping (thesis Fig. 22)"), "",
        "Noise and disturbance, one factor at a time, 10 runs x 100 steps from x0 per sigma, uniform noise every "
        "step: theta + sigma U(-1, 1); Pb and Pt each + sigma U(0, 1); apex speed / height measured + sigma U(-1, 1); "
        "ground height + sigma U(-1, 1) at each touchdown (the step starts at y - h above the new ground, the "
        "controller sees y; the next apex is measured from the new ground).", "",
        table(["factor", "largest sigma, all 100 steps", "first sigma with a failure", "thesis threshold"],
              [[k, s["threshold"], s["first_failure"], ("< " if k == "h" else "~") + fmt(THESIS["threshold"][k], 3)]
               for k, s in d["noise"].items()], 3), "",
        "The thesis's own Fig. 24 shows step heights of 2, 5 and 8 cm as disturbances the controller sustains, "
        "against its text's threshold below 1 cm.", "",
        figure(files[3], "Steps survived, mean foot angle and mean forces against sigma (thesis Fig. 23)"), "",
        figure(files[4], "Apex states over 30 steps for the thesis's three sigmas per factor; grey: V <= 1, dark: "
                         "V <= 0.1 (thesis Fig. 24)"), "",
        "## Noisy-sensor estimator", "",
        "filterpy's UKF at the apex (Merwe sigma points): process model the exact step map under the applied "
        f"controls, measurement the noisy apex state, R the uniform noise's variance sigma^2/3, Q = {DEFAULT_Q:g} "
        "per state; the estimate, not the measurement, goes to the quadratic policy.", "",
        table(["sensor", "raw: largest sigma, all 100 steps", "UKF: largest sigma, all 100 steps", "thesis (raw)"],
              [[k, d["thresholds"][k], d["thresholds_ukf"][k], "~" + fmt(THESIS["threshold"][k], 3)] for k in SENSOR],
              3), "",
        "Failed UKF runs over the whole grid: "
        + ", ".join(f"{k}: {v['first_step']} in the first step, {v['later']} later" for k, v in d["ukf_failures"].items())
        + " (the filter starts from the first raw measurement, so its first step is the raw policy's).", "",
        figure(files[5], "Sensor-noise study with the raw measurement and with the UKF estimate"),
    ]
    return "\n".join(lines)


def _rmse(info: dict):
    r = info.get("rmse")
    if r is None:
        return float("nan")
    return float(r[0]) if isinstance(r, list) else float(r)


# -- benchmarks ------------------------------------------------------------------------------------
@benchmark("policy")
def bench_policy(quick: bool) -> dict:
    """The tabulation on 2 worker processes (451 samples; --quick: 105) and policy evaluation:
    compiled call from Python, NumPy rows, and the generated C in a C loop."""
    levels, points = (5, 21) if quick else (11, 41)
    spec = OCLFProblem(model="hopper", S=S0, alpha=ALPHA, control_switch=True)
    samples = level_set_samples([FIXED], S0, levels=levels, points=points)
    t0 = time.perf_counter()
    tab = tabulate(spec, samples, workers=2)
    out = {"policy_tabulation_samples": len(samples), "policy_tabulation_s_2_workers": time.perf_counter() - t0,
           "policy_tabulation_solved": tab.status_counts()["solved"], "policy_tabulation_thesis_min": 131}
    X = verification_states(fit_policy(tab, "linear").context, 2000, seed=1)
    for kind in POLICY_KINDS:
        pol = fit_policy(tab, kind, **({"restarts": 1} if kind == "network" else {}))
        pol(X[0])
        n = 5000 if quick else 20000
        t = time.perf_counter()
        for i in range(n):
            pol(X[i % len(X)])
        out[f"policy_{kind}_python_call_us"] = 1e6 * (time.perf_counter() - t) / n
        t = time.perf_counter()
        pol.batch(X)
        out[f"policy_{kind}_numpy_row_us"] = 1e6 * (time.perf_counter() - t) / len(X)
        c = _c_loop_ns(pol, 200_000 if quick else 2_000_000)
        if c is not None:
            out[f"policy_{kind}_generated_c_ns"] = c
    return out


HARNESS = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "policy.h"
int main(int argc, char** argv) {
  long n = atol(argv[1]);
  static casadi_real x[%(nx)d], u[%(nu)d], w[%(nw)d];
  static casadi_int iw[%(niw)d];
  const casadi_real* arg[%(narg)d] = {x};
  casadi_real* res[%(nres)d] = {u};
  struct timespec t0, t1;
  double acc = 0;
  clock_gettime(CLOCK_MONOTONIC, &t0);
  for (long i = 0; i < n; i++) {
    x[0] = 4.2 + 1.6 * (double)(i %% 1000) / 1000.0; x[1] = 1.05 + 0.5 * (double)(i %% 777) / 777.0;
    %(name)s(arg, res, iw, w, 0);
    acc += u[0] + u[1] + u[2];
  }
  clock_gettime(CLOCK_MONOTONIC, &t1);
  printf("%%.6f %%.17g\n", ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / (double)n, acc);
  return 0;
}
"""


def _c_loop_ns(pol: Policy, n: int) -> float | None:
    """ns per call of the policy's generated C, in a C loop (None without a compiler)."""
    from ...optim.core.compile import compiler

    cc = compiler()
    if cc is None:
        return None
    f = pol.function("policy")
    with tempfile.TemporaryDirectory() as tmp:
        src = pol.generate_c(Path(tmp) / "policy.c", name="policy")
        main = Path(tmp) / "main.c"
        main.write_text(HARNESS % {"nx": f.nnz_in(0), "nu": f.nnz_out(0), "nw": max(1, f.sz_w()),
                                   "niw": max(1, f.sz_iw()), "narg": max(1, f.sz_arg()), "nres": max(1, f.sz_res()),
                                   "name": "policy"})
        exe = Path(tmp) / "bench"
        subprocess.run([cc, "-O2", str(main), str(src), "-o", str(exe), "-lm"], check=True, capture_output=True)
        r = subprocess.run([str(exe), str(n)], check=True, capture_output=True, text=True)
        return float(r.stdout.split()[0])
