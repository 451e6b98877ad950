"""Run the ``stepmap`` command as another user, for the permission tests (they run as root, as CI
does, and skip otherwise).

Where the other user can run this Python, the command is started as that user
(``subprocess.run(user=...)``).  Where it cannot (an interpreter under a home folder only root may
enter), the process imports what the command needs while it is root, then drops to the other
user for good (``setgroups``, ``setgid``, ``setuid``: real and effective ids) before the command
runs: every file the command reads, writes or refuses, it does as that user.
"""

import os
import subprocess
import sys
from functools import lru_cache

import pytest

#: the user the tests act as (``nobody`` on Debian and Red Hat)
NOBODY = 65534

#: what the command imports on its way, imported before the ids are dropped
PRELOAD = ("stepmap.tools.cli", "stepmap.tools.reproduce", "stepmap.models", "stepmap.files", "stepmap.symbolic.codegen",
           "stepmap.symbolic.models", "stepmap.optim.core.step_map", "stepmap.optim.core.limit_cycle",
           "importlib.readers", "importlib.resources", "encodings.ascii", "encodings.idna", "pwd", "csv", "tempfile",
           "multiprocessing", "traceback", "sysconfig", "scipy.integrate._ivp.dop853_coefficients", "sympy")

BOOTSTRAP = f"""
import importlib, os, sys
uid, gid = int(sys.argv[1]), int(sys.argv[2])
for name in {PRELOAD!r}:
    importlib.import_module(name)
from stepmap.optim.core.model import manifest
manifest()
os.setgroups([])
os.setgid(gid)
os.setuid(uid)
from stepmap.tools.cli import main
sys.exit(main(sys.argv[3:]))
"""


def require_root() -> None:
    if os.geteuid() != 0:
        pytest.skip("acting as another user needs root (CI runs the tests as root)")


@lru_cache(maxsize=None)
def python_runs_as(uid: int) -> bool:
    """Whether ``uid`` can start this Python and import stepmap."""
    try:
        probe = subprocess.run([sys.executable, "-c", "import stepmap.tools.cli"], user=uid, group=uid,
                               capture_output=True, cwd="/")
    except OSError:
        return False
    return probe.returncode == 0


def stepmap_as(uid: int, args, env=None, gid: int | None = None, cwd=None) -> subprocess.CompletedProcess:
    """``stepmap ARGS`` run as ``uid`` (and ``gid``, default the same number) in the environment
    ``env`` (default this process's)."""
    require_root()
    gid = uid if gid is None else gid
    env = dict(os.environ if env is None else env)
    if python_runs_as(uid):
        return subprocess.run([sys.executable, "-m", "stepmap.tools.cli", *args], env=env, user=uid, group=gid,
                              capture_output=True, text=True, cwd=cwd or "/")
    return subprocess.run([sys.executable, "-c", BOOTSTRAP, str(uid), str(gid), *args], env=env,
                          capture_output=True, text=True, cwd=cwd or "/")


@pytest.fixture
def shared_tmp():
    """A fresh folder another user can enter (``0755``, under ``/tmp``: pytest's own are ``0700``)."""
    import shutil
    import tempfile
    from pathlib import Path

    folder = Path(tempfile.mkdtemp(prefix="stepmap-other-user-", dir="/tmp"))
    os.chmod(folder, 0o755)
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def shell_as(uid: int, script: str) -> None:
    """Run a ``sh`` script as ``uid`` (no Python needed: e.g. another user planting a file)."""
    require_root()
    subprocess.run(["sh", "-ec", script], user=uid, group=uid, check=True, cwd="/")


__all__ = ["NOBODY", "stepmap_as", "shell_as", "require_root", "python_runs_as", "shared_tmp"]
