"""
A surrogate step map learned from exact steps (chapter 7)
=========================================================

Chapter 7 replaces the exact step map of the nondimensional hopper (eqs 7.4-7.5) by
polynomials fitted to exact steps (7.3, 7.4.2): the next apex (ẋ, y) as 21-term quadratics of
the five inputs (ẋ, y, θ, Pᵇ, Pᵗ), and the step's energy, phase times and length as 56-term
cubics.  A success classifier says which inputs give a step that succeeds under the failure
rules of 7.4.1.  This example computes the thesis's dataset of 100,000 exact steps, fits both,
and measures them on held-out steps.  Lengths are in leg lengths l₀, speeds in √(g l₀).
"""

import matplotlib.pyplot as plt
import numpy as np

import stepmap.optim as so
from stepmap.tools.experiments.surrogate import THESIS_WITHIN_90     # the thesis's printed shares

# %%
# The dataset
# -----------
# Ten values of each input over the ranges of 7.4.2.1 (apex speed and height in √(g l₀) and
# l₀, θ in rad, the forces in m g; :func:`stepmap.optim.dataset_grid`), one exact step each,
# computed as a batch on the compiled step map.  Every row keeps its failure code: the fits use the successes, the classifier all.
RANGES = {"xdot": (0.5, 2.0), "y": (1.01, 1.5), "theta": (0.035, 0.7854), "Pb": (0.0, 7.0), "Pt": (0.0, 7.0)}
data = so.step_dataset("hopper_nondim", so.dataset_grid("hopper_nondim", RANGES, 10).points())
print(f"{len(data)} steps, {int(data.ok.sum())} succeed; failures per rule:", data.failure_counts())

# %%
# The polynomial surrogate
# ------------------------
# :func:`stepmap.optim.fit_step_surrogate` fits by least squares on a 75 % split of the
# successful steps and measures each output on the other 25 %: the share of test steps
# predicted within 10 % of the exact value, beside the thesis's (7.4.2.2).
fit = so.fit_step_surrogate(data, seed=0)
for name, q in fit.quality.items():
    thesis = THESIS_WITHIN_90.get(name)
    print(f"{name:12s} within 10 %: {100 * q.within_90pct:5.1f} %"
          + (f" (thesis {100 * thesis:.1f} %)" if thesis is not None else "") + f", RMS {q.rms:.3g}")

# %%
# The success classifier
# ----------------------
# :func:`stepmap.optim.fit_success_classifier` fits the log-odds of success as a polynomial;
# the planner accepts a step whose probability of success is at least 0.95.
classifier, quality = so.fit_success_classifier(data)
print(f"classifier: {100 * quality.accuracy:.1f} % of {quality.n} test steps classified correctly; "
      f"{100 * quality.accepted_failing:.2f} % of the {quality.accepted} it accepts fail")

# %%
# The figure: the surrogate's next apex height against the exact one on the test steps.
fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
for ax, name, unit in zip(axes, ("next_xdot", "next_y"), ("√(g l₀)", "l₀")):
    true, pred = fit.test_true[name], fit.test_predicted[name]
    ax.plot(true, pred, ".", ms=1, alpha=0.3)
    lim = [np.min(true), np.max(true)]
    ax.plot(lim, lim, "k-", lw=0.8)
    ax.set(xlabel=f"exact {name} ({unit})", ylabel=f"surrogate {name} ({unit})",
           title=f"{name}: {100 * fit.quality[name].within_90pct:.1f} % within 10 %")
fig.tight_layout()
