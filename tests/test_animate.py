"""Motion within steps (optim/core/trajectory.py), model drawings (symbolic/drawing.py) and
`stepmap animate` (tools/animate.py).

Certificates: the sampled stance of the hopper equals an independent scipy integration of its
equations (eq 4.11) and the fall its closed form (eq 4.10); a walker's new stance foot is where
its swing foot struck (the relabelling of eqs 2.6-2.9 and the anchor's continuity); a user
model's drawing follows its own states.  Every animation is read back with PIL."""


import numpy as np
import pytest
import sympy as sp
from PIL import Image
from scipy.integrate import solve_ivp

import stepmap
from stepmap.optim.core.model import builtin_model
from stepmap.optim.core.step_map import step_map
from stepmap.optim.core.trajectory import step_motion, trajectory
from stepmap.symbolic import ModelBuilder, ModelError
from stepmap.tools.animate import animate_funnel, animate_stepping_stones, animate_trajectory
from stepmap.tools.cli import main

FRAMES = ["--frames", "6"]


def frames_of(path) -> int:
    with Image.open(path) as im:
        assert im.format == "GIF"
        return im.n_frames


# -- the motion within a step -----------------------------------------------------------------
def test_hopper_motion_equals_an_independent_integration():
    """Fall: the ballistic closed form; stance: scipy's DOP853 at 1e-12 on eq 4.11 (P = 0)."""
    m = builtin_model("hopper")
    p = m.named("parameter", m.parameter_vector())
    x, u = np.array([5.0, 1.3]), np.array([0.34, 0.0, 0.0])
    mo = step_motion(m, x, u, dt=0.004)
    assert mo.ok
    np.testing.assert_allclose(mo.next_state, step_map("hopper")(x, u).next_vector, atol=1e-12)
    fall, stance, rise = mo.phases
    g, l0, k, mass = p["g"], p["l0"], p["k"], p["m"]
    t = fall.t
    np.testing.assert_allclose(fall.z[:, 2], 1.3 - g * t**2 / 2, atol=1e-12)
    np.testing.assert_allclose(fall.z[:, 0], 5.0 * t, atol=1e-12)
    xc = stance.z[0, 4]
    assert xc == pytest.approx(fall.z[-1, 0] + l0 * np.sin(0.34), abs=1e-12)

    def f(_, z):
        dx, y = z[0] - xc, z[2]
        leg = np.hypot(dx, y)
        F = k * (l0 - leg)
        return [z[1], F * dx / (mass * leg), z[3], F * y / (mass * leg) - g]

    t0 = stance.t[0]
    ref = solve_ivp(f, (t0, stance.t[-1]), stance.z[0, :4], method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    np.testing.assert_allclose(stance.z[:, :4], ref.sol(stance.t).T, atol=2e-7)
    assert len(stance.t) > 10
    # the drawing: the foot stays on the ground at x_c in stance, the body is the state
    body, foot = (m.meta.drawing.points.index(n) for n in ("body", "foot"))
    np.testing.assert_allclose(stance.points[:, foot], np.c_[np.full(len(stance.t), xc), np.zeros(len(stance.t))])
    np.testing.assert_allclose(stance.points[:, body], stance.z[:, [0, 2]])


def test_walker_lands_where_its_swing_foot_struck():
    """simplest_walker, passive cycle: at foot-strike the swing foot is on the slope, and after the
    relabelling the new stance foot is at that point of the world (the hip, the anchor, moves on)."""
    from stepmap.optim.control.walker_control import passive_cycle

    cycle = passive_cycle()
    traj = trajectory("simplest_walker", cycle.state, cycle.controls, cycle.parameters, steps=2)
    assert traj.ok and len(traj.steps) == 2
    names = traj.drawing.points
    st, sw, ga = (names.index(n) for n in ("stance_foot", "swing_foot", "ground_ahead"))
    strike = int(np.flatnonzero(traj.phase == "to_strike")[-1])
    P, Q = traj.points[strike], traj.points[strike + 1]
    slope = (P[ga] - P[st]) / np.linalg.norm(P[ga] - P[st])
    d = P[sw] - P[st]
    assert abs(d[0] * slope[1] - d[1] * slope[0]) < 1e-9           # on the ground line
    np.testing.assert_allclose(Q[st], P[sw], atol=1e-9)              # the new stance foot
    gamma = cycle.parameters["gamma"]
    assert np.arctan2(-slope[1], slope[0]) == pytest.approx(gamma, abs=1e-12)
    np.testing.assert_allclose(traj.sections[1], traj.sections[0], atol=1e-9)   # a cycle


# -- a user model that draws itself -----------------------------------------------------------
def rimless_wheel(drawn: bool = True, name: str = "rimless_wheel_drawn", units=None):
    """A rimless wheel on a slope (l = g = 1): stance theta'' = sin(theta) from gamma - a to
    gamma + a, impact omega+ = cos(2a) omega-."""
    b = ModelBuilder(name if drawn else "rimless_wheel_plain", doc="rimless wheel", thesis="test")
    gamma = b.parameter("gamma", 0.08, "rad", (0, 0.5), "slope")
    a = b.parameter("a", 0.3, "rad", (0, 1.0), "half the angle between spokes")
    w_k = b.section_state("omega", "rad/time", (0, None), "rate just after impact", guess=1.0)
    th, w = sp.symbols("theta w", real=True)
    b.enter({th: gamma - a, w: w_k})
    st = b.numeric_phase("stance", (th, w), "one spoke on the ground")
    st.set_flow({th: w, w: sp.sin(th)})
    st.event("impact", gamma + a - th, terminal=True, doc="the next spoke touches the slope")
    st.grid(1, max_duration=10.0, steps_per_scale=10)
    st.then({w_k: sp.cos(2 * a) * w})
    if drawn:
        hip = (sp.sin(th), sp.cos(th))                            # theta from the vertical
        b.draw({"foot": (0, 0), "hip": hip, "next_foot": (hip[0] + sp.sin(2 * a - th), hip[1] - sp.cos(2 * a - th)),
                "down": (sp.cos(gamma), -sp.sin(gamma))},
               links=[("foot", "hip"), ("hip", "next_foot")], masses=["hip"], ground=("foot", "down"), anchor="hip",
               units=units)
    return b.freeze()


def test_user_model_draws_itself_and_animates(tmp_path):
    m = stepmap.load_model(rimless_wheel())
    assert m.meta.drawing.anchor == "hip"
    traj = trajectory(m, [1.0], steps=3)
    assert traj.ok and len(traj.steps) == 3
    hip, nxt = traj.drawing.points.index("hip"), traj.drawing.points.index("next_foot")
    th = traj.states("theta")
    # points are the declared expressions of the states (before the world shift of the first step)
    first = traj.step == 0
    np.testing.assert_allclose(traj.points[first, hip], np.c_[np.sin(th[first]), np.cos(th[first])], atol=1e-12)
    # at impact the next spoke's foot is on the slope: next_foot . normal = 0
    end = int(np.flatnonzero(first)[-1])
    g = 0.08
    d = traj.points[end, nxt] - traj.points[end, traj.drawing.points.index("foot")]
    assert abs(d[0] * -np.sin(g) - d[1] * np.cos(g)) < 1e-9
    out = animate_trajectory(traj, tmp_path / "wheel.gif", max_frames=8)
    assert frames_of(out) > 1


def test_user_model_without_a_drawing_is_a_phase_plot(tmp_path):
    m = stepmap.load_model(rimless_wheel(drawn=False))
    assert m.meta.drawing is None
    traj = trajectory(m, [1.0], steps=2)
    assert traj.points is None and traj.common_states == ("theta", "w")
    assert frames_of(animate_trajectory(traj, tmp_path / "phase.gif", max_frames=6)) > 1
    with pytest.raises(ValueError, match="declares no drawing"):
        animate_trajectory(traj, tmp_path / "x.gif", view="drawing")


def test_bad_drawing_declarations_are_refused():
    b = ModelBuilder("bad", doc="", thesis="")
    x_k = b.section_state("x", guess=1.0)
    z = sp.Symbol("z", real=True)
    b.enter({z: x_k})
    ph = b.numeric_phase("p", (z,))
    ph.set_flow({z: -1})
    ph.event("end", z, terminal=True)
    ph.grid(1, max_duration=10.0, steps_per_scale=10)
    ph.then({x_k: z + 1})
    b.draw({"a": (z, 0)}, links=[("a", "nowhere")])
    with pytest.raises(ModelError, match="links names 'nowhere'"):
        b.freeze()
    b.draw({"a": (z, sp.Symbol("elsewhere"))})
    with pytest.raises(ModelError, match="drawing point 'a'.*elsewhere"):
        b.freeze()
    b.draw({"a": (z, 0)}, phases={"q": {"a": (0, 0)}})
    with pytest.raises(ModelError, match="phases"):
        b.freeze()


# -- the command, for every built-in model ------------------------------------------------------
@pytest.mark.parametrize("model,extra", [
    ("hopper", ["--state", "xdot=5", "y=1.3", "--control", "theta=0.35", "--free", "theta"]),
    ("hopper_nondim", ["--state", "xdot=1", "y=1.1", "--control", "theta=0.3", "--free", "theta"]),
    ("compass_gait", []),
    ("simplest_walker", []),
    ("kuo_walker", ["--state", "theta_dot=-0.35", "phi=0", "phi_dot=-1.2", "--control", "P=0.2"]),
])
def test_every_built_in_model_animates_its_limit_cycle(model, extra, tmp_path, capsys):
    out = tmp_path / f"{model}.gif"
    assert main(["animate", model, *extra, "--steps", "1", *FRAMES, "--out", str(out)]) == 0
    assert frames_of(out) == 6
    assert "wrote" in capsys.readouterr().out


def test_phase_view_of_a_built_in_model(tmp_path):
    out = tmp_path / "phase.gif"
    assert main(["animate", "compass_gait", "--view", "phase", "--steps", "2", *FRAMES, "--out", str(out)]) == 0
    assert frames_of(out) == 6


@pytest.mark.parametrize("argv,message", [
    (["animate", "no_such_model", "--out", "{tmp}/a.gif"], "neither a built-in model"),
    (["animate", "hopper", "--out", "{tmp}/missing/a.gif"], "does not exist"),
    (["animate", "hopper", "--out", "{tmp}/a.txt"], "must end in"),
    (["animate", "hopper", "--show", "stepping-stones", "--out", "{tmp}/a.gif"], "hopper_nondim"),
    (["animate", "hopper", "--show", "funnel", "--start", "2,x", "--out", "{tmp}/a.gif"], "--start"),
    (["animate", "hopper", "--frames", "1", "--out", "{tmp}/a.gif"], "max_frames"),
])
def test_bad_input_exits_2_with_one_line(argv, message, tmp_path, capsys):
    argv = [a.format(tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not list(tmp_path.glob("*.gif"))


def test_an_output_path_that_cannot_be_written_exits_2(tmp_path, capsys):
    """A folder where the file should go (root may write anywhere else, so no chmod test)."""
    (tmp_path / "taken.gif").mkdir()
    assert main(["animate", "hopper", "--out", str(tmp_path / "taken.gif")]) == 2
    assert "cannot be written" in capsys.readouterr().err


# -- funnels and stepping stones ------------------------------------------------------------------
def test_funnel_path_over_its_roas(tmp_path):
    """Thesis 5.5.1: {4.20, 1.48} -> {5, 1.3} in a few steps; one frame per sub-step of the path."""
    from stepmap.optim.agility.compose import funnel_transition
    from stepmap.tools.experiments.funnels import hopper_library
    from stepmap.optim.agility.roa import ROASettings

    lib = hopper_library(settings=ROASettings(levels=2, points=8))
    lib.add((5.0, 1.3))
    lib.estimate_roas()
    plan = funnel_transition(lib, (4.20, 1.48), (5.0, 1.3))
    assert plan.ok
    motion = trajectory("hopper", plan.start, [s.controls for s in plan.steps], steps=len(plan.steps))
    np.testing.assert_allclose(motion.sections, plan.states, atol=1e-9)   # the same exact steps
    out = animate_funnel(lib, plan, tmp_path / "funnel.gif", motion=motion, fps=10)
    assert frames_of(out) == 10 * plan.n_steps + 1                      # 10 frames a step at 10 a second
    with Image.open(out) as im:
        assert im.info["duration"] == 100


def test_stepping_stone_run_over_its_terrain(planning_fit, classifier, tmp_path, monkeypatch):
    """The title says whether the run reached the goal (not the plans' solver status)."""
    import dataclasses

    from stepmap.optim.planning.mpc import Planner, run_mpc
    from stepmap.status import Status
    from stepmap.tools import animate

    titles = []
    write = animate._write

    def write_and_keep_title(fig, *args, **kw):
        titles.append(fig.axes[0].get_title())
        return write(fig, *args, **kw)

    monkeypatch.setattr(animate, "_write", write_and_keep_title)
    from stepmap.optim.planning.planning_model import surrogate_model
    from stepmap.optim.planning.terrain import TerrainCost, random_terrain

    terrain = random_terrain(3, length=2.8, width=(0.35, 0.6), gap=(0.2, 0.45), start=(-1.0, 0.75))
    run = run_mpc(Planner(surrogate_model(planning_fit.surrogate, classifier[0]), TerrainCost(terrain)))
    assert run.steps
    motion = trajectory("hopper_nondim", run.steps[0].state, [s.controls for s in run.steps], steps=len(run.steps))
    np.testing.assert_allclose(motion.sections[1:], [s.next_state for s in run.steps], atol=1e-9)
    out = animate_stepping_stones(run, terrain, motion, tmp_path / "stones.gif", max_frames=10)
    per_step = 10 // len(run.steps)
    assert frames_of(out) == per_step * len(run.steps)                  # as many frames of every step
    assert run.ok and run.message == "reached"
    assert f"{len(run.steps)} steps, reached the goal, MCOT" in titles[-1]
    fell = dataclasses.replace(run, status=Status.STEP_FAILED, message="step failed: FELL")
    animate_stepping_stones(fell, terrain, motion, tmp_path / "fell.gif", max_frames=2)
    assert "goal not reached (step failed: FELL)" in titles[-1] and "reached the goal" not in titles[-1]


# -- what an animation shows: units, one step a second, a counter, a camera with ticks ------------
def recorded(monkeypatch):
    """Replace the writer by one that keeps (fig, draw, frames, fps, moving) and writes nothing."""
    from stepmap.tools import animate

    calls = []

    def keep(fig, draw, frames, out, fps, moving=False):
        calls.append((fig, draw, list(frames), fps, moving))
        return out
    monkeypatch.setattr(animate, "_write", keep)
    return calls


def test_a_walker_is_shown_in_its_own_units_one_step_a_second(monkeypatch, tmp_path):
    from stepmap.optim.control.walker_control import passive_cycle

    cycle = passive_cycle()
    traj = trajectory("simplest_walker", cycle.state, cycle.controls, cycle.parameters, steps=2, samples_per_step=40)
    calls = recorded(monkeypatch)
    animate_trajectory(traj, tmp_path / "w.gif", fps=10)
    fig, draw, frames, fps, _ = calls[0]
    assert fps == 10 and len(frames) == 20                               # 10 frames of each step, 1 s a step
    assert [int((traj.step[frames] == k).sum()) for k in (0, 1)] == [10, 10]
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x (l)" and ax.get_ylabel() == "height (l)"
    texts = []
    for k in (frames[0], frames[-1]):
        draw(k)
        texts.append(next(t.get_text() for t in ax.texts if t.get_text().startswith("t = ")))
    assert "√(l/g)" in texts[0] and " s " not in texts[0] + " "
    assert "step 1 of 2" in texts[0] and "step 2 of 2" in texts[1]


def test_the_camera_follows_the_hopper_with_its_x_ticks(monkeypatch, tmp_path):
    traj = trajectory("hopper", [5.0, 1.3], [0.3465, 0.0, 0.0], steps=3)
    calls = recorded(monkeypatch)
    animate_trajectory(traj, tmp_path / "h.gif")
    fig, draw, frames, _, moving = calls[0]
    ax = fig.axes[0]
    assert moving and ax.get_xlabel() == "x (m)"
    draw(frames[0])
    first = ax.get_xlim()
    draw(frames[-1])
    last = ax.get_xlim()
    assert last[0] > first[0] + 5.0                                      # three steps of about 2.5 m
    ticks = [v for v in ax.get_xticks() if last[0] <= v <= last[1]]
    assert len(ticks) >= 3


def test_a_gif_shows_one_step_a_second(tmp_path):
    from stepmap.optim.control.walker_control import passive_cycle

    cycle = passive_cycle()
    traj = trajectory("simplest_walker", cycle.state, cycle.controls, cycle.parameters, steps=2, samples_per_step=20)
    out = animate_trajectory(traj, tmp_path / "w.gif", fps=5)
    with Image.open(out) as im:                                          # (GIF times are in 10 ms)
        assert im.n_frames == 10 and im.info["duration"] == 200            # 5 frames of 200 ms a step


def test_a_changed_drawing_is_not_taken_from_the_cache():
    """The formulation hash leaves the drawing out; the cached module must not (units here)."""
    plain = stepmap.load_model(rimless_wheel(name="rimless_wheel_units"))
    assert (plain.meta.drawing.length_unit, plain.meta.drawing.time_unit) == ("m", "s")
    own = stepmap.load_model(rimless_wheel(name="rimless_wheel_units", units={"length": "l", "time": "√(l/g)"}))
    assert own.meta.formulation_hash == plain.meta.formulation_hash
    assert (own.meta.drawing.length_unit, own.meta.drawing.time_unit) == ("l", "√(l/g)")


def test_drawing_units_are_checked():
    with pytest.raises(ModelError, match="units"):
        rimless_wheel(name="rimless_wheel_bad_units", units={"speed": "m/s"})


def test_the_rimless_wheel_example_draws_its_spokes_on_the_slope():
    """examples/models/rimless_wheel.py (the README's complete user model) declares a drawing:
    through the first stance the stance spoke's foot stays at the origin and every spoke is
    l long; at impact the next spoke's tip is on the slope, 2 l sin(alpha) down it."""
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "examples" / "models" / "rimless_wheel.py"
    m = stepmap.load_model(str(path))
    d = m.meta.drawing
    assert d is not None and d.anchor == "hub"
    traj = trajectory(m, [1.5], steps=2)
    assert traj.ok
    p = {q.name: q.default for q in m.parameters}                 # the file's defaults
    leg, alpha, gamma = p["l"], p["alpha"], p["gamma"]
    first = traj.step == 0
    pts = traj.points[first]
    hub = pts[:, d.points.index("hub")]
    tips = [n for n in d.points if n.startswith("tip_")]
    np.testing.assert_allclose(pts[:, d.points.index("tip_0")], 0.0, atol=1e-12)
    for n in tips:
        np.testing.assert_allclose(np.linalg.norm(pts[:, d.points.index(n)] - hub, axis=1), leg, rtol=1e-12)
    end = pts[-1]
    down = np.array([np.cos(gamma), -np.sin(gamma)])
    normal = np.array([np.sin(gamma), np.cos(gamma)])
    on_slope = [n for n in tips if abs(end[d.points.index(n)] @ normal) < 1e-6 and end[d.points.index(n)] @ down > 1e-6]
    assert len(on_slope) == 1
    assert end[d.points.index(on_slope[0])] @ down == pytest.approx(2 * leg * np.sin(alpha), rel=1e-6)
