"""Fault injection (slow): kill -9 a chunked job at random points and at the writes themselves,
damage every kind of file on disk, kill Dask workers, feed malformed input, run two jobs in one
folder, SIGTERM the command, fill the disk, make folders read-only, plant files in the cache as
another user; every run must end in the uninterrupted run's result, bit for bit, or in a named,
one-line refusal.

The counts (kills, corruptions, inputs, permission cases, identical results) are printed
(``pytest -m slow -s``).
"""

import contextlib
import json
import logging
import os
import shutil
import signal
import stat
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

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


COUNTS = {"kills": 0, "corruptions": 0, "inputs": 0, "permissions": 0, "identical": 0}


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


# -- two runs in one folder, SIGTERM ------------------------------------------------------------------------------
PROBE = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from test_faults import register_probe

    if __name__ == "__main__":
        from stepmap.tools.cli import main
        register_probe()
        sys.exit(main(["reproduce", "fault-probe", *sys.argv[1:]]))
""")


def register_probe() -> None:
    """Register ``stepmap reproduce fault-probe``: the fault-injection job (60 chunks of
    :func:`slow_work`) through the command line, saving its result beside its report."""
    from stepmap.optim.infra.parallel import executor
    from stepmap.tools.reproduce import Report, renders, target

    @target("fault-probe", "a chunked job through the command line")
    def compute(ctx):
        with executor(workers=ctx.workers) as ex:
            out = run_chunked(slow_work, ITEMS, ctx.out / "chunks", {"job": "probe"}, executor=ex,
                              chunk_size=CHUNK, resume=ctx.resume)
        np.savez(ctx.out / "result.npz", **out)
        return {"rows": len(out["x"])}

    @renders("fault-probe")
    def render(data, ctx):
        return Report("fault-probe", "fault probe", f"{data['rows']} rows", data)


#: while the file named by this variable exists, the probe's chunks from item HOLD_FROM on wait
#: (the test acts on a run that is certainly still going, however loaded the machine)
HOLD, HOLD_FROM = "STEPMAP_FAULT_PROBE_HOLD", 10


def slow_work(items):
    """:func:`work`, slow, and held from item :data:`HOLD_FROM` while the hold file exists."""
    time.sleep(0.25)
    hold = os.environ.get(HOLD)
    while hold and items[0] >= HOLD_FROM and os.path.exists(hold):
        time.sleep(0.05)
    return work(items)


def _probe(tmp_path, *args, hold: Path | None = None) -> subprocess.Popen:
    """``stepmap reproduce fault-probe ARGS`` (the fault-injection job, 60 chunks) in a new
    process; with ``hold``, its chunks from item :data:`HOLD_FROM` wait while that file exists."""
    script = tmp_path / "probe.py"
    script.write_text(PROBE.format(tests=os.path.dirname(__file__)))
    env = {**os.environ, "STEPMAP_PROGRESS": "0", **({HOLD: str(hold)} if hold else {})}
    return subprocess.Popen([sys.executable, str(script), *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)


def _chunks(folder):
    return {p.name: p.stat().st_mtime_ns for p in folder.glob("chunk_*.npz")}


def _wait_for_chunks(proc, folder, n: int) -> None:
    for _ in range(3000):
        if len(_chunks(folder)) >= n or proc.poll() is not None:
            break
        time.sleep(0.1)
    assert proc.poll() is None and len(_chunks(folder)) >= n, proc.communicate()[1] if proc.poll() is not None else ""


def _result(folder) -> dict:
    with np.load(folder / "result.npz", allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


def test_two_runs_in_one_folder_the_second_exits_2_and_nothing_is_lost(tmp_path, reference):
    """The second run's start-up deleted the first one's chunks and temporary files and the first
    exited 1 (FileNotFoundError): now the second exits 2 naming the folder and the first's PID,
    with or without --resume, and the first ends in the uninterrupted result."""
    out, hold = tmp_path / "out", tmp_path / "hold"
    chunks = out / "fault-probe" / "chunks"
    hold.touch()
    first = _probe(tmp_path, "--out", out, "--workers", "2", hold=hold)
    _wait_for_chunks(first, chunks, 3)
    for extra in ([], ["--resume"], ["--workers", "1"]):
        before = _chunks(chunks)
        second = _probe(tmp_path, "--out", out, *extra)
        _, err = second.communicate(timeout=600)
        assert second.returncode == 2 and len(err.strip().splitlines()) == 1, err
        assert f"{out / 'fault-probe'} is in use" in err and f"PID {first.pid}" in err, err
        assert before.items() <= _chunks(chunks).items()           # nothing of the first run deleted or rewritten
        COUNTS["inputs"] += 1
    from stepmap.files import FolderInUseError

    with pytest.raises(FolderInUseError, match=f"PID {first.pid}"):    # and through the API
        run_chunked(work, ITEMS, chunks, {"job": "probe"}, chunk_size=CHUNK)
    assert first.poll() is None                                    # held all along: the refusals met a running job
    hold.unlink()
    _, err = first.communicate(timeout=900)
    assert first.returncode == 0, err
    assert same(_result(out / "fault-probe"), reference)
    assert not list((out / "fault-probe").rglob(".stepmap.lock"))
    COUNTS["identical"] += 1


def _descendants(pid: int) -> set[int]:
    """Every live process below ``pid`` (from /proc)."""
    parents = {}
    for status in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = status.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parents[int(status.parent.name)] = int(fields[1])
    found, todo = set(), [pid]
    while todo:
        p = todo.pop()
        kids = {c for c, parent in parents.items() if parent == p}
        todo += list(kids - found)
        found |= kids
    return found


def _running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def test_sigterm_ends_the_workers_and_the_resume_is_identical(tmp_path, reference):
    """SIGTERM to the command left its worker processes and the resource tracker running; they
    wrote chunks after the parent died and then idled."""
    out, hold = tmp_path / "out", tmp_path / "hold"
    chunks = out / "fault-probe" / "chunks"
    hold.touch()
    proc = _probe(tmp_path, "--out", out, "--workers", "2", hold=hold)
    _wait_for_chunks(proc, chunks, 4)
    below = _descendants(proc.pid)
    assert len(below) >= 3, below                     # two workers and the multiprocessing resource tracker
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert err.strip().splitlines()[-1] == ("stepmap reproduce: terminated (SIGTERM) (finished chunks are kept: "
                                            "rerun with --resume)") and "Traceback" not in err, err
    for _ in range(300):
        if not any(_running(p) for p in below):
            break
        time.sleep(0.1)
    assert not [p for p in below if _running(p)], "orphan processes after SIGTERM"
    after = _chunks(chunks)
    time.sleep(2.0)
    assert _chunks(chunks) == after                  # nobody writes chunks any more
    COUNTS["kills"] += 1
    hold.unlink()
    resumed = _probe(tmp_path, "--out", out, "--workers", "2", "--resume")
    _, err = resumed.communicate(timeout=900)
    assert resumed.returncode == 0, err
    assert same(_result(out / "fault-probe"), reference)
    assert after.items() <= _chunks(chunks).items()  # the finished chunks were kept, not recomputed
    COUNTS["identical"] += 1


BALL = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from toy_models import kicked_ball_declaration

    def build():
        return kicked_ball_declaration({name!r}, e={e!r}).builder.freeze()
""")


def _ball(folder: Path, name: str = "ball30", e: float = 0.6) -> Path:
    path = folder / f"{name}.py"
    path.write_text(BALL.format(tests=os.path.dirname(__file__), name=name, e=e))
    return path


def test_codegen_runs_into_one_folder_at_once_keep_both_models(tmp_path):
    """`stepmap codegen a.py --out G` and `codegen b.py --out G` at once: MANIFEST.json ended with
    one model in 2 of 6 trials."""
    a, b = _ball(tmp_path, "ball_a", 0.6), _ball(tmp_path, "ball_b", 0.5)
    for trial in range(3):
        out = tmp_path / f"G{trial}"
        procs = [subprocess.Popen([sys.executable, "-m", "stepmap.tools.cli", "codegen", str(src), "--out", str(out)],
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for src in (a, b)]
        errs = [p.communicate(timeout=600)[1] for p in procs]
        assert [p.returncode for p in procs] == [0, 0], errs
        assert sorted(json.loads((out / "MANIFEST.json").read_text())["models"]) == ["ball_a", "ball_b"]
        assert sorted(p.name for p in out.iterdir()) == ["MANIFEST.json", "ball_a.py", "ball_b.py"]
        COUNTS["identical"] += 1


# -- a full disk, a read-only folder ---------------------------------------------------------------------------------
@contextlib.contextmanager
def small_disk(folder: Path, prepare=None, fill: bool = True, read_only: bool = False):
    """``folder`` on a 1 MB tmpfs (root), with ``prepare(folder)`` run first, then filled to the
    last byte or remounted read-only.  Without root (or ``mount``) the same faults are raised at
    the write layer instead: ``os.fsync`` of a file under ``folder`` fails with ENOSPC, and
    ``os.open`` of a new file under it with EROFS."""
    import errno

    folder.mkdir(parents=True, exist_ok=True)
    mounted = os.geteuid() == 0 and shutil.which("mount") and subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=1m,mode=0755", "tmpfs", str(folder)], capture_output=True).returncode == 0
    if prepare is not None:
        prepare(folder)
    if not mounted:
        real_fsync, real_open = os.fsync, os.open

        def under(path) -> bool:
            return str(path).startswith(str(folder) + os.sep)

        def fsync(fd):
            if fill and under(os.readlink(f"/proc/self/fd/{fd}")):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            return real_fsync(fd)

        def open_(path, flags, *a, **k):
            if read_only and flags & os.O_CREAT and under(os.path.abspath(path)):
                raise OSError(errno.EROFS, os.strerror(errno.EROFS), path)
            return real_open(path, flags, *a, **k)

        os.fsync, os.open = fsync, open_
        try:
            yield folder
        finally:
            os.fsync, os.open = real_fsync, real_open
        return
    try:
        if read_only:
            subprocess.run(["mount", "-o", "remount,ro", str(folder)], check=True)
        elif fill:
            with open(folder / ".filler", "wb", buffering=0) as fh:    # unbuffered: closing it flushes nothing
                try:
                    while True:
                        fh.write(b"\0" * 4096)
                except OSError as exc:
                    assert exc.errno == errno.ENOSPC
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=True)


def _refused(code, err, *needles):
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for n in needles:
        assert str(n) in err, (n, err)


def _visible(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name != ".filler")


def test_a_full_disk_is_one_line_naming_the_file_and_leaves_no_part(tmp_path, capsys, monkeypatch):
    """A full disk under `reproduce --out`, `codegen --out`, `step --output` and built-in codegen
    was an internal error; built-in codegen left a truncated module."""
    from stepmap.tools import reproduce

    reproduce.load_targets()
    register_probe()
    ball = _ball(tmp_path)
    src = tmp_path / "in.csv"
    src.write_text(GOOD * 1 + "5,1.3,0.3465,0,0\n" * 200)

    def previous(folder):
        (folder / "B").mkdir()
        (folder / "B" / "compass_gait.py").write_text("# the previous module\n")

    try:
        with small_disk(tmp_path / "disk", prepare=previous) as disk:
            cases = {
                "reproduce --out": (["reproduce", "fault-probe", "--out", disk / "out", "--workers", "1"],
                                    disk / "out" / "fault-probe" / "chunks" / "job.json"),
                "codegen --out": (["codegen", str(ball), "--out", disk / "G"], disk / "G" / "ball30.py"),
                "step --output": (["step", "hopper", "--input", src, "--output", disk / "steps.csv"], disk / "steps.csv"),
                "built-in codegen": (["codegen", "--model", "compass_gait", "--out", disk / "B"],
                                     disk / "B" / "compass_gait.py"),
            }
            for name, (argv, path) in cases.items():
                code = main([str(a) for a in argv])
                _refused(code, capsys.readouterr().err, path, "no space left")
                assert not list(disk.rglob(".*.tmp")), name                   # no part of a file left behind
                COUNTS["inputs"] += 1
            assert (disk / "B" / "compass_gait.py").read_text() == "# the previous module\n"
            assert not (disk / "G" / "ball30.py").exists() and not (disk / "steps.csv").exists()
    finally:
        reproduce.REGISTRY.pop("fault-probe", None)


def test_a_read_only_folder_is_one_line_naming_it(tmp_path, capsys, monkeypatch):
    """A read-only `codegen --out` and a read-only cache with a user model were internal errors."""
    ball = _ball(tmp_path)

    def existing(folder):
        (folder / "G").mkdir()
        (folder / "cache").mkdir(mode=0o700)

    with small_disk(tmp_path / "disk", prepare=existing, fill=False, read_only=True) as disk:
        monkeypatch.setenv("STEPMAP_JIT", "0")
        code = main(["codegen", str(ball), "--out", str(disk / "G")])
        _refused(code, capsys.readouterr().err, disk / "G", "read-only")
        monkeypatch.setenv("STEPMAP_CACHE", str(disk / "cache"))
        code = main(["step", str(ball), "--state", "v=2", "--control", "P=0.5"])
        _refused(code, capsys.readouterr().err, disk / "cache", "read-only")
        COUNTS["inputs"] += 2


# -- another user's files ------------------------------------------------------------------------------------------
#: a library whose constructor leaves a marker file when it is loaded (``marker`` is a C string literal)
PLANTED = "#include <stdio.h>\n__attribute__((constructor)) static void planted(void) {{ FILE *f = fopen({marker}, \"w\"); if (f) fclose(f); }}\nint cube(void) {{ return 0; }}\n"


@pytest.mark.skipif(not (shutil.which("gcc") or shutil.which("cc")), reason="needs a C compiler")
def test_libraries_planted_in_the_cache_by_another_user_are_never_loaded(tmp_path, shared_tmp):
    """A .so planted in a shared STEPMAP_CACHE by another user, with its own .sha256, was loaded
    and its constructor ran."""
    from other_user import NOBODY, shell_as

    cache, marker = shared_tmp / "cache", shared_tmp / "constructor-ran"
    ball = _ball(shared_tmp)
    # foreground: the first step leaves its compiled library in the cache before it exits
    env = {**os.environ, "STEPMAP_CACHE": str(cache), "STEPMAP_JIT": "1", "STEPMAP_COMPILE": "foreground"}
    step = [sys.executable, "-m", "stepmap.tools.cli", "step", str(ball), "--state", "v=2", "--control", "P=0.5"]
    first = subprocess.run(step, env=env, capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    libraries = sorted(cache.glob("ball30_*.so"))
    assert libraries and stat.S_IMODE(cache.stat().st_mode) == 0o700
    (shared_tmp / "planted.c").write_text(PLANTED.format(marker=json.dumps(str(marker))))
    subprocess.run([shutil.which("gcc") or shutil.which("cc"), "-shared", "-fPIC", "-Werror", str(shared_tmp / "planted.c"),
                    "-o", str(shared_tmp / "planted.so")], check=True)
    subprocess.run([sys.executable, "-c", f"import ctypes; ctypes.CDLL({str(shared_tmp / 'planted.so')!r})"], check=True)
    assert marker.exists()                        # the planted library is potent: loading it leaves the marker
    marker.unlink()
    for lib in libraries:                         # the cache was shared: another user replaces every library
        lib.unlink()
        Path(f"{lib}.sha256").unlink()
    os.chmod(cache, 0o1777)
    shell_as(NOBODY, "; ".join(f"cp {shared_tmp / 'planted.so'} {lib}; sha256sum {lib} | cut -d' ' -f1 > {lib}.sha256"
                               for lib in libraries))
    assert libraries[0].stat().st_uid == NOBODY
    shared = subprocess.run(step, env=env, capture_output=True, text=True)
    _refused(shared.returncode, shared.stderr, cache, "writable by group and others")
    os.chmod(cache, 0o700)                        # made private again, the planted files still inside
    private = subprocess.run(step, env=env, capture_output=True, text=True)
    _refused(private.returncode, private.stderr, "belongs to", f"uid {NOBODY}", ".so")
    assert not marker.exists()                   # no planted constructor ever ran
    COUNTS["permissions"] += 2


def test_another_user_meets_a_cache_that_is_not_theirs(shared_tmp):
    """As another user: root's cache, a cache whose models/ cannot be written, a hash file root
    wrote into the user's cache (a PermissionError), an --out the user may not write to; each is
    one line naming the path (they were tracebacks)."""
    from other_user import NOBODY, stepmap_as

    ball = _ball(shared_tmp)
    step = ["step", str(ball), "--state", "v=2", "--control", "P=0.5"]
    env = {**os.environ, "STEPMAP_JIT": "0"}
    roots = shared_tmp / "root-cache"
    roots.mkdir(mode=0o755)
    res = stepmap_as(NOBODY, step, env={**env, "STEPMAP_CACHE": str(roots)})
    _refused(res.returncode, res.stderr, roots, "belongs to user root")
    mine = shared_tmp / "nobody-cache"
    (mine / "models").mkdir(parents=True)
    for d in (mine, mine / "models"):
        os.chown(d, NOBODY, NOBODY)
        os.chmod(d, 0o700)
    os.chmod(mine / "models", 0o500)              # a cache that cannot be written
    res = stepmap_as(NOBODY, step, env={**env, "STEPMAP_CACHE": str(mine)})
    _refused(res.returncode, res.stderr, mine / "models", "permission denied")
    os.chmod(mine / "models", 0o700)
    assert stepmap_as(NOBODY, step, env={**env, "STEPMAP_CACHE": str(mine)}).returncode == 0
    digest = next((mine / "models").glob("*.py.sha256"))
    os.chown(digest, 0, 0)                        # written by another user (root), unreadable to this one
    os.chmod(digest, 0o600)
    res = stepmap_as(NOBODY, step, env={**env, "STEPMAP_CACHE": str(mine)})
    _refused(res.returncode, res.stderr, digest, "belongs to user root")
    out = shared_tmp / "root-out"
    out.mkdir(mode=0o755)
    res = stepmap_as(NOBODY, ["codegen", str(ball), "--out", str(out)], env=env)
    _refused(res.returncode, res.stderr, out, "permission denied")
    COUNTS["permissions"] += 4


# -- a large CSV ----------------------------------------------------------------------------------------------------
RSS_CHILD = textwrap.dedent("""
    import resource, sys
    from stepmap.tools.cli import main
    code = main(sys.argv[1:])
    print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)
    sys.exit(code)
""")


def test_a_large_csv_is_stepped_in_constant_memory(tmp_path):
    """`stepmap step --input` of a 200 MB CSV (6.45 M rows) peaked at 5.35 GB, 27 times the file:
    it streams now.  A 40 MB file (1.3 M rows) read whole would peak near 1 GB; streamed it stays
    under 300 MB (the interpreter, CasADi and the compiled step).  The hopper is dropped from
    below the ground (y < 0: no touchdown, the quickest failure), so the test measures the reading
    and writing more than the integration."""
    src, dst = tmp_path / "big.csv", tmp_path / "out.csv"
    row = "5.1250,-1.3000,0.34650,0.0,0.0\n"                    # 31 bytes
    with open(src, "w") as fh:
        fh.write("xdot,y,theta,Pb,Pt\n")
        block = row * 100_000
        while fh.tell() < 40_000_000:
            fh.write(block)
    rows = (src.stat().st_size - len("xdot,y,theta,Pb,Pt\n")) // len(row)
    script = tmp_path / "rss.py"
    script.write_text(RSS_CHILD)
    res = subprocess.run([sys.executable, str(script), "step", "hopper", "--input", str(src), "--output", str(dst)],
                         capture_output=True, text=True, env={**os.environ, "STEPMAP_PROGRESS": "0"})
    assert res.returncode == 0, res.stderr[-2000:]
    peak_mb = int(res.stderr.strip().splitlines()[-1]) / 1024
    print(f"\n{src.stat().st_size / 1e6:.0f} MB CSV ({rows} rows): peak RSS {peak_mb:.0f} MB")
    assert res.stdout.startswith(f"{rows} steps") and peak_mb < 300
    with open(dst) as fh:
        header, first = fh.readline(), fh.readline()
    assert header.startswith("xdot,y,theta,Pb,Pt,next_xdot") and ",NO_TOUCHDOWN," in first
    COUNTS["inputs"] += 1


def test_zz_report_counts():
    """Printed for the closing note (runs last in this module)."""
    print(f"\nfault injection: {COUNTS}")
    assert COUNTS["kills"] > 0 and COUNTS["corruptions"] > 0 and COUNTS["inputs"] > 0
