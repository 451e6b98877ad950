"""
Your own model: McGeer's passive kneed walker, a step of two phases
===================================================================

A three-link walker (stance leg, thigh, shank) declared in its own file,
``examples/models/kneed_walker.py``: an unlocked-knee swing, a knee strike that locks the knee
(so the phase after it has two degrees of freedom instead of three), then heel strike.  This
example finds its period-one cycles by Newton on the exact step map (the stable gait of Hsu
Chen 2007 and an unstable one), prints their Floquet multipliers and checks them with
certificates: periodicity re-simulated, energy conserved within each phase, and the impact
losses equal to the slope's work over a cycle.  (Run it from the ``examples`` folder: the
model's path is relative.)
"""

import matplotlib.pyplot as plt
import numpy as np

import stepmap
import stepmap.optim as so

# %%
# Load and find the gaits
# -----------------------
# The section is just after heel strike, the state (θ, θ̇, swing rate).  Two guesses lead Newton
# to the two gaits; ``stable`` says whether every multiplier lies inside the unit circle.
F = so.step_map(stepmap.load_model("models/kneed_walker.py"))
cycles = {"stable gait": so.fixed_point(F, [0.24, -1.1, -0.06]),
          "unstable gait": so.fixed_point(F, [0.19, -1.1, -0.1])}
for name, lc in cycles.items():
    mult = ", ".join(f"{abs(v):.4f}" for v in lc.multipliers)
    print(f"{name}: {lc.status}, x* =", {k: round(v, 5) for k, v in lc.state.items()},
          f"period {lc.period:.4f} s, |multipliers| {mult} ({'stable' if lc.stable else 'NOT stable'})")

# %%
# Certificates
# ------------
# The model's outputs hold the energy at the end of each phase and the slope's work, so one
# exact step from the fixed point certifies it: the step returns to x*, each phase conserves
# energy (no dissipation in a phase), and what the two impacts lose is what gravity gives.
for name, lc in cycles.items():
    x = np.array(list(lc.state.values()))
    r = F(x, lc.controls, lc.parameters)
    o = r.outputs
    losses = (o["energy_before_knee_strike"] - o["energy_after_knee_strike"]
              + o["energy_before_heel_strike"] - o["energy_after_heel_strike"])
    print(f"{name}: periodicity {np.abs(r.next_vector - x).max():.1e}, energy drift unlocked "
          f"{abs(o['energy_before_knee_strike'] - o['energy']):.1e} J, locked "
          f"{abs(o['energy_before_heel_strike'] - o['energy_after_knee_strike']):.1e} J, "
          f"impact losses {losses:.6f} J vs slope work {o['slope_work']:.6f} J")

# %%
# The motion within a step
# ------------------------
# :func:`stepmap.optim.trajectory` samples each phase with the step map's own integrator.  The
# phases have different states (the locked phase has no shank of its own), so each is plotted
# from its own columns.
traj = so.trajectory(F, cycles["stable gait"].state, steps=1)
fig, ax = plt.subplots(figsize=(7, 3.4))
for ph in traj.steps[0].phases:
    for state, colour in (("theta", "C0"), ("thigh", "C1"), ("shank", "C2"), ("theta_l", "C0"), ("thigh_l", "C1")):
        if state in ph.states:
            ax.plot(ph.t, ph.z[:, ph.states.index(state)], color=colour, ls="-" if ph.phase == "unlocked" else "--",
                    label=f"{state} ({ph.phase})")
ax.set(xlabel="time since the phase began (s)", ylabel="angle from the slope normal (rad)",
       title="the stable gait: unlocked (solid), then locked (dashed)")
ax.legend(fontsize=7, ncol=2)
fig.tight_layout()
