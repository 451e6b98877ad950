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


def subcommands():
    """(name, parser) of every ``stepmap`` subcommand."""
    import argparse

    from stepmap.tools.cli import parser

    sub = next(a for a in parser()._actions if isinstance(a, argparse._SubParsersAction))
    return list(sub.choices.items())


def test_cli_page_is_generated_from_the_parser():
    text = (DOCS / "cli.md").read_text()
    assert re.search(r"\.\. argparse::\n   :module: stepmap\.tools\.cli\n   :func: parser\n", text)
    assert "cli" in (DOCS / "index.md").read_text().split("```{toctree}")[1]


def test_every_command_and_option_says_what_it_is():
    """The generated page shows each command's and option's help: none may be missing, and a
    MODEL is described the same way everywhere, naming every built-in model."""
    import argparse

    from stepmap.models import SOURCE_HELP
    from stepmap.optim import model_names

    assert all(name in SOURCE_HELP for name in model_names())
    commands = subcommands()
    assert {"codegen", "limit-cycle", "step", "oclf", "reproduce", "bench", "animate"} <= {n for n, _ in commands}
    for name, sub in commands:
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            what = f"stepmap {name} {'/'.join(action.option_strings) or action.dest}"
            assert action.help, f"{what} has no help"
            assert "generated model" not in action.help, what
            if action.dest == "model" and not action.option_strings:
                assert action.help == SOURCE_HELP, what
