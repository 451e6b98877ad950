"""
A first OCLF: choosing one step's controls
==========================================

An orbital control Lyapunov function (OCLF, thesis 4.3, eqs 4.6-4.8) measures the distance of
the apex state from a fixed point *x** by V(x) = (x - x*)ᵀ S (x - x*), and chooses a step's
controls u as the cheapest that make V fall by the factor 1 - α in that one step:

    minimise  MCOT(xₖ, u)   subject to   V(F(xₖ, u)) ≤ (1 - α) V(xₖ),  u within its bounds.

:class:`stepmap.optim.OCLF` writes this as a nonlinear program on the exact step map F (single
shooting, derivatives by automatic differentiation through the located events) and solves it
with IPOPT.  This example solves it for the hopper from the start state of thesis 5.5.1, checks
the answer on the exact map, and then applies it at every apex.
"""

import matplotlib.pyplot as plt
import numpy as np

import stepmap.optim as so

# %%
# One solve
# ---------
# The fixed point {ẋ, y} = {5, 1.3} with S = diag(1, 11.1) and α = 0.9 (thesis 5.5.1).  The
# start {4.2, 1.48} lies on the level set V = 1, so a solved step ends at V ≤ 0.1.  The NLP is
# built and compiled once per problem; later solves reuse it.
oc = so.OCLF([5.0, 1.3], model="hopper", S=[1.0, 11.1], alpha=0.9)
sol = oc.solve({"xdot": 4.2, "y": 1.48})
print(f"{sol.status} in {sol.iterations} IPOPT iterations ({1000 * sol.seconds:.0f} ms)")
print("controls:", {k: round(v, 4) for k, v in sol.controls.items()})
print(f"V {sol.V:.4f} -> {sol.V_next:.4f} (needs <= {(1 - oc.alpha) * sol.V:.4f}), MCOT {sol.cost:.4f}")

# %%
# The answer is checked, not trusted
# ----------------------------------
# A solution is reported ``solved`` only after the controls are stepped again on the exact map
# and meet the decrease condition and every bound there.  The same check by hand:
r = oc.F(sol.state, sol.controls)
print("exact next apex:", {k: round(v, 6) for k, v in r.next_state.items()}, r.failure.name)
print(f"V of it: {oc.V(r.next_vector):.6f}")

# %%
# Closing the loop
# ----------------
# Solved again at every apex, each solve warm-started from the previous step's controls, the
# OCLF brings V down at least as fast as (1 - α)ᵏ.  The hopper's own step map is unstable at
# this fixed point (largest multiplier 1.33), so without control the same start drifts away.
x, warm = np.array([4.2, 1.48]), None
V, controls = [oc.V(x)], []
for k in range(4):
    s = oc.solve(x, warm=warm)
    if not s.ok:
        print(f"step {k}: {s.status} ({s.message})")
        break
    x, warm = np.array(list(s.next_state.values())), s
    V.append(s.V_next)
    controls.append(s.control_vector)
print("V per step:", " ".join(f"{v:.2e}" for v in V))

# %%
# With ``control_switch=True`` the OCLF uses the control switch the hopper declares
# (``ModelBuilder.control_switch``, thesis Fig. 19): the braking force Pᵇ only above the fixed
# point's total energy, the thrust Pᵗ only below it.  The start {4.2, 1.48} has less energy than the cycle, so Pᵇ is fixed at 0.
switched = so.OCLF([5.0, 1.3], model="hopper", S=[1.0, 11.1], alpha=0.9, control_switch=True)
s2 = switched.solve({"xdot": 4.2, "y": 1.48})
print(f"energy switch: {s2.status}, controls", {k: round(v, 4) for k, v in s2.controls.items()},
      f"MCOT {s2.cost:.4f} (free forces: {sol.cost:.4f})")

# %%
# The figure: V per step against the guaranteed rate, and the controls chosen at each step.
controls = np.array(controls)
fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.4))
k = np.arange(len(V))
ax.semilogy(k, V, "o-", label="OCLF")
ax.semilogy(k, V[0] * (1 - oc.alpha) ** k, "k:", label="(1 - α)ᵏ V₀")
ax.set(xlabel="step k", ylabel="V(xₖ)", title="V falls by at least 1 - α a step")
ax.legend()
bx.plot(k[:-1], controls[:, 0], "o-", label="θ (rad)")
bx.set(xlabel="step k", ylabel="touchdown angle θ (rad)", title="controls per step")
cx = bx.twinx()
cx.plot(k[:-1], controls[:, 1], "s--", color="C1", label="Pᵇ (N)")
cx.plot(k[:-1], controls[:, 2], "^--", color="C2", label="Pᵗ (N)")
cx.set_ylabel("extra leg force (N)")
fig.legend(loc="upper right", bbox_to_anchor=(0.98, 0.9), fontsize=8)
fig.tight_layout()
