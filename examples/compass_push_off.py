"""
Your own model: a compass gait with push-off, stabilised by OCLF
================================================================

A compass gait walking on level ground needs energy at every step: here an impulsive push-off
P along the trailing leg at foot-strike (Kuo 2002) and a constant hip torque τ, declared in the
user's file ``examples/models/compass_push_off.py`` on top of the package's compass-gait
derivation.  The example finds the period-one gait for a push of 2 N s, prints its Floquet
multipliers, and then recovers from a push from the front (a slower stance-leg rate): passively
the gait returns at the rate of its largest multiplier, with OCLF (both controls chosen once
per step) at least as fast as (1 - α)ᵏ.  (A push from behind of the same size makes this
gait scuff: the swing foot meets the ground at mid-swing and the step is cut short, the compass
gait's well-known foot-scuffing, which the model declares as a failure of its own, SCUFFED.)  (Run it from the ``examples`` folder: the model's path
is relative.)
"""

import time

import matplotlib.pyplot as plt
import numpy as np

import stepmap
import stepmap.optim as so
from stepmap.models import declaration

# %%
# Declare, generate, compile
# --------------------------
# The three stages a user's model goes through on first use, each timed: ``build()`` derives
# the equations in SymPy and validates them (``declaration``), the CasADi
# module is printed into the compile cache (:func:`stepmap.load_model`), and the first step
# compiles the step to C.  Later runs reuse the cache while the model's hash is unchanged.
t0 = time.perf_counter()
frozen = declaration("models/compass_push_off.py")
t1 = time.perf_counter()
model = stepmap.load_model(frozen)
t2 = time.perf_counter()
F = so.step_map(model)
F(model.state_guess, {"tau": 0.0, "P": 2.0})
t3 = time.perf_counter()
print(f"freeze {t1 - t0:.1f} s, codegen {t2 - t1:.1f} s, first step {t3 - t2:.1f} s")

# %%
# The gait
# --------
# Newton on the exact step map for the state, with both controls held.
u_star = {"tau": 0.0, "P": 2.0}
cycle = so.fixed_point(F, None, u_star)
x_star = np.array(list(cycle.state.values()))
print(f"gait with P = 2 N s: {cycle.status} in {cycle.iterations} iterations, residual {cycle.residual:.1e}")
print("  x* =", {k: round(v, 6) for k, v in cycle.state.items()})
print(f"  |multipliers| = {np.round(np.abs(cycle.multipliers), 6).tolist()}, step time {cycle.period:.4f} s")

# %%
# Recovering from a push
# ----------------------
# The stance leg slowed by 0.02 rad/s.  The OCLF's cost, S and control ranges are the model
# file's declared defaults; each step it chooses τ and P, the cheapest that make
# V = (x - x*)ᵀ S (x - x*) fall by the factor 1 - α.  (A push from behind of the same size makes
# this gait scuff: the swing foot meets the ground at mid-swing, the compass gait's well-known
# foot-scuffing, which the step map reports as an early foot-strike.)
alpha = 0.5
oc = so.OCLF(x_star, model=F, alpha=alpha, u_star=u_star)
x0 = x_star + np.array([0.0, 0.02, 0.0])
V_passive, V_oclf, xp, xo = [oc.V(x0)], [oc.V(x0)], x0, x0
for k in range(3):
    xp = F(xp, u_star).next_vector
    sol = oc.solve(xo, warm=u_star)
    if not sol.ok:
        raise SystemExit(f"OCLF failed at step {k}: {sol.message}")
    xo = np.array(list(sol.next_state.values()))
    V_passive.append(oc.V(xp))
    V_oclf.append(sol.V_next)
    print(f"step {k + 1}: V passive {V_passive[-1]:.3e}  V OCLF {sol.V_next:.3e} "
          f"(<= {(1 - alpha) ** (k + 1) * V_oclf[0]:.3e})  tau {sol.controls['tau']:+.4f} N m  P {sol.controls['P']:.4f} N s")

# %%
# The figure: V per step, passive and with OCLF.
fig, ax = plt.subplots(figsize=(5, 3.5))
ax.semilogy(V_passive, "o-", label="passive (P = 2 N s held)")
ax.semilogy(V_oclf, "s-", label=f"OCLF, α = {alpha}")
ax.semilogy(V_oclf[0] * (1 - alpha) ** np.arange(len(V_oclf)), "k:", label="(1 - α)ᵏ V₀")
ax.set(xlabel="step k", ylabel="V(xₖ)", title="after a push from the front")
ax.legend()
fig.tight_layout()
