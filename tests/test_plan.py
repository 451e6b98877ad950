"""``stepmap plan``: stepping stones for any model with a planning interface (issue 24, items 5-6).

The Kuo walker (actuated swing: its step length is 2 sin(-phi_minus / 2), 0.68 to 0.84) crosses
seeded terrains of one stone per step with the real-time planner on its exact map, also one that
no constant step crosses; every executed step is the exact map, so a foothold on a stone is the
model's own foot-strike position.  No wall-clock limit: the plan times are printed, not checked.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from stepmap.optim.planning.planner import Planner, PlannerSettings
from stepmap.optim.planning.planning_model import exact_model
from stepmap.optim.planning.realtime import RealTimePlanner
from stepmap.optim.planning.run import run_mpc
from stepmap.optim.planning.terrain import TerrainCost, stride_terrain
from stepmap.tools.cli import main

#: step lengths the terrains are drawn from: the walker's declared 0.68-0.84, narrowed a little
STRIDES = (0.70, 0.82)
#: two short steps, two long ones: no constant step crosses it (checked below)
SHORT_LONG = (0.70, 0.70, 0.82, 0.82)
#: the walker's plans differentiate its step by a stencil of its compiled values (AD through its
#: swing phase costs 24 values per Jacobian); plan times on the CPU clock (the time on a core of
#: its own: the cores here are shared), printed, never checked
WALKER = ("--derivatives", "differences", "--clock", "cpu")


def write_stones(path, terrain):
    path.write_text("start,end\n" + "".join(f"{s.start!r},{s.end!r}\n" for s in terrain.stones))
    return str(path)


def plan_json(capsys, *argv):
    code = main(["plan", *argv, "--json"])
    out = capsys.readouterr()
    try:
        return code, (json.loads(out.out) if out.out.strip() else None), out.err
    except json.JSONDecodeError:
        raise AssertionError(f"stepmap plan printed no JSON document: {out.out[:400]!r}") from None


def walker_step_lengths(data) -> np.ndarray:
    """The executed step lengths of a walker run: its footholds' differences (the foot lands a
    step length ahead of the hip, which is over the stance foot at mid-stance)."""
    return np.diff(np.concatenate([[0.0], data["footholds"]]))


def assert_crossed(code, data, terrain):
    assert code == 0, data
    assert data["status"] == "reached" and data["ok"]
    assert data["footholds_on_stones"] is True
    assert all(terrain.on_stone(f) for f in data["footholds"])           # checked here too, by the terrain
    assert data["goal"] - data["distance"] < 0.34 + 1e-9                 # within the goal tolerance (L_min / 2)
    assert data["failed_plans"] == 0
    lengths = walker_step_lengths(data)
    assert np.all((lengths >= 0.68 - 1e-6) & (lengths <= 0.84 + 1e-6))  # the declared progress range
    assert data["steps"] == len(data["footholds"]) and data["steps"] >= 6
    assert data["cost"] > 0 and np.isfinite(data["cost_per_distance"])
    assert set(data["plan_seconds"]) == {"median", "max"} and data["plan_seconds"]["max"] >= data["plan_seconds"]["median"] > 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_walker_crosses_seeded_stones_on_its_exact_map_in_real_time(tmp_path, capsys, seed):
    terrain = stride_terrain(seed, STRIDES)
    code, data, err = plan_json(capsys, "kuo_walker", "--stones", write_stones(tmp_path / "s.csv", terrain),
                                "--goal", repr(terrain.goal), *WALKER)
    assert_crossed(code, data, terrain)
    assert data["planner"] == "realtime" and data["planning_model"] == "exact" and data["derivatives"] == "differences"
    assert data["clock"] == "cpu"
    print(f"seed {seed}: plan_seconds {data['plan_seconds']}, preparation_seconds {data['preparation_seconds']}, cost {data['cost']:.4f}")


def test_a_terrain_that_needs_short_and_long_steps(tmp_path, capsys):
    terrain = stride_terrain(0, STRIDES, steps=7, width=(0.12, 0.14), pattern=SHORT_LONG)
    # no constant step in the declared range puts every foot on a stone
    constant = [L for L in np.arange(0.68, 0.84, 2e-4)
                if all(terrain.on_stone(k * L) for k in range(1, len(terrain.stones) - 1))]
    assert constant == []
    code, data, _ = plan_json(capsys, "kuo_walker", "--stones", write_stones(tmp_path / "s.csv", terrain),
                              "--goal", repr(terrain.goal), *WALKER)
    assert_crossed(code, data, terrain)
    lengths = walker_step_lengths(data)
    assert lengths.max() - lengths.min() > 0.04                        # steps of different lengths were taken
    print(f"short-long: lengths {np.round(lengths, 3)}, plan_seconds {data['plan_seconds']}")


def test_the_hoppers_plan_is_its_mpc_run(tmp_path, capsys):
    """stepmap plan hopper_nondim is the report's exact-map real-time MPC run (the same planner,
    settings and terrain cost): the same footholds and MCOT."""
    from stepmap.optim.planning.terrain import stones

    terrain = stones([[-1.0, 0.75], [0.95, 1.5], [1.7, 2.3], [2.6, 4.0]], goal=3.4)
    code, data, _ = plan_json(capsys, "hopper_nondim", "--stones", write_stones(tmp_path / "s.csv", terrain),
                              "--goal", "3.4")
    run = run_mpc(RealTimePlanner(Planner(exact_model("hopper_nondim"), TerrainCost(terrain), PlannerSettings())))
    assert code == 0 and data["status"] == "reached" and data["footholds_on_stones"]
    assert data["footholds"] == [s.foothold for s in run.steps]
    assert data["cost_per_distance"] == run.mcot and data["steps"] == len(run.steps)


@pytest.mark.parametrize("argv, words", [
    (["simplest_walker", "--stones", "{stones}", "--goal", "1"], "declares no planning interface"),
    (["kuo_walker", "--stones", "{missing}", "--goal", "1"], "cannot read it"),
    (["kuo_walker", "--stones", "{stones}", "--goal", "9"], "off the terrain"),
    (["kuo_walker", "--stones", "{stones}", "--goal", "1", "--classifier", "{missing}"], "no such file"),
    (["kuo_walker", "--stones", "{stones}", "--goal", "1", "--state", "nope=1"], "nope"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, capsys, argv, words):
    stones = write_stones(tmp_path / "s.csv", stride_terrain(0, STRIDES, steps=1))
    argv = [a.format(stones=stones, missing=str(tmp_path / "none.csv")) for a in argv]
    code, data, err = plan_json(capsys, *argv)
    assert code == 2 and data is None
    assert len(err.strip().splitlines()) == 1 and words in err


def test_stride_terrains_are_reproducible_and_checked():
    a, b = stride_terrain(3, STRIDES), stride_terrain(3, STRIDES)
    assert a == b and a != stride_terrain(4, STRIDES)
    assert a.on_stone(0.0) and a.on_stone(a.goal)
    with pytest.raises(Exception, match="width"):
        stride_terrain(0, STRIDES, width=(0.1, 0.7))


def test_the_clock_in_use_is_restored_and_checked():
    from stepmap.errors import InputError
    from stepmap.optim.planning import clock

    assert clock.current() == "wall"
    with clock.measured_by("cpu"):
        assert clock.current() == "cpu"
        with clock.measured_by("wall"):
            assert clock.current() == "wall"
        assert clock.current() == "cpu"
    assert clock.current() == "wall"
    with pytest.raises(InputError, match="clock must be one of"):
        with clock.measured_by("sundial"):
            pass


@pytest.mark.slow
def test_stepmap_plan_on_the_hopper_gives_the_ch7_reports_runs(tmp_path, capsys):
    """``stepmap plan hopper_nondim`` over the ch. 7 report's quick terrain (seed 0), with the
    report's success classifier and planning surrogate saved to files, makes the report's
    exact-map and surrogate MPC runs (tools/experiments/stepping_stones.py: the same planner,
    settings and terrain cost): the same footholds and cost of transport, exactly."""
    from stepmap.optim.planning.planning_model import surrogate_model
    from stepmap.tools.experiments.stepping_stones import quick_terrain, surrogates

    terrain = quick_terrain(0)
    plan_fit, _, classifier = surrogates(0)
    sur, cls = str(plan_fit.surrogate.save(tmp_path / "surrogate")), str(classifier.save(tmp_path / "classifier"))
    stones = write_stones(tmp_path / "s.csv", terrain)
    for extra, planning in (([], exact_model("hopper_nondim", classifier=classifier)),
                            (["--surrogate", sur], surrogate_model(plan_fit.surrogate, classifier))):
        code, data, _ = plan_json(capsys, "hopper_nondim", "--stones", stones, "--goal", repr(terrain.goal),
                                  "--classifier", cls, *extra)
        report = run_mpc(RealTimePlanner(Planner(planning, TerrainCost(terrain), PlannerSettings())))
        assert code == 0 and data["status"] == "reached" and data["footholds_on_stones"] and data["classifier"]
        assert data["footholds"] == [s.foothold for s in report.steps]
        assert data["cost_per_distance"] == report.mcot and data["steps"] == len(report.steps)


COMPASS = str(Path(__file__).resolve().parent.parent / "examples" / "models" / "compass_push_off.py")


def compass_terrain(seed):
    """Stones one per step of the compass push-off walker (examples/models/compass_push_off.py):
    steps of 0.25-0.33 m, its stance foot l sin(theta) = 0.14 m ahead of the hip at the section."""
    return stride_terrain(seed, (0.25, 0.33), width=(0.14, 0.2), end_platform=1.0, offset=0.14)


def test_a_users_compass_walker_crosses_stones_with_its_hip_torque(tmp_path, capsys):
    """A model the package has never seen (the user's compass gait with push-off): its declared
    hip torque places the foot, and stepmap plan crosses seeded stones on its exact map."""
    terrain = compass_terrain(1)
    code, data, _ = plan_json(capsys, COMPASS, "--stones", write_stones(tmp_path / "s.csv", terrain),
                              "--goal", repr(terrain.goal), "--horizon", "1.2", *WALKER)
    assert code == 0 and data["status"] == "reached" and data["footholds_on_stones"] is True
    assert all(terrain.on_stone(f) for f in data["footholds"]) and data["failed_plans"] == 0
    print(f"compass: plan_seconds {data['plan_seconds']}, preparation_seconds {data['preparation_seconds']}, cost {data['cost']:.3g}")


def test_where_the_compass_walkers_torque_does_not_reach_the_run_says_so(tmp_path, capsys):
    """On seed 0 a 4-step horizon leads the compass walker to a section from which its hip torque
    range cannot put the next foot on a stone (the stone ends 3 mm short of what it reaches with
    the margin): the run stops there with that status (exit 1), not as bad input."""
    terrain = compass_terrain(0)
    code, data, err = plan_json(capsys, COMPASS, "--stones", write_stones(tmp_path / "s.csv", terrain),
                                "--goal", repr(terrain.goal), "--horizon", "1.2", *WALKER)
    assert code == 1 and data["ok"] is False
    assert data["status"].startswith("terrain: no stone within reach of the section")
    assert 0 < data["steps"] and data["footholds_on_stones"] is True        # the steps it took were on stones


def test_the_walker_crosses_on_a_surrogate_fitted_to_its_own_steps(tmp_path, capsys):
    """The Kuo walker's own dataset (its planning box and controls on a 6^5 grid, stepped with
    the declared parameters), the planning surrogate fitted to it and saved, and stepmap plan
    --surrogate on it: every executed step is the exact map, every foot on a stone."""
    from stepmap.optim.learning.dataset import dataset_grid, step_dataset
    from stepmap.optim.learning.surrogate import fit_planning_surrogate
    from stepmap.optim.planning.problem import PlanningProblem

    problem = PlanningProblem.of("kuo_walker")
    i = problem.interface
    grid = dataset_grid("kuo_walker", {**i.states, **i.controls}, counts=6)
    data = step_dataset("kuo_walker", grid.points(), parameters=problem.parameters, outputs=problem.outputs)
    assert 0 < data.ok.sum() < len(data) and set(data.failure_counts()) >= {"FELL_BACKWARDS"}
    fit = fit_planning_surrogate(data, outputs=problem.outputs)
    assert fit.quality["step_length"].max_abs < 1e-6                # 2 sin(-phi_minus / 2): a polynomial fits it
    saved = str(fit.surrogate.save(tmp_path / "walker_surrogate"))
    capsys.readouterr()                                              # the dataset's progress lines
    said = []
    for seed in (0, 1):
        terrain = stride_terrain(seed, STRIDES)
        code, run, _ = plan_json(capsys, "kuo_walker", "--stones", write_stones(tmp_path / f"s{seed}.csv", terrain),
                                 "--goal", repr(terrain.goal), "--surrogate", saved, "--clock", "cpu")
        assert_crossed(code, run, terrain)
        assert run["planning_model"] == "surrogate"
        said.append(f"surrogate seed {seed}: plan_seconds {run['plan_seconds']}, preparation_seconds {run['preparation_seconds']}, "
                    f"cost {run['cost']:.4f}")
    print("\n".join(said))
