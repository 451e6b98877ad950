"""
Stepping stones: step-level MPC on the surrogate and on the exact map (chapter 7)
=================================================================================

The hopper of chapter 7 must cross a gap-strewn terrain landing every foot on a stone.  A
step-level nonlinear MPC (eq 7.3) plans the next d = 4 steps' controls at every apex, with the
terrain written as a cubic-spline cost on the footholds (7.3.3) and a success classifier's
probability as a constraint, executes the first step on the exact map, and plans again.  The
step map in the plan is either the polynomial surrogate of the previous example or the exact
map itself.  This example runs both on a short terrain of random stones and compares their
mechanical cost of transport (MCOT).  Lengths are in leg lengths l₀.
"""

import matplotlib.pyplot as plt
import numpy as np

import stepmap.optim as so
from stepmap.optim.planning.terrain import random_terrain

# %%
# The terrain as a cost
# ---------------------
# Stones between a start platform and a final platform that holds the goal;
# :class:`stepmap.optim.TerrainCost` is a smooth penalty that is low on the stones and high in
# the gaps, with a margin at each edge.
terrain = random_terrain(0, length=4.0, width=(0.35, 0.6), gap=(0.2, 0.45), start=(-1.0, 0.75),
                         name="short random stones")
cost = so.TerrainCost(terrain)
print(f"{len(terrain.stones)} stones, goal at x = {terrain.goal:.2f} l0")

# %%
# The planning models
# -------------------
# The surrogate for planning is fitted on the steps whose next apex stays inside the dataset's
# box (:func:`stepmap.optim.fit_planning_surrogate`), so that a plan of several steps never
# evaluates it outside what it was fitted on.  :func:`stepmap.optim.exact_model` wraps the exact
# step map with its derivatives for the same planner.
RANGES = {"xdot": (0.5, 2.0), "y": (1.01, 1.5), "theta": (0.035, 0.7854), "Pb": (0.0, 7.0), "Pt": (0.0, 7.0)}
data = so.step_dataset("hopper_nondim", so.dataset_grid("hopper_nondim", RANGES, 10).points())
classifier, _ = so.fit_success_classifier(data)
surrogate = so.surrogate_model(so.fit_planning_surrogate(data).surrogate, classifier)
exact = so.exact_model("hopper_nondim", classifier=classifier)

# %%
# The runs
# --------
# :class:`stepmap.optim.RealTimePlanner` plans each apex by CasADi's SQP warm-started from the
# previous plan (falling back to IPOPT); :func:`stepmap.optim.run_mpc` executes every planned
# step on the exact map, so a run's footholds and MCOT are the real ones, whatever it planned with.
runs = {name: so.run_mpc(so.RealTimePlanner(so.Planner(model, cost)), name=name)
        for name, model in (("surrogate", surrogate), ("exact map", exact))}
for name, run in runs.items():
    print(f"MPC, {name:9s}: {run.status}, {len(run.steps)} steps, MCOT {run.mcot:.3f}, "
          f"every foothold on a stone: {run.footholds_on_stones}, "
          f"median plan {1e3 * np.median(run.solve_times):.0f} ms")

# %%
# The figure: the stones, the terrain cost, and each run's footholds.
fig, ax = plt.subplots(figsize=(9, 3))
x = np.linspace(terrain.stones[0].start, terrain.goal + 0.3, 800)
for s in terrain.stones:
    ax.axvspan(s.start, s.end, color="0.88", lw=0)
ax.plot(x, cost(x), color="0.5", lw=1, label="terrain cost")
for i, (name, run) in enumerate(runs.items()):
    feet = [s.foothold for s in run.steps]
    ax.plot(feet, np.full(len(feet), -0.1 - 0.15 * i), "v", ms=8, label=f"footholds, {name} (MCOT {run.mcot:.3f})")
ax.axvline(terrain.goal, color="C2", ls="--", lw=1, label="goal")
ax.set(xlabel="x (l₀)", ylabel="terrain cost", title="stones (grey) and footholds")
ax.legend(fontsize=7, loc="upper left")
fig.tight_layout()

# %%
# Watch it
# --------
# ``stepmap animate hopper_nondim --show stepping-stones --out stones.gif`` draws a surrogate
# run across the thesis-like terrain:
#
# .. image:: /_generated/stepping_stones.gif
#    :alt: surrogate MPC across stepping stones
