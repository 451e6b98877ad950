"""Executors and resumable chunked runs (DESIGN parallel.py; 'long jobs resume')."""

import numpy as np
import pytest

from stepmap.optim.infra.parallel import chunks, executor
from stepmap.optim.infra.store import load_table, run_chunked, save_table


def square_rows(items):
    a = np.asarray(items, dtype=float)
    return {"x": a, "y": a**2}


def failing_after_half(items):
    if items[0] >= 10:
        raise RuntimeError("interrupted")
    return square_rows(items)


def test_local_processes_equal_serial():
    items = list(range(12))
    with executor(workers=1) as ex:
        a = ex.map(square_rows, [items[i:i + 3] for i in range(0, 12, 3)])
    with executor(workers=2) as ex:
        b = ex.map(square_rows, [items[i:i + 3] for i in range(0, 12, 3)])
    for ra, rb in zip(a, b):
        np.testing.assert_array_equal(ra["y"], rb["y"])


def test_dask_local_cluster_equals_local():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cl:
        with executor(scheduler=cl.scheduler_address) as ex:
            a = ex.map(square_rows, [[1, 2], [3, 4], [5]])
    with executor(workers=1) as ex:
        b = ex.map(square_rows, [[1, 2], [3, 4], [5]])
    assert [r["y"].tolist() for r in a] == [r["y"].tolist() for r in b]


def test_resume_after_interruption_gives_the_same_table(tmp_path):
    items = list(range(20))
    spec = {"job": "squares", "n": 20}
    with pytest.raises(RuntimeError):
        run_chunked(failing_after_half, items, tmp_path / "job", spec, chunk_size=5)
    done = sorted(p.name for p in (tmp_path / "job").glob("chunk_*.npz"))
    assert done == ["chunk_00000.npz", "chunk_00001.npz"]            # finished chunks were kept
    resumed = run_chunked(square_rows, items, tmp_path / "job", spec, chunk_size=5, resume=True)
    fresh = run_chunked(square_rows, items, tmp_path / "fresh", spec, chunk_size=5)
    np.testing.assert_array_equal(resumed["y"], fresh["y"])
    np.testing.assert_array_equal(resumed["x"], np.arange(20.0))


def test_resume_refuses_a_different_job(tmp_path):
    run_chunked(square_rows, [1, 2], tmp_path / "job", {"job": "a"}, chunk_size=1)
    with pytest.raises(ValueError, match="different job"):
        run_chunked(square_rows, [1, 2], tmp_path / "job", {"job": "b"}, chunk_size=1, resume=True)


def test_save_and_load_table(tmp_path):
    path = save_table(tmp_path / "t", {"a": np.arange(3.0), "b": np.eye(3)}, {"model": "hopper"})
    arrays, meta = load_table(path)
    np.testing.assert_array_equal(arrays["b"], np.eye(3))
    assert meta["model"] == "hopper" and meta["columns"] == ["a", "b"]
    assert (tmp_path / "t.csv").read_text().splitlines()[0] == "a"


def test_bad_sizes():
    with pytest.raises(ValueError, match="workers"):
        executor(workers=0)
    with pytest.raises(ValueError, match="chunk size"):
        chunks([1], 0)
