"""Every examples/*.py runs as a user would run it (a subprocess, from a temporary folder, quick
mode) and prints numbers that match their closed forms."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))


def run_example(path: Path, tmp_path: Path) -> str:
    env = dict(os.environ, STEPMAP_EXAMPLES_QUICK="1", STEPMAP_PROGRESS="0", MPLBACKEND="Agg")
    proc = subprocess.run([sys.executable, str(path)], cwd=tmp_path, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


def errors(text: str, label: str) -> list[float]:
    """The 'error X' figures printed on lines that start with ``label``."""
    return [float(m) for line in text.splitlines() if line.strip().startswith(label)
            for m in re.findall(r"error ([0-9.e+-]+)", line)]


@pytest.mark.parametrize("path", SCRIPTS, ids=[p.stem for p in SCRIPTS])
def test_example_runs_and_starts_with_a_gallery_title(path, tmp_path):
    doc = path.read_text().split('"""')[1].strip().splitlines()
    assert doc[0].strip() and set(doc[1].strip()) == {"="}, "a sphinx-gallery title: text, then ===="
    if path.stem == "rimless_wheel":
        return                                      # run (with its checks) below
    run_example(path, tmp_path)


def test_rimless_wheel_matches_the_closed_forms(tmp_path):
    out = run_example(EXAMPLES / "rimless_wheel.py", tmp_path)
    (omega,) = errors(out, "omega*")
    (mult,) = errors(out, "multiplier")
    (push,) = errors(out, "push P")
    assert omega < 1e-12 and mult < 1e-12
    assert push < 1e-6                               # the OCLF row's back-off (1e-9 in V) moves P by ~1e-8
    assert "OCLF on level ground from omega = 1.800 (cycle 2.0): solved" in out
    assert (tmp_path / "rimless_wheel.png").stat().st_size > 0
