"""
Funnels and RRT between walking speeds
======================================

Chapters 5 and 6 move the hopper between limit cycles: funnels (Algorithm 1) hand the state from
one cycle's region of attraction to the next, and an RRT (Algorithm 2) grows a tree of exact steps,
each steered to a fixed point by a policy over fixed points.  Here the same functions move the
Kuo walker (thesis ch. 3; inner loop on, ``actuated = 1``) between walking speeds.  The library of
cycles is the user's: a continuation over the push-off ``P`` with the step length held (foot
placement ``phi_minus = -0.69``), which walks from speed 0.33 to 0.59.  The OCLF of every cycle
minimises the push-off work; each ROA estimate is the largest level set of V on which that OCLF
has a solution at every sample.
"""

import os

import matplotlib.pyplot as plt
import numpy as np
import stepmap.optim as so
from stepmap.optim.agility.roa import ROASettings
from stepmap.optim.agility.rrt import RRTSettings
from stepmap.optim.core.limit_cycle import CycleFamily

QUICK = os.environ.get("STEPMAP_EXAMPLES_QUICK") == "1"

# %%
# A library of cycles over walking speed
# --------------------------------------
# The inner loop's swing targets come from the passive-swing cycle of 3.5.1; the continuation
# then follows the cycles of the controlled walker in ``P``.
nominal = so.kuo_nominal_cycle()
parameters = nominal.controlled_parameters()
F = so.step_map("kuo_walker")
pushes = np.linspace(0.16, 0.24, 5)
family = so.continuation(F, "P", pushes, state=nominal.state, controls={"phi_minus": -0.69, "P": pushes[0]},
                         parameters=parameters)
print(f"continuation in P: {family.status}; speeds "
      f"{[round(c.outputs['speed'], 3) for c in family.cycles]}")

S = (1 / 0.15**2, 1 / 0.1**2, 1 / 0.3**2)
library = so.CycleLibrary(F, alpha=0.9, cost="push_off_work", controls={"phi_minus": (-0.87, -0.69), "P": (0.0, 0.6)},
                          S=S, parameters=parameters,
                          roa=ROASettings(levels=2, points=4 if QUICK else 10, tol=0.1))
library.extend(family.cycles)
library.estimate_roas()
for c in library.cycles:
    print(f"  cycle {library.index(c)}: theta_dot* {c.fixed_point[0]:.4f}, speed {c.limit_cycle.outputs['speed']:.3f}, "
          f"P* {c.limit_cycle.controls['P']:.3f}, ROA c = {c.c:.3f} ({c.roa.n_solves} OCLF solves)")

# %%
# Funnels from the slowest cycle to the fastest
# ---------------------------------------------
# At each mid-stance the cycle whose ROA holds the state and whose fixed point is nearest the goal
# takes one step with its OCLF control (its V falls by 1 - alpha = 0.1 each step).
slow, fast = library.cycles[-1], library.cycles[0]
funnel = so.funnel_transition(library, slow.fixed_point, fast.fixed_point, delta=0.005)
print(f"funnel: {funnel.status} ({funnel.reason}) in {funnel.n_steps} steps, push-off work "
      f"{funnel.total('push_off_work'):.4f} M g l")
for s in funnel.steps:
    print(f"  step {s.k}: cycle {s.cycle}, theta_dot {s.state[0]:.4f}, P {s.controls['P']:.4f}, "
          f"phi_minus {s.controls['phi_minus']:.3f}, V {s.V:.4f} -> {s.V_next:.5f}, speed {s.outputs['speed']:.3f}")

# %%
# A policy over fixed points and an RRT
# -------------------------------------
# The OCLF is tabulated on level sets of every cycle and one network per control is trained on
# (x - x_i, x_i).  The fixed points the tree steers to are the library's; the policy's anchor
# u_i comes from the family of cycles with P free and the step length held.
table = so.tabulate(library.cycles[0].spec, so.level_set_samples([c.limit_cycle for c in library.cycles], S,
                                                                 levels=2 if QUICK else 3, points=4 if QUICK else 10), workers=1)
cycles = CycleFamily.of(F, free=("P",), controls={"phi_minus": -0.69}, parameters=parameters)
fit = so.train_cycle_policy(table, family=cycles, restarts=1, max_nfev=200 if QUICK else 500)
print(f"{len(table)} OCLF solves {table.status_counts()}; training RMSE "
      + ", ".join(f"{n} {v['rmse']:.1e}" for n, v in fit.as_json().items())
      + "; anchor gap " + ", ".join(f"{n} {v:.1e}" for n, v in fit.anchor_gap.items()))

region = ((-0.65, -0.2), (-0.1, 0.1), (-1.6, -0.9))          # theta_dot, phi, phi_dot of the random states
axes = (0.15, 0.1, 0.3)
fixed_points = [c.fixed_point for c in library.cycles]
rrt = so.plan_rrt(fit.policy, slow.fixed_point, fast.fixed_point, np.random.default_rng(0),
                  RRTSettings(region, axes, max_nodes=200), fixed_points=fixed_points)
star = so.plan_rrt_star(fit.policy, slow.fixed_point, fast.fixed_point, np.random.default_rng(0),
                        RRTSettings(region, axes, max_nodes=60 if QUICK else 150, radius=0.03),
                        objective="push_off_work", fixed_points=fixed_points)
for plan in (rrt, star):
    print(f"{plan.planner}: {plan.status}, {plan.steps} steps, {plan.nodes} nodes, push-off work "
          f"{plan.total('push_off_work'):.4f} M g l, final theta_dot {plan.states[-1][0]:.4f}")


def speeds(steps):
    return [s.outputs["speed"] for s in steps]


fig, ax = plt.subplots(figsize=(6, 3.8))
for c in library.cycles:
    ax.axhline(c.limit_cycle.outputs["speed"], color="0.85", lw=0.8)

ax.plot(speeds(funnel.steps), "o-", label=f"funnels ({funnel.n_steps} steps)")
ax.plot(speeds(rrt.path), "s-", label=f"RRT ({rrt.steps} steps)")
ax.plot(speeds(star.path), "^-", label=f"RRT*, push-off work ({star.steps} steps)")
ax.set(xlabel="step", ylabel="speed of the step", title="Kuo walker: slowest cycle to fastest (grey: the library)")
ax.legend(fontsize=8)
fig.tight_layout()
plt.show()
