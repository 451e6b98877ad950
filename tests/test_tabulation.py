"""Control/state tabulation on level sets (optim/control/tabulation.py; thesis 4.3.3, 4.4.2, 6.6.1):
sampling, parallel and resumable runs, every row's status, the OCLF condition re-checked on
the exact step map at every row reported solved."""

import numpy as np
import pytest

from stepmap.optim.control import tabulation
from stepmap.optim.control.switch import ControlSwitch
from stepmap.optim.core.lyapunov import QuadraticLyapunov
from stepmap.tools.experiments.peer_solutions import PEER_S, load_peer
from stepmap.optim.core.step_map import step_map
from stepmap.optim.control.oclf import OCLFProblem
from stepmap.optim.control.tabulation import (TIMING_COLUMNS, Samples, Tabulation, level_set_samples,
                                      tabulate)

SPEC = OCLFProblem(model="hopper", S=(1.0, 11.1), alpha=0.9, control_switch=True)                  # thesis 4.4.1


def _small(fixed=((5.0, 1.3),), levels=(0.0, 0.5, 1.0), points=6, S=SPEC.S):
    return level_set_samples(list(fixed), S, levels=list(levels), points=points)


def _same(a: Tabulation, b: Tabulation) -> None:
    assert set(a.columns) == set(b.columns)
    for k in a.columns:
        if k in TIMING_COLUMNS:
            continue
        if a[k].dtype.kind in "US":
            assert a[k].tolist() == b[k].tolist(), k
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.fixture(scope="module")
def small_table():
    return tabulate(SPEC, _small(), workers=1, chunk_size=5)


def test_sample_counts_and_the_peer_level_sets():
    """4.4.2: 451 samples (11 levels x 41 points); the peer (data/peer): 5 levels x 21 points on
    7 fixed points, the same start states as the published table."""
    assert len(level_set_samples([(5.0, 1.3)], SPEC.S)) == 451
    peer = load_peer()
    s = level_set_samples(peer.fixed_points(), PEER_S, levels=5, points=21)
    order = np.lexsort((peer.index, peer.level, peer.fixed[:, 1], peer.fixed[:, 0]))
    assert len(s) == 735
    np.testing.assert_allclose(s.state, peer.state[order], atol=1e-9)
    np.testing.assert_array_equal(s.level, peer.level[order])


def test_every_solved_row_meets_the_oclf_condition_on_the_exact_map(small_table):
    t = small_table
    assert len(t) == 18 and t.status_counts()["solved"] == 18
    ok = t.ok
    b = step_map("hopper").batch(t.states[ok], t.controls[ok])
    assert b.ok.all()
    ly = QuadraticLyapunov(np.array([5.0, 1.3]), np.diag(SPEC.S))
    assert np.all(ly(b.next_state) <= 0.1 * ly(t.states[ok]) + 1e-9)
    np.testing.assert_allclose(b.next_state, t.next_states[ok], rtol=0, atol=1e-12)
    # the energy-switched structure (default for tabulation) and the bounds
    sw = ControlSwitch.for_model(step_map("hopper").model, [5.0, 1.3], step_map("hopper").model.parameter_vector())
    U = t.controls[ok]
    allowed = sw.allowed(t.states[ok])
    assert np.all(U[~allowed] == 0) and allowed[:, 0].all()          # theta is never switched
    np.testing.assert_array_equal(t["switch_side"][ok], sw.side(t.states[ok]))
    np.testing.assert_allclose(t.fixed_controls[:, 0], 0.34651, atol=1e-5)          # theta* (4.4.1: 0.3465)
    lo = [t.metadata["bounds"]["controls"][n][0] for n in t.control_names]
    hi = [t.metadata["bounds"]["controls"][n][1] for n in t.control_names]
    assert np.all(U >= np.array(lo) - 1e-9) and np.all(U <= np.array(hi) + 1e-9)
    assert np.all(t["F_max"][ok] <= t.metadata["bounds"]["path_max"]["F_max"] * (1 + 1e-9))


def test_saved_table_has_metadata_and_loads_back(small_table, tmp_path):
    path = small_table.save(tmp_path / "tab")
    back = Tabulation.load(path)
    _same(small_table, back)
    m = back.metadata
    assert m["model"] == "hopper" and len(m["formulation_hash"]) >= 12 and m["alpha"] == 0.9
    assert m["S"] == [[1.0, 0.0], [0.0, 11.1]] and m["fixed_points"] == [[5.0, 1.3]]
    assert m["spec"]["control_switch"] is True and "F_max" in m["bounds"]["path_max"] and m["version"]
    assert m["status_counts"] == {"solved": 18, "infeasible": 0, "failed": 0}
    header = (tmp_path / "tab.csv").read_text().splitlines()[0].split(",")
    assert {"xdot", "y", "status", "theta", "Pb", "Pt", "V_next", "mcot"} <= set(header)


def test_resume_after_an_interruption_gives_the_same_table(tmp_path, monkeypatch):
    """An interrupted run keeps its finished chunks; --resume solves only the rest, and the table
    equals an uninterrupted run's."""
    samples = _small()
    real = tabulation._solve_chunk
    calls = []

    def interrupted(spec, items):
        if len(calls) == 2:
            raise KeyboardInterrupt("simulated interruption")
        calls.append(len(items))
        return real(spec, items)

    monkeypatch.setattr(tabulation, "_solve_chunk", interrupted)
    with pytest.raises(KeyboardInterrupt):
        tabulate(SPEC, samples, directory=tmp_path / "run", workers=1, chunk_size=5)
    assert len(list((tmp_path / "run").glob("chunk_*.npz"))) == 2
    monkeypatch.setattr(tabulation, "_solve_chunk", lambda spec, items: (calls.append(len(items)), real(spec, items))[1])
    calls.clear()
    resumed = tabulate(SPEC, samples, directory=tmp_path / "run", workers=1, chunk_size=5, resume=True)
    assert calls == [5, 3]                               # only the two unfinished chunks were solved
    fresh = tabulate(SPEC, samples, directory=tmp_path / "fresh", workers=1, chunk_size=5)
    _same(resumed, fresh)


def test_resume_refuses_another_problem(tmp_path):
    samples = _small(levels=(0.5,), points=3)
    tabulate(SPEC, samples, directory=tmp_path / "run", workers=1)
    with pytest.raises(ValueError, match="different job"):
        tabulate(OCLFProblem(model="hopper", S=(1.0, 11.1), alpha=0.8, control_switch=True), samples, directory=tmp_path / "run", workers=1, resume=True)


def test_dask_local_cluster_and_local_processes_give_identical_tables(tmp_path):
    """The executor of DESIGN.md: a real dask.distributed LocalCluster (worker processes) and local
    processes; two fixed points (as the agility studies tabulate several into one table)."""
    distributed = pytest.importorskip("distributed")
    samples = _small(fixed=((5.0, 1.3), (4.0, 1.4)), levels=(0.25, 1.0), points=5, S=(1.0, 1 / 0.09))
    spec = OCLFProblem(model="hopper", S=(1.0, 1 / 0.09), alpha=0.9, control_switch=True)
    local = tabulate(spec, samples, workers=2, chunk_size=4)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        dask = tabulate(spec, samples, scheduler=cl.scheduler_address, chunk_size=4)
    assert dask.metadata["executor"] == "dask" and local.metadata["executor"] == "local"
    _same(local, dask)
    assert len(local.fixed_points()) == 2 and len(local.at((4.0, 1.4))) == 10
    assert local.status_counts()["solved"] == 20


def test_a_sample_that_cannot_be_solved_is_a_row_with_its_status():
    """Apex at y = 0.5 m: below l0 cos(theta) for every allowed theta, no step exists."""
    good = _small(levels=(0.5,), points=2)
    s = Samples(fixed=np.vstack([good.fixed, [[5.0, 1.3]]]), state=np.vstack([good.state, [[5.0, 0.5]]]),
                level=np.r_[good.level, 9], index=np.r_[good.index, 0], c=np.r_[good.c, np.nan])
    t = tabulate(SPEC, s, workers=1)
    assert len(t) == 3 and t["status"][-1] in ("failed", "infeasible") and t.ok[:2].all()
    assert t["message"][-1] and not np.isfinite(t["V_next"][-1])


@pytest.mark.parametrize("make, match", [
    (lambda: tabulate(SPEC, Samples(np.array([[5.0, 1.3]]), np.array([[-1.0, 1.3]]), np.zeros(1, int),
                                    np.zeros(1, int), np.ones(1)), workers=1), r"samples.state\[0\]: xdot"),
    (lambda: OCLFProblem(model="hopper", S=(1.0, 11.1), alpha=1.5, control_switch=True), "alpha"),
    (lambda: OCLFProblem(model="hopper", S=(1.0, 11.1), alpha=0.0, control_switch=True), "alpha"),
    (lambda: tabulate(OCLFProblem(model="hopper", S=((1.0, 2.0), (2.0, 1.0)), control_switch=True), _small(levels=(0.0,), points=1), workers=1),
     "S:.*positive definite"),
    (lambda: level_set_samples([(5.0, 1.3)], (1.0, -1.0)), "S"),
    (lambda: tabulate(SPEC, level_set_samples([(-5.0, 1.3)], SPEC.S, 1, 1), workers=1), r"fixed_points\[0\]"),
    (lambda: tabulate(SPEC, _small(), workers=1, chunk_size=0), "chunk_size"),
    (lambda: tabulate(SPEC, _small(), resume=True), "resume"),
    (lambda: level_set_samples([(5.0, 1.3)], SPEC.S, levels=[-1.0]), "levels"),
])
def test_bad_input_raises_naming_the_argument(make, match):
    with pytest.raises(ValueError, match=match):
        make()
