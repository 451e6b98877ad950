"""The documentation's generated parts: the API pages cover the front door, the gallery runs
every example but not examples/models/, and the first example runs as a user would run it."""

import importlib.util
import os
import re
import runpy
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"


def _ext(name: str):
    spec = importlib.util.spec_from_file_location(f"docs_ext_{name}", DOCS / "_ext" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_api_page_lists_every_front_door_name():
    import stepmap.optim as so

    text = _ext("api_pages").optim_page()
    listed = set(re.findall(r"^   (\w+)$", text, flags=re.M))
    assert listed == set(so.__all__)


def test_gallery_runs_every_example_but_not_the_model_files():
    conf = (DOCS / "conf.py").read_text()
    ignore = re.search(r'"ignore_pattern": r"(.+?)",', conf).group(1)
    run = re.search(r'"filename_pattern": r"(.+?)",', conf).group(1)
    for path in ("examples/models/rimless_wheel.py", "examples/models/__init__.py"):
        assert re.search(ignore, os.path.normpath(str(ROOT / path)))
    for path in ("examples/first_limit_cycle.py", "examples/rimless_wheel.py"):
        assert re.search(run, path) and not re.search(ignore, os.path.normpath(str(ROOT / path)))
    order = _ext("gallery_order").ExampleOrder(str(ROOT / "examples"))
    assert order("first_limit_cycle.py") < order("rimless_wheel.py") < order("stepping_stones.py") < order("zzz.py")


def test_first_example_runs(monkeypatch, capsys):
    monkeypatch.setenv("STEPMAP_EXAMPLES_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    pytest.importorskip("matplotlib")
    import matplotlib.pyplot as plt

    runpy.run_path(str(ROOT / "examples" / "first_limit_cycle.py"), run_name="__main__")
    plt.close("all")
    out = capsys.readouterr().out
    theta = float(re.search(r"theta\* = ([0-9.]+) rad", out).group(1))
    assert theta == pytest.approx(0.3465, abs=5e-5)          # thesis 5.5.1, printed to 4 digits
    multiplier = float(re.search(r"\|multipliers\|: \[([0-9.]+)", out).group(1))
    assert multiplier == pytest.approx(1.33, abs=5e-3)       # 5.5.1: largest eigenvalue 1.33
    ratios = [float(v) for v in re.search(r"ratios: \[([^\]]+)\]", out).group(1).split()]
    assert ratios and all(abs(r - multiplier) < 0.05 for r in ratios)   # the linearisation predicts the drift
