"""Sphinx extension: write the site's animations into ``docs/_generated/`` when the build starts.

Each is made by :mod:`stepmap.tools.animate` from motions that :mod:`stepmap.optim` computes;
nothing is committed, and every one is shown on a page (index, chapters 2-7, the gallery).  An animation that exists and is newer than every file of the package is
kept; ``STEPMAP_DOCS_ANIMATIONS=refresh`` rewrites them all, ``=keep`` keeps any that exists.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from sphinx.util import logging

log = logging.getLogger(__name__)
DOCS = Path(__file__).resolve().parent.parent
OUT = DOCS / "_generated"
ROOT = DOCS.parent


def _cycle(model: str, state=None, controls=None, free=None, steps: int = 3):
    def make(out: Path) -> None:
        from stepmap.optim import fixed_point, step_map, trajectory
        from stepmap.tools.animate import animate_trajectory

        F = step_map(model)
        lc = fixed_point(F, state, controls, free=free)
        if not lc.ok:
            raise RuntimeError(f"{model}: no limit cycle ({lc.status})")
        traj = trajectory(F, lc.state, lc.controls, steps=steps, samples_per_step=36)
        animate_trajectory(traj, out, title=f"{model}: limit cycle, |multiplier| max {lc.max_multiplier:.3g}")
    return make


def _funnel(out: Path) -> None:
    from stepmap.optim import funnel_transition, trajectory
    from stepmap.optim.agility.roa import ROASettings
    from stepmap.tools.animate import animate_funnel
    from stepmap.tools.experiments.funnels import TABLE_II, hopper_library

    lib = hopper_library(TABLE_II, settings=ROASettings(levels=2, points=8))
    lib.estimate_roas()
    plan = funnel_transition(lib, (2.0, 1.2), (5.0, 2.0))
    motion = trajectory("hopper", plan.start, [s.controls for s in plan.steps], steps=len(plan.steps),
                        samples_per_step=24)
    animate_funnel(lib, plan, out, motion=motion)


def _stones(out: Path) -> None:
    """The surrogate run across the thesis-like terrain, and its summary beside the animation
    (``stepping_stones.json``, read by the chapter 7 page)."""
    import json

    from stepmap.optim.infra.store import atomic_file
    from stepmap.tools.animate import animate_stepping_stones, stepping_stone_run

    run, terrain, motion = stepping_stone_run(0)
    animate_stepping_stones(run, terrain, motion, out, max_frames=200)
    with atomic_file(out.with_suffix(".json"), "w") as fh:
        json.dump({"name": run.name, "terrain": terrain.name, "steps": len(run.steps), "mcot": run.mcot,
                   "reached": run.ok, "footholds_on_stones": run.footholds_on_stones}, fh, indent=1)


ANIMATIONS = {
    "hopper.gif": _cycle("hopper", {"xdot": 5.0, "y": 1.3}, {"theta": 0.35}, free=("theta",)),
    "simplest_walker.gif": _cycle("simplest_walker", steps=4),
    "kuo_walker.gif": _cycle("kuo_walker", {"theta_dot": -0.35, "phi": 0.0, "phi_dot": -1.2}, {"P": 0.2}, steps=4),
    "funnel.gif": _funnel,
    "stepping_stones.gif": _stones,
}


def _newest_source() -> float:
    return max(p.stat().st_mtime for d in ("optim", "tools", "symbolic", "generated") for p in (ROOT / d).rglob("*.py"))


def write_animations(app) -> None:
    OUT.mkdir(exist_ok=True)
    mode = os.environ.get("STEPMAP_DOCS_ANIMATIONS", "")
    newest = _newest_source()
    for name, make in ANIMATIONS.items():
        path = OUT / name
        written = [path, *([path.with_suffix(".json")] if make is _stones else [])]
        if all(p.exists() for p in written) and (mode == "keep" or (mode != "refresh" and path.stat().st_mtime > newest)):
            continue
        t0 = time.perf_counter()
        make(path)
        log.info(f"animation {name}: {time.perf_counter() - t0:.1f} s")


def setup(app):
    app.connect("builder-inited", write_animations)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
