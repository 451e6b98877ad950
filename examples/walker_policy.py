"""
Tabulated OCLF policies for a walker
====================================

Chapter 4 tabulates the hopper's OCLF controls and fits linear, quadratic and network policies to
them.  Nothing in that pipeline knows the hopper: this example runs it on the Kuo walker (thesis
ch. 3: point feet, hip spring, push-off ``P`` just before foot-strike, foot placement
``phi_minus``), whose section is mid-stance with the 3-D state (theta_dot, phi, phi_dot).  With
its parameter ``actuated = 1`` the hip torque realises ``phi_minus``, so the walker chooses its
step length, and the swing leg arrives at the next mid-stance at the nominal cycle's swing state
whatever the step did.  The OCLF here minimises the push-off work (the walker's energy input),
with the step length between 0.68 and 0.84 leg lengths; the policies are verified as in 4.4.3.4:
one exact step from random states inside V <= 1, the share of them with V below 0.1, 0.2 and 0.3
after it, beside the hopper's.
"""

import os
import tempfile
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import stepmap.optim as so
from stepmap.optim.control.policy import POLICY_KINDS, verification_states

# sphinx_gallery_thumbnail_number = 2
QUICK = os.environ.get("STEPMAP_EXAMPLES_QUICK") == "1"

# %%
# The cycle to stabilise
# ----------------------
# The passive-swing cycle at speed 0.41 (3.5.1) gives the inner loop's swing targets
# (``controlled_parameters``: ``actuated = 1``, ``phi_ref``, ``phi_dot_ref``).  With them the
# walker's cycles form a family over the push-off; the one used here takes the shortest step of
# the box (``phi_minus = -0.69``), the step the cheapest OCLF control takes at the fixed point.
nominal = so.kuo_nominal_cycle()
parameters = nominal.controlled_parameters()
F = so.step_map("kuo_walker")
cycle = so.fixed_point(F, nominal.state, {"phi_minus": -0.69, "P": 0.18}, parameters, free=())
x_star = np.array(list(cycle.state.values()))
print(f"cycle: {cycle.status}, x* = {np.round(x_star, 4).tolist()}, speed {cycle.outputs['speed']:.3f}, "
      f"step length {cycle.outputs['step_length']:.3f}, |multipliers| {np.round(np.abs(cycle.multipliers), 3).tolist()}")

# %%
# Tabulation on level sets of V
# -----------------------------
# V = (x - x*)' S (x - x*) with semi-axes 0.15 in theta_dot, 0.1 in phi and 0.3 in phi_dot.  A
# 3-D section has no equally spaced angles, so each level set V = c is sampled at the same
# quasi-uniform directions (a Halton sequence on the sphere).
S = (1 / 0.15**2, 1 / 0.1**2, 1 / 0.3**2)
problem = so.OCLFProblem(model="kuo_walker", S=S, alpha=0.9, cost="push_off_work", parameters=parameters,
                         controls={"phi_minus": (-0.87, -0.69), "P": (0.0, 0.6)})
samples = so.level_set_samples([cycle], S, levels=3 if QUICK else 5, points=12 if QUICK else 24)
table = so.tabulate(problem, samples, workers=1)
print(f"{len(table)} OCLF solves: {table.status_counts()}, median {1e3 * np.median(table['seconds']):.0f} ms")
ok = table.ok
b = F.batch(table.states[ok], table.controls[ok], F.model.parameter_vector(parameters))
lyapunov = so.QuadraticLyapunov(x_star, np.diag(S))
holds = b.ok & (lyapunov(b.next_state) <= 0.1 * lyapunov(table.states[ok]) + 1e-9)
print(f"OCLF condition re-checked on the exact map: holds on {int(holds.sum())} of {int(ok.sum())} solved rows")

# %%
# Fitted policies and their verification
# --------------------------------------
# Linear and quadratic in dx = x - x* (least squares) and one network per control
# (Levenberg-Marquardt); each is verified on the same random states inside V <= 1.
policies = {k: so.fit_policy(table, k, **({"restarts": 1} if k == "network" else {})) for k in POLICY_KINDS}
X = verification_states(policies["linear"].context, 300 if QUICK else 1500, seed=0)
checks = {k: so.verify(p, X) for k, p in policies.items()}
HOPPER = {"linear": 0.52, "quadratic": 0.73, "network": 0.84}          # thesis 4.4.3.4, V < 0.1
for k, v in checks.items():
    s = v.summary()
    print(f"{k:9s} {policies[k].n_params:3d} parameters: V after one step < 0.1 for {s['share_below_0.1']:.3f}, "
          f"< 0.2 for {s['share_below_0.2']:.3f}, < 0.3 for {s['share_below_0.3']:.3f} "
          f"(hopper, thesis: {HOPPER[k]} below 0.1); failed steps {s['failed']}")

fig, ax = plt.subplots(1, 2, figsize=(10, 3.8))
dthd = table.states[ok, 0] - x_star[0]
ax[0].plot(dthd, table["P"][ok], "o", ms=3, label="OCLF push-off P")
ax[0].plot(dthd, table["phi_minus"][ok], "s", ms=3, label="OCLF foot placement phi_minus")
ax[0].set(xlabel="theta_dot - theta_dot* at mid-stance", title="tabulated controls")
ax[0].legend(fontsize=8)
edges = np.array(checks["linear"].histogram()["edges"])
for j, (k, v) in enumerate(checks.items()):
    ax[1].bar(edges[:-1] + 0.03 * j, 100 * np.array(v.histogram()["shares"]), width=0.03, align="edge", label=k)
ax[1].set(xlabel="V after one step", ylabel="% of start states", title="verification (cf. Fig. 21)")
ax[1].legend(fontsize=8)
fig.tight_layout()

# %%
# A policy as C
# -------------
# Each policy is a CasADi expression with the clipping to the control box, so it prints as C.
with tempfile.TemporaryDirectory() as tmp:
    path = policies["quadratic"].generate_c(Path(tmp) / "walker_policy_quadratic.c")
    print(f"{path.name}: {path.stat().st_size} bytes of C; u(x*) = {np.round(policies['quadratic'](x_star), 4).tolist()}")
plt.show()
