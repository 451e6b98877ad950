"""
RRT over regions of attraction (chapter 6)
==========================================

Chapter 6 fills the apex plane with the regions of attraction of many limit cycles.  One
neural-network policy u = f(xᵢ, xₖ) serves every fixed point xᵢ (6.5.1): trained on tabulated
OCLF solutions around a few cycles, it is asked for cycles it never saw.  An RRT (Algorithm 2)
then grows a tree of exact steps: from a node, pick a random fixed point, step once with the
policy's controls for it, and keep the new apex when the step succeeds, until a node lies in
the goal's region.  This example trains a small policy on the seven cycles of 6.6.1 and plans
the speed-up of Fig. 32 from {ẋ, y} = {2, 1.3} to {5, 1.3}.
"""

import matplotlib.pyplot as plt
import numpy as np

import stepmap.optim as so
from stepmap.optim.agility.rrt import RRTSettings

# %%
# Training data: OCLF solutions around seven cycles
# -------------------------------------------------
# The ROA of each cycle is taken as (x - xᵢ)ᵀ S (x - xᵢ) ≤ 1 with S = diag(1, 1/0.09) (6.6);
# :func:`stepmap.optim.tabulate` solves the energy-switched OCLF from start states on its level
# sets (here 3 levels × 7 points around each cycle; the report uses 5 × 21).
S = (1.0, 1 / 0.09)
cycles = [(2, 1.3), (2, 1.6), (3, 1.5), (4, 1.4), (4, 1.6), (5, 1.4), (5, 1.6)]
problem = so.OCLFProblem(model="hopper", S=S, alpha=0.9, control_switch=True)
table = so.tabulate(problem, so.level_set_samples(cycles, S, levels=3, points=7), workers=1)
print(len(table), "OCLF solves:", table.status_counts())

# %%
# The policy over fixed points
# ----------------------------
# :func:`stepmap.optim.train_cycle_policy` fits three networks (θ, Pᵇ, Pᵗ), each with 12 hidden
# units, by Levenberg-Marquardt; its inputs are the state relative to the cycle and the cycle.
fit = so.train_cycle_policy(table, restarts=1, max_nfev=300)
for name, f in fit.as_json().items():
    print(f"{name}: {f['rows']} training rows, RMSE {f['rmse']:.3g}")

# %%
# Planning
# --------
# :func:`stepmap.optim.plan_rrt` grows the tree until a node has V_goal < 0.1; every edge is an
# exact step with the policy's controls, so the path is executable as planned.
# The random states and new fixed points are drawn in the published planner's box (0-6 m/s,
# 1-2 m), one ROA semi-axis (1 m/s, 0.3 m) from the nearest node (6.6).
settings = RRTSettings(region=((0, 6), (1, 2)), axes=(1.0, 0.3), max_nodes=300)
plan = so.plan_rrt(fit.policy, (2.0, 1.3), (5.0, 1.3), np.random.default_rng(0), settings)
print(f"{plan.status}: {plan.steps} steps, {plan.nodes} nodes in the tree, "
      f"actuator work {plan.total('energy'):.0f} J")
for s in plan.path:
    print(f"  from {tuple(round(float(v), 3) for v in s.state)} towards the cycle",
          tuple(round(float(v), 2) for v in s.fixed_point), "->", tuple(round(float(v), 3) for v in s.next_state))

# %%
# The figure: the tree of exact steps, the path found and the goal region.
fig, ax = plt.subplots(figsize=(6, 4))
tree, parents = plan.tree, plan.parents
for i in range(1, len(tree)):
    a, b = tree[parents[i]], tree[i]
    ax.plot([a[0], b[0]], [a[1], b[1]], color="0.75", lw=0.6)
X = plan.states
ax.plot(X[:, 0], X[:, 1], "o-", color="C3", ms=4, label="path")
goal = so.QuadraticLyapunov(np.array([5.0, 1.3]), settings.S).level_set(0.1, 100)
ax.fill(goal[:, 0], goal[:, 1], color="C2", alpha=0.3, label="goal region")
ax.plot(*plan.start, "ks", label="start")
ax.set(xlabel="apex speed ẋ (m/s)", ylabel="apex height y (m)", title=f"RRT: {plan.nodes} nodes, {plan.steps} steps")
ax.legend(fontsize=8)
fig.tight_layout()
