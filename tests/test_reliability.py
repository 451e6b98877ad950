"""Nothing lost, nothing silent: one test per way a kill, a damaged file, a cluster or bad input
used to lose work or give a wrong answer without a word (each failed before the fix)."""

import contextlib
import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import numpy as np
import pytest

from stepmap.errors import DamagedFileError, InputError
from stepmap.optim.infra import store
from stepmap.optim.infra.parallel import SerialExecutor, executor
from stepmap.optim.infra.store import load_table, run_chunked, save_table
from stepmap.tools.cli import main

SPEC = {"job": "squares"}


def squares(items):
    a = np.asarray(items, dtype=float)
    return {"x": a, "y": np.sqrt(a) * np.pi}


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# -- 1. a kill at the wrong moment, a damaged checkpoint --------------------------------------------------
def test_an_empty_job_description_is_named_and_the_chunks_are_kept(tmp_path, caplog):
    """A kill while job.json was rewritten in place left it empty: every later run failed with an
    unnamed JSONDecodeError and every finished chunk was stranded."""
    folder = tmp_path / "job"
    fresh = run_chunked(squares, list(range(10)), folder, SPEC, chunk_size=3)
    stamps = {p.name: p.stat().st_mtime_ns for p in folder.glob("chunk_*.npz")}
    (folder / "job.json").write_text("")
    with caplog.at_level(logging.WARNING):
        resumed = run_chunked(squares, list(range(10)), folder, SPEC, chunk_size=3, resume=True)
    assert "job.json" in caplog.text
    assert stamps == {p.name: p.stat().st_mtime_ns for p in folder.glob("chunk_*.npz")}   # none redone
    for k in fresh:
        assert resumed[k].tobytes() == fresh[k].tobytes()
    assert json.loads((folder / "job.json").read_text())["key"] == store.job_key(SPEC)


@pytest.mark.parametrize("damage", ["empty", "truncated", "changed"])
def test_a_damaged_chunk_is_named_and_recomputed(tmp_path, caplog, damage):
    """A damaged chunk gave a BadZipFile traceback that did not name the file."""
    folder = tmp_path / "job"
    fresh = run_chunked(squares, list(range(10)), folder, SPEC, chunk_size=3)
    chunk = folder / "chunk_00001.npz"
    raw = chunk.read_bytes()
    chunk.write_bytes({"empty": b"", "truncated": raw[: len(raw) // 2],
                       "changed": raw.replace(np.float64(3.0).tobytes(), np.float64(3.5).tobytes())}[damage])
    with caplog.at_level(logging.WARNING):
        resumed = run_chunked(squares, list(range(10)), folder, SPEC, chunk_size=3, resume=True)
    assert str(chunk) in caplog.text
    for k in fresh:
        assert resumed[k].tobytes() == fresh[k].tobytes()


def test_a_chunk_of_another_job_is_refused_with_the_reason(tmp_path):
    folder = tmp_path / "job"
    run_chunked(squares, list(range(4)), folder, SPEC, chunk_size=2)
    (folder / "job.json").write_text("")                       # damaged, so only the chunk can tell
    with pytest.raises(InputError, match="different job"):
        run_chunked(squares, list(range(4)), folder, {"job": "other"}, chunk_size=2, resume=True)


@pytest.mark.parametrize("part", ["npz", "json"])
def test_a_damaged_table_names_the_file(tmp_path, part):
    path = save_table(tmp_path / "t", {"a": np.arange(5.0)}, {"what": "test"}).with_suffix("")
    target = path.with_suffix(f".{part}")
    target.write_bytes(target.read_bytes()[:-7])
    with pytest.raises(DamagedFileError, match=str(target.name)):
        load_table(path)


def test_a_damaged_roa_cache_entry_is_recomputed(tmp_path, caplog):
    """A damaged ROA cache entry gave KeyError: 'bracket'."""
    from stepmap.optim.agility.library import CycleLibrary
    from stepmap.optim.agility.roa import ROASettings

    st = ROASettings(levels=1, points=4, tol=0.5)
    lib = CycleLibrary("hopper", roa=st, cache=tmp_path)
    first = lib.add((5.0, 1.3))
    lib.estimate_roas()
    entry = next(tmp_path.glob("roa_*.json"))
    entry.write_text(json.dumps({k: v for k, v in json.loads(entry.read_text()).items() if k != "bracket"}))
    with caplog.at_level(logging.WARNING):
        again = CycleLibrary("hopper", roa=st, cache=tmp_path).add((5.0, 1.3))
    assert "roa_" in caplog.text and again.roa is None                 # named, and left to be recomputed
    lib2 = CycleLibrary("hopper", roa=st, cache=tmp_path)
    lib2.add((5.0, 1.3))
    assert lib2.estimate_roas()[0].c == first.c


def test_writes_are_atomic(tmp_path):
    """A failure half-way through a write leaves the old file, and no temporary file."""
    target = tmp_path / "out.txt"
    target.write_text("old\n")
    with pytest.raises(RuntimeError):
        with store.atomic_file(target, "w") as fh:
            fh.write("new, half")
            raise RuntimeError("killed")
    assert target.read_text() == "old\n" and sorted(p.name for p in tmp_path.iterdir()) == ["out.txt"]


def test_json_is_strict():
    text = store.dumps({"a": float("nan"), "b": np.array([1.0, np.inf]), "c": np.float64(-np.inf), "d": 2})
    assert json.loads(text, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}")) == \
        {"a": None, "b": [1.0, None], "c": None, "d": 2}


# -- 2. a damaged compiled library -------------------------------------------------------------------------
COMPILED = textwrap.dedent("""
    import casadi as ca
    from stepmap.optim.core.compile import native
    x = ca.SX.sym("x")
    print(float(native([ca.Function("cube", [x], [x ** 3])], "faulttest")["cube"](2.0)[0][0]))
""")


def _compiled_in_subprocess(cache):
    env = {**os.environ, "STEPMAP_CACHE": str(cache), "STEPMAP_JIT": "1"}
    return subprocess.run([sys.executable, "-c", COMPILED], env=env, capture_output=True, text=True)


@pytest.mark.skipif(not (shutil.which("gcc") or shutil.which("cc")), reason="needs a C compiler")
@pytest.mark.parametrize("damage", ["truncated", "empty", "changed"])
def test_a_damaged_compiled_library_is_rebuilt(tmp_path, damage):
    """A truncated library crashed the process with a bus error, an empty one gave a misleading
    CasADi traceback, a changed one was loaded silently.  Each is loaded in a fresh process (a
    library a process has loaded must not change under it)."""
    first = _compiled_in_subprocess(tmp_path)
    assert first.returncode == 0 and float(first.stdout) == 8.0, first.stderr
    lib = next(tmp_path.glob("faulttest_*.so"))
    raw = lib.read_bytes()
    lib.unlink()
    lib.write_bytes({"truncated": raw[: len(raw) // 3], "empty": b"",
                     "changed": raw[:4000] + bytes([raw[4000] ^ 0xFF]) + raw[4001:]}[damage])
    again = _compiled_in_subprocess(tmp_path)
    assert again.returncode == 0 and float(again.stdout) == 8.0, again.stderr
    assert str(lib) in again.stderr and "rebuilding" in again.stderr
    assert lib.read_bytes() == raw


@pytest.mark.skipif(not (shutil.which("gcc") or shutil.which("cc")), reason="needs a C compiler")
def test_the_optimisation_level_is_part_of_a_librarys_cache_key(tmp_path, monkeypatch):
    """A library built at -O1 is not loaded when -O3 is asked for (the step Jacobians moved from
    -O1 to -O3, and a cache from before kept serving the slower build)."""
    import casadi as ca
    from stepmap.optim.core import compile as C

    monkeypatch.setenv("STEPMAP_CACHE", str(tmp_path))
    monkeypatch.setenv("STEPMAP_JIT", "1")
    x = ca.SX.sym("x")
    f = [ca.Function("square", [x], [x ** 2])]
    slow, fast = C.library(f, "optlevel", opt="-O1"), C.library(f, "optlevel", opt="-O3")
    assert slow is not None and fast is not None and slow != fast
    assert C.library(f, "optlevel", opt="-O1") == slow
    assert sorted(p.name for p in tmp_path.glob("optlevel_*.so")) == sorted([slow.name, fast.name])


@pytest.mark.skipif(not (shutil.which("gcc") or shutil.which("cc")), reason="needs a C compiler")
def test_an_nlps_library_is_keyed_by_its_functions_not_by_the_iteration_options(tmp_path, monkeypatch):
    """Every IPOPT option was part of an NLP library's key: each max_iter, tol or print_level
    compiled the same C again (a hopper OCLF's 22 s).  Solvers that differ only in such options
    share one library and keep their own options (the capped one stops at its limit, the other
    reaches the closed-form minimiser); a limited-memory Hessian is other C (no nlp_hess_l)."""
    import casadi as ca
    from stepmap.optim.core import compile as C

    monkeypatch.setenv("STEPMAP_CACHE", str(tmp_path))
    monkeypatch.setenv("STEPMAP_JIT", "1")
    built = []
    real = C._compile

    def counting(source, lib, *args, **kw):
        built.append(lib.name)
        real(source, lib, *args, **kw)

    monkeypatch.setattr(C, "_compile", counting)
    x, p = ca.MX.sym("x", 2), ca.MX.sym("p")
    nlp = {"x": x, "p": p, "f": (x[0] - p) ** 2 + 3 * (x[1] - 2 * p) ** 2 + x[0] ** 4, "g": x[0] + x[1]}
    quiet = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"}
    capped = C.compiled_nlpsol("a", "ipopt", nlp, {**quiet, "ipopt.max_iter": 0}, "nlpkey")
    tight = C.compiled_nlpsol("b", "ipopt", nlp, {**quiet, "ipopt.tol": 1e-12, "ipopt.print_level": 1}, "nlpkey")
    assert len(built) == 1 and [q.name for q in tmp_path.glob("nlpkey_*.so")] == built
    capped(x0=[3.0, 3.0], p=0.0, lbg=-10, ubg=10)
    assert capped.stats()["return_status"] == "Maximum_Iterations_Exceeded"
    sol = tight(x0=[3.0, 3.0], p=0.0, lbg=-10, ubg=10)
    assert tight.stats()["return_status"] == "Solve_Succeeded"
    np.testing.assert_allclose(sol["x"].full().ravel(), 0.0, atol=1e-8)         # p = 0: the minimiser is 0
    C.compiled_nlpsol("c", "ipopt", nlp, {**quiet, "ipopt.hessian_approximation": "limited-memory"}, "nlpkey")
    assert len(built) == 2 and len(set(built)) == 2


@pytest.mark.skipif(not (shutil.which("gcc") or shutil.which("cc")), reason="needs a C compiler")
def test_solvers_of_one_c_wait_for_one_background_build(tmp_path, monkeypatch):
    """Compiled in the background (the OCLF's default), a second solver of the same C with other
    options started a second gcc while the first was still compiling; it waits for that one and
    then loads the library with its own options."""
    import casadi as ca
    from stepmap.optim.core import compile as C

    monkeypatch.setenv("STEPMAP_CACHE", str(tmp_path))
    monkeypatch.setenv("STEPMAP_JIT", "1")
    monkeypatch.setenv("STEPMAP_COMPILE", "background")
    started = []

    class Counted(C.BackgroundBuild):
        def __init__(self, *args, **kw):
            started.append(args[1].name)
            super().__init__(*args, **kw)

    monkeypatch.setattr(C, "BackgroundBuild", Counted)
    x = ca.MX.sym("x", 2)
    nlp = {"x": x, "f": (x[0] - 1) ** 2 + (x[1] + 2) ** 2 + x[0] ** 4 / 10}
    quiet = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"}
    capped, tight = (C.compiled_nlpsol(n, "ipopt", nlp, {**quiet, **o}, "nlpwait", background=True)
                     for n, o in (("a", {"ipopt.max_iter": 0}), ("b", {"ipopt.tol": 1e-12})))
    capped.wait()
    tight.wait()
    assert len(started) == 1 and capped.compiled and tight.compiled
    assert [q.name for q in tmp_path.glob("nlpwait_*.so")] == started
    capped(x0=[0.0, 0.0])
    sol = tight(x0=[0.0, 0.0])
    assert capped.stats()["return_status"] == "Maximum_Iterations_Exceeded"
    assert tight.stats()["return_status"] == "Solve_Succeeded"
    # the minimiser: x1 = -2 and 2 (x0 - 1) + 0.4 x0^3 = 0
    x0 = sol["x"].full().ravel()
    np.testing.assert_allclose([2 * (x0[0] - 1) + 0.4 * x0[0] ** 3, x0[1]], [0.0, -2.0], atol=1e-9)


def test_a_given_hessian_is_part_of_an_nlps_library_key():
    """The options were keyed by their text, and two ``hess_lag`` functions of one signature
    (the planner's, with and without reuse) print alike: the second would have loaded the
    first's C.  The key reads the functions themselves."""
    import casadi as ca
    from stepmap.optim.core.compile import nlp_library_key

    x, p, lam_f, lam_g = ca.MX.sym("x", 2), ca.MX.sym("p"), ca.MX.sym("lam_f"), ca.MX.sym("lam_g")
    nlp = {"x": x, "p": p, "f": p * ca.sumsqr(x), "g": x[0] + x[1]}
    hessians = [ca.Function("hess_lag", [x, p, lam_f, lam_g], [ca.triu(scale * lam_f * p * ca.MX.eye(2))],
                            ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]) for scale in (2.0, 3.0)]
    assert str(hessians[0]) == str(hessians[1])
    keys = {nlp_library_key(ca.nlpsol("s", "sqpmethod", nlp, {"hess_lag": h, "print_time": False}), "sqpmethod",
                            "-O1") for h in hessians}
    assert len(keys) == 2


def test_a_library_that_stays_damaged_fails_naming_the_file_and_the_cache(tmp_path, monkeypatch):
    from stepmap.optim.core import compile as C

    monkeypatch.setenv("STEPMAP_CACHE", str(tmp_path))
    lib = tmp_path / "broken.so"
    lib.write_bytes(b"not a library")

    def rebuild():
        lib.write_bytes(b"still not a library")
        C.record_library_hash(lib)
        return True

    with pytest.raises(C.CompiledLibraryError, match="broken.so") as err:
        C.load_verified(lib, lambda path: C.ca.external("f", str(path)), rebuild)
    assert str(tmp_path) in str(err.value) and "STEPMAP_CACHE" in str(err.value)


# -- 3. Dask: relative paths, no scheduler, no workers --------------------------------------------------------
class Recording(SerialExecutor):
    def map(self, fn, items, desc=""):
        self.items = list(items)
        return super().map(fn, items, desc)


def test_chunk_paths_are_absolute_before_tasks_leave(tmp_path, monkeypatch):
    """Workers resolved the default relative --out against their own working directory."""
    monkeypatch.chdir(tmp_path)
    ex = Recording()
    run_chunked(squares, [1, 2, 3], "relative/out", SPEC, executor=ex, chunk_size=2)
    assert all(Path(task.path).is_absolute() for task in ex.items)


def test_an_unreachable_scheduler_is_a_user_error():
    before = set(threading.enumerate())
    with pytest.raises(InputError, match="127.0.0.1:1"):
        executor(scheduler="tcp://127.0.0.1:1", timeout=1)
    assert set(threading.enumerate()) <= before          # no Dask event-loop thread left behind


def test_something_else_on_the_port_is_a_user_error():
    """A proxy answering on the port led to 'Unable to allocate 3.07 EiB'."""
    import socket
    import threading

    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(4)

    def answer():
        while True:
            try:
                conn, _ = srv.accept()
            except OSError:
                return
            conn.recv(64)
            conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n" * 64)
            conn.close()

    threading.Thread(target=answer, daemon=True).start()
    try:
        with pytest.raises(InputError, match="not a Dask scheduler|no Dask scheduler"):
            executor(scheduler=f"tcp://127.0.0.1:{srv.getsockname()[1]}", timeout=2)
    finally:
        srv.close()


@contextlib.contextmanager
def scheduler_without_workers():
    """The address of a Dask scheduler with no worker, served on an event loop in a thread of its
    own that is waited for as long as it takes (LocalCluster gives its loop 10 s to start, which a
    loaded machine once missed)."""
    import asyncio
    import queue
    import threading

    distributed = pytest.importorskip("distributed")
    started: queue.Queue = queue.Queue()

    async def serve():
        try:
            stop = asyncio.Event()
            async with distributed.Scheduler(host="127.0.0.1", port=0, dashboard=False) as scheduler:
                started.put((scheduler.address, asyncio.get_running_loop(), stop))
                await stop.wait()
        except BaseException as exc:
            started.put(exc)
            raise

    thread = threading.Thread(target=asyncio.run, args=(serve(),), name="test scheduler", daemon=True)
    thread.start()
    answer = started.get()
    if isinstance(answer, BaseException):
        raise answer
    address, loop, stop = answer
    try:
        yield address
    finally:
        loop.call_soon_threadsafe(stop.set)
        thread.join()


def test_a_scheduler_without_workers_is_a_user_error():
    """No worker joins within the timeout (1 s); the scheduler may take as long as it needs to
    answer (connect_timeout), so a slow machine cannot turn this into "no scheduler answered"."""
    before = {t.ident for t in threading.enumerate()}
    with scheduler_without_workers() as address:
        with pytest.raises(InputError, match="no worker joined within 1 s") as err:
            executor(scheduler=address, timeout=1, connect_timeout=600)
        assert "\n" not in str(err.value) and address in str(err.value)
        # the check ran on its own loop: no Dask event-loop thread is left behind
        assert {t.name for t in threading.enumerate() if t.ident not in before} == {"test scheduler"}


def test_what_a_worker_returns_is_checked(tmp_path):
    def other_columns(items):
        return {"x" if items[0] == 1 else "z": np.zeros(len(items))}

    with pytest.raises(RuntimeError, match="columns"):
        run_chunked(other_columns, [1, 2, 3], tmp_path / "j", SPEC, chunk_size=2)


# -- 4. inputs that bypassed validation -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def hopper():
    from stepmap.optim.core.step_map import step_map

    return step_map("hopper")


def test_vector_and_batch_parameters_are_range_checked(hopper):
    """c_v = -5 was refused by name but 'succeeded' as a vector or a batch column."""
    m = hopper.model
    p = m.parameter_vector()
    p[m.parameter_names.index("c_v")] = -5.0
    x, u = [5.0, 1.3], [0.3465, 0.0, 0.0]
    with pytest.raises(InputError, match="c_v"):
        hopper(x, u, p)
    P = np.repeat(m.parameter_vector()[None], 3, axis=0)
    P[2] = p
    with pytest.raises(InputError, match=r"c_v = -5.0 \(row 2\)"):
        hopper.batch(np.tile(x, (3, 1)), np.tile(u, (3, 1)), P)


def test_complex_input_is_refused(hopper):
    """Complex input dropped its imaginary part with only a warning."""
    with pytest.raises(InputError, match="complex"):
        hopper([5.0 + 1j, 1.3], [0.3465, 0.0, 0.0])
    with pytest.raises(InputError, match="complex"):
        hopper.batch(np.array([[5.0, 1.3]]), np.array([[0.3465, 0.0, 0.0j]]))
    with pytest.raises(InputError, match="real"):
        hopper({"xdot": 5.0 + 0j, "y": 1.3}, {"theta": 0.3465, "Pb": 0, "Pt": 0})


def _csv(tmp_path, text, name="in.csv"):
    path = tmp_path / name
    path.write_bytes(text.encode("utf-8") if isinstance(text, str) else text)
    return path


def test_csv_parameters_are_range_checked(tmp_path, capsys):
    src = _csv(tmp_path, "xdot,y,theta,Pb,Pt,c_v\n5,1.3,0.3465,0,0,0.5\n5,1.3,0.3465,0,0,-5\n")
    code, _, err = run(capsys, "step", "hopper", "--input", str(src), "--output", str(tmp_path / "o.csv"))
    assert code == 2 and "c_v" in err and "line 3" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o.csv").exists()


def test_a_duplicate_csv_column_is_refused(tmp_path, capsys):
    """A duplicate column silently took the last value."""
    src = _csv(tmp_path, "xdot,y,theta,Pb,Pt,xdot\n5,1.3,0.3465,0,0,6\n")
    code, _, err = run(capsys, "step", "hopper", "--input", str(src), "--output", str(tmp_path / "o.csv"))
    assert code == 2 and "'xdot' appears twice" in err


def test_a_bom_and_header_spaces_are_tolerated(tmp_path, capsys, hopper):
    """A UTF-8 BOM or a space after a comma in the header said "missing columns ['xdot']"."""
    src = _csv(tmp_path, b"\xef\xbb\xbfxdot, y ,theta, Pb,Pt\n5, 1.3,0.3465,0,0\n")
    dst = tmp_path / "o.csv"
    code, _, err = run(capsys, "step", "hopper", "--input", str(src), "--output", str(dst))
    assert code == 0, err
    row = dst.read_text().splitlines()
    assert row[0].startswith("xdot,y,theta,Pb,Pt,next_xdot")
    expected = hopper([5.0, 1.3], [0.3465, 0.0, 0.0]).next_state["y"]
    assert float(row[1].split(",")[6]) == expected


@pytest.mark.parametrize("value", ["-5", "0", "nan", "x"])
def test_path_bound_must_be_positive_and_finite(capsys, value):
    """A leg-force bound of -5 was accepted; nan failed inside CasADi with a traceback."""
    code, _, err = run_usage(capsys, "oclf", "hopper", "--fixed", "xdot=5", "y=1.3", "--state", "xdot=4.2", "y=1.48",
                             "--path-max", f"F_max={value}")
    assert code == 2 and ("--path-max" in err or "F_max" in err), err


def test_path_bounds_are_checked_in_the_library():
    from stepmap.optim.control.oclf import OCLFBounds
    from stepmap.optim.core.model import builtin_model

    m = builtin_model("hopper")
    for bad in (-5.0, 0.0, float("nan")):
        with pytest.raises(InputError, match="F_max"):
            OCLFBounds.default(m, path_max={"F_max": bad}).vectors(m)


def run_usage(capsys, *argv):
    """``main`` for argument errors that argparse reports (SystemExit 2)."""
    try:
        return run(capsys, *argv)
    except SystemExit as exc:
        out, err = capsys.readouterr()
        return exc.code, out, err


# -- 5. output written in place --------------------------------------------------------------------------------
def test_output_is_written_atomically(tmp_path, capsys, monkeypatch):
    """--output replaced an existing file in place: a kill left a plausible, truncated CSV."""
    src = _csv(tmp_path, "xdot,y,theta,Pb,Pt\n5,1.3,0.3465,0,0\n5,1.3,0.3,0,0\n")
    dst = tmp_path / "o.csv"
    dst.write_text("the previous result\n")
    import csv as csv_module

    class Killed(csv_module.Error):
        pass

    real_writer = csv_module.writer

    def dying_writer(fh, *a, **k):
        w = real_writer(fh, *a, **k)
        rows = []

        class Writer:
            def writerow(self, row):
                rows.append(row)
                if len(rows) == 2:
                    raise KeyboardInterrupt("killed during the write")
                return w.writerow(row)

            def writerows(self, many):
                for row in many:
                    self.writerow(row)
        return Writer()

    monkeypatch.setattr(csv_module, "writer", dying_writer)
    code, _, err = run(capsys, "step", "hopper", "--input", str(src), "--output", str(dst))
    assert code == 130 and err.strip() == "stepmap step: interrupted"      # Ctrl-C: one line, no traceback
    assert dst.read_text() == "the previous result\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in.csv", "o.csv"]
    monkeypatch.setattr(csv_module, "writer", real_writer)
    code, out, _ = run(capsys, "step", "hopper", "--input", str(src), "--output", str(dst))
    assert code == 0 and "replaced the previous file" in out and len(dst.read_text().splitlines()) == 3


# -- 6. user errors exit 2 with one line, internal errors exit 1 with a traceback -------------------------------
USER_ERRORS = {
    "missing input": lambda d: ["--input", str(d / "nope.csv"), "--output", str(d / "o.csv")],
    "folder as input": lambda d: ["--input", str(d), "--output", str(d / "o.csv")],
    "missing output folder": lambda d: ["--input", str(d / "ok.csv"), "--output", str(d / "no" / "o.csv")],
    "unwritable output folder": lambda d: ["--input", str(d / "ok.csv"), "--output", "/proc/stepmap-o.csv"],
    "folder as output": lambda d: ["--input", str(d / "ok.csv"), "--output", str(d)],
    "short row": lambda d: ["--input", str(d / "short.csv"), "--output", str(d / "o.csv")],
    "nan value": lambda d: ["--input", str(d / "nan.csv"), "--output", str(d / "o.csv")],
    "empty file": lambda d: ["--input", str(d / "empty.csv"), "--output", str(d / "o.csv")],
    "not a number": lambda d: ["--input", str(d / "word.csv"), "--output", str(d / "o.csv")],
}


@pytest.mark.parametrize("case", sorted(USER_ERRORS))
def test_user_errors_exit_2_with_one_line(tmp_path, capsys, case):
    _csv(tmp_path, "xdot,y,theta,Pb,Pt\n5,1.3,0.3465,0,0\n", "ok.csv")
    _csv(tmp_path, "xdot,y,theta,Pb,Pt\n5,1.3,0.3465\n", "short.csv")
    _csv(tmp_path, "xdot,y,theta,Pb,Pt\nnan,1.3,0.3465,0,0\n", "nan.csv")
    _csv(tmp_path, "", "empty.csv")
    _csv(tmp_path, "xdot,y,theta,Pb,Pt\nfast,1.3,0.3465,0,0\n", "word.csv")
    code, _, err = run(capsys, "step", "hopper", *USER_ERRORS[case](tmp_path))
    assert code == 2, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "o.csv").exists() and not (tmp_path / "no").exists()


def test_an_internal_error_exits_1_with_the_traceback(capsys, monkeypatch):
    """cli.py mapped every ValueError to exit 2, so an internal bug looked like a usage error."""
    def broken(*args, **kwargs):
        raise ValueError("an internal bug")

    monkeypatch.setattr("stepmap.optim.core.step_map.step_map", broken)
    code, _, err = run(capsys, "step", "hopper", "--state", "xdot=5", "y=1.3")
    assert code == 1 and "Traceback" in err and "an internal bug" in err and "report" in err


def test_json_output_has_no_nan(capsys):
    """--json printed NaN, which strict parsers refuse."""
    code, out, _ = run(capsys, "step", "hopper", "--state", "xdot=5", "y=0.1", "--control", "theta=0.3", "Pb=0", "Pt=0",
                       "--json")
    data = json.loads(out, parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert code == 0 and data["failure"] == "NO_TOUCHDOWN" and data["next_state"]["y"] is None


def test_a_failed_command_creates_no_output_folder(tmp_path, capsys, monkeypatch):
    from stepmap.tools import reproduce

    def fails(ctx):
        raise InputError("--scheduler tcp://nowhere: no Dask scheduler answered")

    reproduce.load_targets()
    monkeypatch.setitem(reproduce.REGISTRY, "always-fails", reproduce.Target("always-fails", "test", fails,
                                                                               lambda data, ctx: None))
    code, _, err = run(capsys, "reproduce", "always-fails", "--out", str(tmp_path / "new" / "out"))
    assert code == 2 and "no Dask scheduler" in err
    assert list(tmp_path.iterdir()) == []


def test_an_unwritable_out_folder_is_a_user_error(capsys):
    code, _, err = run(capsys, "reproduce", "fixed-points", "--out", "/proc/stepmap-out")
    assert code == 2 and "/proc" in err


# -- 7. two runs at once, a chunk out of place, a damaged data.json or manifest (issue 30) -----------------------
HOLDER = textwrap.dedent("""
    import sys, time
    import numpy as np
    from stepmap.optim.infra.store import run_chunked

    def slow(items):
        time.sleep(0.2)
        a = np.asarray(items, dtype=float)
        return {"x": a, "y": np.sqrt(a) * np.pi}

    if __name__ == "__main__":
        out = run_chunked(slow, list(range(40)), sys.argv[1], {"job": "squares"}, chunk_size=2)
        np.save(sys.argv[2], out["y"])
""")


def test_a_second_run_on_a_folder_is_refused_and_the_first_loses_nothing(tmp_path):
    """The second run's start-up deleted the first one's chunks and temporary files, and the
    first then failed with FileNotFoundError."""
    folder, script = tmp_path / "job", tmp_path / "holder.py"
    script.write_text(HOLDER)
    first = subprocess.Popen([sys.executable, str(script), str(folder), str(tmp_path / "first.npy")],
                             stderr=subprocess.PIPE, text=True, env={**os.environ, "STEPMAP_PROGRESS": "0"})
    try:
        for _ in range(600):
            if len(list(folder.glob("chunk_*.npz"))) >= 2 or first.poll() is not None:
                break
            threading.Event().wait(0.1)
        before = {p.name: p.stat().st_mtime_ns for p in folder.glob("chunk_*.npz")}
        assert before and first.poll() is None, first.stderr.read() if first.poll() is not None else "no chunks"
        with pytest.raises(InputError, match=rf"{folder}.* in use .*PID {first.pid}"):
            run_chunked(squares, list(range(40)), folder, SPEC, chunk_size=2)
        after = {p.name: p.stat().st_mtime_ns for p in folder.glob("chunk_*.npz")}
        assert before.items() <= after.items()                   # nothing of the first run deleted or rewritten
    finally:
        assert first.wait(300) == 0, first.stderr.read()
    np.testing.assert_array_equal(np.load(tmp_path / "first.npy"), np.sqrt(np.arange(40.0)) * np.pi)
    # the folder is free again: the lock file went with the run that held it
    assert not (folder / ".stepmap.lock").exists()
    run_chunked(squares, list(range(40)), folder, SPEC, chunk_size=2, resume=True)


MANIFEST_WRITER = textwrap.dedent("""
    import sys
    from pathlib import Path
    from stepmap.symbolic import codegen

    out, who = Path(sys.argv[1]), sys.argv[2]
    for i in range(15):
        codegen._write_manifest(out, [codegen.GeneratedModule(f"{who}_{i}", who, {}, f"hash{i}", 0.0)])
""")


def test_codegen_runs_into_one_folder_at_once_keep_every_model(tmp_path):
    """Two `stepmap codegen --out G` at once left MANIFEST.json with one model (a read-modify-write
    through a fixed temporary name)."""
    script = tmp_path / "writer.py"
    script.write_text(MANIFEST_WRITER)
    out = tmp_path / "G"
    out.mkdir()
    procs = [subprocess.Popen([sys.executable, str(script), str(out), f"m{k}"], stderr=subprocess.PIPE, text=True)
             for k in range(4)]
    errors = [p.communicate()[1] for p in procs]
    assert all(p.returncode == 0 for p in procs), errors
    models = json.loads((out / "MANIFEST.json").read_text())["models"]
    assert sorted(models) == sorted(f"m{k}_{i}" for k in range(4) for i in range(15))
    assert sorted(p.name for p in out.iterdir()) == ["MANIFEST.json"]        # no temporary or lock file left


def test_a_chunk_at_another_index_is_recomputed(tmp_path, caplog):
    """A valid chunk of the same job at another index was accepted (its rows in the wrong place)."""
    folder = tmp_path / "job"
    fresh = run_chunked(squares, list(range(10)), folder, SPEC, chunk_size=3)
    (folder / "chunk_00002.npz").write_bytes((folder / "chunk_00001.npz").read_bytes())
    with caplog.at_level(logging.WARNING):
        resumed = run_chunked(squares, list(range(10)), folder, SPEC, chunk_size=3, resume=True)
    assert "chunk_00002.npz" in caplog.text and "chunk 1 of size 3" in caplog.text
    for k in fresh:
        assert resumed[k].tobytes() == fresh[k].tobytes()


def test_a_resume_with_another_chunk_size_gives_every_row(tmp_path, caplog):
    """A resume with another chunk size returned 70 rows for 100 items."""
    folder = tmp_path / "job"
    run_chunked(squares, list(range(100)), folder, SPEC, chunk_size=10)
    with caplog.at_level(logging.WARNING):
        resumed = run_chunked(squares, list(range(100)), folder, SPEC, chunk_size=7, resume=True)
    assert "another chunking" in caplog.text
    np.testing.assert_array_equal(resumed["x"], np.arange(100.0))


def _probe_target(monkeypatch, compute=None):
    from stepmap.tools import reproduce

    def render(data, ctx):
        return reproduce.Report("probe", "probe", f"mean {sum(data['values']) / len(data['values'])}", data)

    reproduce.load_targets()
    monkeypatch.setitem(reproduce.REGISTRY, "probe", reproduce.Target(
        "probe", "test", compute or (lambda ctx: {"values": [1.25, 2.5, 3.75]}), render))


def test_a_changed_data_json_is_named_not_rendered(tmp_path, capsys, monkeypatch):
    """One digit changed in data.json and --render-only rendered it."""
    _probe_target(monkeypatch)
    assert run(capsys, "reproduce", "probe", "--out", str(tmp_path))[0] == 0
    data = tmp_path / "probe" / "data.json"
    assert run(capsys, "reproduce", "probe", "--render-only", "--out", str(tmp_path))[0] == 0
    data.write_text(data.read_text().replace("2.5", "2.6"))
    code, _, err = run(capsys, "reproduce", "probe", "--render-only", "--out", str(tmp_path))
    assert code == 2 and str(data) in err and "checksum" in err and len(err.strip().splitlines()) == 1
    assert "mean 2.5" in (tmp_path / "probe" / "report.md").read_text()


def test_a_second_reproduce_on_its_folder_exits_2_naming_the_first(tmp_path, capsys, monkeypatch):
    """The same through the command: while another run holds the target's folder, a second
    `stepmap reproduce` exits 2 naming it and the first's PID, and touches nothing of it."""
    _probe_target(monkeypatch)
    folder, script = tmp_path / "probe", tmp_path / "holder.py"
    script.write_text(HOLDER)
    first = subprocess.Popen([sys.executable, str(script), str(folder), str(tmp_path / "first.npy")],
                             stderr=subprocess.PIPE, text=True, env={**os.environ, "STEPMAP_PROGRESS": "0"})
    try:
        for _ in range(600):
            if list(folder.glob("chunk_*.npz")) or first.poll() is not None:
                break
            threading.Event().wait(0.1)
        before = {p.name: p.stat().st_mtime_ns for p in folder.glob("chunk_*.npz")}
        assert before and first.poll() is None, "the holder ended before the test"
        code, _, err = run(capsys, "reproduce", "probe", "--out", str(tmp_path))
        assert code == 2 and f"{folder} is in use" in err and f"PID {first.pid}" in err, err
        assert not (folder / "data.json").exists()
        assert before.items() <= {p.name: p.stat().st_mtime_ns for p in folder.glob("chunk_*.npz")}.items()
    finally:
        assert first.wait(300) == 0, first.stderr.read()


def test_an_invalid_manifest_is_named(tmp_path, capsys):
    """--check suggested a command that then crashed without naming MANIFEST.json."""
    model = Path(__file__).resolve().parent.parent / "examples" / "models" / "rimless_wheel.py"
    out = tmp_path / "G"
    out.mkdir()
    (out / "MANIFEST.json").write_text('{"models": {"rimless_wheel": ')
    for extra in (["--check"], []):
        code, _, err = run(capsys, "codegen", str(model), "--out", str(out), *extra)
        assert code == 2 and str(out / "MANIFEST.json") in err and "remove it" in err, (extra, err)
        assert len(err.strip().splitlines()) == 1


# -- 8. input the command and the API took without a word (issue 30) ----------------------------------------------
DUPLICATED = [
    ["step", "hopper", "--state", "xdot=5", "y=1.3", "xdot=4"],
    ["step", "hopper", "--state", "xdot=5", "y=1.3", "--param", "k=20000", "k=21000"],
    ["step", "hopper", "--state", "xdot=5", "y=1.3", "--control", "theta=0.3", " theta=0.35"],
    ["step", "hopper", "--state", "xdot=5", "y=1.3", "--option", "switch=length", "switch=ldot"],   # the last one valid
    ["oclf", "hopper", "--fixed", "xdot=5", "y=1.3", "y=1.4", "--state", "xdot=4.2", "y=1.48"],
    ["oclf", "hopper", "--fixed", "xdot=5", "y=1.3", "--state", "xdot=4.2", "y=1.48", "--range", "Pb=0,1",
     "Pb=0,2"],
]


@pytest.mark.parametrize("argv", DUPLICATED, ids=lambda a: " ".join(a[2:]))
def test_a_name_given_twice_is_refused(capsys, argv):
    """Duplicate keys in --state, --fixed, --option silently took the last value."""
    code, _, err = run(capsys, *argv)
    assert code == 2 and "given twice" in err and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("argv, said", [
    (["step", "", "--state", "xdot=5"], "empty name"),
    (["reproduce", "fixed-points", "--seed", "-1"], "--seed must be >= 0"),
    (["animate", "hopper", "--fps", "0", "--out", "never.gif"], "--fps must be a positive number"),
    (["animate", "hopper", "--seed", "-3", "--out", "never.gif"], "--seed must be >= 0"),
])
def test_arguments_that_ended_in_a_traceback_are_refused(tmp_path, capsys, monkeypatch, argv, said):
    monkeypatch.chdir(tmp_path)
    code, _, err = run(capsys, *argv, *(["--out", str(tmp_path / "never")] if argv[0] == "reproduce" else []))
    assert code == 2 and said in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", ["my walker", "wälker", "2walker", "walker-1"])
def test_a_model_name_that_is_not_an_ascii_identifier_is_refused_at_freeze(name):
    """It passed freeze and failed inside CasADi."""
    from stepmap.symbolic.model import ModelError
    from toy_models import kicked_ball_declaration

    with pytest.raises(ModelError, match="ASCII identifier"):
        kicked_ball_declaration(name).builder.freeze()


BUILDS = {
    "exit": "import sys\n\ndef build():\n    sys.exit(0)\n",
    "exit at import": "import sys\nsys.exit(3)\n",
}


@pytest.mark.parametrize("case", sorted(BUILDS))
def test_a_build_that_calls_sys_exit_is_an_error_saying_so(tmp_path, capsys, case):
    """The command exited 0 with no output."""
    src = tmp_path / "model.py"
    src.write_text(BUILDS[case])
    code, out, err = run(capsys, "step", str(src), "--state", "v=1")
    assert code == 2 and "sys.exit" in err and len(err.strip().splitlines()) == 1 and not out, err


HANGS = "import time\n\ndef build():\n    time.sleep(3600)\n"


def test_a_build_that_hangs_says_what_is_built_and_ctrl_c_exits_130(tmp_path):
    """It hung with no way to learn why; Ctrl-C gave a traceback."""
    src = tmp_path / "model.py"
    src.write_text(HANGS)
    proc = subprocess.Popen([sys.executable, "-m", "stepmap.tools.cli", "step", str(src), "--state", "v=1"],
                            stderr=subprocess.PIPE, text=True, env={**os.environ, "STEPMAP_PROGRESS": "1"})
    import select

    ready, _, _ = select.select([proc.stderr], [], [], 120)  # the notice, printed after BUILD_NOTICE_SECONDS
    first = proc.stderr.readline() if ready else ""
    proc.send_signal(signal.SIGINT)
    try:
        rest = proc.communicate(timeout=120)[1]
    finally:
        proc.kill()
    assert proc.returncode == 130, rest
    assert f"building the model {src}" in first and "Ctrl-C" in first
    assert rest.strip() == "stepmap step: interrupted" and "Traceback" not in rest


def test_numeric_strings_are_refused_by_the_api(hopper):
    """core/inputs.py promised to refuse them; "5" became 5.0."""
    u = [0.3465, 0.0, 0.0]
    for call in (lambda: hopper(["5", "1.3"], u), lambda: hopper({"xdot": "5", "y": 1.3}, u),
                 lambda: hopper.batch(np.array([["5", "1.3"]]), [u]),
                 lambda: hopper.batch(np.array([[5.0, "1.3"]], dtype=object), [u]),
                 lambda: hopper([5.0, 1.3], u, {"k": "20000"}),
                 lambda: hopper.model.control_vector({"theta": "0.3"})):
        with pytest.raises(InputError, match="text"):
            call()


def test_a_csv_is_stepped_in_batches_with_the_same_output(tmp_path, capsys, monkeypatch):
    """The whole CSV was held in memory (5.35 GB for 200 MB); batches give the same bytes."""
    from stepmap.tools import cli

    rng = np.random.default_rng(3)
    rows = [f"{rng.uniform(3, 6)!r}, {rng.uniform(1.1, 1.6)!r},{rng.uniform(0.2, 0.45)},{rng.uniform(0, 500)},"
            f"{rng.uniform(0, 500)},{'' if i % 5 == 0 else rng.uniform(0, 5)}" for i in range(300)]
    src = _csv(tmp_path, "\ufeffxdot , y,theta,Pb,Pt,c_v\n" + "\n\n".join(rows) + "\n")
    outputs = {}
    for size in (getattr(cli, "CSV_BATCH_ROWS", 16384), 7, 1):
        monkeypatch.setattr(cli, "CSV_BATCH_ROWS", size, raising=False)
        dst = tmp_path / f"out{size}.csv"
        code, out, err = run(capsys, "step", "hopper", "--input", str(src), "--output", str(dst))
        assert code == 0 and out.startswith("300 steps"), err
        outputs[size] = dst.read_bytes()
    assert outputs[7] == outputs[1] == outputs[16384]
    # a bad line after the first batches: refused with its line number, and no output at all
    bad = _csv(tmp_path, "xdot,y,theta,Pb,Pt\n" + "5,1.3,0.3465,0,0\n" * 20 + "5,fast,0.3465,0,0\n", "bad.csv")
    code, _, err = run(capsys, "step", "hopper", "--input", str(bad), "--output", str(tmp_path / "bad_out.csv"))
    assert code == 2 and "line 22" in err and not (tmp_path / "bad_out.csv").exists()
    assert not list(tmp_path.glob(".*.tmp"))
