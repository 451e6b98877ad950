"""
Your own model: the rimless wheel against its closed forms
==========================================================

A model stepmap has never seen, declared in the user's own file
``examples/models/rimless_wheel.py`` with :class:`stepmap.symbolic.ModelBuilder`: a hub on
spokes of length l spaced 2α apart rolls down a slope γ, and may be pushed by an impulse P
along the trailing spoke at each impact.  Its passive cycle has closed forms (McGeer 1990):
just after impact the stance spoke turns at

    ω* = cos(2α) √(4 (g/l) sin(α) sin(γ) / (1 - cos²(2α)))

and the cycle's one Floquet multiplier is cos²(2α).  This example loads the file, finds the
cycle by Newton on the exact step map and compares both with the closed forms, then keeps the
wheel rolling on level ground with OCLF and compares the push with its closed form.  (Run it
from the ``examples`` folder: the model's path is relative.)
"""

import matplotlib.pyplot as plt
import numpy as np

import stepmap
import stepmap.optim as so

# %%
# Load the user's file
# --------------------
# :func:`stepmap.load_model` calls the file's ``build()`` (the SymPy declaration, validated by
# ``freeze()``), prints its CasADi functions into the compile cache under the model's hash and
# returns the model every function of :mod:`stepmap.optim` takes.
model = stepmap.load_model("models/rimless_wheel.py")
print(model.name, "| state:", model.state_names, "| controls:", model.control_names)
print("parameters:", {q.name: f"{q.default:g} {q.units}" for q in model.parameters})
F = so.step_map(model)
p = model.named("parameter", model.parameter_vector())
alpha, gamma, g, leg = p["alpha"], p["gamma"], p["g"], p["l"]
c = np.cos(2 * alpha)

# %%
# The passive cycle against the closed forms
# ------------------------------------------
# Newton on F(ω) = ω with P = 0; the multiplier is the derivative of the step map at ω*, by
# automatic differentiation through the located impact.
cycle = so.fixed_point(F, [1.5], {"P": 0.0})
omega_closed = c * np.sqrt(4 * (g / leg) * np.sin(alpha) * np.sin(gamma) / (1 - c**2))
omega = cycle.state["omega"]
mult = cycle.max_multiplier
print(f"passive cycle: {cycle.status} in {cycle.iterations} iterations")
print(f"  omega*     = {omega:.15f}  closed form {omega_closed:.15f}  error {abs(omega - omega_closed):.2e}")
print(f"  multiplier = {mult:.15f}  closed form {c**2:.15f}  error {abs(mult - c**2):.2e}")

# %%
# OCLF on level ground
# --------------------
# On level ground the passive wheel slows and stops.  The model declares its OCLF defaults
# (``b.defaults(cost="push_energy", S={"omega": 1.0}, control_ranges=...)``), so the OCLF needs
# only its target: ω = 2 rad/s with α = 0.9.  Stance conserves energy there, so
# ω' = cos(2α) ω + sin(2α) P / (m l), and the cheapest push puts ω' on the lower edge
# ω* - √(1 - α) (ω* - ω) of the decrease condition: a closed form for the push.
level = {"gamma": 0.0}
target, a = 2.0, 0.9
oc = so.OCLF([target], model=F, alpha=a, parameters=level)
start = 0.9 * target
sol = oc.solve([start])
omega_next = target - np.sqrt(1 - a) * (target - start)
push_closed = (omega_next - c * start) * p["m"] * leg / np.sin(2 * alpha)
print(f"OCLF on level ground from omega = {start:.3f} (cycle {target}): {sol.status}")
print(f"  push P = {sol.controls['P']:.10f}  closed form {push_closed:.10f}  error "
      f"{abs(sol.controls['P'] - push_closed):.2e}")
print(f"  V {sol.V:.6f} -> {sol.V_next:.6f} (needs <= {(1 - a) * sol.V:.6f})")

# %%
# Rolling on: the OCLF at every impact from the slow start.
w, history = start, [start]
for _ in range(4):
    w = oc.solve([w]).next_state["omega"]
    history.append(w)
print("omega per step:", " ".join(f"{v:.6f}" for v in history))

# %%
# The figure: the passive step map ω ↦ F(ω) on the slope, with its fixed point on the diagonal,
# evaluated as one batch of exact steps.
grid = np.linspace(1.0, 2.0, 21)
nxt = F.batch(grid[:, None], np.zeros((len(grid), 1))).next_state[:, 0]
fig, ax = plt.subplots(figsize=(4.5, 4))
ax.plot(grid, nxt, label=r"$\omega_{k+1} = F(\omega_k)$")
ax.plot(grid, grid, "k--", lw=0.8, label="diagonal")
ax.plot([omega], [omega], "o", label=r"$\omega^*$")
ax.set_xlabel(r"$\omega_k$ (rad/s)")
ax.set_ylabel(r"$\omega_{k+1}$ (rad/s)")
ax.set_title(f"slope γ = {gamma:g} rad")
ax.legend()
fig.tight_layout()

# %%
# Watch it
# --------
# The model file declares how the wheel draws itself (``b.draw``: the hub, the spokes and the
# slope), so ``stepmap animate`` can show it rolling down the slope::
#
#     stepmap animate examples/models/rimless_wheel.py --steps 4 --out wheel.gif
