"""docs/own-model.md runs as written (issue 25 item 13): its declaration is saved as my_model.py in a
temporary folder, every ``stepmap`` command of its console blocks runs there and succeeds, and its
Python blocks run in order in one namespace, with the numbers the page quotes."""

import re
import shlex
import sys
from pathlib import Path

import numpy as np
import pytest

from stepmap.tools.cli import main

PAGE = Path(__file__).resolve().parent.parent / "docs" / "own-model.md"
FENCE = re.compile(r"^```(python|console)\n(.*?)^```", re.M | re.S)


def _blocks() -> list[tuple[str, str]]:
    return FENCE.findall(PAGE.read_text())


def test_the_page_declares_one_model_and_runs_commands_and_python():
    kinds = [kind for kind, _ in _blocks()]
    assert kinds.count("console") >= 3 and kinds.count("python") >= 4
    assert sum("def build(" in text for _, text in _blocks()) == 1


def test_the_own_model_page_runs_as_written(tmp_path, monkeypatch, capsys):
    blocks = _blocks()
    declaration = next(text for kind, text in blocks if kind == "python" and "def build(" in text)
    (tmp_path / "my_model.py").write_text(declaration)
    monkeypatch.chdir(tmp_path)
    # CasADi's virtual machine, no C compiled: the page's numbers are the same (a user's first
    # run also starts interpreted while its libraries compile), and a test process that ends
    # leaves no compilation running for libraries nobody uses again
    monkeypatch.setenv("STEPMAP_JIT", "0")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "my_model", raising=False)
    namespace: dict = {}
    commands = 0
    for kind, text in blocks:
        if text is declaration:
            continue
        if kind == "console":
            for line in text.splitlines():
                argv = shlex.split(line.split("  #")[0])
                assert argv[0] == "stepmap", line
                code = main(argv[1:])
                out = capsys.readouterr()
                assert code == 0, f"{line}\n{out.out}\n{out.err}"
                commands += 1
        else:
            exec(compile(text, f"{PAGE.name} block", "exec"), namespace)
    assert commands >= 9
    # the numbers the page quotes: omega* and its multiplier cos^2(0.4), in closed form
    g, slope = 9.81, 0.08
    omega = -np.cos(0.4) * np.sqrt(4 * g * np.sin(0.2) * np.sin(slope) / np.sin(0.4) ** 2)
    cycle = namespace["cycle"]
    assert cycle.ok and cycle.state["omega"] == pytest.approx(omega, rel=1e-10) and round(omega, 4) == -1.8669
    assert abs(cycle.multipliers[0]) == pytest.approx(np.cos(0.4) ** 2, rel=1e-9)
    assert namespace["sol"].ok and namespace["report"].ok
    assert (tmp_path / "walk.gif").stat().st_size > 0 and (tmp_path / "generated_here" / "pendulum_walker.py").exists()
