"""
A first limit cycle: the spring-mass hopper
===========================================

The built-in ``hopper`` (thesis ch. 4-6, eqs 4.10-4.12) is a point mass on a massless spring leg.
Its Poincaré section is the apex of flight, so a step maps the apex state xₖ = (ẋ, y) and the
controls u = (θ, Pᵇ, Pᵗ) to the next apex, xₖ₊₁ = F(xₖ, u).  This example takes one step, finds
the period-one limit cycle through the apex {5, 1.3} (thesis 5.5.1: θ* = 0.3465 rad, largest
eigenvalue 1.33), and looks at the motion within a step and at the cycle's instability.
"""

import matplotlib.pyplot as plt
import numpy as np

import stepmap.optim as so

# sphinx_gallery_thumbnail_number = 2

# %%
# One step of the exact step map
# ------------------------------
# States and controls are passed by name; the result carries the next apex, a failure code
# (``NONE`` when the step succeeds) and the step's outputs, such as the mechanical cost of
# transport (eq 4.12).
F = so.step_map("hopper")
r = F({"xdot": 5.0, "y": 1.3}, {"theta": 0.35, "Pb": 0.0, "Pt": 0.0})
print(r.failure.name, {k: round(v, 4) for k, v in r.next_state.items()}, f"MCOT {r.outputs['mcot']:.4f}")

# %%
# The limit cycle through {5, 1.3}
# --------------------------------
# With Pᵇ = Pᵗ = 0 the hopper conserves energy, so the apex speed fixes the height;
# the fixed point therefore holds the apex state and solves for the touchdown angle
# (``free=("theta",)``).  One multiplier is 1 (the conserved energy), the other decides the
# stability.
cycle = so.fixed_point(F, {"xdot": 5.0, "y": 1.3}, {"theta": 0.35, "Pb": 0.0, "Pt": 0.0}, free=("theta",))
print(f"{cycle.status}: theta* = {cycle.controls['theta']:.4f} rad (thesis 0.3465), residual {cycle.residual:.1e}")
print("|multipliers|:", np.round(np.abs(cycle.multipliers), 4), "(thesis: largest eigenvalue 1.33)")

# %%
# The motion within a step
# ------------------------
# :func:`stepmap.optim.trajectory` samples the continuous states of each phase (fall, stance,
# rise) with the step map's own integrator; here the body's path over two steps of the cycle.
traj = so.trajectory(F, cycle.state, cycle.controls, steps=2)
fig, ax = plt.subplots(figsize=(7, 3))
body = traj.points[:, traj.drawing.points.index("body")]
for name, colour in (("fall", "C0"), ("stance", "C1"), ("rise", "C2")):
    on = traj.phase == name
    ax.plot(np.where(on, body[:, 0], np.nan), np.where(on, body[:, 1], np.nan), color=colour, label=name)
ax.axhline(0, color="0.4", lw=1)
ax.set_xlabel("x (m)")
ax.set_ylabel("body height y (m)")
ax.set_aspect("equal")
ax.legend(loc="lower right", ncol=3)
ax.set_title("two steps of the limit cycle through the apex {5, 1.3}")
fig.tight_layout()

# %%
# The cycle is unstable
# ---------------------
# Start 1 cm above the fixed point at the same total energy (the speed lowered to match), so
# that the start differs from the cycle only along its unstable direction, and hold the
# cycle's controls: the distance to the fixed point grows by about the nontrivial multiplier
# each step.  The apexes stay on the curve of that energy.
g = F.model.named("parameter", F.model.parameter_vector())["g"]
steps = 6
x = np.array([np.sqrt(5.0**2 - 2 * g * 0.01), 1.31])
apexes = [x]
for _ in range(steps):
    r = F(apexes[-1], cycle.controls)
    if not r.ok:
        print("the step failed:", r.failure.name)
        break
    apexes.append(r.next_vector)
apexes = np.array(apexes)
dev = np.linalg.norm(apexes - [5.0, 1.3], axis=1)
print("distance ratios:", np.round(dev[1:] / dev[:-1], 3))

fig, ax = plt.subplots(figsize=(5, 3.5))
ax.plot(apexes[:, 0], apexes[:, 1], "o-", ms=4)
ax.plot(5.0, 1.3, "k+", ms=12, label="fixed point")
for k, (a, b) in enumerate(apexes[:4]):
    ax.annotate(str(k), (a, b), textcoords="offset points", xytext=(4, 4), fontsize=8)
ax.set_xlabel("apex speed xdot (m/s)")
ax.set_ylabel("apex height y (m)")
ax.legend()
fig.tight_layout()

# %%
# Watch it
# --------
# ``stepmap animate`` draws the cycle from the model's declaration (the hopper declares its body,
# spring leg and ground with ``ModelBuilder.draw``)::
#
#     stepmap animate hopper --state xdot=5 y=1.3 --control theta=0.35 --free theta --out hopper.gif
#
# .. image:: /_generated/hopper.gif
#    :alt: the hopper on its limit cycle
