"""Every examples/*.py runs as a user would run it (a subprocess, from the examples folder, as
the gallery runs it), writes nothing there, and prints numbers that match their closed forms,
the thesis's printed values or the certificates the example computes.

Where the docs build has just executed the examples (CI builds the docs first, then sets
``STEPMAP_GALLERY_OUTPUT`` to sphinx-gallery's output folder), each check reads what that run
printed, as the gallery page shows it, instead of running the example a second time; the
output must be of the example's current source (sphinx-gallery's MD5 of it), else the test fails.
"""

import hashlib
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
SCRIPTS = sorted(EXAMPLES.glob("*.py"))
#: the examples that take more than a few seconds of CPU (datasets, tabulations, MPC runs); the
#: docs build runs them all
SLOW = {"funnels", "rrt", "surrogate", "stepping_stones", "walker_policy", "walker_funnels", "walker_stepping_stones"}


def files(folder: Path) -> set[Path]:
    """Every file under ``folder`` except Python's bytecode caches."""
    return {p for p in folder.rglob("*") if p.is_file() and "__pycache__" not in p.parts}


#: sphinx-gallery's output folder of a docs build from this checkout (set by .ci/run), or None
GALLERY_OUTPUT = os.environ.get("STEPMAP_GALLERY_OUTPUT")


def gallery_output(path: Path, folder: Path) -> str:
    """What example ``path`` printed when the docs build ran it: the text of the gallery page's
    output blocks (sphinx-gallery's ``sphx-glr-script-out``), in order."""
    rst, md5 = folder / f"{path.stem}.rst", folder / f"{path.stem}.py.md5"
    assert rst.exists() and md5.exists(), f"no gallery output of {path.name} in {folder}"
    assert md5.read_text().strip() == hashlib.md5(path.read_bytes()).hexdigest(), \
        f"the gallery output of {path.name} in {folder} is of another version of it"
    lines, out, inside = rst.read_text().splitlines(), [], False
    for i, line in enumerate(lines):
        if line.startswith(".. rst-class:: sphx-glr-script-out"):
            inside, block = True, []
        elif inside and line.strip() == ".. code-block:: none":
            continue
        elif inside and (not line.strip() or line.startswith("    ")):
            block.append(line[4:])
        elif inside:
            out.extend("\n".join(block).strip("\n").splitlines())
            inside = False
    if inside:
        out.extend("\n".join(block).strip("\n").splitlines())
    return "\n".join(out) + "\n"


def run_example(path: Path) -> str:
    if GALLERY_OUTPUT:
        return gallery_output(path, Path(GALLERY_OUTPUT))
    env = dict(os.environ, STEPMAP_PROGRESS="0", MPLBACKEND="Agg")
    before = files(EXAMPLES)
    proc = subprocess.run([sys.executable, path.name], cwd=EXAMPLES, env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    written = files(EXAMPLES) - before
    assert not written, f"{path.name} wrote into the examples folder: {sorted(map(str, written))}"
    return proc.stdout


def numbers(pattern: str, text: str) -> list[float]:
    return [float(v) for v in re.findall(pattern, text)]


def errors(text: str, label: str) -> list[float]:
    """The 'error X' figures printed on lines that start with ``label``."""
    return [float(m) for line in text.splitlines() if line.strip().startswith(label)
            for m in re.findall(r"error ([0-9.e+-]+)", line)]


def check_first_limit_cycle(out):
    (theta,) = numbers(r"theta\* = ([0-9.]+) rad", out)
    assert theta == pytest.approx(0.3465, abs=5e-5)               # thesis 5.5.1, 4 digits
    multiplier = float(re.search(r"\|multipliers\|: \[([0-9.]+)", out).group(1))
    assert multiplier == pytest.approx(1.33, abs=5e-3)            # 5.5.1: largest eigenvalue 1.33
    ratios = [float(v) for v in re.search(r"ratios: \[([^\]]+)\]", out).group(1).split()]
    assert ratios and all(abs(r - multiplier) < 0.1 for r in ratios)


def check_first_oclf(out):
    assert out.startswith("solved")
    V, V_next, bound = (float(v) for v in re.search(r"V ([0-9.]+) -> ([0-9.]+) \(needs <= ([0-9.]+)\)", out).groups())
    assert V == pytest.approx(1.0, abs=1e-3) and V_next <= bound + 1e-9     # 5.5.1: V from 1 to 0.1
    per_step = numbers(r"([0-9.]+e[+-][0-9]+)", out.split("V per step:")[1].splitlines()[0])
    assert len(per_step) == 5 and all(b <= 0.1 * a * (1 + 1e-6) for a, b in zip(per_step, per_step[1:]))
    assert "energy switch: solved" in out and "'Pb': 0.0" in out.split("energy switch:")[1]


def check_walker_control(out):
    largest = numbers(r"\|multipliers\|: \[([0-9.]+)", out)[0]
    assert largest == pytest.approx(0.5891, abs=5e-5)             # thesis 2.5, 4 digits
    dead_beat = numbers(r"([0-9.]+e[+-][0-9]+)", out.split("c =  1.0:")[1].splitlines()[0])
    assert max(dead_beat[1:]) < 1e-8                              # c = 1: on the cycle after one step
    assert "h = 0.005, eigenvalue: theta_dot" in out and out.count("walks on") >= 3


def check_kuo_walker_control(out):
    (speed,) = numbers(r"speed ([0-9.]+), step length", out)
    assert speed == pytest.approx(0.41, abs=1e-9)                 # 3.5.1: the nominal's speed
    step_up_push = numbers(r"([0-9.]+e[+-][0-9]+)", out.split("h = -0.05, P        :")[1].splitlines()[0])
    assert step_up_push[2] < 1e-8                                  # push-off: dead-beat after the step up
    assert out.count("walks on") == 4


def check_hopper_policy(out):
    counts = re.search(r"(\d+) start states: \{'solved': (\d+)", out)
    assert int(counts.group(2)) == int(counts.group(1))
    assert out.count("0 steps failed") == 2


def check_funnels(out):
    assert re.search(r"^solved: \d+ steps \(reached\)", out, flags=re.M)


def check_rrt(out):
    assert re.search(r"^solved: \d+ steps", out, flags=re.M)


def check_surrogate(out):
    n, ok = (int(v) for v in re.search(r"(\d+) steps, (\d+) succeed", out).groups())
    failures = {k: int(v) for k, v in re.findall(r"'(\w+)': (\d+)", out.splitlines()[0])}
    assert n == 100_000 and ok + sum(failures.values()) == n     # 7.4.2.1: ten values of each input
    from stepmap.tools.experiments.surrogate import THESIS_WITHIN_90

    for name in THESIS_WITHIN_90:                                  # 7.4.2.2: each beside the thesis's share
        assert re.search(rf"^{name} +within 10 %: +[0-9.]+ % \(thesis [0-9.]+ %\)", out, flags=re.M), name


def check_stepping_stones(out):
    runs = [line for line in out.splitlines() if line.startswith("MPC,")]
    assert len(runs) == 2 and all(": solved," in r and "every foothold on a stone: True" in r for r in runs)


def check_walker_stepping_stones(out):
    assert "constant step lengths that cross it: none" in out            # the terrain needs short and long steps
    assert re.search(r"^reached: \d+ steps, every foothold on a stone: True", out, flags=re.M)
    lengths = [float(v) for v in re.search(r"^step lengths \[([^\]]+)\]", out, flags=re.M).group(1).split(",")]
    assert min(lengths) < 0.75 < max(lengths)                          # it chose both
    assert re.search(r"^surrogate plans: reached, every foothold on a stone: True", out, flags=re.M)


def check_walker_policy(out):
    assert out.startswith("cycle: solved")
    holds, solved = (int(v) for v in re.search(r"exact map: holds on (\d+) of (\d+) solved rows", out).groups())
    assert solved > 0 and holds == solved                          # every solved row meets V+ <= (1 - alpha) V
    for kind in ("linear", "quadratic", "network"):                # shares of V after one step, cumulative
        found = re.search(rf"^{kind} +\d+ parameters: V after one step < 0.1 for ([0-9.]+), < 0.2 for ([0-9.]+), "
                          rf"< 0.3 for ([0-9.]+)", out, flags=re.M)
        assert found, kind
        shares = [float(v) for v in found.groups()]
        assert 0 <= shares[0] <= shares[1] <= shares[2] <= 1, kind
    assert "bytes of C" in out


def check_walker_funnels(out):
    assert re.search(r"^continuation in P: solved", out, flags=re.M)
    assert re.search(r"^funnel: solved \(reached\)", out, flags=re.M)
    steps = re.findall(r"V ([0-9.e+-]+) -> ([0-9.e+-]+), speed", out)
    assert steps and all(float(b) <= 0.1 * float(a) * (1 + 1e-6) + 1e-12 for a, b in steps)   # alpha = 0.9
    assert len(re.findall(r"^RRT\*?[^:]*: solved", out, flags=re.M)) == 2


def check_rimless_wheel(out):
    (omega,) = errors(out, "omega*")
    (mult,) = errors(out, "multiplier")
    (push,) = errors(out, "push P")
    assert omega < 1e-12 and mult < 1e-12
    assert push < 1e-6                               # the OCLF row's back-off (1e-9 in V) moves P by ~1e-8
    assert "OCLF on level ground from omega = 1.800 (cycle 2.0): solved" in out


def check_compass_push_off(out):
    rows = re.findall(r"V OCLF ([0-9.e+-]+) \(<= ([0-9.e+-]+)\)", out)
    assert len(rows) == 3 and all(float(v) <= float(b) * (1 + 1e-6) for v, b in rows)


def check_kneed_walker(out):
    assert "stable gait: solved" in out and "(NOT stable)" in out and "(stable)" in out
    for line in [ln for ln in out.splitlines() if "periodicity" in ln]:
        periodic, unlocked, locked = numbers(r"(?:periodicity|unlocked|locked) ([0-9.e+-]+)", line)
        losses, work = (float(v) for v in re.search(r"losses ([0-9.]+) J vs slope work ([0-9.]+)", line).groups())
        assert periodic < 1e-9 and unlocked < 1e-8 and locked < 1e-8 and abs(losses - work) < 1e-6


CHECKS = {name[len("check_"):]: fn for name, fn in globals().items() if name.startswith("check_")}


def test_every_example_has_its_checks():
    assert set(CHECKS) == {p.stem for p in SCRIPTS}


@pytest.mark.parametrize("path", [pytest.param(p, id=p.stem, marks=[pytest.mark.slow] if p.stem in SLOW else [])
                                  for p in SCRIPTS])
def test_example_runs_and_prints_what_it_claims(path):
    doc = path.read_text().split('"""')[1].strip().splitlines()
    assert doc[0].strip() and set(doc[1].strip()) == {"="}, "a sphinx-gallery title: text, then ===="
    assert "# %%" in path.read_text(), "sphinx-gallery cells: prose between the code"
    CHECKS[path.stem](run_example(path))
