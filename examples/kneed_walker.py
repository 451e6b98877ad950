"""McGeer's passive kneed walker
==============================

A three-link walker (stance leg, thigh, shank) declared in its own file,
``examples/models/kneed_walker.py``: an unlocked-knee swing, a knee strike that locks the knee
(the phase after it has two degrees of freedom instead of three), then heel strike.  This script
freezes and generates the model, finds its period-one cycles by Newton on the exact step map (the
stable gait of Hsu Chen 2007 and an unstable one), prints their Floquet multipliers and checks
them with certificates: periodicity re-simulated, energy conserved within each phase, and the
impact losses equal to the slope's work over a cycle.  ``STEPMAP_EXAMPLES_QUICK=1`` skips the
multiple-shooting comparison.
"""

import importlib.util
import os
import time
from pathlib import Path

import numpy as np

import stepmap
from stepmap.optim import fixed_point, step_map

# the folder of this script (sphinx-gallery runs it from there without __file__)
HERE = Path(__file__).resolve().parent if "__file__" in globals() else Path.cwd()
MODEL_FILE = HERE / "models" / "kneed_walker.py"
QUICK = os.environ.get("STEPMAP_EXAMPLES_QUICK") == "1"


def freeze():
    """Import the model file and call its build() (the SymPy derivation and validation)."""
    spec = importlib.util.spec_from_file_location("kneed_walker_model", MODEL_FILE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.build()


def main():
    t0 = time.perf_counter()
    frozen = freeze()
    t_freeze = time.perf_counter() - t0
    t0 = time.perf_counter()
    model = stepmap.load_model(frozen)             # generate the CasADi functions
    t_codegen = time.perf_counter() - t0
    F = step_map(model)
    x0 = [0.24, -1.1, -0.06]
    t0 = time.perf_counter()
    F(x0)                                          # the step's C, compiled on first use
    t_step = time.perf_counter() - t0
    t0 = time.perf_counter()
    F.jacobian(x0)
    t_jac = time.perf_counter() - t0
    print(f"freeze {t_freeze:.1f} s, codegen {t_codegen:.1f} s, first step {t_step:.1f} s, "
          f"first Jacobian {t_jac:.1f} s")

    cycles = {"stable gait": fixed_point(F, x0), "unstable gait": fixed_point(F, [0.19, -1.1, -0.1])}
    for name, lc in cycles.items():
        if not lc.ok:
            raise SystemExit(f"{name}: no cycle ({lc.status}: {lc.message})")
        mult = ", ".join(f"{abs(v):.4f}" for v in lc.multipliers)
        print(f"{name}: {lc.state}  period {lc.period:.4f} s  |multipliers| {mult}  "
              f"{'stable' if lc.stable else 'NOT stable'}  ({1e3 * lc.seconds:.0f} ms)")
        certify(F, lc)
    if not QUICK:
        lc = fixed_point(F, x0, formulation="multiple")
        print(f"multiple shooting: {lc.status}, {lc.iterations} iterations, exact-map residual "
              f"{lc.residual:.1e}, {lc.seconds:.1f} s")
    return cycles


def certify(F, lc):
    """Periodicity on the exact map, energy within the phases, losses against the slope's work."""
    x = np.array(list(lc.state.values()))
    r = F(x, lc.controls, lc.parameters)
    o = r.outputs
    periodic = np.abs(r.next_vector - x).max()
    unlocked = abs(o["energy_before_knee_strike"] - o["energy"])
    locked = abs(o["energy_before_heel_strike"] - o["energy_after_knee_strike"])
    losses = (o["energy_before_knee_strike"] - o["energy_after_knee_strike"]
              + o["energy_before_heel_strike"] - o["energy_after_heel_strike"])
    print(f"  periodicity {periodic:.1e}, energy drift unlocked {unlocked:.1e} J, locked {locked:.1e} J, "
          f"impact losses {losses:.6f} J vs slope work {o['slope_work']:.6f} J")
    assert periodic < 1e-9 and unlocked < 1e-8 and locked < 1e-8 and abs(losses - o["slope_work"]) < 1e-8


if __name__ == "__main__":
    main()
