"""
Walker control: foot placement by OCLF (chapter 2)
==================================================

The simplest walker (Garcia et al. 1998; thesis eqs 2.2-2.10) walks down a slope γ on a point
foot.  Its Poincaré section is mid-stance, the state (θ̇, φ, φ̇), and its one control is where
the swing foot lands, the swing angle at foot-strike φ⁻, realised by a hip torque that tracks
a swing trajectory (2.4.3).  The OCLF of chapter 2 is V = (θ̇ - θ̇₀)² with
Vₖ₊₁ = (1 - c) Vₖ: each step the foot is placed so that the mid-stance rate's error shrinks by
√(1 - c).  Units are the walker's own: lengths in leg lengths l, times in √(l/g).
"""

import matplotlib.pyplot as plt
import numpy as np

import stepmap.optim as so

# %%
# The passive cycle
# -----------------
# With the hip torque off, the walker has a period-one gait at γ = 0.009 (thesis 2.5).
# :func:`stepmap.optim.passive_cycle` finds it by Newton on the exact step map and reports its
# swing angle at foot-strike φ₀⁻ beside the state; the multipliers come from the step map's
# Jacobian by automatic differentiation.
cycle = so.passive_cycle()
print(cycle.status, {k: round(v, 4) for k, v in cycle.state.items()},
      f"phi_minus {cycle.controls['phi_minus']:.4f}")
print("|multipliers|:", np.round(np.abs(cycle.multipliers), 4), "(thesis: largest 0.5891)")

# %%
# The rate of stabilisation (thesis Fig. 4)
# -----------------------------------------
# :class:`stepmap.optim.OCLFController` computes φ⁻ from the energy map of eqs 2.12-2.13 for
# each measured state; :func:`stepmap.optim.rollout` advances the exact step map with it, here
# from θ̇ = -0.5 for three rates c.  c = 1 is dead-beat: the error is gone after one step.
x0 = np.array([[-0.5, cycle.state["phi"], cycle.state["phi_dot"]]])
runs = {}
for c in (0.25, 0.5, 1.0):
    ctl = so.OCLFController(cycle, c=c)
    runs[c] = so.rollout(ctl.F, ctl, x0, 6, parameters=ctl.parameters())
    err = np.abs(runs[c].states[0, :, 0] - cycle.state["theta_dot"])
    print(f"c = {c:4}: |theta_dot - theta_dot_0| per step", " ".join(f"{e:.1e}" for e in err))

# %%
# Against pole placement, after a step down
# -----------------------------------------
# The eigenvalue controller of eqs 2.21-2.23 linearises the same energy map at the cycle and
# places its eigenvalue at √(1 - c).  Both walk the cycle; a step down of h leg lengths at the
# first foot-strike (the model's parameter ``h``) kicks them off it.  The OCLF solves the
# nonlinear energy map and is back on the cycle one step later for c = 1; the linear
# controller overshoots after h = 0.005 and, after h = 0.01, places the foot where the walker
# cannot go on (the rollout reports the failure code of the step that failed).
F = so.step_map("simplest_walker")
start = np.array([list(cycle.state.values())])
ih = F.model.parameter_names.index("h")
after = {}
for h in (0.005, 0.01):
    for name, ctl in (("OCLF", so.OCLFController(cycle, c=1.0)), ("eigenvalue", so.EigenvalueController(cycle, c=1.0))):
        p = ctl.parameters()
        lower = p.copy()
        lower[ih] = h
        x1 = F(start[0], ctl(start)[0], lower).next_vector       # the step onto the lower ground
        r = so.rollout(ctl.F, ctl, x1[None, :], 5, parameters=p)
        after[h, name] = np.r_[start[:, 0], r.states[0, :, 0]]
        fate = "walks on" if r.survived[0] else f"fails: {F.model.failure(r.failure[0]).name}"
        print(f"h = {h}, {name:10s}: theta_dot", " ".join(f"{v:+.4f}" for v in after[h, name][:4]), "...", fate)

# %%
# The figure: θ̇ per step for the three rates, and the two controllers after the step down.
fig, (ax, bx) = plt.subplots(1, 2, figsize=(9, 3.4))
for c in (0.25, 0.5, 1.0):
    ax.plot(runs[c].states[0, :, 0], "o-", ms=4, label=f"OCLF, c = {c:g}")
ax.axhline(cycle.state["theta_dot"], color="k", lw=0.6)
ax.set(xlabel="step k", ylabel="mid-stance rate θ̇ₖ (rad/√(l/g))", title="from θ̇ = -0.5 (Fig. 4)")
ax.legend(fontsize=8)
for name, marker in (("OCLF", "o-"), ("eigenvalue", "s--")):
    bx.plot(after[0.005, name], marker, ms=4, label=f"{name}, c = 1")
bx.axhline(cycle.state["theta_dot"], color="k", lw=0.6)
bx.set(xlabel="step k", ylabel="θ̇ₖ (rad/√(l/g))", title="a step down of 0.005 l at step 1")
bx.legend(fontsize=8)
fig.tight_layout()
