"""The documentation's generated parts: the API pages cover the front door, the gallery runs
every example (in its order) but not examples/models/ (tests/test_examples.py runs them)."""

import importlib.util
import os
import re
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
                assert action.help.startswith(SOURCE_HELP), what      # a command may add what it needs


# -- the comparison tables of the chapter pages (docs/_ext/comparisons.py) -----------------------
def comparison_row(key, section, verdict="match", reason=None, ours=1.2361):
    """A row in the shape of the reports' data.json ``comparisons`` (tools/comparison.py)."""
    return {"key": key, "chapter": int(section[2]), "where": "Table II", "quantity": f"E_i^k ({key})",
            "thesis": 1.234, "thesis_text": "1.234", "ours": ours, "units": "J/kg", "verdict": verdict,
            "reason": reason, "section": section}


def write_report(folder, target, rows):
    import json

    (folder / target).mkdir(parents=True)
    (folder / target / "data.json").write_text(json.dumps({"title": target, "comparisons": rows}))


def test_comparison_rows_are_read_per_chapter_page_in_report_order(tmp_path):
    cmp = _ext("comparisons")
    write_report(tmp_path, "b-funnels", [comparison_row("ch5.b", "ch5-funnels"), comparison_row("ch6.x", "ch6-rrt")])
    write_report(tmp_path, "a-funnels", [comparison_row("ch5.a", "ch5-funnels", "differs", "a 1 % drift, see 5.5")])
    (tmp_path / "no-rows").mkdir()                     # a report without data.json is no report
    rows = cmp.read_reports(tmp_path, "ch5-funnels")
    assert [r["key"] for r in rows] == ["ch5.a", "ch5.b"]
    assert [r["key"] for r in cmp.read_reports(tmp_path, "ch6-rrt")] == ["ch6.x"]
    text = cmp.table(rows).astext()
    for piece in ("E_i^k (ch5.a)", "Table II", "1.234", "1.236 J/kg", "differs", "a 1 % drift, see 5.5", "match"):
        assert piece in text


def test_a_comparison_row_of_the_wrong_shape_is_refused(tmp_path):
    cmp = _ext("comparisons")
    bad = {"missing field": {k: v for k, v in comparison_row("k", "ch5-funnels").items() if k != "ours"},
           "unknown verdict": comparison_row("k", "ch5-funnels", verdict="same"),
           "differs without a reason": comparison_row("k", "ch5-funnels", verdict="differs")}
    for what, row in bad.items():
        folder = tmp_path / what.replace(" ", "_")
        write_report(folder, "t", [row])
        with pytest.raises(cmp.RowError):
            cmp.read_reports(folder, "ch5-funnels")


def test_table_formats_numbers_and_missing_values():
    cmp = _ext("comparisons")
    assert cmp.number(0.589057) == "0.5891"
    assert cmp.number(44013) == "44,013" and cmp.number(68260.0, "steps") == "68,260 steps"
    assert cmp.number(None) == cmp.number(float("nan")) == "—"
    assert "verdict" not in cmp.table([_ext("beside").row("theta*", 0.3465, "0.3465")]).astext()


def test_without_reports_a_chapter_page_lists_the_thesis_numbers_and_their_targets():
    from stepmap.tools.comparison import SECTIONS, thesis_numbers

    cmp = _ext("comparisons")
    numbers = list(thesis_numbers().values())
    for section in SECTIONS.values():
        rows, targets = cmp.printed_rows(section)
        mine = [n for n in numbers if n.section == section]
        assert len(rows) == len(mine) > 0, section
        assert set(targets) == {n.target for n in mine}
        text = cmp.table(rows).astext()
        assert "verdict" not in text and all(n.thesis_text in text for n in mine)
    assert sum(len(cmp.printed_rows(s)[0]) for s in SECTIONS.values()) == len(numbers)


def test_every_chapter_page_shows_its_comparisons():
    pages = sorted((DOCS / "chapters").glob("ch*.md"))
    assert len(pages) == 6
    for page in pages:
        assert f".. comparisons:: {page.stem}\n" in page.read_text(), page.name
    try:
        from stepmap.tools.comparison import SECTIONS       # the reports' side of the contract
    except ImportError:
        return
    assert set(SECTIONS.values()) == {p.stem for p in pages}


# -- inline names on the narrative pages link to the API (docs/_ext/api_links.py) --------------
def test_inline_names_link_only_when_they_name_one_object():
    import doctest

    result = doctest.testmod(_ext("api_links"), optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 9 and result.failed == 0


def test_inline_name_in_a_link_or_a_code_block_is_left_alone():
    from docutils import nodes

    links = _ext("api_links")
    table = {"step_map": ("stepmap.optim.step_map", "api/optim", "stepmap.optim.step_map")}
    inside = nodes.reference("", "", nodes.literal("", "step_map"), refuri="x.html")
    block = nodes.literal("", "step_map", language="python")
    called = nodes.literal("", "stepmap.optim.step_map(m, x)")
    page = nodes.paragraph("", "", inside, block, called, nodes.literal("", "batch"))
    assert links.link(page, "chapters/ch2", table | {"stepmap.optim.step_map": table["step_map"]},
                      lambda a, b: "../" + b + ".html") == 1
    assert page[2]["refuri"] == "../api/optim.html#stepmap.optim.step_map"
    assert isinstance(page[0][0], nodes.literal) and isinstance(page[1], nodes.literal) and isinstance(page[3], nodes.literal)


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
