"""Compass gait with push-off, stabilised by OCLF
===============================================

A compass gait walking on level ground needs energy at every step: here an impulsive push-off
``P`` along the trailing leg at foot-strike (Kuo 2002) and a constant hip torque ``tau``, declared
in the user's file ``examples/models/compass_push_off.py``.  The example finds the period-one gait
for a push of 2 N s (Newton on the exact step map), prints its Floquet multipliers, and then
recovers from a push from the front (a slower stance-leg rate): passively the gait returns at the
rate of its largest multiplier, after a first step on which V grows; with OCLF (both controls
chosen once per step, the cheapest that make V = (x - x*)' S (x - x*) fall by the factor
1 - alpha) it returns at least as fast as (1 - alpha)^k.  (A push from behind of the same size
makes this gait scuff: the swing foot meets the ground at mid-swing and the step is cut short --
the compass gait's well-known foot-scuffing, which the model declares as a failure of its own,
SCUFFED.)
The figure compares V per step.
"""

import os
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import stepmap  # noqa: E402
import stepmap.optim as so  # noqa: E402
from stepmap.models import declaration  # noqa: E402

QUICK = os.environ.get("STEPMAP_EXAMPLES_QUICK") == "1"
# the folder of this script (sphinx-gallery runs it from there without __file__)
HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()

t0 = time.perf_counter()
frozen = declaration(str(HERE / "models" / "compass_push_off.py"))     # runs build(): SymPy derivation
t1 = time.perf_counter()
model = stepmap.load_model(frozen)                                    # CasADi module, cached by hash
t2 = time.perf_counter()
F = so.step_map(model)
F(model.state_guess, {"tau": 0.0, "P": 2.0})                          # first step: compiles to C
t3 = time.perf_counter()
print(f"freeze {t1 - t0:.1f} s, codegen {t2 - t1:.1f} s, first step (compile) {t3 - t2:.1f} s")

u_star = {"tau": 0.0, "P": 2.0}
cycle = so.fixed_point(F, None, u_star)
x_star = np.array(list(cycle.state.values()))
print(f"gait with P = 2 N s: {cycle.status} in {cycle.iterations} iterations, residual {cycle.residual:.1e}")
print(f"  x* = {cycle.state}")
print(f"  |multipliers| = {np.round(np.abs(cycle.multipliers), 6).tolist()}, step time {cycle.period:.4f} s")

alpha = 0.5
oc = so.OCLF(x_star, model=F, alpha=alpha, u_star=u_star)             # S, cost, ranges: model defaults
x0 = x_star + np.array([0.0, 0.02, 0.0])                               # slowed down by 0.02 rad/s
steps = 2 if QUICK else 8
t4 = time.perf_counter()
V_passive, V_oclf, xp, xo, controls = [oc.V(x0)], [oc.V(x0)], x0, x0, []
for k in range(steps):
    xp = F(xp, u_star).next_vector
    sol = oc.solve(xo, warm=u_star)
    if not sol.ok:
        raise SystemExit(f"OCLF failed at step {k}: {sol.message}")
    xo = np.array(list(sol.next_state.values()))
    controls.append(sol.controls)
    V_passive.append(oc.V(xp))
    V_oclf.append(sol.V_next)
t5 = time.perf_counter()
print(f"OCLF (alpha = {alpha}), {steps} steps in {t5 - t4:.1f} s (the first includes the NLP's compilation)")
for k, (vp, vo, u) in enumerate(zip(V_passive[1:], V_oclf[1:], controls), start=1):
    print(f"  step {k}: V passive {vp:.3e}  V OCLF {vo:.3e} (<= {(1 - alpha) ** k * V_oclf[0]:.3e})  "
          f"tau {u['tau']:+.4f} N m  P {u['P']:.4f} N s")
assert all(vo <= (1 - alpha) * v + 1e-9 for v, vo in zip(V_oclf, V_oclf[1:])), "OCLF decrease violated"

fig, ax = plt.subplots(figsize=(5, 3.5))
ax.semilogy(V_passive, "o-", label="passive (P = 2 N s held)")
ax.semilogy(V_oclf, "s-", label=f"OCLF, alpha = {alpha}")
ax.set_xlabel("step k")
ax.set_ylabel("V(x_k)")
ax.legend()
fig.tight_layout()
fig.savefig("compass_push_off.png", dpi=100)
print("figure: compass_push_off.png")
