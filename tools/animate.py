"""``stepmap animate``: pictures that move, drawn from trajectories that :mod:`stepmap.optim` computes.

* :func:`animate_trajectory`: steps of any model, drawn from its declaration
  (:meth:`stepmap.symbolic.ModelBuilder.draw`: legs for the walkers, the spring leg and body for
  the hoppers) or, when it declares no drawing, as a phase-plot trace of its continuous states;
* :func:`animate_funnel`: a funnel transition (thesis 5.4.5, Algorithm 1) over the estimated ROAs
  of its cycle library, beside the hopper's motion;
* :func:`animate_stepping_stones`: a stepping-stone run (7.4.3) over its terrain.

Each writes a GIF (matplotlib's ``PillowWriter``) or an MP4 (``FFMpegWriter``, needs ffmpeg),
chosen by the file's suffix, atomically (a temporary file beside it, then renamed).  No numerics
here: the motions come from :func:`stepmap.optim.core.trajectory.trajectory`::

    stepmap animate MODEL [--state NAME=V ...] [--control ...] [--param ...] [--free NAME ...] [--steps N]
                    [--no-cycle] [--view auto|drawing|phase] [--fps F] --out FILE.gif|FILE.mp4
    stepmap animate hopper --show funnel [--start XDOT,Y] [--goal XDOT,Y] --out FILE
    stepmap animate hopper_nondim --show stepping-stones [--seed S] --out FILE      (surrogate MPC, 7.4.3)
"""

from __future__ import annotations

import math
import os
import tempfile
from dataclasses import replace
from pathlib import Path
from typing import Sequence

import numpy as np

from ..errors import InputError
from ..meta import DeclaredDrawing
from ..models import SOURCE_HELP
from .arguments import model_step_map, name_values, non_negative

SUFFIXES = (".gif", ".mp4")
VIEWS = ("auto", "drawing", "phase")
SHOWS = ("cycle", "funnel", "stepping-stones")
#: most frames an animation holds (longer trajectories are subsampled)
MAX_FRAMES = 150


def output_path(out) -> Path:
    """Check that ``out`` can be written as an animation (suffix, folder) before any work."""
    path = Path(out)
    if path.suffix.lower() not in SUFFIXES:
        raise InputError(f"out: {str(out)!r} must end in one of {', '.join(SUFFIXES)}")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"out: folder {str(folder)!r} does not exist")
    if path.is_dir() or not os.access(folder, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise InputError(f"out: {str(out)!r} cannot be written")
    if path.suffix.lower() == ".mp4":
        from matplotlib import animation

        if not animation.FFMpegWriter.isAvailable():
            raise InputError("out: writing .mp4 needs ffmpeg on the PATH; write a .gif instead")
    return path


def _write(fig, draw, frames, out: Path, fps: float, moving: bool = False) -> Path:
    """Call ``draw(k)`` (which returns the artists it changed) for every frame k and write the
    frames to a temporary file beside ``out`` that then replaces it.

    GIF: the figure is rendered once without the changing artists, and each frame only redraws
    those on a copy of it (blitting); with ``moving`` (a camera that follows the model, so the
    axes' ticks change) every frame is rendered whole.  The frames are quantised to the last
    frame's palette (Pillow's own conversion costs about 0.3 s a frame).  MP4: every frame is a
    full render piped to ffmpeg."""
    from matplotlib import animation, pyplot as plt
    from PIL import Image

    fd, tmp = tempfile.mkstemp(suffix=out.suffix, dir=out.parent if str(out.parent) else ".")
    os.close(fd)
    try:
        if out.suffix.lower() == ".gif":
            canvas = fig.canvas

            def render(k):
                if moving:
                    draw(k)
                    canvas.draw()
                else:
                    canvas.restore_region(background)
                    for artist in draw(k):
                        fig.draw_artist(artist)

            if not moving:
                for artist in draw(frames[0]):
                    artist.set_animated(True)
            canvas.draw()
            background = canvas.copy_from_bbox(fig.bbox)
            # the palette of the last frame, where every trace is complete
            render(frames[-1])
            palette = Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(), "raw", "RGBA", 0, 1) \
                .convert("RGB").quantize(colors=128, method=Image.Quantize.MEDIANCUT)
            images = []
            for k in frames:
                render(k)
                im = Image.frombuffer("RGBA", canvas.get_width_height(), canvas.buffer_rgba(), "raw", "RGBA", 0, 1)
                im = im.convert("RGB")
                images.append(im.quantize(palette=palette, dither=Image.Dither.NONE))
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                           duration=int(round(1000 / fps)), loop=0)
        else:
            writer = animation.FFMpegWriter(fps=fps)
            with writer.saving(fig, tmp, dpi=fig.dpi):
                for k in frames:
                    draw(k)
                    writer.grab_frame()
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)          # mkstemp makes it private; give it a normal file's mode
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
        plt.close(fig)
    return out


def _count(max_frames) -> int:
    if not isinstance(max_frames, (int, np.integer)) or max_frames < 2:
        raise InputError(f"max_frames must be an integer >= 2, got {max_frames!r}")
    return int(max_frames)


def step_frames(step: np.ndarray, fps: float, max_frames: int = MAX_FRAMES) -> tuple[np.ndarray, float]:
    """The samples to show so that each step takes about one second: ``fps`` samples of each
    step, evenly spaced within it (fewer when the steps would need more than ``max_frames``),
    and the frame rate that shows one step a second.

    Parameters
    ----------
    step : ndarray of int
        The step of every sample (``Trajectory.step``).
    fps : float
        Frames per second, at most.
    max_frames : int
        Most frames in all.

    Returns
    -------
    (ndarray of int, float)
        The sample indices and the frame rate.

    Examples
    --------
    >>> import numpy as np
    >>> frames, fps = step_frames(np.repeat([0, 1, 2], 40), fps=10)
    >>> len(frames), fps
    (30, 10.0)
    >>> step_frames(np.repeat([0, 1, 2], 40), fps=10, max_frames=15)[1]
    5.0
    """
    steps = np.unique(step)
    per_step = int(max(1, min(round(fps), max_frames // max(len(steps), 1))))
    frames = []
    for k in steps:
        idx = np.flatnonzero(step == k)
        frames.append(idx[np.unique(np.linspace(0, len(idx) - 1, min(len(idx), per_step)).round().astype(int))])
    return np.concatenate(frames), float(per_step)


def units(drawing: DeclaredDrawing | None) -> tuple[str, str]:
    """(length, time) units of a model's drawing (m and s for a model without one)."""
    if drawing is None:
        return "m", "s"
    return drawing.length_unit, drawing.time_unit


# -- drawing a model from its declaration ----------------------------------------------------
def _spring(a, b, coils: int = 6, width: float = 0.06) -> np.ndarray:
    """A zig-zag from a to b (width relative to the rest of the figure's scale)."""
    a, b = np.asarray(a), np.asarray(b)
    d = b - a
    n = np.hypot(*d)
    if n == 0:
        return np.array([a, b])
    e, nrm = d / n, np.array([-d[1], d[0]]) / n
    s = np.r_[0, 0.15, np.linspace(0.15, 0.85, 2 * coils + 1)[1:-1], 0.85, 1]
    off = np.r_[0, 0, [(-1) ** i for i in range(2 * coils - 1)], 0, 0] * width
    return a + np.outer(s * n, e) + np.outer(off, nrm)


class _Figure:
    """Artists for a model's drawing (links, springs, ground, masses, the anchor's trace)."""

    def __init__(self, ax, drawing: DeclaredDrawing, points: np.ndarray, follow: bool):
        names = drawing.points
        self.ix = {n: i for i, n in enumerate(names)}
        self.drawing, self.points, self.ax = drawing, points, ax
        body = [i for n, i in self.ix.items() if not (drawing.ground and n in drawing.ground)] or list(self.ix.values())
        P = points[:, body]
        # the figure's own size (largest extent within one frame), not the distance travelled
        self.scale = float(max(np.nanmax(np.ptp(P, axis=1)), 1e-3))
        lo, hi = np.nanmin(P[..., 1]), np.nanmax(P[..., 1])
        ax.set_ylim(lo - 0.25 * self.scale, hi + 0.25 * self.scale)
        self.anchor = self.ix[drawing.anchor]
        # following: the camera moves with the anchor (the x ticks move with the world)
        self.follow = follow
        if follow:
            x0 = points[0, self.anchor, 0]
            ax.set_xlim(x0 - 1.6 * self.scale, x0 + 1.6 * self.scale)
        else:
            ax.set_xlim(np.nanmin(P[..., 0]) - 0.3 * self.scale, np.nanmax(P[..., 0]) + 0.3 * self.scale)
        length, _ = units(drawing)
        ax.set_xlabel(f"x ({length})")
        ax.set_ylabel(f"height ({length})")
        ax.set_aspect("equal", adjustable="box")
        (self.ground,) = ax.plot([], [], color="0.35", lw=1.5)
        self.links = [ax.plot([], [], color="C0", lw=3, solid_capstyle="round")[0] for _ in drawing.links]
        self.springs = [ax.plot([], [], color="C1", lw=1.8)[0] for _ in drawing.springs]
        (self.masses,) = ax.plot([], [], "o", color="C3", ms=11, zorder=5)
        (self.trace,) = ax.plot([], [], color="C3", lw=0.8, alpha=0.5)

    def update(self, k: int) -> list:
        d, ix = self.drawing, self.ix
        P = self.points[k]
        if self.follow:
            xa = P[self.anchor, 0]
            self.ax.set_xlim(xa - 1.6 * self.scale, xa + 1.6 * self.scale)
        if d.ground:
            g0, g1 = P[ix[d.ground[0]]], P[ix[d.ground[1]]]
            e = (g1 - g0) / max(np.hypot(*(g1 - g0)), 1e-12)
            far = 1e3 * self.scale
            self.ground.set_data([g0[0] - far * e[0], g0[0] + far * e[0]], [g0[1] - far * e[1], g0[1] + far * e[1]])
        for line, (a, b) in zip(self.links, d.links):
            line.set_data(*np.array([P[ix[a]], P[ix[b]]]).T)
        for line, (a, b) in zip(self.springs, d.springs):
            line.set_data(*_spring(P[ix[a]], P[ix[b]], width=0.05 * self.scale).T)
        m = np.array([P[ix[n]] for n in d.masses]).reshape(-1, 2)
        self.masses.set_data(m[:, 0], m[:, 1])
        self.trace.set_data(self.points[:k + 1, self.anchor, 0], self.points[:k + 1, self.anchor, 1])
        return [self.ground, *self.links, *self.springs, self.masses, self.trace]


def _phase_plot(ax, traj, names: Sequence[str]):
    """A trace of the continuous states: (a, b) for two or more, (t, a) for one."""
    if len(names) >= 2:
        X, Y = traj.states(names[0]), traj.states(names[1])
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
    else:
        X, Y = traj.t, traj.states(names[0])
        ax.set_xlabel("t")
        ax.set_ylabel(names[0])
    # no line across a reset (a foot-strike's relabelling): NaN between phases
    cuts = np.flatnonzero((traj.phase[1:] != traj.phase[:-1]) | (traj.step[1:] != traj.step[:-1])) + 1
    Xc, Yc = np.insert(X, cuts, np.nan), np.insert(Y, cuts, np.nan)
    ax.plot(Xc, Yc, color="0.8", lw=1)
    ax.margins(0.08)
    (trace,) = ax.plot([], [], color="C0", lw=1.5)
    (dot,) = ax.plot([], [], "o", color="C3", ms=8)

    def update(k):
        end = k + int(np.searchsorted(cuts, k, side="right")) + 1
        trace.set_data(Xc[:end], Yc[:end])
        dot.set_data([X[k]], [Y[k]])
        return [trace, dot]
    return update


def animate_trajectory(traj, out, *, view: str = "auto", fps: float = 25, title: str | None = None,
                       max_frames: int = MAX_FRAMES) -> Path:
    """Write an animation of a :class:`~stepmap.optim.core.trajectory.Trajectory`.

    Parameters
    ----------
    traj
        Steps computed by :func:`stepmap.optim.core.trajectory.trajectory`.
    out
        A ``.gif`` or ``.mp4`` path.
    view
        "drawing" (the model's declared drawing), "phase" (a phase-plot trace of the continuous
        states) or "auto" (the drawing if the model declares one, else the phase plot).
    fps
        Frames per second, at most: each step takes about one second (``fps`` samples of it,
        fewer when the steps would need more than ``max_frames``).
    title
        Figure title (default: the model's name).
    max_frames
        Most frames written.

    Returns
    -------
    Path
        The written file.
    """
    from matplotlib import pyplot as plt

    out = output_path(out)
    if view not in VIEWS:
        raise InputError(f"view must be one of {VIEWS}, got {view!r}")
    if view == "drawing" and traj.drawing is None:
        raise InputError(f"view: model {traj.model!r} declares no drawing (ModelBuilder.draw); use view 'phase'")
    if len(traj.t) < 2:
        raise InputError(f"model {traj.model!r}: the first step failed ({traj.failure.name}); nothing to animate")
    names = traj.common_states
    if view != "drawing" and traj.drawing is None and not names:
        raise InputError(f"model {traj.model!r}: no drawing and no state common to every phase to plot")
    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=80)
    ax.set_title(title or traj.model)
    moving = False
    if traj.drawing is not None and view != "phase":
        span = np.ptp(traj.points[..., 0])
        moving = bool(span > 6 * max(np.ptp(traj.points[..., 1]), 1e-3))
        update = _Figure(ax, traj.drawing, traj.points, follow=moving).update
        _, time = units(traj.drawing)
    else:
        update = _phase_plot(ax, traj, names)
        time = ""
    label = ax.text(0.02, 0.95, "", transform=ax.transAxes, va="top", fontsize=9)
    frames, rate = step_frames(traj.step, fps, _count(max_frames))

    def draw(k):
        label.set_text(f"t = {traj.t[k]:.2f} {time}   step {traj.step[k] + 1} of {len(traj.steps)}   {traj.phase[k]}")
        return [*update(k), label]
    fig.tight_layout()
    return _write(fig, draw, frames, out, rate, moving=moving)


# -- funnels over ROAs ---------------------------------------------------------------------------
def animate_funnel(library, plan, out, *, motion=None, fps: float = 12) -> Path:
    """A funnel transition over its library's ROAs: the ellipses V_i = c_i in the first two section
    states (the hopper's apex speed and height), the fixed points, the path growing step by step
    (the chosen cycle highlighted), and, with ``motion`` (a Trajectory of the plan's steps), the
    model moving beside it.

    Parameters
    ----------
    library
        A :class:`~stepmap.optim.agility.library.CycleLibrary` with estimated ROAs.
    plan
        Its :class:`~stepmap.optim.agility.compose.FunnelPlan`.
    out
        A ``.gif`` or ``.mp4`` path.
    motion
        Optional Trajectory of the plan's steps (one frame per apex is shown).
    fps
        Frames per second; each step takes one second (``fps`` frames between two apexes).

    Returns
    -------
    Path
    """
    from matplotlib import pyplot as plt

    from ..optim.core.step_map import step_map

    out = output_path(out)
    X = plan.states
    if len(X) < 2:
        raise InputError(f"plan: no step taken ({plan.reason}); nothing to animate")
    cols = 2 if motion is not None else 1
    fig, axes = plt.subplots(1, cols, figsize=(5.2 * cols, 4.2), dpi=80, squeeze=False)
    ax = axes[0, 0]
    ellipses = []
    for i, cyc in enumerate(library.cycles):
        E = cyc.lyapunov.level_set(cyc.c, 120)
        (e,) = ax.plot(E[:, 0], E[:, 1], color=f"C{i % 10}", lw=1.2, label=f"cycle {i + 1}, c = {cyc.c:.2g}")
        ax.plot(*cyc.fixed_point, "+", color=f"C{i % 10}", ms=9)
        ellipses.append(e)
    ax.plot(*plan.goal, "*", color="k", ms=12, label="goal")
    (path,) = ax.plot([], [], "o-", color="k", lw=1.2, ms=4)
    section = step_map(library.model).model.section          # the first two section states
    ax.set_xlabel(f"{section[0].doc} {section[0].name} ({section[0].units})")
    ax.set_ylabel(f"{section[1].doc} {section[1].name} ({section[1].units})")
    # the counter in the corner the legend leaves free, boxed so that no ellipse hides it
    counter = ax.text(0.98, 0.97, "", transform=ax.transAxes, va="top", ha="right", fontsize=9, zorder=5,
                      bbox={"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1.5})
    ax.set_title(f"funnel transition: {plan.n_steps} steps, {plan.reason}", fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    update_motion, apex_frames = None, None
    if motion is not None and motion.drawing is not None:
        ax2 = axes[0, 1]
        ax2.set_title(motion.model, fontsize=10)
        fig_m = _Figure(ax2, motion.drawing, motion.points, follow=True)
        update_motion = fig_m.update
        # the sample where each step starts, and the last one
        apex_frames = np.r_[[int(np.argmax(motion.step == k)) for k in range(len(motion.steps))], len(motion.t) - 1]
    sub = max(1, int(round(fps))) if update_motion else 1

    def draw(f):
        k = min(f // sub, len(X) - 1)
        counter.set_text(f"step {min(k + 1, len(plan.steps))} of {len(plan.steps)}")
        path.set_data(X[:k + 1, 0], X[:k + 1, 1])
        for i, e in enumerate(ellipses):
            chosen = k < len(plan.steps) and plan.steps[k].cycle == i + 1
            e.set_linewidth(2.8 if chosen else 1.0)
        artists = [path, *ellipses, counter]
        if update_motion:
            a, b = apex_frames[min(k, len(apex_frames) - 1)], apex_frames[min(k + 1, len(apex_frames) - 1)]
            j = int(round(a + (b - a) * (f % sub) / sub)) if k < len(X) - 1 else b
            artists += update_motion(j)
        return artists
    fig.tight_layout()
    return _write(fig, draw, range(sub * (len(X) - 1) + 1), out, sub if update_motion else 1.0,
                  moving=update_motion is not None)


# -- stepping stones -----------------------------------------------------------------------------
def _run_outcome(run) -> str:
    """Whether a stepping-stone run reached its goal, in words: "reached the goal", or why not
    (the run's message: "step failed: ...", "max_plans", "plan ...").

    Parameters
    ----------
    run
        A :class:`~stepmap.optim.planning.run.Run`.

    Returns
    -------
    str
    """
    return "reached the goal" if run.ok else f"goal not reached ({run.message or run.status})"


def animate_stepping_stones(run, terrain, motion, out, *, fps: float = 15, max_frames: int = 2 * MAX_FRAMES) -> Path:
    """A stepping-stone run: the stones, the goal, the hopper's motion and its footholds.

    Parameters
    ----------
    run
        A :class:`~stepmap.optim.planning.run.Run`.
    terrain
        Its :class:`~stepmap.optim.planning.terrain.Terrain`.
    motion
        Trajectory of the run's executed steps (``trajectory(F, run.steps[0].state,
        [s.controls for s in run.steps], steps=len(run.steps))``); drawn from x = the run's start.
    out
        A ``.gif`` or ``.mp4`` path.
    fps
        Frames per second, at most: each step takes about one second.
    max_frames
        Most frames written.

    Returns
    -------
    Path
    """
    from matplotlib import pyplot as plt
    from matplotlib.patches import Rectangle

    out = output_path(out)
    if not run.steps or motion.points is None:
        raise InputError("run: no executed step with a drawing to animate")
    x0 = run.steps[0].x
    points = motion.points + np.array([x0, 0.0])
    fig, ax = plt.subplots(figsize=(9, 2.6), dpi=80)
    lo, hi = min(s.start for s in terrain.stones), max(max(s.end for s in terrain.stones), terrain.goal)
    for s in terrain.stones:
        ax.add_patch(Rectangle((s.start, -0.12), s.end - s.start, 0.12, color="0.55"))
    ax.axvline(terrain.goal, color="C2", ls="--", lw=1)
    ax.text(terrain.goal, 1.6, " goal", color="C2", fontsize=9)
    drawing = replace(motion.drawing, ground=None)
    fig_m = _Figure(ax, drawing, points, follow=False)
    ax.set_xlim(lo - 0.2, hi + 0.4)
    ax.set_ylim(-0.3, max(1.8, float(np.nanmax(points[..., 1])) + 0.2))
    ax.set_aspect("equal")
    feet = np.array([s.foothold for s in run.steps])
    (marks,) = ax.plot([], [], "v", color="C3", ms=7)
    ax.set_title(f"{run.name}: {len(run.steps)} steps, {_run_outcome(run)}, MCOT {run.mcot:.3f}, "
                 f"footholds on stones: {run.footholds_on_stones}", fontsize=10)
    length, time = units(motion.drawing)
    ax.set_xlabel(f"x ({length})")
    ax.set_ylabel(f"height ({length})")
    counter = ax.text(0.01, 0.95, "", transform=ax.transAxes, va="top", fontsize=9)
    frames, rate = step_frames(motion.step, fps, _count(max_frames))

    def draw(k):
        n = int(motion.step[k]) + (motion.phase[k] != motion.steps[0].phases[0].phase)
        marks.set_data(feet[:n], np.zeros(n))
        counter.set_text(f"t = {motion.t[k]:.2f} {time}   step {motion.step[k] + 1} of {len(run.steps)}")
        return [*fig_m.update(k), marks, counter]
    fig.tight_layout()
    return _write(fig, draw, frames, out, rate)


# -- the command ---------------------------------------------------------------------------------
def _vector(text: str | None, what: str, n: int = 2):
    if text is None:
        return None
    try:
        v = [float(s) for s in text.split(",")]
    except ValueError:
        raise InputError(f"--{what}: {text!r} is not {n} comma-separated numbers") from None
    if len(v) != n or not np.all(np.isfinite(v)):
        raise InputError(f"--{what}: {text!r} is not {n} comma-separated finite numbers")
    return tuple(v)


def cmd_animate(args) -> int:
    out = output_path(args.out)
    if args.steps < 1:
        raise InputError(f"--steps must be >= 1, got {args.steps}")
    if not (math.isfinite(args.fps) and args.fps > 0):
        raise InputError(f"--fps must be a positive number of frames per second, got {args.fps}")
    non_negative("--seed", args.seed)
    _count(args.frames)
    if args.show == "funnel":
        return _funnel(args, out)
    if args.show == "stepping-stones":
        return _stones(args, out)
    from ..optim.core.limit_cycle import fixed_point
    from ..optim.core.trajectory import trajectory

    F = model_step_map(args)
    m = F.model
    if args.view == "drawing" and m.meta.drawing is None:
        raise InputError(f"--view drawing: model {m.name!r} declares no drawing (ModelBuilder.draw); use --view phase")
    p = m.parameter_vector(name_values(args.param, "param"))
    state, controls = name_values(args.state, "state"), name_values(args.control, "control")
    x = m.state_vector(state) if state else m.state_guess
    u = m.control_vector(controls)
    title = m.name
    if not args.no_cycle:
        lc = fixed_point(F, x if state else None, u, p, free=args.free)
        if not lc.ok:
            print(f"stepmap animate: no limit cycle of {m.name} from this guess ({lc.status}); "
                  f"give --state/--control/--free or --no-cycle")
            return 1
        x, u = m.state_vector(lc.state), m.control_vector(lc.controls)
        title = f"{m.name}: limit cycle, |multiplier| max {lc.max_multiplier:.3g}"
    traj = trajectory(F, x, u, p, steps=args.steps)
    animate_trajectory(traj, out, view=args.view, fps=args.fps, title=title, max_frames=args.frames)
    print(f"wrote {out} ({len(step_frames(traj.step, args.fps, args.frames)[0])} frames, {len(traj.steps)} steps"
          f"{'' if traj.ok else ', stopped: ' + traj.failure.name})")
    return 0


def _funnel(args, out: Path) -> int:
    from ..optim.agility.compose import funnel_transition
    from ..optim.agility.library import CycleLibrary
    from ..optim.agility.roa import ROASettings
    from ..optim.core.trajectory import trajectory
    from .experiments.funnels import TABLE_II, UNBOUNDED_CONTROLS, UNBOUNDED_PATH, ground_touching_S

    start = _vector(args.start, "start") or (2.0, 1.2)
    goal = _vector(args.goal, "goal") or (5.0, 2.0)
    lib = CycleLibrary(args.model, controls=UNBOUNDED_CONTROLS, path_max=UNBOUNDED_PATH, S=ground_touching_S,
                       roa=ROASettings(levels=3, points=12))
    lib.extend(TABLE_II)
    lib.estimate_roas()
    plan = funnel_transition(lib, start, goal)
    motion = trajectory(args.model, plan.start, [s.controls for s in plan.steps], steps=len(plan.steps)) \
        if plan.steps else None
    animate_funnel(lib, plan, out, motion=motion)
    print(f"wrote {out}: {plan.n_steps} steps, {plan.reason}")
    return 0 if plan.ok else 1


def stepping_stone_run(seed: int = 0):
    """Surrogate MPC (eq 7.3, IPOPT) across the thesis-like terrain ``seed``, as in 7.4.3: the
    7.4.2.1 dataset, the planning surrogate and the success classifier fitted on it.  Returns
    (run, terrain, motion) with the run's steps re-simulated for drawing."""
    from ..optim.core.trajectory import trajectory
    from ..optim.learning.feasibility import fit_success_classifier
    from ..optim.learning.surrogate import fit_planning_surrogate
    from .experiments.surrogate import thesis_dataset
    from ..optim.planning.planner import Planner
    from ..optim.planning.run import run_mpc
    from ..optim.planning.planning_model import surrogate_model
    from ..optim.planning.terrain import TerrainCost, thesis_terrain

    data = thesis_dataset()
    fit = fit_planning_surrogate(data, seed)
    classifier, _ = fit_success_classifier(data, seed=seed)
    terrain = thesis_terrain(seed)
    run = run_mpc(Planner(surrogate_model(fit.surrogate, classifier), TerrainCost(terrain)), name="MPC, surrogate")
    motion = trajectory("hopper_nondim", run.steps[0].state, [s.controls for s in run.steps], steps=len(run.steps),
                        samples_per_step=30) if run.steps else None
    return run, terrain, motion


def _stones(args, out: Path) -> int:
    if args.model != "hopper_nondim":
        raise InputError(f"--show stepping-stones plans with hopper_nondim (chapter 7), not {args.model!r}")
    run, terrain, motion = stepping_stone_run(args.seed)
    if motion is None:
        print(f"stepmap animate: the run took no step ({run.status})")
        return 1
    animate_stepping_stones(run, terrain, motion, out, max_frames=args.frames)
    print(f"wrote {out}: {len(run.steps)} steps, {_run_outcome(run)}")
    return 0 if run.ok else 1


def add_animate_parser(sub) -> None:
    """Register ``stepmap animate`` on the CLI's subparsers."""
    a = sub.add_parser("animate", help="write a GIF/MP4 of a limit cycle, a funnel path or a stepping-stone run")
    a.add_argument("model", help=SOURCE_HELP)
    a.add_argument("--out", required=True, help="output file, .gif or .mp4")
    a.add_argument("--show", choices=SHOWS, default="cycle",
                   help="cycle (default), funnel (hopper: Algorithm 1 over Table II's ROAs), "
                        "stepping-stones (hopper_nondim: surrogate MPC on the thesis-like terrain)")
    a.add_argument("--param", nargs="*", metavar="NAME=VALUE", help="model parameters")
    a.add_argument("--state", nargs="*", metavar="NAME=VALUE", help="section state (the fixed point's guess)")
    a.add_argument("--control", nargs="*", metavar="NAME=VALUE", help="step controls")
    a.add_argument("--option", nargs="*", metavar="NAME=VALUE", help="model options, e.g. switch=ldot")
    a.add_argument("--free", nargs="*", metavar="NAME", help="controls the fixed point solves for (default: the state)")
    a.add_argument("--no-cycle", action="store_true", help="animate the steps from --state as given")
    a.add_argument("--steps", type=int, default=3, help="steps to show (default 3)")
    a.add_argument("--view", choices=VIEWS, default="auto", help="the model's drawing, a phase plot, or auto")
    a.add_argument("--fps", type=float, default=25,
                   help="frames per second at most; each step takes about one second (default 25)")
    a.add_argument("--start", help="funnel start apex XDOT,Y (default 2,1.2)")
    a.add_argument("--goal", help="funnel goal apex XDOT,Y (default 5,2)")
    a.add_argument("--seed", type=int, default=0, help="stepping-stone terrain and fit seed (default 0)")
    a.add_argument("--frames", type=int, default=MAX_FRAMES, help=f"most frames (default {MAX_FRAMES})")
    a.set_defaults(func=cmd_animate)


__all__ = ["animate_funnel", "animate_stepping_stones", "animate_trajectory", "output_path", "step_frames", "units",
           "add_animate_parser"]
