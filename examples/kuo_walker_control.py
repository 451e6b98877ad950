"""
Walker control: foot placement or push-off (chapter 3)
======================================================

The Kuo walker (Kuo 2002; thesis eqs 3.1-3.8) is the walker of chapter 2 on level ground, with
a hip spring k and an impulsive push-off P along the trailing leg just before foot-strike.  Its
nominal cycle walks at the average human's nondimensional speed 0.41 (3.5.1).  The OCLF of
chapter 3 stabilises it by one control a step: foot placement φ⁻ (eq 3.17, P held at P₀) or
push-off P (eq 3.19, φ⁻ held at φ₀⁻).  This example finds the nominal cycle and sends both
controllers over a step up and a step down.  Lengths are in leg lengths l, times in √(l/g).
"""

import matplotlib.pyplot as plt
import numpy as np

import stepmap.optim as so

# %%
# The nominal cycle
# -----------------
# :func:`stepmap.optim.kuo_nominal_cycle` solves F(x, P) = x together with speed(x, P) = 0.41
# by Newton on the state and the push-off, with the swing leg passive.
cycle = so.kuo_nominal_cycle(0.41, k=2.11)
o = cycle.outputs
print(cycle.status, {k: round(v, 4) for k, v in cycle.state.items()})
print(f"push-off P0 = {cycle.controls['P']:.4f}, phi0^- = {cycle.controls['phi_minus']:.4f}")
print(f"speed {o['speed']:.4f}, step length {o['step_length']:.4f} l, step time {o['step_time']:.4f} √(l/g)")

# %%
# One disturbance, two controls
# -----------------------------
# A step of height h at the first foot-strike (``h`` > 0 steps down, < 0 up), then level ground.
# Each controller's rollout starts on the cycle; with c = 1 each asks for dead-beat control,
# V = (θ̇ - θ̇₀)² back to 0 in one step, and takes the nearest achievable control when that
# cannot be met.
F = so.step_map("kuo_walker")
ih = F.model.parameter_names.index("h")
start = np.array([list(cycle.state.values())])
result = {}
for h in (-0.05, 0.05):
    for control in ("phi_minus", "P"):
        ctl = so.OCLFController(cycle, c=1.0, control=control)
        p = ctl.parameters()
        stepped = p.copy()
        stepped[ih] = h
        x1 = F(start[0], ctl(start)[0], stepped).next_vector
        r = so.rollout(ctl.F, ctl, x1[None, :], 6, parameters=p)
        result[h, control] = np.r_[start[:, 0], r.states[0, :, 0]]
        fate = "walks on" if r.survived[0] else f"fails: {F.model.failure(r.failure[0]).name}"
        err = np.abs(result[h, control] - cycle.state["theta_dot"])
        print(f"h = {h:+.2f}, {control:9s}: |theta_dot - theta_dot_0|", " ".join(f"{e:.1e}" for e in err), fate)

# %%
# After the step down (too fast) both controls brake the walker back onto the cycle in one
# step.  After the step up the walker arrives too slow: foot placement can add energy only by
# a shorter step, which is not enough for one step (its controller saturates and needs a
# second), while the push-off adds the missing energy at once.
fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharey=True)
for ax, h in zip(axes, (-0.05, 0.05)):
    for control, marker in (("phi_minus", "o-"), ("P", "s--")):
        ax.plot(result[h, control], marker, ms=4, label={"phi_minus": "foot placement φ⁻", "P": "push-off P"}[control])
    ax.axhline(cycle.state["theta_dot"], color="k", lw=0.6)
    ax.set(xlabel="step k", title=f"a step {'up' if h < 0 else 'down'} of {abs(h):g} l at step 1")
axes[0].set_ylabel("mid-stance rate θ̇ₖ (rad/√(l/g))")
axes[0].legend(fontsize=8)
fig.tight_layout()
