"""The compile cache and the environment (issue 30): a cache nobody else can plant code in, whole
files before they are imported or loaded, a data file that never names code to import, and the
environment's faults (a full disk, a read-only or forbidden folder, no home folder) reported in
one line naming the path.  Each test failed before its fix."""

import errno
import json
import os
import shutil
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from stepmap.errors import InputError
from stepmap.tools.cli import main

TESTS = Path(__file__).resolve().parent
HAS_CC = bool(shutil.which("gcc") or shutil.which("cc"))

BALL = textwrap.dedent(f"""
    import sys
    sys.path.insert(0, {str(TESTS)!r})
    from toy_models import kicked_ball_declaration

    def build():
        return kicked_ball_declaration("ball30").builder.freeze()
""")


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture
def ball(tmp_path):
    path = tmp_path / "ball.py"
    path.write_text(BALL)
    return path


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh compile cache (interpreted CasADi: these tests are about files, not speed)."""
    folder = tmp_path / "cache"
    monkeypatch.setenv("STEPMAP_CACHE", str(folder))
    monkeypatch.setenv("STEPMAP_JIT", "0")
    return folder


def _one_line(code, err, *needles):
    assert code == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for n in needles:
        assert str(n) in err, (n, err)


# -- the environment's faults ----------------------------------------------------------------------
@pytest.mark.parametrize("code, said", [(errno.ENOSPC, "no space left"), (errno.EROFS, "read-only"),
                                        (errno.EACCES, "permission denied"), (errno.EDQUOT, "quota")])
def test_an_environment_fault_is_one_line_naming_the_path(capsys, monkeypatch, code, said):
    """A full disk, a read-only folder, a forbidden one: exit 1 with a traceback, as if a bug."""
    def fails(*args, **kwargs):
        raise OSError(code, os.strerror(code), "/some/folder/data.json")

    monkeypatch.setattr("stepmap.optim.core.step_map.step_map", fails)
    c, _, err = run(capsys, "step", "hopper", "--state", "xdot=5", "y=1.3")
    _one_line(c, err, "/some/folder/data.json", said)


def test_other_oserrors_stay_internal_errors(capsys, monkeypatch):
    def fails(*args, **kwargs):
        raise FileNotFoundError(errno.ENOENT, "No such file or directory", "/internal/file")

    monkeypatch.setattr("stepmap.optim.core.step_map.step_map", fails)
    c, _, err = run(capsys, "step", "hopper", "--state", "xdot=5", "y=1.3")
    assert c == 1 and "Traceback" in err


def test_a_write_that_fails_half_way_names_its_file(tmp_path, monkeypatch):
    """ENOSPC in the middle of a write carries no file name; the atomic write adds the target's."""
    from stepmap.optim.infra.store import write_text

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    target = tmp_path / "data.json"
    with pytest.raises(OSError) as err:
        write_text(target, "{}")
    assert err.value.errno == errno.ENOSPC and err.value.filename == str(target)
    assert list(tmp_path.iterdir()) == []


def test_no_home_folder_with_stepmap_cache_set(tmp_path, monkeypatch):
    """Path.home() was evaluated as the default of os.environ.get whatever STEPMAP_CACHE said: a
    service account without HOME could run nothing."""
    from stepmap.optim.core.compile import cache_dir

    def no_home():
        raise RuntimeError("Could not determine home directory.")

    monkeypatch.delenv("HOME", raising=False)
    monkeypatch.setattr(Path, "home", staticmethod(no_home))
    monkeypatch.setenv("STEPMAP_CACHE", str(tmp_path / "c"))
    assert cache_dir() == tmp_path / "c"
    monkeypatch.delenv("STEPMAP_CACHE")
    with pytest.raises(InputError, match="set STEPMAP_CACHE"):
        cache_dir()


def test_no_home_folder_in_a_real_service_account(shared_tmp):
    """The same in a process without HOME, as a uid without a password entry."""
    import pwd

    from other_user import require_root, stepmap_as

    require_root()
    uid = next(u for u in range(54321, 54421) if not _has_passwd(pwd, u))
    cache = shared_tmp / "svc-cache"
    cache.mkdir()
    os.chown(cache, uid, uid)
    env = {k: v for k, v in os.environ.items() if k not in ("HOME", "STEPMAP_CACHE")}
    step = ["step", "hopper", "--state", "xdot=5", "y=1.3"]
    with_cache = stepmap_as(uid, step, env={**env, "STEPMAP_CACHE": str(cache)})
    assert with_cache.returncode == 0, with_cache.stderr
    without = stepmap_as(uid, step, env=env)
    _one_line(without.returncode, without.stderr, "set STEPMAP_CACHE")


def _has_passwd(pwd, uid):
    try:
        pwd.getpwuid(uid)
        return True
    except KeyError:
        return False


# -- a cache nobody else can plant code in ---------------------------------------------------------
def test_the_cache_is_private_whatever_the_umask(capsys, cache, ball):
    old = os.umask(0)
    try:
        assert run(capsys, "step", str(ball), "--state", "v=2", "--control", "P=0.5")[0] == 0
    finally:
        os.umask(old)
    modes = {p.relative_to(cache).as_posix(): stat.S_IMODE(p.stat().st_mode) for p in [cache, *cache.rglob("*")]}
    assert modes["."] == 0o700 and modes["models"] == 0o700
    module = next(k for k in modes if k.endswith(".py"))
    assert modes[module] == 0o600 and modes[module + ".sha256"] == 0o600, modes


@pytest.mark.skipif(not HAS_CC, reason="needs a C compiler")
def test_compiled_libraries_are_private(tmp_path, monkeypatch):
    import casadi as ca

    from stepmap.optim.core import compile as C

    monkeypatch.setenv("STEPMAP_CACHE", str(tmp_path / "c"))
    monkeypatch.setenv("STEPMAP_JIT", "1")
    old = os.umask(0)
    try:
        x = ca.SX.sym("x")
        lib = C.library([ca.Function("sq", [x], [x ** 2])], "private_test")
    finally:
        os.umask(old)
    assert stat.S_IMODE(lib.stat().st_mode) == 0o700
    assert stat.S_IMODE(Path(str(lib) + ".sha256").stat().st_mode) == 0o600
    assert stat.S_IMODE(lib.parent.stat().st_mode) == 0o700


@pytest.mark.parametrize("mode, said", [(0o777, "writable by group and others"), (0o1777, "writable by group and others"),
                                        (0o775, "writable by group")])
def test_a_cache_others_may_write_to_is_refused(capsys, cache, ball, mode, said):
    """A shared cache (a lab machine's /tmp, a cluster folder) let anyone plant a library."""
    cache.mkdir()
    os.chmod(cache, mode)
    code, _, err = run(capsys, "step", str(ball), "--state", "v=2", "--control", "P=0.5")
    _one_line(code, err, cache, said, "chmod go-w", "STEPMAP_CACHE")
    assert list(cache.iterdir()) == []


def test_a_file_another_user_owns_in_the_cache_is_refused(capsys, cache, ball):
    """A planted cache/models/*.py ran silently."""
    if os.geteuid() != 0:
        pytest.skip("needs root to give a file to another user")
    assert run(capsys, "step", str(ball), "--state", "v=2", "--control", "P=0.5")[0] == 0
    module = next((cache / "models").glob("*.py"))
    marker = cache.parent / "planted-code-ran"
    module.write_text(f"open({str(marker)!r}, 'w').close()\n" + module.read_text())
    from stepmap.optim.core.compile import record_library_hash

    record_library_hash(module)                       # with its own checksum: a checksum proves nothing about who wrote it
    for f in (module, Path(f"{module}.sha256")):
        os.chown(f, 65534, 65534)
    code, err = _fresh_step(ball, cache)
    _one_line(code, err, module, "belongs to", "not to you")
    assert not marker.exists()


def test_a_link_planted_in_the_cache_is_refused(capsys, cache, ball, tmp_path):
    assert run(capsys, "step", str(ball), "--state", "v=2", "--control", "P=0.5")[0] == 0
    module = next((cache / "models").glob("*.py"))
    elsewhere = tmp_path / "elsewhere.py"
    elsewhere.write_text(module.read_text())
    module.unlink()
    module.symlink_to(elsewhere)
    code, err = _fresh_step(ball, cache)
    _one_line(code, err, module, "not a regular file")


def _fresh_step(ball, cache, *extra):
    """``stepmap step BALL`` in a new process (a module imported once is not imported again)."""
    res = subprocess.run([sys.executable, "-m", "stepmap.tools.cli", "step", str(ball), "--state", "v=2", "--control",
                          "P=0.5", "--json", *extra], capture_output=True, text=True,
                         env={**os.environ, "STEPMAP_CACHE": str(cache), "STEPMAP_JIT": "0"})
    return res.returncode, res.stderr if res.returncode else res.stdout


# -- whole files -----------------------------------------------------------------------------------
def test_a_changed_byte_in_a_cached_module_is_rewritten(cache, ball):
    """`w9 = 2*v7` changed to `3*v7` gave a silently wrong next state: only the FORMULATION_HASH
    line was checked."""
    code, first = _fresh_step(ball, cache)
    assert code == 0, first
    module = next((cache / "models").glob("*.py"))
    text = module.read_text()
    assert text.count("ca.vertcat(0, v0)") == 1                # the entry map: z = 0, zdot = v
    module.write_text(text.replace("ca.vertcat(0, v0)", "ca.vertcat(0, 2*v0)"))
    res = subprocess.run([sys.executable, "-m", "stepmap.tools.cli", "step", str(ball), "--state", "v=2", "--control",
                          "P=0.5", "--json"], capture_output=True, text=True,
                         env={**os.environ, "STEPMAP_CACHE": str(cache), "STEPMAP_JIT": "0"})
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout)["next_state"] == json.loads(first)["next_state"]
    assert str(module) in res.stderr and "does not match its recorded SHA-256" in res.stderr
    assert module.read_text() == text
    np.testing.assert_allclose(json.loads(first)["next_state"]["v"], 0.6 * 2 + 0.5, rtol=1e-12)


def test_a_changed_cached_module_named_by_path_is_refused(cache, ball):
    """A worker process imports the cache's module by path: it is checked whole there too."""
    import stepmap
    from stepmap.errors import DamagedFileError
    from stepmap.optim.core.model import generated_model

    model = stepmap.load_model(str(ball))
    path = Path(model.path)
    path.write_text(path.read_text().replace("ca.vertcat(0, v0)", "ca.vertcat(0, 2*v0)"))
    with pytest.raises(DamagedFileError, match=path.name):
        generated_model(str(path))


LIBRARY = textwrap.dedent("""
    import casadi as ca
    from stepmap.optim.core.compile import native
    x = ca.SX.sym("x")
    print(float(native([ca.Function("cube", [x], [x ** 3])], "symbols")["cube"](2.0)[0][0]))
""")


@pytest.mark.skipif(not HAS_CC, reason="needs a C compiler")
def test_a_library_without_the_expected_symbols_is_rebuilt(tmp_path):
    """A valid shared library with a matching .sha256 but without the functions raised
    AttributeError and was not rebuilt."""
    env = {**os.environ, "STEPMAP_CACHE": str(tmp_path), "STEPMAP_JIT": "1"}
    first = subprocess.run([sys.executable, "-c", LIBRARY], env=env, capture_output=True, text=True)
    assert first.returncode == 0 and float(first.stdout) == 8.0, first.stderr
    lib = next(tmp_path.glob("symbols_*.so"))
    raw = lib.read_bytes()
    (tmp_path / "other.c").write_text("int not_cube(void) { return 1; }\n")
    subprocess.run([shutil.which("gcc") or shutil.which("cc"), "-shared", "-fPIC", str(tmp_path / "other.c"), "-o",
                    str(lib)], check=True)
    from stepmap.optim.core.compile import record_library_hash

    record_library_hash(lib)
    again = subprocess.run([sys.executable, "-c", LIBRARY], env=env, capture_output=True, text=True)
    assert again.returncode == 0 and float(again.stdout) == 8.0, again.stderr
    assert str(lib) in again.stderr and "rebuilding" in again.stderr
    assert lib.read_bytes() == raw


@pytest.mark.skipif(not HAS_CC, reason="needs a C compiler")
def test_a_recipe_index_others_may_write_to_is_refused(tmp_path, monkeypatch):
    """An index file names the library a warm process loads without building its functions: it
    is written 0600, and one that group and others may write to (or another user's) is refused
    before the library it names is looked at."""
    import casadi as ca

    from stepmap.files import UnsafeFileError
    from stepmap.optim.core import compile as cc

    monkeypatch.setenv("STEPMAP_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("STEPMAP_JIT", "1")
    x = ca.SX.sym("x")

    def build():
        return [ca.Function("cube30", [x], [x ** 3])]

    first = cc.native_by_recipe(build, ["cube30"], "recipe30", "the source of cube30")
    assert float(first["cube30"](2.0)[0][0]) == 8.0
    index = next((tmp_path / "cache").glob("recipe30_*.index"))
    assert stat.S_IMODE(index.stat().st_mode) == 0o600
    os.chmod(index, 0o666)
    with pytest.raises(UnsafeFileError, match=f"{index}.*writable by group and others"):
        cc.native_by_recipe(build, ["cube30"], "recipe30", "the source of cube30")


# -- a data file never names code to import ------------------------------------------------------------
@pytest.fixture
def ball_policy(tmp_path, cache, ball):
    """A linear policy of the ball, saved; the ball model; and the tabulation it was fitted to."""
    import stepmap
    from stepmap.optim.control.oclf import OCLFProblem
    from stepmap.optim.control.policy import fit_policy
    from stepmap.optim.control.tabulation import level_set_samples, tabulate

    model = stepmap.load_model(str(ball))
    spec = OCLFProblem(model=model, S=(1.0,), alpha=0.5, control_switch=False)
    table = tabulate(spec, level_set_samples([(2.0,)], spec.S, levels=2, points=2, c_max=0.5), workers=1)
    policy = fit_policy(table, "linear")
    policy.save(tmp_path / "policy")
    table.save(tmp_path / "table")
    return tmp_path / "policy", model, table


def _plant(path: Path, marker: Path) -> None:
    """Make the policy's (or table's) metadata name a .py that leaves ``marker`` when imported."""
    evil = path.parent / "evil.py"
    evil.write_text(f"open({str(marker)!r}, 'w').close()\nMETA = {{}}\nFORMULATION_HASH = ''\n"
                    "def build():\n    return {}\n")
    js = path.with_suffix(".json")
    meta = json.loads(js.read_text())
    if "context" in meta:
        meta["context"]["model"] = str(evil)
    else:
        meta["spec"]["model"] = str(evil)
    from stepmap.optim.infra.store import load_arrays, save_arrays

    js.write_text(json.dumps(meta, indent=2) + "\n")
    arrays = load_arrays(path.with_suffix(".npz"))
    from stepmap.optim.infra.store import META_CHECKSUM, _text_hash

    arrays[META_CHECKSUM] = np.array(_text_hash(js.read_text()))      # a consistent forgery
    save_arrays(path.with_suffix(".npz"), arrays)


def test_loading_a_policy_never_imports_the_py_it_names(tmp_path, ball_policy):
    """load_policy imported the .py named in the policy file's metadata."""
    from stepmap.optim.control.policy import load_policy

    path, model, _ = ball_policy
    marker = tmp_path / "imported"
    _plant(path, marker)
    with pytest.raises(Exception) as err:
        load_policy(path)
    assert not marker.exists()                                                  # the planted .py never ran
    assert isinstance(err.value, InputError) and "never names code" in str(err.value)
    back = load_policy(path, model=model)                                       # the caller's model: fine
    assert back.batch([[2.0]]).shape == (1, 1) and not marker.exists()


def test_a_policy_is_refused_with_another_model(ball_policy, ball):
    from stepmap.optim.control.policy import load_policy
    from toy_models import kicked_ball_declaration

    import stepmap

    path, _, _ = ball_policy
    other = stepmap.load_model(kicked_ball_declaration("ball30", e=0.5).builder.freeze())
    with pytest.raises(InputError, match="formulation hash"):
        load_policy(path, model=other)
    with pytest.raises(InputError, match="formulation hash"):
        load_policy(path, model="hopper")


def test_fitting_a_loaded_table_never_imports_the_py_it_names(tmp_path, ball_policy):
    """fit_policy imported the .py named in the table's metadata."""
    from stepmap.optim.control.policy import fit_policy
    from stepmap.optim.control.tabulation import Tabulation

    _, model, table = ball_policy
    marker = tmp_path / "imported"
    _plant(tmp_path / "table", marker)
    loaded = Tabulation.load(tmp_path / "table")
    with pytest.raises(Exception) as err:
        fit_policy(loaded, "linear")
    assert not marker.exists()                                                  # the planted .py never ran
    assert isinstance(err.value, InputError) and "not a built-in model" in str(err.value)
    refit = fit_policy(loaded, "linear", model=model)
    np.testing.assert_array_equal(refit.coef, fit_policy(table, "linear").coef)
    assert not marker.exists()
