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


#: words that mark a page as unfinished: a placeholder for a figure still to be measured, or a
#: thesis value said to be missing (the full thesis prints them all, data/thesis_numbers.json)
UNFINISHED = re.compile(r"\b\w*PLACEHOLDER\w*\b|\bTBD\b|\bwithheld\b", re.I)


def _written_pages():
    yield ROOT / "README.md"
    yield from sorted(DOCS.rglob("*.md"))
    for folder in ("tools", "optim", "symbolic", "data"):
        yield from sorted(p for p in (ROOT / folder).rglob("*") if p.suffix in (".py", ".md", ".json"))


def test_no_placeholder_or_withheld_value_left():
    found = [f"{p.relative_to(ROOT)}:{text[:m.start()].count(chr(10)) + 1}: {m.group()}"
             for p in _written_pages() for text in [p.read_text(errors="replace")] for m in UNFINISHED.finditer(text)]
    assert not found, "unfinished text: " + "; ".join(found)


def test_readme_states_the_main_jobs_time_on_two_cores():
    text = (ROOT / "README.md").read_text()
    head = text.split("---")[0]
    assert re.search(r"\b\d+(\.\d+)? min\b", head) and re.search(r"\b2[- ](idle )?cores?\b", head), \
        "README: the main job's measured time on 2 cores"
