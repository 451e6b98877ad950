"""Step datasets of any model: the 7.4.2.1 dataset (grid, rows vs single calls of the exact map,
chunked/resumable runs, local vs Dask executors, readings of the 7.4.1 rules) and a walker's (its
own failure codes, its declared grid)."""

import json

import numpy as np
import pytest

from stepmap.failures import Failure
from stepmap.optim.learning.dataset import FailureRules, Grid, StepDataset, dataset_grid, step_dataset, step_rows
from stepmap.optim.infra.parallel import Executor, SerialExecutor, executor
from stepmap.optim.core.step_map import step_map
from stepmap.tools.experiments.surrogate import (MODEL, RULES, literal_increment_grid, reading, thesis_dataset,
                                                 thesis_grid)

INPUT_NAMES = ("xdot", "y", "theta", "Pb", "Pt")
OUTPUT_NAMES = ("next_xdot", "next_y", "energy", "t_fall", "t_stance", "t_rise", "step_length")


def test_thesis_grid_matches_7421():
    """7.4.2.1: ten values each, the printed ranges and increments (0.1667, 0.0833 rad, 0.7778)."""
    g = thesis_grid()
    P = g.points()
    assert P.shape == (100_000, 5) and g.names == INPUT_NAMES
    lo, hi = g.bounds()
    np.testing.assert_allclose(lo, [0.5, 1.01, 0.035, 0, 0])
    np.testing.assert_allclose(hi, [2.0, 1.5, 0.7854, 7, 7])
    steps = [np.diff(a)[0] for a in g.axes]
    # printed to 4 decimals (0.0833 for 0.08338: truncated), hence 1e-4
    np.testing.assert_allclose([steps[0], steps[2], steps[3], steps[4]], [0.1667, 0.0833, 0.7778, 0.7778], atol=1e-4)
    assert len(np.unique(P, axis=0)) == 100_000
    assert literal_increment_grid().axes[1][-1] == pytest.approx(1.46)


def test_rows_agree_with_single_calls(thesis_dataset):
    """Every sampled dataset row equals a single call of the exact map (failure code and outputs)."""
    F = step_map("hopper_nondim")
    rng = np.random.default_rng(3)
    idx = np.concatenate([rng.choice(np.flatnonzero(thesis_dataset.ok), 40, replace=False),
                          rng.choice(np.flatnonzero(~thesis_dataset.ok), 20, replace=False)])
    for i in idx:
        x, u = thesis_dataset.inputs[i, :2], thesis_dataset.inputs[i, 2:]
        r = F(x, u)
        assert int(r.failure) == thesis_dataset.failure[i]
        if r.ok:
            got = [thesis_dataset.outputs[n][i] for n in OUTPUT_NAMES]
            want = [r.next_state["xdot"], r.next_state["y"]] + [r.outputs[n] for n in OUTPUT_NAMES[2:]]
            np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
        else:
            assert all(np.isnan(thesis_dataset.outputs[n][i]) for n in OUTPUT_NAMES)


def test_failure_counts_cover_every_rule(thesis_dataset):
    counts = thesis_dataset.failure_counts()
    assert set(RULES) <= set(counts)
    assert sum(counts.values()) + int(thesis_dataset.ok.sum()) == len(thesis_dataset)
    assert int(thesis_dataset.ok.sum()) > 0 and sum(counts.values()) > 0


def test_rule_one_at_apex_keeps_every_stance_success(thesis_dataset):
    """Checking rule (1) only at the apex can only let more steps through rule (1): every step that
    succeeds with rule (1) checked throughout the stance succeeds identically at the apex reading."""
    sub = np.random.default_rng(0).choice(len(thesis_dataset), 5000, replace=False)
    apex = step_rows(MODEL, thesis_dataset.inputs[sub], reading(backwards="apex"), outputs=OUTPUT_NAMES[2:])
    ok = thesis_dataset.ok[sub]
    assert np.all(apex["failure"][ok] == 0)
    for n in OUTPUT_NAMES:
        np.testing.assert_allclose(apex[n][ok], thesis_dataset.outputs[n][sub][ok], rtol=1e-12, atol=1e-12)
    assert np.all(apex["next_xdot"][apex["failure"] == 0] >= 0)


def test_save_load_roundtrip(tmp_path, thesis_dataset):
    small = thesis_dataset.take(np.arange(300))
    small.save(tmp_path / "d")
    back = StepDataset.load(tmp_path / "d")
    np.testing.assert_array_equal(back.inputs, small.inputs)
    np.testing.assert_array_equal(back.failure, small.failure)
    meta = json.loads((tmp_path / "d.json").read_text())
    for key in ("model", "formulation_hash", "parameters", "stepmap_version", "engine", "rules"):
        assert key in meta
    assert meta["parameters"] == {"beta": 40.0, "eps": 0.0}
    assert back.state_names == ("xdot", "y") and back.output_names == OUTPUT_NAMES[2:]
    assert back.failure_counts() == small.failure_counts()


def test_a_walker_dataset_counts_its_own_failures():
    """The Kuo walker's dataset on its declared grid (``defaults(state_ranges=..., control_ranges=...)``,
    its region of stepping): inputs (theta_dot, phi, phi_dot, phi_minus, P), its own failure names
    (FLIGHT_PHASE, NO_FOOT_STRIKE, ...), every row equal to a single exact step.  A model that
    declares no finite range for some inputs gets a grid only with ranges for them, and is told which."""
    with pytest.raises(ValueError, match=r"\['theta_dot', 'phi_dot'\]"):
        dataset_grid("simplest_walker")
    grid = dataset_grid("kuo_walker", counts=[3, 2, 2, 2, 2])
    m = step_map("kuo_walker").model
    declared = m.meta.defaults.state_ranges | m.meta.defaults.control_ranges
    assert grid.names == ("theta_dot", "phi", "phi_dot", "phi_minus", "P") and grid.size == 48
    np.testing.assert_array_equal(np.transpose(grid.bounds()), [declared[n] for n in grid.names])
    assert dataset_grid("kuo_walker", {"P": (0.1, 0.2)}, counts=2).bounds()[1][-1] == 0.2     # given ranges first
    data = step_dataset("kuo_walker", grid.points(), outputs=("step_length", "speed"))
    counts = data.failure_counts()
    assert {"FELL_BACKWARDS", "FLIGHT_PHASE", "NO_FOOT_STRIKE", "EVENT_NOT_FOUND"} <= set(counts)
    assert sum(counts.values()) + int(data.ok.sum()) == len(data) and 0 < data.ok.sum() < len(data)
    F = step_map("kuo_walker")
    for i in range(len(data)):
        r = F(data.inputs[i, :3], data.inputs[i, 3:])
        assert int(r.failure) == data.failure[i]
        if r.ok:
            got = [data.outputs[n][i] for n in ("next_theta_dot", "next_phi", "next_phi_dot", "step_length", "speed")]
            np.testing.assert_allclose(got, [*r.next_vector, r.outputs["step_length"], r.outputs["speed"]], rtol=1e-12)


class _Interrupting(Executor):
    """Runs the first ``k`` tasks, then stops as an interrupted job would."""

    def __init__(self, k):
        self.k = k

    def map(self, fn, items, desc=""):
        for it in items[:self.k]:
            fn(it)
        raise KeyboardInterrupt


def test_resume_after_interruption_gives_the_same_dataset(tmp_path):
    P = thesis_grid().points()[::97]
    whole = thesis_dataset(P, executor=SerialExecutor(), directory=tmp_path / "a", chunk_size=128)
    with pytest.raises(KeyboardInterrupt):
        thesis_dataset(P, executor=_Interrupting(3), directory=tmp_path / "b", chunk_size=128)
    assert len(list((tmp_path / "b").glob("chunk_*.npz"))) == 3
    stamps = {f.name: f.stat().st_mtime_ns for f in (tmp_path / "b").glob("chunk_*.npz")}
    resumed = thesis_dataset(P, executor=SerialExecutor(), directory=tmp_path / "b", chunk_size=128, resume=True)
    for f, t in stamps.items():
        assert (tmp_path / "b" / f).stat().st_mtime_ns == t       # kept, not recomputed
    np.testing.assert_array_equal(resumed.failure, whole.failure)
    for n in OUTPUT_NAMES:
        np.testing.assert_array_equal(resumed.outputs[n], whole.outputs[n])
    with pytest.raises(ValueError, match="different job"):
        thesis_dataset(P[:50], executor=SerialExecutor(), directory=tmp_path / "b", chunk_size=128, resume=True)


def test_local_and_dask_executors_give_identical_results(tmp_path):
    from dask.distributed import Client, LocalCluster

    P = thesis_grid().points()[::251]
    serial = thesis_dataset(P, executor=SerialExecutor(), directory=tmp_path / "s", chunk_size=100)
    with executor(workers=2) as ex:
        local = thesis_dataset(P, executor=ex, directory=tmp_path / "l", chunk_size=100)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        with executor(scheduler=client) as ex:
            dask = thesis_dataset(P, executor=ex, directory=tmp_path / "d", chunk_size=100)
    for other in (local, dask):
        np.testing.assert_array_equal(other.failure, serial.failure)
        for n in OUTPUT_NAMES:
            np.testing.assert_array_equal(other.outputs[n], serial.outputs[n])


def test_bad_input():
    with pytest.raises(ValueError, match="points"):
        step_dataset(MODEL, np.zeros((3, 4)))
    with pytest.raises(ValueError, match="backwards"):
        reading(backwards="sometimes")
    with pytest.raises(ValueError, match="switch"):
        step_rows(MODEL, np.zeros((1, 5)), reading(switch="x"))
    with pytest.raises(ValueError, match="time_limit"):
        FailureRules(time_limit=0.5)
    with pytest.raises(ValueError, match="section state"):
        step_rows(MODEL, np.zeros((1, 5)), FailureRules(at_exit={"FELL_BACKWARDS": "x"}))
    with pytest.raises(ValueError, match="not a failure"):
        step_rows(MODEL, np.zeros((1, 5)), FailureRules(at_exit={"FLIGHT_PHASE": "xdot"}))
    with pytest.raises(ValueError, match="outputs"):
        step_dataset(MODEL, np.zeros((1, 5)), outputs=("speed",))
    with pytest.raises(ValueError, match="axis"):
        Grid(("a",), ((),))
    with pytest.raises(ValueError, match="lower <= upper"):
        Grid.linspace(("a",), (1.0,), (0.0,), 3)


def test_non_finite_row_is_a_failure_code():
    cols = step_rows(MODEL, np.array([[1.0, np.nan, 0.2, 0.0, 0.0]]))
    assert cols["failure"][0] == int(Failure.NON_FINITE_INPUT)
