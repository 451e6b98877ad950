"""
Hopper policies: tabulate the OCLF, fit it, verify the fit (chapter 4)
======================================================================

An OCLF solve takes tens of milliseconds; a robot needs its controls within a flight phase.
Chapter 4 therefore solves the OCLF offline from many start states around the fixed point
(4.4.2), fits policies u = f(x) to the solutions (linear, quadratic and neural-network, 4.4.3),
and checks each fit by stepping the exact map with its controls (Fig. 21).  This example does
all three at a small size: 3 level sets of V around {ẋ, y} = {5, 1.3} (thesis: 11 levels × 41
points) with the energy-switched force structure of Fig. 19.
"""

import matplotlib.pyplot as plt
import numpy as np

import stepmap.optim as so
from stepmap.optim.control.policy import verification_states

# %%
# Tabulate
# --------
# :func:`stepmap.optim.level_set_samples` places start states on the level sets V = c;
# :func:`stepmap.optim.tabulate` solves the OCLF from each (in chunks, each solve warm-started
# from its solved neighbour) and keeps every row, solved or not, with its status.
problem = so.OCLFProblem(model="hopper", S=(1.0, 11.1), alpha=0.9, control_switch=True)
samples = so.level_set_samples([(5.0, 1.3)], problem.S, levels=[0.25, 0.6, 1.0], points=13)
table = so.tabulate(problem, samples, workers=1)
print(len(table), "start states:", table.status_counts())

# %%
# Fit
# ---
# :func:`stepmap.optim.fit_policy` fits one fixed point's table.  With the energy switch each
# force is fitted on the rows of its own side of the cycle's energy, and the policy's output is
# clipped to the control bounds.
policies = {kind: so.fit_policy(table, kind) for kind in ("linear", "quadratic")}
for kind, pol in policies.items():
    u = dict(zip(table.control_names, pol([4.2, 1.48])))
    print(f"{kind:9s}: {pol.n_params} coefficients; at {{4.2, 1.48}}:", {k: round(float(v), 4) for k, v in u.items()})

# %%
# Verify
# ------
# :func:`stepmap.optim.verify` takes one exact step from each start state with the policy's
# controls.  A perfect fit would bring every start inside V ≤ 1 to V ≤ 0.1 (α = 0.9); the
# thesis's Fig. 21 reports the share of starts below V = 0.1, 0.2 and 0.3 after the step.
states = verification_states(policies["linear"].context, n=200, seed=0)
checks = {kind: so.verify(pol, states) for kind, pol in policies.items()}
for kind, chk in checks.items():
    print(f"{kind:9s}: V after one step < 0.1 for {100 * chk.share_below(0.1):.0f} %, "
          f"< 0.3 for {100 * chk.share_below(0.3):.0f} % of {len(states)} starts; "
          f"{int(np.sum(chk.failure != 0))} steps failed")

# %%
# The figure: the tabulated touchdown angle over the start states, and V after one step with
# each policy's controls against V before it.
fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.6))
ok = table.ok
sc = ax.scatter(table.states[ok, 0], table.states[ok, 1], c=table.controls[ok, 0], s=18, cmap="viridis")
fig.colorbar(sc, ax=ax, label="OCLF touchdown angle θ (rad)")
ax.plot(5.0, 1.3, "k+", ms=12)
ax.set(xlabel="apex speed ẋ (m/s)", ylabel="apex height y (m)", title="tabulated OCLF solutions")
for kind, marker in (("linear", "o"), ("quadratic", "s")):
    chk = checks[kind]
    bx.scatter(chk.V, np.minimum(chk.V_next, 2.0), s=8, marker=marker, alpha=0.6, label=kind)
bx.axhline(0.1, color="k", ls=":", lw=1, label="(1 - α) V, V = 1")
bx.plot([0, 1], [0, 0.1], "k-", lw=0.8)
bx.set(xlabel="V(xₖ)", ylabel="V(xₖ₊₁) (failed steps at 2)", title="verification (Fig. 21)")
bx.legend(fontsize=8)
fig.tight_layout()
