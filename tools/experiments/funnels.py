"""``stepmap reproduce hopper-funnels``: ROA estimates, the Table II library and funnel transitions
between limit cycles (thesis ch. 5: 5.4.3, Algorithm 1, examples 1-3, Tables I-III), and the
funnel benchmarks of ``stepmap bench``."""

from __future__ import annotations

import shutil
import time

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from ...errors import InputError
from ...optim.agility.compose import FunnelPlan, funnel_transition
from ...optim.control.switch import ControlSwitch
from ...optim.agility.library import Cycle, CycleLibrary
from ...optim.core.limit_cycle import fixed_point
from ...optim.core.step_map import step_map
from ...optim.infra.parallel import executor
from ...optim.agility.roa import ROASettings, certify_by_sampling
from ..bench import benchmark
from ..comparison import claim, compare, rows_json, thesis_numbers
from ..reproduce import Context, Report, figure, pyplot, renders, save_figure, table, target

# -- the hopper's library of ch. 5 ---------------------------------------------------------------
#: the limit cycles of thesis Table II (5.5.3, example 3)
TABLE_II = ((2.0, 1.2), (2.7, 1.4), (3.4, 1.6), (4.2, 1.8), (5.0, 2.0))
#: "no actuator bounds" (5.5.3 a): no leg-force bound, and the constant forces in a box wide enough
#: not to be active on the funnels (10 kN, above 12 m g; the report checks that it is not reached)
UNBOUNDED_CONTROLS = {"Pb": (0.0, 1e4), "Pt": (0.0, 1e4)}
UNBOUNDED_PATH = {"F_max": float("inf")}


def ground_touching_axes(fixed_point, l0: float = 1.0, s1: float = 1.0) -> tuple[float, float]:
    """(s1, y_i - l0): the semi-axes whose level-1 ellipse touches y = l0 (5.4.3, Table II)."""
    y = float(fixed_point[1])
    if not np.isfinite(y) or y <= l0:
        raise InputError(f"fixed_point: apex height {y} must be above the leg length l0 = {l0}")
    if not (np.isfinite(s1) and s1 > 0):
        raise InputError(f"s1 must be positive, got {s1}")
    return float(s1), y - float(l0)


def ground_touching_S(fixed_point, l0: float = 1.0, s1: float = 1.0) -> tuple[float, float]:
    """S_i = diag(1/s1^2, 1/(y_i - l0)^2): the hopper's ellipse touching y = l0 (5.4.3), the
    library's S rule for the Table II cycles."""
    return tuple(1.0 / np.square(ground_touching_axes(fixed_point, l0, s1)))


def leg_force_bound(model="hopper", weights: float = 12.0) -> dict[str, float]:
    """The actuator bound of 5.5.3: the model's declared path bound (the hopper's leg force
    F_max) at ``weights`` times its weight m g (parameters ``m`` and ``g``)."""
    m = step_map(model).model
    names = sorted(m.defaults.path_bounds)
    v = m.named("parameter", m.parameter_vector())
    if len(names) != 1 or not {"m", "g"} <= set(v):
        raise InputError(f"leg_force_bound: model {m.name} must declare one path bound (it declares {names}) "
                         f"and parameters m and g (it has {list(v)})")
    return {names[0]: float(weights * v["m"] * v["g"])}


def hopper_library(fixed_points=(), settings=None, cache=None, path_max=None, **kw) -> CycleLibrary:
    """The hopper's library of ch. 5: S_i touching y = l0, forces in the unbounded box, no
    leg-force bound unless ``path_max``; ``kw`` as :class:`CycleLibrary`."""
    lib = CycleLibrary("hopper", controls=UNBOUNDED_CONTROLS, path_max=path_max or UNBOUNDED_PATH,
                       S=ground_touching_S, roa=settings, cache=cache, **kw)
    lib.extend(fixed_points)
    return lib


def cycle_json(cyc: Cycle) -> dict:
    """A cycle's row of Table II, with the hopper's columns theta, E_k and MCOT."""
    r = cyc.summary().as_json()
    return dict(r, theta=r["controls"]["theta"], E_k=r["outputs"]["E_k"], mcot=r["cost"])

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


_library = hopper_library


def _plan_json(plan: FunnelPlan, box: float) -> dict:
    """A plan as data: its rows (Tables I and III, with E^k - E_i^k), states, controls, actuator
    work and force-structure counts."""
    U = plan.controls
    rows = [dict(r, dE_k=s.outputs["E_k"] - s.cycle_outputs["E_k"]) for r, s in zip(plan.rows(), plan.steps)]
    return {**plan.as_json(), "rows": rows, "energy": plan.total("energy"), "states": plan.states.tolist(),
            "controls": U.tolist(),
            "mean_mcot": float(np.mean([s.outputs["mcot"] for s in plan.steps])),
            "max_F_max": float(max(s.outputs["F_max"] for s in plan.steps)),
            "steps_both_forces": int(np.sum(np.all(U[:, 1:] > 10.0, axis=1))),
            "steps_force_at_box": int(np.sum(np.any(U[:, 1:] >= box * (1 - 1e-6), axis=1)))}


def _library_json(lib: CycleLibrary, goal) -> dict:
    """What the phase-plane figure draws: each cycle's fixed point and ROA ellipse V_i = c_i, and
    the goal cycle's total-energy line TE(v) = (TE0 - m v^2 / 2) / (m g)."""
    m = step_map("hopper").model
    p = m.parameter_vector()
    sw = ControlSwitch.for_model(m, goal, p)
    v = m.named("parameter", p)
    return {"cycles": [{"fixed_point": list(c.fixed_point), "c": c.c, "ellipse": c.lyapunov.level_set(c.c, 200).tolist()}
                       for c in lib.cycles], "TE0": sw.level, "m": v["m"], "g": v["g"], "goal": list(goal)}


def _rows_md(plan: dict) -> str:
    rows = [[str(r["k"]), str(r["cycle"]), "{" + ", ".join(f"{v:.4f}" for v in r["x"]) + "}", r["theta"], r["Pb"], r["Pt"],
             r["dE_k"], r["E_b"], r["E_t"], r["mcot"], r["V"], r["F_max"], r["alpha"]] for r in plan["rows"]]
    end = "{" + ", ".join(f"{v:.4f}" for v in plan["final_state"]) + "}"
    rows.append([str(plan["steps"]), "", end] + [""] * (len(ROW_HEADERS) - 3))
    return table(ROW_HEADERS, rows, 4)


def _phase_plane(ax, lib: dict, plans, labels, title):
    for cyc in lib["cycles"]:
        pts = np.array(cyc["ellipse"])
        ax.fill(pts[:, 0], pts[:, 1], alpha=0.15, color="C0")
        ax.plot(pts[:, 0], pts[:, 1], color="C0", lw=0.6)
        ax.plot(*cyc["fixed_point"], "k+", ms=9)
    xlim, ylim = ax.get_xlim(), ax.get_ylim()
    v = np.linspace(*xlim, 100)
    ax.plot(v, (lib["TE0"] - 0.5 * lib["m"] * v ** 2) / (lib["m"] * lib["g"]), "k--", lw=0.8,
            label="TE of the goal cycle")
    ax.set_xlim(*xlim)
    ax.set_ylim(min(ylim[0], 0.95), ylim[1])
    for plan, lab, col in zip(plans, labels, ("C3", "C2", "C1")):
        X = np.array(plan["states"])
        ax.plot(X[:, 0], X[:, 1], "o-", color=col, ms=4, lw=0.8, label=f"{lab}: {plan['steps']} steps ({plan['reason']})")
        for k, x in enumerate(X):
            ax.annotate(str(k), x, textcoords="offset points", xytext=(3, 3), fontsize=7, color=col)
    ax.axhline(1.0, color="0.5", lw=0.6)
    ax.set(xlabel="apex speed xdot (m/s)", ylabel="apex height y (m)", title=title)
    ax.legend(fontsize=7, loc="best")


def _controls_figure(plans, labels, path):
    plt = pyplot()
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.5))
    for plan, lab, mk in zip(plans, labels, ("o-", "s--", "^:")):
        U = np.array(plan["controls"]).reshape(-1, 3)
        k = np.arange(len(U))
        ax[0].plot(k, U[:, 0], mk, label=lab)
        ax[1].plot(k, U[:, 1], mk, label=f"Pb, {lab}")
        ax[1].plot(k, U[:, 2], mk, label=f"Pt, {lab}")
    ax[0].set(xlabel="step k", ylabel="theta (rad)", title="foot placement")
    ax[1].set(xlabel="step k", ylabel="force (N)", title="constant forces")
    for a in ax:
        a.legend(fontsize=7)
    return save_figure(fig, path)


def _same_path(a: dict, b: dict, tol: float = 1e-9) -> bool:
    """Whether two plans take the same steps (states and controls within ``tol``)."""
    return (a["steps"] == b["steps"] and np.allclose(a["states"], b["states"], atol=tol)
            and np.allclose(np.reshape(a["controls"], (-1, 3)), np.reshape(b["controls"], (-1, 3)), atol=tol))


@target("hopper-funnels", "ROA estimates, Table II cycles and funnel transitions (thesis ch. 5, Tables I-III)")
def compute(ctx: Context) -> dict:
    settings = ROASettings(points=12, tol=0.04) if ctx.quick else ROASettings()
    cache = ctx.out / "roa-cache"
    if not ctx.resume and cache.exists():
        shutil.rmtree(cache)
    rng = np.random.default_rng(ctx.seed)
    n_cert = 8 if ctx.quick else 40
    bound = leg_force_bound()
    box = UNBOUNDED_CONTROLS["Pt"][1]
    e1, e2, e3 = THESIS["example_1"], THESIS["example_2"], THESIS["example_3"]

    t0 = time.perf_counter()
    with executor(ctx.workers, ctx.scheduler) as ex:
        lib = _library(TABLE_II, settings=settings, cache=cache)
        lib.estimate_roas(ex)
        lib1 = _library([e1["goal"]], settings=settings, cache=cache)
        lib1.estimate_roas(ex)
        lib2 = _library([e2["goal"]], settings=settings, cache=cache)
        lib2.estimate_roas(ex)
        roa_s = time.perf_counter() - t0
        certs = [certify_by_sampling(c.problem, c.c, n_cert, rng, ex) for c in lib.cycles]
        under_bound = None
        if not ctx.quick:
            under_bound = _library(TABLE_II, settings=settings, cache=cache, path_max=bound)
            under_bound.estimate_roas(ex)
    def plan(library, e, **kw):
        return _plan_json(funnel_transition(library, e["start"], e["goal"], delta=DELTA, **kw), box)
    free = lib.with_switch(False)
    data = {
        "thesis": THESIS, "delta": DELTA, "seed": ctx.seed, "box": box, "bound": bound, "roa_s": roa_s,
        "roa_settings": {"levels": settings.levels, "tol": settings.tol, "points": settings.points},
        "table_ii": [dict(cycle_json(c), index=lib.index(c), bracket=list(c.roa.bracket), n_solves=c.roa.n_solves,
                          certified=cert.certified, certified_samples=int(cert.holds.sum()),
                          certificate_samples=len(cert.holds),
                          infeasible_states=c.roa.infeasible_states.round(3).tolist() if c.roa.bracket[1] is not None
                          else None, **_energy_check(c.limit_cycle, _printed(f"ch5.table2.c{i}.E_k")))
                     for i, (c, cert) in enumerate(zip(lib.cycles, certs), start=1)],
        "example_1": {"cycle": cycle_json(lib1.cycles[0]), "c": lib1.cycles[0].c, "plan": plan(lib1, e1),
                      "free": plan(lib1.with_switch(False), e1)},
        "example_2": {"cycle": cycle_json(lib2.cycles[0]), "c": lib2.cycles[0].c, "plan": plan(lib2, e2),
                      "free": plan(lib2.with_switch(False), e2)},
        "example_3": {"a": plan(lib, e3), "b": plan(lib, e3, path_max=bound, relax=RELAX), "free_a": plan(free, e3),
                      "free_b": plan(free, e3, path_max=bound, relax=RELAX)},
        "libraries": {"example_1": _library_json(lib1, e1["goal"]), "example_2": _library_json(lib2, e2["goal"]),
                      "example_3": _library_json(lib, e3["goal"])}}
    if under_bound is not None:
        pu = funnel_transition(under_bound, e3["start"], e3["goal"], delta=DELTA)
        data["roa_under_bound"] = {"c": [c.c for c in under_bound.cycles], "reason": pu.reason, "steps": pu.n_steps,
                                   "final_state": list(pu.final_state)}
    data["replay"] = {"table1": _replay(lib2, "ch5.table1", e2["start"], {}),
                      "table3a": _replay(lib, "ch5.table3a", e3["start"], {}),
                      "table3b": _replay(lib, "ch5.table3b", e3["start"], bound)}
    data["ditch"] = _ditch(lib2)
    data["within_1pct"] = _two_steps(lib1, n_cert)
    data["run_sizes"] = {"ROA levels": settings.levels, "ROA bisection": settings.tol, "points a level": settings.points,
                         "certificate samples": n_cert, "states on V = 1 stepped twice": n_cert}
    data["comparisons"] = _rows(data)
    return data


def _energy_check(lc, E_printed: float) -> dict:
    """Eq 5.4's E^k of a passive cycle in closed form: with P^b = P^t = 0 the stance is the spring
    alone, so E^k = 2 (k/2) (l0 - l_min)^2 = F_max^2 / k (F_max = k (l0 - l_min)), an independent
    check of the integrated E_i^k; the step length the MCOT divides by; and readings that could
    lower the energy: k (l0 - l_min)^2 with l_min sampled as ode45 prints it, the parameter (one at
    a time) that gives the printed ``E_printed``, and the cycle through the same apex with ch. 4's
    g = 9.81."""
    k, m, g = (lc.parameters[n] for n in ("k", "m", "g"))
    return {"closed_form_E_k": lc.outputs["F_max"] ** 2 / k, "step_length": lc.outputs["step_length"],
            "compression": lc.outputs["F_max"] / k, "weight": m * g,
            "E_k_ode45_sampled": k * _sampled_compression(lc) ** 2,
            "fitted_parameters": _fitted_parameters(lc, E_printed),
            "E_k_g981": fixed_point(lc.model, list(lc.state.values()), free=("theta",),
                                    parameters={**lc.parameters, "g": 9.81}).outputs["E_k"]}


#: MATLAB ode45's defaults (RelTol, AbsTol, Refine): a reading of how Table II's l_min could have been sampled
ODE45_DEFAULTS = {"rtol": 1e-3, "atol": 1e-6, "refine": 4}
#: the parameters fitted, one cycle at a time, to the printed E_i^k (a constant value would name the cause)
FITTED_PARAMETERS = {"m": (60.0, 100.0), "g": (8.0, 14.0), "l0": (0.99, 1.2)}


def _sampled_compression(lc) -> float:
    """l0 - min l of the passive cycle ``lc``'s stance as ode45 would print it at its defaults:
    eq 4.11 (P = 0) from touchdown to take-off by scipy's RK45 (ode45's Dormand-Prince pair) at
    :data:`ODE45_DEFAULTS`, the leg length at ``refine`` points per accepted step (ode45's Refine)."""
    m, l0, k, g = (lc.parameters[n] for n in ("m", "l0", "k", "g"))
    xdot, y, theta = lc.state["xdot"], lc.state["y"], lc.controls["theta"]
    y_td = l0 * np.cos(theta)
    t_fall = np.sqrt(2 * (y - y_td) / g)
    xc = xdot * t_fall + l0 * np.sin(theta)

    def flow(t, z):
        leg = np.hypot(z[0] - xc, z[1])
        F = k * (l0 - leg)
        return [z[2], z[3], F * (z[0] - xc) / (m * leg), F * z[1] / (m * leg) - g]

    def takeoff(t, z):
        return np.hypot(z[0] - xc, z[1]) - l0
    takeoff.terminal, takeoff.direction = True, 1
    o = ODE45_DEFAULTS
    sol = solve_ivp(flow, (t_fall, t_fall + 2.0), [xdot * t_fall, y_td, xdot, -g * t_fall], method="RK45",
                    rtol=o["rtol"], atol=o["atol"], events=takeoff, dense_output=True)
    t = sol.t
    ts = np.append((t[:-1, None] + np.diff(t)[:, None] * np.arange(o["refine"]) / o["refine"]).ravel(), t[-1])
    z = sol.sol(ts)
    return float(l0 - np.hypot(z[0] - xc, z[1]).min())


def _fitted_parameters(lc, E_printed: float) -> dict:
    """Each of :data:`FITTED_PARAMETERS` alone set so that the cycle's step (its apex and theta_i,
    P = 0) has the printed E_i^k (None: no value in the range does)."""
    F = step_map(lc.model)
    x, u = list(lc.state.values()), list(lc.controls.values())

    def gap(name, v):
        return F(x, u, parameters={**lc.parameters, name: v}).outputs["E_k"] - E_printed
    out = {}
    for name, (lo, hi) in FITTED_PARAMETERS.items():
        try:
            out[name] = float(brentq(lambda v: gap(name, v), lo, hi, xtol=1e-6))
        except ValueError:
            out[name] = None
    return out


def _table2_why(data: dict) -> str:
    """Why Table II's E_i^k and MCOT_i differ: the experiments (closed form, implied step length,
    Table III's own rows) that place the difference in the printed energy, not in the cycle."""
    rp, t2 = data["replay"], data["table_ii"]
    implied = [abs(r["replay"]["E_k"] / (r["printed"]["dE_k"] + _printed(f"ch5.table2.c{r['cycle']}.E_k")) - 1)
               for r in rp["table3a"]]
    E = [_printed(f"ch5.table2.c{i}.E_k") for i in range(1, len(t2) + 1)]
    M = [_printed(f"ch5.table2.c{i}.mcot") for i in range(1, len(t2) + 1)]
    drift = ", ".join(f"{100 * (t['E_k'] / e - 1):+.1f} %" for t, e in zip(t2, E))
    closed = max(abs(t["E_k"] / t["closed_form_E_k"] - 1) for t in t2)
    # the step length the printed columns imply (MCOT_i = E_i^k / (m g D)), against ours
    D_err = max(abs(e / (mc * t["weight"]) / t["step_length"] - 1) for t, e, mc in zip(t2, E, M))
    short = ", ".join(f"{1000 * t['compression'] * (1 - np.sqrt(e / t['closed_form_E_k'])):.1f}" for t, e in zip(t2, E))
    g981 = ", ".join(f"{100 * (t['E_k_g981'] / e - 1):+.1f} %" for t, e in zip(t2, E))
    sampled = ", ".join(f"{100 * (t['E_k_ode45_sampled'] / e - 1):+.1f} %" for t, e in zip(t2, E))
    fits = "; ".join(f"{n} = " + ", ".join("none" if t["fitted_parameters"][n] is None else f"{t['fitted_parameters'][n]:.4g}"
                                          for t in t2) for n in FITTED_PARAMETERS)
    return (f"our E_i^k is eq 5.4 for the cycle: it equals the closed form of a passive stance, k (l0 - l_min)^2, "
            f"within {100 * closed:.1g} %; the printed MCOT_i / E_i^k implies a step length D within {100 * D_err:.2f} % of "
            f"ours at every cycle and theta_i matches, so the cycles are the same and only the printed energy is lower: "
            f"ours is {drift} of it from cycle 1 to 5 (growing with speed, and MCOT_i with it), the printed value being "
            f"k (l0 - l)^2 at a compression short of ours by {short} mm. The thesis's own Table III rows give each step's E^k (the printed E^k - E_i^k plus this "
            f"E_i^k) equal to our step's within {100 * max(implied):.3f} %, and Table I's E_i^k of {{2, 1.3}} is ours to "
            f"all printed digits. Readings tried: l_min sampled as MATLAB's ode45 prints it at its defaults (RelTol 1e-3, "
            f"AbsTol 1e-6, Refine 4; scipy's RK45) gives {sampled} of the printed E_i^k: the samples fall near the bottom, "
            f"so the drift stays and sampling does not explain it; "
            f"one parameter fitted to each printed E_i^k (the cycle's apex and theta_i) needs {fits} from cycle 1 to 5 "
            f"(no constant value, so no parameter of ch. 5's list explains it); with ch. 4's g = 9.81 the cycles through "
            f"the same apexes are {g981} of the printed E_i^k: Table II's column was computed otherwise than eq 5.4, by a "
            "route the thesis does not give")


#: the columns of the thesis's Tables I and III replayed and solved again, and the step outputs they come from
TABLE_COLUMNS = ("theta", "Pb", "Pt", "dE_k", "E_b", "E_t", "mcot")


def _printed(key: str) -> float:
    return thesis_numbers()[key].value


def _printed_rows(prefix: str, start) -> list[dict]:
    """A printed table (I or III) as rows: x_k (the start for k = 0), cycle i (1 for Table I) and
    the columns of :data:`TABLE_COLUMNS`, from data/thesis_numbers.json."""
    nums, rows, k = thesis_numbers(), [], 0
    while f"{prefix}.k{k}.theta" in nums:
        x = tuple(start) if k == 0 else (_printed(f"{prefix}.k{k}.xdot"), _printed(f"{prefix}.k{k}.y"))
        i = int(_printed(f"{prefix}.k{k}.cycle")) if f"{prefix}.k{k}.cycle" in nums else 1
        rows.append({"k": k, "x": x, "cycle": i, **{c: _printed(f"{prefix}.k{k}.{c}") for c in TABLE_COLUMNS}})
        k += 1
    return rows


def _step_outputs(F, x, u, E_i: float) -> dict:
    r = F(list(x), list(u))
    o = r.outputs
    return {"next": list(r.next_state.values()), "failure": r.failure.name, "theta": u[0], "Pb": u[1], "Pt": u[2],
            "dE_k": o["E_k"] - E_i, "E_b": o["E_b"], "E_t": o["E_t"], "mcot": o["mcot"], "E_k": o["E_k"],
            "F_max": o["F_max"]}


def _replay(lib: CycleLibrary, prefix: str, start, path_max: dict) -> list[dict]:
    """Each printed row of Table I or III two ways: its printed controls through our exact step
    (``replay``; E_i^k: Table II's printed one), and our OCLF solution at its printed state toward
    its printed cycle (``ours``; our E_i^k), with ``path_max`` (the 12 m g bound for III(b))."""
    F = step_map("hopper")
    out = []
    for row in _printed_rows(prefix, start):
        cyc = lib.cycles[row["cycle"] - 1]
        E_printed = (_printed(f"ch5.table2.c{row['cycle']}.E_k") if prefix != "ch5.table1"
                     else _printed("ch5.table1.E_k_cycle"))
        sol = cyc.solver(path_max=path_max or None).solve(list(row["x"]))
        u = [sol.controls[n] for n in ("theta", "Pb", "Pt")]
        out.append({"k": row["k"], "x": list(row["x"]), "cycle": row["cycle"], "printed": row,
                    "replay": _step_outputs(F, row["x"], [row["theta"], row["Pb"], row["Pt"]], E_printed),
                    "ours": {**_step_outputs(F, row["x"], u, float(cyc.limit_cycle.outputs["E_k"])), "status": str(sol.status)}})
    return out


def _ditch(lib2: CycleLibrary) -> list[float]:
    """Example 2's start: the cycle {2, 1.3}'s own step into a 0.2 m ditch (the apex 0.2 m higher
    above the new ground)."""
    c = lib2.cycles[0]
    x = c.fixed_point + np.array([0.0, 0.2])
    u = [float(c.limit_cycle.controls[n]) for n in ("theta", "Pb", "Pt")]
    return list(step_map("hopper")(list(x), u).next_state.values())


def _two_steps(lib1: CycleLibrary, n: int) -> dict:
    """5.6's 'within 1 % of the fixed point in at most 2 steps': ``n`` states on V = 1 of the
    cycle {5, 1.3} stepped twice by its OCLF; the relative distance |x_2 - x*| / |x*| of each."""
    c = lib1.cycles[0]
    F = step_map("hopper")
    dist = []
    for x in c.lyapunov.level_set(1.0, n):
        for _ in range(2):
            sol = c.solver().solve(list(x))
            x = np.array(list(F(list(x), [sol.controls[k] for k in ("theta", "Pb", "Pt")]).next_state.values()))
        dist.append(float(np.linalg.norm(x - c.fixed_point) / np.linalg.norm(c.fixed_point)))
    return {"states": n, "relative_distance": dist}


def _row_reason(r: dict, col: str) -> str:
    rp, pr, ours = r["replay"], r["printed"], r["ours"]
    replayed = "" if col in ("theta", "Pb", "Pt", "mcot") else f"{col} = {rp[col]:.5g} (printed {pr[col]:.5g}) and "
    return (f"the printed controls through our step give {replayed}MCOT {rp['mcot']:.5f} (printed {pr['mcot']:.5f}); "
            f"our OCLF solution at the printed x_k toward cycle {r['cycle']} costs MCOT {ours['mcot']:.5f}: SNOPT's "
            "is not the minimum of the same problem")


def _table_rows(prefix: str, replay: list[dict], plan: dict | None) -> list:
    """Rows of Table I or III: our OCLF at each printed state (reasons: the printed controls
    replayed), the next states of our solutions, the cycles our plan chose."""
    rows = []
    for r in replay:
        k = r["k"]
        if k > 0:
            prev = replay[k - 1]
            for j, n in enumerate(("xdot", "y")):
                rows.append(compare(f"{prefix}.k{k}.{n}", prev["ours"]["next"][j],
                                    why=f"the next state of our cheaper solution at step {k - 1}; the printed controls "
                                        f"there give {prev['replay']['next'][j]:.5g} through our step (printed "
                                        f"{r['x'][j]:.5g})"))
        if plan is not None:
            ours_i = plan["rows"][k]["cycle"] if k < len(plan["rows"]) else None
            rows.append(compare(f"{prefix}.k{k}.cycle", ours_i,
                                why=f"our plan ends after {len(plan['rows'])} steps (within {DELTA} of the goal)"))
        for c in TABLE_COLUMNS:
            why = _row_reason(r, c)
            if c == "dE_k" and prefix != "ch5.table1":
                why += f"; our E_i^k is {r['ours']['E_k'] - r['ours']['dE_k']:.4f} J (Table II)"
            rows.append(compare(f"{prefix}.k{k}.{c}", r["ours"][c], why=why))
    last = replay[-1]
    k = last["k"] + 1
    if f"{prefix}.k{k}.xdot" in thesis_numbers():
        for j, n in enumerate(("xdot", "y")):
            rows.append(compare(f"{prefix}.k{k}.{n}", last["ours"]["next"][j],
                                why=f"the next state of our cheaper solution at step {k - 1}; the printed controls there "
                                    f"give {last['replay']['next'][j]:.5g} through our step"))
    return rows


def _rows(data: dict) -> list:
    """Chapter 5's printed numbers beside ours."""
    d1, d2, d3, rp = data["example_1"], data["example_2"], data["example_3"], data["replay"]
    c1, c2 = d1["cycle"], d2["cycle"]
    V1 = [r["V"] for r in d1["plan"]["rows"]] + [d1["plan"]["rows"][-1]["V_next"]]
    rows = [compare("ch5.s5.5.1.theta_star", c1["theta"]), compare("ch5.s5.5.1.max_eigenvalue", c1["max_eigenvalue"]),
            compare("ch5.s5.5.1.S22", c1["S"][1]), *(compare(f"ch5.s5.5.1.V{k}", V1[k]) for k in range(3)),
            compare("ch5.s5.5.2.theta_star", c2["theta"]),
            compare("ch5.s5.5.2.x0.xdot", data["ditch"][0]), compare("ch5.s5.5.2.x0.y", data["ditch"][1]),
            compare("ch5.table1.E_k_cycle", c2["E_k"]), compare("ch5.table1.mcot_cycle", c2["mcot"])]
    rows += _table_rows("ch5.table1", rp["table1"], None)
    table2_why = _table2_why(data)
    for i, t in enumerate(data["table_ii"], 1):
        rows += [compare(f"ch5.table2.c{i}.max_eigenvalue", t["max_eigenvalue"]),
                 compare(f"ch5.table2.c{i}.theta", t["theta"]), compare(f"ch5.table2.c{i}.s2", t["S"][1]),
                 compare(f"ch5.table2.c{i}.E_k", t["E_k"], why=table2_why),
                 compare(f"ch5.table2.c{i}.mcot", t["mcot"], why=table2_why)]
    pa, pb = d3["a"], d3["b"]
    rows += _table_rows("ch5.table3a", rp["table3a"], pa)
    rows += _table_rows("ch5.table3b", rp["table3b"], pb)
    over = [r["k"] for r in rp["table3a"] if r["replay"]["F_max"] > data["bound"]["F_max"]]
    rows.append(compare("ch5.s5.5.3.steps.a", pa["steps"]))
    rows.append(compare("ch5.s5.5.3.steps.b", pb["steps"],
                        why=f"no step of our plan (a) needs more than 12 m g (largest leg force {pa['max_F_max']:.0f} N "
                            f"against {data['bound']['F_max']:.0f} N), so (b) takes the same steps; the thesis's (a) "
                            f"controls replayed through our step exceed 12 m g at steps {over}: its bound bites because "
                            "SNOPT's solutions use larger forces"))
    same = _same_path({**pa, "steps": 3, "states": pa["states"][:3], "controls": pa["controls"][:3]},
                      {**pb, "steps": 3, "states": pb["states"][:3], "controls": pb["controls"][:3]})
    rows.append(claim("ch5.s5.5.3.same_first_steps", same))
    thrust = [all(r["Pt"] > 0 and r["Pb"] == 0 for r in p["rows"][:4]) for p in (pa, pb)]
    rows.append(claim("ch5.s5.5.3.thrust_first4", all(thrust)))
    w = data["within_1pct"]
    share = 100 * float(np.mean(np.array(w["relative_distance"]) < 0.01))
    rows.append(claim("ch5.s5.6.within_1pct", share == 100, share,
                      why=f"after 2 steps V <= 0.01 V_0 but the distance to x* is up to "
                          f"{100 * max(w['relative_distance']):.2f} % of |x*| ({share:.0f} % within 1 %)"))
    xs = [x[0] for x in pb["states"]]
    first = next((k for k, v in enumerate(xs) if abs(v - 5.0) <= 0.1), None)
    rows.append(compare("ch5.s5.6.speed_steps", first))
    return rows_json(rows)


@renders("hopper-funnels")
def render(data: dict, ctx: Context) -> Report:
    th, box, bound, st = data["thesis"], data["box"], data["bound"], data["roa_settings"]
    md, files = [], []
    # -- Table II ----------------------------------------------------------------------------
    rows = []
    for r, S_thesis in zip(data["table_ii"], th["example_3"]["S"]):
        rows.append([str(r["index"]), "{%g, %g}" % tuple(r["fixed_point"]), r["max_eigenvalue"], r["theta"],
                     "{%g, %.4f}" % tuple(r["S"]), "{%g, %g}" % tuple(S_thesis), r["E_k"], r["mcot"], r["c"],
                     "—" if r["bracket"][1] is None else f"{r['bracket'][1]:.4f}", str(r["n_solves"]),
                     f"{r['certified_samples']}/{r['certificate_samples']}"])
    md += ["## Table II: the limit cycles of example 3 and their ROA estimates", "",
           f"Limit cycles u_i = {{theta_i, 0, 0}} (eq 5.2); S_i from the ellipse touching y = l0 (5.4.3); ROA level c_i: "
           f"the largest c <= 1 with an OCLF control (alpha = 0.9, energy-switched forces, no leg-force bound, forces "
           f"in [0, {box:g}] N, theta in [0, 0.6]) at every sample of the level sets up to c: {st['levels']} grid "
           f"levels and bisection to {st['tol']:g}, {st['points']} points a level; {data['roa_s']:.1f} s for all ROAs "
           f"here.  Certified: random states inside V_i <= c_i (seed {data['seed']}) solved and re-simulated.", "",
           table(["i", "x_i", "max eigenvalue", "theta_i", "S_i", "S_i (thesis)", "E_i^k (J)", "MCOT_i", "c_i",
                  "first infeasible level", "solves", "certified"], rows, 4), ""]
    infeas = {"{%g, %g}" % tuple(r["fixed_point"]): r["infeasible_states"] for r in data["table_ii"]
              if r["infeasible_states"] is not None}
    if infeas:
        md += ["Samples without an OCLF control (they bound c_i): " +
               "; ".join(f"{k}: {v}" for k, v in infeas.items()) + ".", ""]

    # -- example 1 ---------------------------------------------------------------------------
    e1, d1 = th["example_1"], data["example_1"]
    p1, c1 = d1["plan"], d1["cycle"]
    V1 = [r["V"] for r in p1["rows"]] + [p1["rows"][-1]["V_next"]]
    md += ["## Example 1 (5.5.1): exponential stabilisation", "",
           table(["quantity", "thesis", "stepmap"],
                 [["theta* at {5, 1.3}", e1["theta"], c1["theta"]],
                  ["maximum eigenvalue", e1["max_eigenvalue"], c1["max_eigenvalue"]],
                  ["S* (5.4.3)", "diag(%g, %g)" % tuple(e1["S"]), "diag(%g, %.4f)" % tuple(c1["S"])],
                  ["ROA level c", "—", d1["c"]]] +
                 [[f"V(x_{k})", e1["V"][k] if k < len(e1["V"]) else "—", v] for k, v in enumerate(V1)], 4), "",
           _rows_md(p1), ""]

    # -- example 2 (Table I) -----------------------------------------------------------------
    e2, d2 = th["example_2"], data["example_2"]
    c2 = d2["cycle"]
    md += ["## Example 2 (5.5.2, Table I): a 0.2 m ditch", "",
           f"Target cycle {{{e2['goal'][0]:g}, {e2['goal'][1]:g}}}: theta* = {c2['theta']:.4f} (thesis {e2['theta']}), "
           f"E_i^k = {c2['E_k']:.2f} J, MCOT_i = {c2['mcot']:.4f}, S = diag(1, {c2['S'][1]:.4f}), "
           f"c = {d2['c']:.4f}.  Thesis: at step 0 TE > TE*, energy is removed by P^b; then the state is on the TE* line "
           "and mostly foot placement acts.", "", _rows_md(d2["plan"]), ""]

    # -- example 3 (Table III) ---------------------------------------------------------------
    e3, d3 = th["example_3"], data["example_3"]
    pa, pb = d3["a"], d3["b"]
    md += ["## Example 3 (5.5.3, Table III): {2, 1.2} to {5, 2}", "",
           f"Stop within delta = {data['delta']} of the goal (Euclidean, (m/s, m)).  Steps: without actuator bounds "
           f"**{pa['steps']}** (thesis {e3['steps_unbounded']}), with the leg force <= 12 m g = {bound['F_max']:g} N "
           f"**{pb['steps']}** (thesis {e3['steps_bounded']}).", "", "(a) no actuator bounds", "", _rows_md(pa), "",
           "(b) leg force <= 12 m g", "", _rows_md(pb), ""]
    active = [r["k"] for r in pb["rows"] if r["F_max"] >= bound["F_max"] * (1 - 1e-6)]
    exceeds = pa["max_F_max"] > bound["F_max"] * (1 + 1e-6)
    same = _same_path(pa, pb)
    md += [f"Steps where the bound is active in (b): {active or 'none'}; largest leg force in (a): "
           f"{pa['max_F_max']:.0f} N, which " + ("exceeds" if exceeds else "stays within") + " 12 m g.  "
           + ("So (b) takes the same steps as (a)" if same else "(b) departs from (a)") + "; the thesis's (b) departs "
           "from (a) after step 2" + (", so its unbounded solutions must have exceeded the bound." if same and not exceeds
                                      else "."), ""]
    if "roa_under_bound" in data:
        ub = data["roa_under_bound"]
        md += [f"Variant: ROAs estimated under the bound too: c_i = {', '.join(f'{c:.3f}' for c in ub['c'])}; the "
               f"funnel then ends **{ub['reason']}** after {ub['steps']} steps at {{{ub['final_state'][0]:.3f}, "
               f"{ub['final_state'][1]:.3f}}}.", ""]

    # -- the force structure -----------------------------------------------------------------
    comp = {"example 1": (p1, d1["free"]), "example 2": (d2["plan"], d2["free"]), "example 3 (a)": (pa, d3["free_a"]),
            "example 3 (b)": (pb, d3["free_b"])}
    srows = []
    for name, (pe, pf) in comp.items():
        for lab, s in (("energy-switched", pe), ("free", pf)):
            srows.append([name, lab, str(s["steps"]), s["energy"], s["mean_mcot"], s["max_F_max"],
                          str(s["steps_both_forces"]), str(s["steps_force_at_box"])])
    md += ["## The force structure", "",
           "Chosen: the energy-switched forces (Pb only above the cycle's TE, Pt only below; thesis Fig. 19), which "
           "the thesis's results clearly have (Table I's text: braking at step 0 because TE > TE*; 5.5.3: only thrust "
           "in the first 4 steps).  With both forces free, "
           + "; ".join(f"{name}: {pf['steps_both_forces']} of {pf['steps']} steps brake and thrust together, "
                       f"{pf['steps_force_at_box']} with a force at the {box:g} N box, largest leg force "
                       f"{pf['max_F_max']:.0f} N" for name, (_, pf) in comp.items())
           + ".  The free runs switch on the same ROA estimates (valid for them: every "
           "energy-switched control is feasible for the free problem).", "",
           table(["run", "forces", "steps", "actuator work (J)", "mean MCOT", "max leg force (N)",
                  "steps braking and thrusting", "steps with a force at the box"], srows, 4), "",
           "(b) with free forces:", "", _rows_md(d3["free_b"]), ""]

    # -- figures -----------------------------------------------------------------------------
    libs = data["libraries"]
    plt = pyplot()
    fig, ax = plt.subplots(1, 3, figsize=(16, 4.8))
    _phase_plane(ax[0], libs["example_1"], [p1, d1["free"]], ["energy-switched", "free forces"], "Example 1 (5.5.1)")
    _phase_plane(ax[1], libs["example_2"], [d2["plan"], d2["free"]], ["energy-switched", "free forces"],
                 "Example 2 (Fig. 26)")
    _phase_plane(ax[2], libs["example_3"], [pa, pb, d3["free_b"]], ["(a) no bound", "(b) 12 m g", "(b), free forces"],
                 "Example 3 (Fig. 27)")
    files.append(save_figure(fig, ctx.out / "phase_planes.png"))
    files.append(_controls_figure([pa, pb, d3["free_b"]], ["(a)", "(b)", "(b) free"], ctx.out / "example3_controls.png"))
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
