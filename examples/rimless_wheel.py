"""Rimless wheel: a user's model against its closed form
=========================================================

The rimless wheel of ``examples/models/rimless_wheel.py`` is declared in the user's own file with
``stepmap.symbolic.ModelBuilder`` and reaches every tool through ``stepmap.load_model``.  Its
passive cycle has closed forms (McGeer 1990): just after impact the stance spoke turns at

    omega* = cos(2 alpha) sqrt(4 (g/l) sin(alpha) sin(gamma) / (1 - cos^2(2 alpha)))

and the cycle's one Floquet multiplier is cos^2(2 alpha).  This example finds the cycle by Newton
on the exact step map, prints both errors, and on level ground (where the passive wheel stops)
keeps it rolling with OCLF: the push at impact that makes V = (omega - omega*)^2 fall by the
factor 1 - alpha in one step, against the closed-form smallest push.  The figure is the step map
omega_k -> omega_k+1 with its fixed point.
"""

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import stepmap  # noqa: E402
import stepmap.optim as so  # noqa: E402

QUICK = os.environ.get("STEPMAP_EXAMPLES_QUICK") == "1"
# the folder of this script (sphinx-gallery runs it from there without __file__)
HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()

model = stepmap.load_model(HERE / "models" / "rimless_wheel.py")
F = so.step_map(model)
p = model.named("parameter", model.parameter_vector())
alpha, gamma, g, leg = p["alpha"], p["gamma"], p["g"], p["l"]
c = np.cos(2 * alpha)

# -- the passive cycle against the closed form --------------------------------------------------
cycle = so.fixed_point(F, [1.5], {"P": 0.0})
omega_closed = c * np.sqrt(4 * (g / leg) * np.sin(alpha) * np.sin(gamma) / (1 - c**2))
omega = cycle.state["omega"]
mult = cycle.max_multiplier
print(f"passive cycle: {cycle.status} in {cycle.iterations} iterations")
print(f"  omega*     = {omega:.15f}  closed form {omega_closed:.15f}  error {abs(omega - omega_closed):.2e}")
print(f"  multiplier = {mult:.15f}  closed form {c**2:.15f}  error {abs(mult - c**2):.2e}")

# -- OCLF on level ground: the smallest push that meets the decrease condition ------------------
level = {"gamma": 0.0}
target, a = 2.0, 0.9
oc = so.OCLF([target], model=F, alpha=a, parameters=level)      # cost and S: the model's defaults
start = 0.9 * target
sol = oc.solve([start])
# level ground: no energy change in stance, so omega' = cos(2 alpha) omega + sin(2 alpha) P / (m l)
# and the cheapest push puts omega' on the lower edge sqrt(1 - alpha) |omega - omega*| of the level
omega_next = target - np.sqrt(1 - a) * (target - start)
push_closed = (omega_next - c * start) * p["m"] * leg / np.sin(2 * alpha)
print(f"OCLF on level ground from omega = {start:.3f} (cycle {target}): {sol.status}")
print(f"  push P = {sol.controls['P']:.10f}  closed form {push_closed:.10f}  error "
      f"{abs(sol.controls['P'] - push_closed):.2e}")
print(f"  V {sol.V:.6f} -> {sol.V_next:.6f} (needs <= {(1 - a) * sol.V:.6f})")

# rolling on: OCLF every step from the slow start
steps = 3 if QUICK else 8
w, history = start, [start]
for _ in range(steps):
    s = oc.solve([w])
    w = s.next_state["omega"]
    history.append(w)
print("  omega per step:", " ".join(f"{v:.6f}" for v in history))

# -- the figure: the passive step map and its fixed point ---------------------------------------
grid = np.linspace(1.0, 2.0, 11 if QUICK else 41)
nxt = F.batch(grid[:, None], np.zeros((len(grid), 1))).next_state[:, 0]
fig, ax = plt.subplots(figsize=(4, 4))
ax.plot(grid, nxt, label=r"$\omega_{k+1} = F(\omega_k)$")
ax.plot(grid, grid, "k--", lw=0.8, label="diagonal")
ax.plot([omega], [omega], "o", label=r"$\omega^*$")
ax.set_xlabel(r"$\omega_k$ (rad/s)")
ax.set_ylabel(r"$\omega_{k+1}$ (rad/s)")
ax.legend()
fig.tight_layout()
fig.savefig("rimless_wheel.png", dpi=100)
print("figure: rimless_wheel.png")
