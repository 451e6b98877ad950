"""The Kuo walker over stepping stones
=====================================

Stepping-stone planning (thesis 7.3-7.4) is not the hopper's alone: any model that declares its
planning interface (``ModelBuilder.planning``: the progress and foothold outputs, the placement
control, the cost, the ranges) gets the NLP of eq 7.3, the converged and the real-time planners
and ``stepmap plan``.  The Kuo walker of ch. 3 declares one: with its swing leg actuated
(parameter ``actuated = 1``) the hip torque lands the swing foot at the angle ``phi_minus``, so
that it chooses its step length, 2 sin(-phi_minus / 2) = 0.68 to 0.84 leg lengths, and its
push-off ``P`` supplies the energy each step needs.  Here it crosses a terrain with one narrow
stone per step, laid out so that no constant step length crosses it (two short steps, two long
ones, in turn), with the real-time planner on its exact step map: each plan is prepared while
the step before it is executed and corrected at the mid-stance reached.
"""

# %%
# The terrain: a CSV of stones, as ``stepmap plan`` reads it
# ------------------------------------------------------------
# ``stride_terrain`` draws one stone around each foothold of the given step lengths.  The same
# run from the command line is ``stepmap plan kuo_walker --stones stones.csv --goal X --json``.

import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from stepmap.optim.planning.clock import measured_by  # noqa: E402
from stepmap.optim.planning.problem import PlanningProblem  # noqa: E402
from stepmap.optim.planning.run import run_stepping_stones  # noqa: E402
from stepmap.optim.planning.terrain import load_stones, stride_terrain  # noqa: E402

QUICK = os.environ.get("STEPMAP_EXAMPLES_QUICK") == "1"

drawn = stride_terrain(0, (0.70, 0.82), steps=4 if QUICK else 7, width=(0.12, 0.14),
                       pattern=(0.70, 0.70, 0.82, 0.82))
folder = Path(tempfile.mkdtemp(prefix="walker_stones_"))
csv = folder / "stones.csv"
csv.write_text("start,end\n" + "".join(f"{s.start!r},{s.end!r}\n" for s in drawn.stones))
terrain = load_stones(csv, goal=drawn.goal)
print(f"{len(terrain.stones)} stones, goal x = {terrain.goal:.3f} leg lengths")
constant = [L for L in np.arange(0.68, 0.84, 1e-3)
            if all(terrain.on_stone(k * L) for k in range(1, len(terrain.stones) - 1))]
print(f"constant step lengths that cross it: {constant or 'none'}")

# %%
# What the planner reads from the model
# -------------------------------------
# The declaration, resolved into vectors: the planned controls, the step outputs (cost and
# progress; the walker's foothold is its step length, ahead of the hip at mid-stance) and the
# parameters every executed step uses.

problem = PlanningProblem.of("kuo_walker")
print("planned controls:", problem.control_names, problem.interface.controls)
print("step outputs:", problem.outputs, "| foothold known at the section:", problem.foothold_known)
print("executed with:", problem.interface.parameters)

# %%
# The run: real-time planning on the exact map
# --------------------------------------------
# Every step is executed with the exact step map (the foot lands where the model's own
# foot-strike puts it); the first plan is made at rest before the first step, the others after
# each mid-stance crossing.  The plans differentiate the step by one stencil of its compiled
# values (``derivatives="differences"``): AD through the walker's located events costs 24 step
# evaluations per Jacobian, the stencil 31 evaluations for the Jacobian and the second
# derivatives together.  The plan times are measured on the process's CPU clock: the time the
# planner takes on a core of its own (the docs build shares its cores), and the preparation of
# each plan has to fit in the step before it on that clock too (else the plan waits for it).

with measured_by("cpu"):
    run = run_stepping_stones("kuo_walker", terrain, derivatives="differences")
s = run.as_json()
lengths = np.array([st.step_length for st in run.steps])
plan_ms, prepared_ms = 1e3 * run.solve_times, 1e3 * run.preparation_times
print(f"{s['message']}: {s['steps']} steps, every foothold on a stone: {s['footholds_on_stones']}")
print(f"step lengths {np.round(lengths, 3).tolist()}")
print(f"actuator work per step {s['cost']:.4f} m g l, per distance {s['cost_per_distance']:.4f}")
print(f"plan after each crossing: median {np.median(plan_ms):.1f} ms, max {plan_ms.max():.1f} ms; "
      f"prepared during the step before: median {np.median(prepared_ms):.0f} ms "
      f"(a step takes {1e3 * s['step_duration_seconds']['median']:.0f} ms)")
assert run.ok and run.footholds_on_stones

# %%
# The same on a surrogate fitted to the walker's own steps
# ---------------------------------------------------------
# A grid over the declared planning box and controls, stepped with the declared parameters
# (``step_dataset``, its failures the walker's own: here it falls backwards), and the planning
# surrogate of 7.4.2 fitted to the successful steps (polynomials of the next section state, the
# cost and the progress).  The plans are made on the polynomials; every step is still executed
# with the exact map.

from stepmap.optim.learning.dataset import dataset_grid, step_dataset  # noqa: E402
from stepmap.optim.learning.surrogate import fit_planning_surrogate  # noqa: E402
from stepmap.optim.planning.planning_model import surrogate_model  # noqa: E402

i = problem.interface
grid = dataset_grid("kuo_walker", {**i.states, **i.controls}, counts=5 if QUICK else 6)
data = step_dataset("kuo_walker", grid.points(), parameters=problem.parameters, outputs=problem.outputs)
fit = fit_planning_surrogate(data, outputs=problem.outputs)
print(f"dataset: {len(data)} steps, {int(data.ok.sum())} successful, failures {data.failure_counts()}")
print("fit within 10 %: " + ", ".join(f"{n} {q.within_90pct:.2f}" for n, q in fit.quality.items()))
with measured_by("cpu"):
    on_surrogate = run_stepping_stones("kuo_walker", terrain, surrogate_model(fit.surrogate, model="kuo_walker"))
t = 1e3 * on_surrogate.solve_times
print(f"surrogate plans: {on_surrogate.message}, every foothold on a stone: "
      f"{on_surrogate.footholds_on_stones}, plan after each crossing median {np.median(t):.1f} ms, max {t.max():.1f} ms, "
      f"actuator work per step {on_surrogate.mean_cost:.4f} (exact-map plans {run.mean_cost:.4f})")

# %%
# The footholds on the stones, and the step lengths the plan chose
# ----------------------------------------------------------------

fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 4.2), gridspec_kw={"height_ratios": [1, 1.3]})
for stone in terrain.stones:
    top.fill_between([max(stone.start, -0.3), stone.end], -0.05, 0, color="0.6")
feet = np.array([st.foothold for st in run.steps])
top.plot(feet, np.zeros_like(feet), "v", color="C3", label="footholds (exact-map plans)")
feet_s = np.array([st.foothold for st in on_surrogate.steps])
top.plot(feet_s, np.full_like(feet_s, 0.03), "^", color="C0", label="footholds (surrogate plans)")
top.axvline(terrain.goal, color="C2", ls="--", label="goal")
top.set_xlim(-0.3, terrain.stones[-1].start + 0.6)
top.set_yticks([])
top.set_ylim(-0.08, 0.12)
top.set_xlabel("x (leg lengths)")
top.legend(loc="upper left", fontsize=8, ncol=2)
bottom.bar(np.arange(1, len(lengths) + 1), lengths, color=["C0" if L < 0.76 else "C1" for L in lengths])
bottom.axhspan(0.68, 0.84, color="0.9", zorder=0, label="declared range")
bottom.set_ylim(0.6, 0.9)
bottom.set_xlabel("step")
bottom.set_ylabel("step length")
bottom.legend(loc="upper left", fontsize=8)
fig.tight_layout()
