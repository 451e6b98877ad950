"""
Funnels: from one limit cycle to another (chapter 5)
====================================================

A hopper that should run faster and higher can be steered through a library of its limit
cycles, each with its OCLF controller and an estimate of its region of attraction (ROA).  At
every apex, among the cycles whose ROA contains the state, take the one whose fixed point is
closest to the goal and apply its OCLF control for one step (Algorithm 1, after Burridge et
al. 1999): the ROAs are funnels that hand the state on to the next.  This example builds the
five cycles of thesis Table II with coarse ROA estimates and plans the transition from the
apex {ẋ, y} = {2, 1.2} to {5, 2}.
"""

import matplotlib.pyplot as plt

import stepmap.optim as so
from stepmap.optim.agility.roa import ROASettings

# %%
# The library and its ROAs
# ------------------------
# :class:`stepmap.optim.CycleLibrary` solves each fixed point (θ* with no extra forces, the
# hopper's declared family of cycles) and builds its OCLF (α = 0.9, no actuator bounds as in
# 5.5.3 a: the forces in a box wider than they reach, no leg-force bound).  Each cycle's Sᵢ is
# the ellipse of 5.4.3 that just touches the ground y = l₀: semi-axes 1 m/s and yᵢ - l₀.
# An ROA is estimated at the Poincaré section as the largest level c ≤ 1 of Vᵢ on which every
# sampled start has an OCLF control (5.4.3); here 2 levels × 8 points per cycle (the reports
# use more).
L0 = 1.0                                                   # the hopper's leg length (m)


def touching_the_ground(fixed_point):
    return (1.0, 1.0 / (fixed_point[1] - L0) ** 2)


library = so.CycleLibrary("hopper", controls={"Pb": (0, 1e4), "Pt": (0, 1e4)}, path_max={"F_max": float("inf")},
                          S=touching_the_ground, roa=ROASettings(levels=2, points=8))
library.extend([(2.0, 1.2), (2.7, 1.4), (3.4, 1.6), (4.2, 1.8), (5.0, 2.0)])   # Table II
library.estimate_roas()
for i, cycle in enumerate(library.cycles, start=1):
    print(f"cycle {i}: x* = {tuple(float(v) for v in cycle.fixed_point)}, ROA level c = {cycle.c:.3g}")

# %%
# The transition
# --------------
# :func:`stepmap.optim.funnel_transition` applies Algorithm 1 until the state is within
# ``delta`` of the goal; each step records the cycle chosen, its V before and after, and the
# exact step's outputs.
plan = so.funnel_transition(library, (2.0, 1.2), (5.0, 2.0))
print(f"{plan.status}: {plan.n_steps} steps ({plan.reason})")
for s in plan.steps[:8]:
    print(f"  step {s.k}: cycle {s.cycle}, V {s.V:.3f} -> {s.V_next:.3f}, apex ->",
          tuple(round(v, 3) for v in s.next_state))

# %%
# The figure: each cycle's ROA V = c in the apex plane, and the apex path of the transition.
fig, ax = plt.subplots(figsize=(6, 4))
for i, cycle in enumerate(library.cycles):
    E = cycle.lyapunov.level_set(cycle.c, 120)
    ax.plot(E[:, 0], E[:, 1], color=f"C{i}", lw=1.2, label=f"cycle {i + 1}")
    ax.plot(*cycle.fixed_point, "+", color=f"C{i}", ms=9)
X = plan.states
ax.plot(X[:, 0], X[:, 1], "ko-", ms=3, lw=1, label="apex path")
ax.plot(5.0, 2.0, "k*", ms=12, label="goal")
ax.set(xlabel="apex speed ẋ (m/s)", ylabel="apex height y (m)",
       title=f"funnel transition, {plan.n_steps} steps")
ax.legend(fontsize=7, ncol=2)
fig.tight_layout()

# %%
# Watch it
# --------
# ``stepmap animate hopper --show funnel --out funnel.gif`` draws the same transition beside
# the hopper's motion (:func:`stepmap.tools.animate.animate_funnel`).
#
# .. image:: /_generated/funnel.gif
#    :alt: a funnel transition over the ROAs of Table II's cycles
