"""Fault injection (slow): kill -9 a chunked job at random points and at the writes themselves,
damage every kind of file on disk, kill Dask workers, feed malformed input; every run must end in
the uninterrupted run's result, bit for bit, or in a named, one-line refusal.

The counts (kills, corruptions, inputs, identical results) are printed (``pytest -m slow -s``).
"""

import json
import logging
import os
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from stepmap.errors import DamagedFileError, InputError
from stepmap.optim.infra.store import load_table, run_chunked, save_table
from stepmap.tools.cli import main

pytestmark = pytest.mark.slow

SPEC = {"job": "fault-injection", "n": 120}
ITEMS = list(range(120))
CHUNK = 2


def work(items):
    """A deterministic chunk with float, integer and text columns (slow enough to be killed)."""
    time.sleep(0.02)
    a = np.asarray(items, dtype=float)
    return {"x": a, "y": np.sin(a) * np.exp(-a / 50.0), "k": (np.asarray(items) * 7) % 5,
            "label": np.array([f"item{i}" for i in items])}


def same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(a[k].dtype == b[k].dtype and a[k].tobytes() == b[k].tobytes() for k in a)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The uninterrupted run."""
    return run_chunked(work, ITEMS, tmp_path_factory.mktemp("reference"), SPEC, chunk_size=CHUNK)


# -- kill -9 -----------------------------------------------------------------------------------------------------
CHILD = textwrap.dedent("""
    import os, signal, sys
    from pathlib import Path
    import numpy as np
    sys.path.insert(0, {tests!r})
    from test_faults import ITEMS, SPEC, CHUNK, work
    from stepmap.optim.infra import store

    folder, resume, kill_at = Path(sys.argv[1]), sys.argv[2] == "resume", sys.argv[3]
    target, _, moment = kill_at.partition(":")

    def die():
        os.kill(os.getpid(), signal.SIGKILL)

    if moment == "replace":        # the temporary file is complete, the rename has not happened
        real_replace = os.replace
        def replace(src, dst):
            if Path(dst).name == target:
                die()
            return real_replace(src, dst)
        os.replace = replace
    elif moment == "fsync":        # the data is written to the temporary file, not yet on disk
        real_fsync = os.fsync
        def fsync(fd):
            if os.readlink(f"/proc/self/fd/{{fd}}").rsplit("/", 1)[-1].startswith("." + target):
                die()
            return real_fsync(fd)
        os.fsync = fsync
    out = store.run_chunked(work, ITEMS, folder, SPEC, chunk_size=CHUNK, resume=resume)
    np.savez(folder.parent / "result.npz", **out)
""")


def _child(tmp_path, folder, resume: bool, kill_at: str = "", delay: float | None = None):
    script = tmp_path / "child.py"
    script.write_text(CHILD.format(tests=os.path.dirname(__file__)))
    proc = subprocess.Popen([sys.executable, str(script), str(folder), "resume" if resume else "fresh", kill_at],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "STEPMAP_PROGRESS": "0"})
    if delay is not None:
        try:
            proc.wait(delay)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
    out, err = proc.communicate()
    return proc.returncode, err


COUNTS = {"kills": 0, "corruptions": 0, "inputs": 0, "identical": 0}


@pytest.mark.parametrize("kill_at", ["job.json:replace", "job.json:fsync", "chunk_00003.npz:replace", "chunk_00003.npz:fsync"])
def test_a_kill_at_a_write_then_random_kills_resume_to_the_same_result(tmp_path, reference, kill_at):
    folder = tmp_path / "job"
    rc, err = _child(tmp_path, folder, resume=False, kill_at=kill_at)
    assert rc == -signal.SIGKILL, err
    COUNTS["kills"] += 1
    rng = np.random.default_rng(sum(map(ord, kill_at)))
    for attempt in range(12):
        rc, err = _child(tmp_path, folder, resume=True, delay=float(rng.uniform(0.3, 2.5)) if attempt < 3 else None)
        if rc == 0:
            break
        assert rc == -signal.SIGKILL, err
        COUNTS["kills"] += 1
    assert rc == 0, err
    with np.load(tmp_path / "result.npz", allow_pickle=False) as data:
        resumed = {k: data[k] for k in data.files}
    assert same(resumed, reference)
    assert not list(folder.glob(".*.tmp")) and json.loads((folder / "job.json").read_text())["spec"] == SPEC
    COUNTS["identical"] += 1


# -- damaged files -------------------------------------------------------------------------------------------------
def damaged(raw: bytes, how: str) -> bytes:
    if how == "empty":
        return b""
    if how == "truncated":
        return raw[: len(raw) // 2]
    i = len(raw) // 2                      # "changed": one byte flipped in the middle
    return raw[:i] + bytes([raw[i] ^ 0x5A]) + raw[i + 1:]


DAMAGE = ("empty", "truncated", "changed")


@pytest.mark.parametrize("how", DAMAGE)
@pytest.mark.parametrize("which", ["job.json", "chunk_00000.npz", "chunk_00017.npz", "chunk_00059.npz"])
def test_a_damaged_checkpoint_is_named_and_recomputed(tmp_path, reference, caplog, which, how):
    folder = tmp_path / "job"
    run_chunked(work, ITEMS, folder, SPEC, chunk_size=CHUNK)
    path = folder / which
    path.write_bytes(damaged(path.read_bytes(), how))
    COUNTS["corruptions"] += 1
    with caplog.at_level(logging.WARNING):
        resumed = run_chunked(work, ITEMS, folder, SPEC, chunk_size=CHUNK, resume=True)
    assert str(path) in caplog.text
    assert same(resumed, reference)
    COUNTS["identical"] += 1


@pytest.mark.parametrize("how", DAMAGE)
@pytest.mark.parametrize("part", ["npz", "json", "csv"])
def test_a_damaged_table_is_named(tmp_path, part, how):
    cols = work(list(range(20)))
    base = save_table(tmp_path / "table", cols, {"what": "fault injection", "values": [1.5, None]}).with_suffix("")
    path = base.with_suffix(f".{part}")
    path.write_bytes(damaged(path.read_bytes(), how))
    COUNTS["corruptions"] += 1
    if part == "csv":                                    # for people: not read back, the table still loads
        arrays, _ = load_table(base)
        assert same(arrays, cols)
        return
    with pytest.raises(DamagedFileError, match=path.name):
        load_table(base)


@pytest.mark.parametrize("how", DAMAGE)
@pytest.mark.parametrize("part", ["npz", "json"])
def test_a_damaged_roa_cache_entry_is_recomputed(tmp_path, caplog, part, how):
    from stepmap.optim.agility.library import CycleLibrary
    from stepmap.optim.agility.roa import ROASettings

    st = ROASettings(levels=1, points=4, tol=0.5)
    lib = CycleLibrary("hopper", roa=st, cache=tmp_path)
    first = lib.add((5.0, 1.3))
    lib.estimate_roas()
    path = next(tmp_path.glob(f"roa_*.{part}"))
    path.write_bytes(damaged(path.read_bytes(), how))
    COUNTS["corruptions"] += 1
    with caplog.at_level(logging.WARNING):
        again = CycleLibrary("hopper", roa=st, cache=tmp_path)
        assert again.add((5.0, 1.3)).roa is None
    assert path.name in caplog.text
    again.estimate_roas()
    assert again.cycles[0].c == first.c and again.cycles[0].roa.bracket == first.roa.bracket
    assert CycleLibrary("hopper", roa=st, cache=tmp_path).add((5.0, 1.3)).roa is not None     # the cache is whole again
    COUNTS["identical"] += 1


# -- Dask workers ----------------------------------------------------------------------------------------------------
@pytest.fixture
def scheduler():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=0, processes=False, host="127.0.0.1", protocol="tcp://",
                                  dashboard_address=None) as cluster:
        workers = []

        def start_worker():
            p = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", cluster.scheduler_address,
                                  "--no-nanny", "--nthreads", "1", "--no-dashboard"],
                                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                 env={**os.environ, "STEPMAP_PROGRESS": "0",       # workers import this module
                                      "PYTHONPATH": os.pathsep.join([os.path.dirname(__file__), *sys.path])})
            workers.append(p)
            for _ in range(1200):                        # joined (a loaded machine: seconds)
                if len(cluster.scheduler.workers) >= sum(w.poll() is None for w in workers):
                    break
                time.sleep(0.1)
            return p

        yield cluster.scheduler_address, start_worker
        for p in workers:
            p.kill()
            p.wait()


def _kill_when_busy(proc, folder, chunks_first: int):
    """kill -9 ``proc`` once ``chunks_first`` chunks are on disk (so it dies mid-run)."""
    def watch():
        while proc.poll() is None and len(list(folder.glob("chunk_*.npz"))) < chunks_first:
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
        t.chunks_at_kill = len(list(folder.glob("chunk_*.npz")))
    t = threading.Thread(target=watch, daemon=True)
    t.start()
    return t


def test_a_killed_dask_worker_is_recovered(tmp_path, reference, scheduler):
    from stepmap.optim.infra.parallel import executor

    address, start_worker = scheduler
    victim, _ = start_worker(), start_worker()
    folder = tmp_path / "job"
    with executor(scheduler=address, timeout=60) as ex:
        watcher = _kill_when_busy(victim, folder, 10)
        out = run_chunked(work, ITEMS, folder, SPEC, executor=ex, chunk_size=CHUNK)
    watcher.join()
    assert victim.wait() == -signal.SIGKILL and watcher.chunks_at_kill < len(ITEMS) // CHUNK   # killed mid-run
    COUNTS["kills"] += 1
    assert same(out, reference)
    COUNTS["identical"] += 1


def test_every_worker_gone_ends_with_a_message_then_resumes(tmp_path, reference, scheduler):
    from stepmap.optim.infra.parallel import executor

    address, start_worker = scheduler
    only = start_worker()
    folder = tmp_path / "job"
    with executor(scheduler=address, timeout=3) as ex:
        watcher = _kill_when_busy(only, folder, 5)
        with pytest.raises(InputError, match="every worker left"):
            run_chunked(work, ITEMS, folder, SPEC, executor=ex, chunk_size=CHUNK)
    watcher.join()
    assert only.wait() == -signal.SIGKILL
    COUNTS["kills"] += 1
    assert 5 <= len(list(folder.glob("chunk_*.npz"))) < len(ITEMS) // CHUNK
    assert same(run_chunked(work, ITEMS, folder, SPEC, chunk_size=CHUNK, resume=True), reference)
    COUNTS["identical"] += 1


# -- malformed input -------------------------------------------------------------------------------------------------
GOOD = "xdot,y,theta,Pb,Pt\n5,1.3,0.3465,0,0\n"
REFUSED_CSV = {
    "duplicate column": "xdot,y,theta,Pb,Pt,y\n5,1.3,0.3465,0,0,1\n",
    "unnamed column": "xdot,y,,theta,Pb,Pt\n5,1.3,1,0.3465,0,0\n",
    "short row": GOOD + "5,1.3\n",
    "long row": GOOD + "5,1.3,0.3465,0,0,9\n",
    "nan": GOOD + "nan,1.3,0.3465,0,0\n",
    "inf": GOOD + "5,inf,0.3465,0,0\n",
    "overflow": GOOD + "5,1e400,0.3465,0,0\n",
    "empty state cell": GOOD + ",1.3,0.3465,0,0\n",
    "text": GOOD + "5,high,0.3465,0,0\n",
    "complex": GOOD + "5,1.3+2j,0.3465,0,0\n",
    "missing column": "xdot,y,theta,Pb\n5,1.3,0.3465,0\n",
    "unknown column": "xdot,y,theta,Pb,Pt,speed\n5,1.3,0.3465,0,0,1\n",
    "header only": "xdot,y,theta,Pb,Pt\n",
    "empty": "",
    "negative damping": "xdot,y,theta,Pb,Pt,c_v\n5,1.3,0.3465,0,0,-5\n",
    "nan parameter": "xdot,y,theta,Pb,Pt,k\n5,1.3,0.3465,0,0,nan\n",
    "not utf-8": b"xdot,y,theta,Pb,Pt\n5,1.3,\xff\xfe,0,0\n",
    "binary": bytes(range(256)) * 4,
    "unclosed quote": 'xdot,y,theta,Pb,Pt\n"5,1.3,0.3465,0,0\n',
}
ACCEPTED_CSV = {
    "bom": "\ufeff" + GOOD,
    "header spaces": "xdot , y,\ttheta,Pb ,Pt\n5,1.3,0.3465,0,0\n",
    "cell spaces": "xdot,y,theta,Pb,Pt\n 5 , 1.3,0.3465 ,0,0\n",
    "blank lines": "xdot,y,theta,Pb,Pt\n\n5,1.3,0.3465,0,0\n\n",
    "crlf": GOOD.replace("\n", "\r\n"),
    "empty parameter cell": "xdot,y,theta,Pb,Pt,c_v\n5,1.3,0.3465,0,0,\n",
}
REFUSED_ARGS = [
    ["step", "hopper", "--state", "xdot=5", "y=1.3", "--param", "c_v=-5"],
    ["step", "hopper", "--state", "xdot=5", "y=1.3", "--param", "c_v=nan"],
    ["step", "hopper", "--state", "xdot=5", "y=1.3", "--param", "k=1e400"],
    ["step", "hopper", "--state", "xdot=5", "y=1.3", "--param", "k=stiff"],
    ["step", "hopper", "--state", "xdot=5", "y=1.3", "--param", "spring=1"],
    ["step", "hopper", "--state", "xdot=5", "y=1.3", "--param", "k"],
    ["step", "hopper", "--state", "xdot=nan", "y=1.3"],
    ["step", "hopper", "--state", "xdot=5"],
    ["step", "hopper", "--state", "xdot=5", "y=1.3", "--control", "theta=inf"],
    ["step", "no_such_model", "--state", "xdot=5", "y=1.3"],
    ["step", "hopper", "--state", "xdot=5", "y=1.3", "--option", "switch=nowhere"],
    ["limit-cycle", "hopper", "--state", "xdot=5"],
    ["oclf", "hopper", "--fixed", "xdot=5", "y=1.3", "--state", "xdot=4.2", "y=1.48", "--alpha", "0"],
    ["oclf", "hopper", "--fixed", "xdot=5", "y=1.3", "--state", "xdot=4.2", "y=1.48", "--range", "theta=1,0"],
    ["oclf", "hopper", "--fixed", "xdot=5", "y=1.3", "--state", "xdot=4.2", "y=1.48", "--range", "theta=nan,1"],
    ["reproduce", "no-such-target"],
]


def _exit(argv):
    try:
        return main(argv)
    except SystemExit as exc:           # argparse's own refusals
        return exc.code


def test_malformed_input_is_refused_with_one_line(tmp_path, capsys):
    for name, text in REFUSED_CSV.items():
        src = tmp_path / "in.csv"
        src.write_bytes(text if isinstance(text, bytes) else text.encode())
        code = _exit(["step", "hopper", "--input", str(src), "--output", str(tmp_path / "out.csv")])
        err = capsys.readouterr().err
        assert code == 2 and len(err.strip().splitlines()) == 1 and str(src) in err, (name, err)
        assert not (tmp_path / "out.csv").exists(), name
        COUNTS["inputs"] += 1
    for argv in REFUSED_ARGS:
        code = _exit(argv + ["--out", str(tmp_path / "never")] if argv[0] == "reproduce" else argv)
        err = capsys.readouterr().err
        assert code == 2 and "Traceback" not in err and err.strip().splitlines()[-1].startswith("stepmap"), (argv, err)
        COUNTS["inputs"] += 1
    assert not (tmp_path / "never").exists()


def test_tolerated_csv_gives_the_same_steps(tmp_path, capsys):
    def steps(text):
        src, dst = tmp_path / "in.csv", tmp_path / "out.csv"
        src.write_bytes(text.encode())
        assert main(["step", "hopper", "--input", str(src), "--output", str(dst)]) == 0, capsys.readouterr().err
        lines = dst.read_text().splitlines()
        return lines[0].split(",")[5:], lines[1].split(",")[5:]

    want = steps(GOOD)
    for name, text in ACCEPTED_CSV.items():
        got = steps(text)
        if name == "empty parameter cell":
            got = (got[0][1:], got[1][1:])
        assert got == want, name
        COUNTS["inputs"] += 1
        COUNTS["identical"] += 1


def test_zz_report_counts():
    """Printed for the closing note (runs last in this module)."""
    print(f"\nfault injection: {COUNTS}")
    assert COUNTS["kills"] > 0 and COUNTS["corruptions"] > 0 and COUNTS["inputs"] > 0
