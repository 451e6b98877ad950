"""The documentation's generated parts: the API pages cover the front door, the gallery runs
every example (in its order) but not examples/models/ (tests/test_examples.py runs them)."""

import importlib.util
import os
import re
from pathlib import Path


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
    assert order("first_limit_cycle.py") < order("first_oclf.py") < order("stepping_stones.py") < order("rimless_wheel.py") \
        < order("zzz.py")
    listed = set(_ext("gallery_order").ORDER)
    missing = {p.name for p in (ROOT / "examples").glob("*.py")} - listed
    assert not missing, f"examples not placed in docs/_ext/gallery_order.py's ORDER: {sorted(missing)}"
