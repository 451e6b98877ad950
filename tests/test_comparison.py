"""The thesis's printed numbers beside ours: the list of numbers, the verdicts, the rows every
target must produce, the combined report's summary and the progress of a run."""

import json
import os

import pytest

from stepmap.tools import comparison, reproduce
from stepmap.tools.cli import main
from stepmap.tools.comparison import (SECTIONS, check_rows, claim, compare, counts, keys_of,
                                      parse_printed, thesis_numbers)
from stepmap.tools.reproduce import Context, Report, captured_output, run_target


def test_every_printed_number_is_listed_once_with_a_target_and_a_value():
    nums = thesis_numbers()
    targets = reproduce.load_targets()
    assert len(nums) > 300
    for key, n in nums.items():
        assert key.startswith(f"ch{n.chapter}.") and n.section == SECTIONS[n.chapter]
        assert n.target in targets, key
        assert n.thesis_text and n.where and n.quantity
        if n.claim:
            assert n.value is None
            continue
        assert n.value is not None
        if n.thesis is None:        # the value is the one number of the text (else the file states it)
            assert parse_printed(n.thesis_text) == n.value, key
    # every target reproduces something, and the chapters come in order in the file
    assert {n.target for n in nums.values()} == set(targets)
    chapters = [n.chapter for n in nums.values()]
    assert chapters == sorted(chapters)


def test_tables_are_listed_cell_by_cell():
    nums = thesis_numbers()
    # Table III(a): 7 steps x (cycle, theta, Pb, Pt, dE, Eb, Et, MCOT) and x_k for k >= 1
    assert sum(k.startswith("ch5.table3a.") for k in nums) == 7 * 8 + 6 * 2
    assert nums["ch5.table3b.k8.Pb"].value == 27.9249 and nums["ch5.table2.c5.E_k"].value == 2533.3107
    assert nums["ch7.s7.4.2.1.failed"].value == 68260 and nums["ch4.fig21.below_0.1.network"].value == 84


@pytest.mark.parametrize("text, value", [("68,260", 68260.0), ("about 9", 9.0), ("-0.0593", -0.0593), ("52%", 52.0),
                                         ("≈ 0.12", 0.12), ("131 minutes", 131.0)])
def test_printed_values_parse(text, value):
    assert parse_printed(text) == value


def test_parse_refuses_text_without_one_number():
    for text in ("zero", "between 2 and 4"):
        with pytest.raises(ValueError, match="one number"):
            parse_printed(text)


def test_verdict_at_the_printed_precision():
    # rounded or truncated to the printed 4 decimals is a match (the thesis truncates some)
    assert compare("ch2.s2.5.A", 0.37113).verdict == "match"
    assert compare("ch2.s2.5.theta_dot0", -0.059377).verdict == "match"        # truncated
    assert compare("ch2.s2.5.theta_dot0", -0.0596).verdict == "close"          # within 1 %
    row = compare("ch2.s2.5.theta_dot0", -0.07, why="because")
    assert (row.verdict, row.reason) == ("differs", "because")
    assert compare("ch5.s5.5.1.max_eigenvalue", 1.3289).verdict == "match"     # printed 1.33
    close = compare("ch2.fig3.area_ratio.c0.25", 19.45)
    assert close.verdict == "close" and "within 1 %" in close.reason
    # a count read as printed: "about 9", within 25 % or 5 steps is close
    assert compare("ch2.fig6a.steps.c1.s0.005", 9.4).verdict == "match"
    assert compare("ch2.fig6a.steps.c1.s0.005", 13).verdict == "close"
    assert compare("ch2.fig6a.steps.c1.s0.005", 400).verdict == "differs"
    # no value of ours is a difference, never a match
    assert compare("ch2.s2.5.A", None).verdict == "differs" and compare("ch2.s2.5.A", float("nan")).ours is None


def test_verdict_of_bounds_ranges_and_statements():
    assert compare("ch4.fig23.threshold.h", 0.005).verdict == "match"          # printed "< 0.01"
    assert compare("ch4.fig23.threshold.h", 0.16).verdict == "differs"
    assert compare("ch7.s7.4.3.3.speedup", 3.3).verdict == "match"            # "between 2 and 4"
    assert compare("ch7.s7.4.3.3.speedup", 9.0).verdict == "differs"
    assert compare("ch3.fig12.hip_cot_nominal", 0.0004).verdict == "match"    # "zero", judged at 3 decimals
    assert compare("ch3.fig12.hip_cot_nominal", 0.249).verdict == "differs"
    yes, no = claim("ch2.fig3.order", True, why="unused"), claim("ch2.fig3.order", False, why="the slopes")
    assert (yes.verdict, yes.reason, no.verdict, no.reason) == ("match", None, "differs", "the slopes")
    with pytest.raises(ValueError, match="statement"):
        compare("ch2.fig3.order", 1.0)
    with pytest.raises(ValueError, match="number"):
        claim("ch2.s2.5.A", True)


def test_a_row_has_the_docs_contract_shape():
    row = compare("ch5.table2.c1.E_k", 593.77, why="Table II's column").as_json()
    assert list(row) == ["key", "chapter", "where", "quantity", "thesis", "thesis_text", "ours", "units", "verdict",
                         "reason", "section"]
    assert row["section"] == "ch5-funnels" and row["thesis"] == 588.9249 and row["thesis_text"] == "588.9249"
    json.dumps(row, allow_nan=False)


def test_a_target_must_give_exactly_its_rows():
    keys = keys_of("walker-basin")
    rows = [{"key": k} for k in keys]
    check_rows("walker-basin", rows)
    with pytest.raises(RuntimeError, match="no row for ch2.fig3.order"):
        check_rows("walker-basin", rows[:-1])
    with pytest.raises(RuntimeError, match="not of this target.*ch2.s2.5.A"):
        check_rows("walker-basin", rows + [{"key": "ch2.s2.5.A"}])
    with pytest.raises(RuntimeError, match="repeated"):
        check_rows("walker-basin", rows + rows[:1])


def test_counts_separate_explained_from_unexplained_differences():
    rows = [compare("ch2.s2.5.A", 0.3711).as_json(), compare("ch2.s2.5.A", 0.3712).as_json(),
            compare("ch2.s2.5.A", 0.5, why="x").as_json(), compare("ch2.s2.5.A", 0.5).as_json()]
    assert counts(rows) == {"match": 2, "close": 0, "differs_explained": 1, "differs_unexplained": 1}


@pytest.fixture
def toy_with_rows(monkeypatch):
    """A toy target that owns two keys of the file (taken from fixed-points for the test)."""
    reproduce.load_targets()
    nums = dict(thesis_numbers())
    for key in ("ch2.s2.5.A", "ch2.fig3.order"):
        monkeypatch.setitem(nums, key, comparison.ThesisNumber(**{**nums[key].__dict__, "target": "toy"}))
    monkeypatch.setattr(comparison, "thesis_numbers", lambda: nums)
    monkeypatch.setattr(reproduce, "thesis_numbers", lambda: nums)

    def compute(ctx):
        return {"comparisons": [compare("ch2.s2.5.A", 0.37111).as_json(),
                                claim("ch2.fig3.order", False, why="the slope range").as_json()],
                "run_sizes": {"steps": 3}}

    def render(data, ctx):
        return Report("toy", "Toy", "toy report")

    monkeypatch.setitem(reproduce.REGISTRY, "toy", reproduce.Target("toy", "toy", compute, render))
    return nums


def test_the_rows_are_saved_and_shown_in_the_report(tmp_path, toy_with_rows):
    run_target("toy", Context(out=tmp_path, quick=True))
    data = json.loads((tmp_path / "toy" / "data.json").read_text())["data"]
    assert [r["verdict"] for r in data["comparisons"]] == ["match", "differs"]
    md = (tmp_path / "toy" / "report.md").read_text()
    assert "beside ours" in md and "the slope range" in md and "| 0.3711 |" in md


def test_a_target_missing_a_row_is_refused(tmp_path, toy_with_rows, monkeypatch):
    monkeypatch.setitem(reproduce.REGISTRY, "toy", reproduce.Target(
        "toy", "toy", lambda ctx: {"comparisons": [compare("ch2.s2.5.A", 0.37).as_json()]},
        lambda data, ctx: Report("toy", "Toy", "")))
    with pytest.raises(RuntimeError, match="reproduce toy: no row for ch2.fig3.order"):
        run_target("toy", Context(out=tmp_path))
    assert not (tmp_path / "toy").exists()


def test_summary_lists_every_row_in_chapter_order_with_sizes_and_counts(toy_with_rows):
    rows = [compare("ch2.s2.5.A", 0.37111).as_json(), claim("ch2.fig3.order", False, why="slopes").as_json()]
    rep = {"toy": Report("toy", "Toy", "", data={"comparisons": rows[::-1], "run_sizes": {"steps": 3}})}
    md = reproduce.summary(rep, seconds=90.0)
    assert "1.5 min" in md and "* `toy`: steps 3" in md
    assert "**1** match" in md and "**1** differ with a stated reason" in md and "**0** differ unexplained" in md
    assert "### Chapter 2" in md and md.index("A = d theta_dot") < md.index("basin area against c")
    assert "(./toy/report.md)" in md and "[2.5](./toy/report.md)" in md        # each row links to its report
    assert "| [2: Simplest walker" in md and "| 2 | 1 | 0 | 1 | 0 |" in md             # the chapter's counts
    assert "no experiment explains" not in md
    # a difference without a reason is listed up front, before the chapter tables
    rows[1] = claim("ch2.fig3.order", False).as_json()
    md = reproduce.summary({"toy": Report("toy", "Toy", "", data={"comparisons": rows})})
    listed = md.index("no experiment explains yet")
    assert listed < md.index("basin area against c", listed) < md.index("### Chapter 2")
    assert "**1** differ unexplained" in md and "| 2 | 1 | 0 | 0 | 1 |" in md


def test_progress_lines_go_to_stdout_when_piped(tmp_path, capsys, toy_with_rows):
    assert main(["reproduce", "toy", "--quick", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "toy: started" and out[1].startswith("toy: done in ") and "report.md" in out[1]
    assert main(["reproduce", "toy", "--quick", "--out", str(tmp_path), "--json"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out)["run_sizes"] == {"steps": 3} and "toy: started" in cap.err


def test_captured_output_takes_what_c_code_writes(capfd):
    with captured_output() as said:
        os.write(1, b"qpOASES banner\n")
        os.write(2, b"Assertion failed\n")
    assert said == ["qpOASES banner", "Assertion failed"]
    seen = capfd.readouterr()
    assert "banner" not in seen.out and "Assertion" not in seen.err


def _toy_compute(ctx):
    return {"n": len(ctx.out.name), "comparisons": []}


def _toy_render(data, ctx):
    return Report(ctx.out.name, ctx.out.name, f"{data['n']} letters")


def _print_line(line):
    print(line, flush=True)


def test_reproduce_all_runs_targets_at_once_and_keeps_their_order(tmp_path, monkeypatch, capfd):
    toys = {n: reproduce.Target(n, n, _toy_compute, _toy_render) for n in ("toy-b", "toy-a", "toy-cc")}
    monkeypatch.setattr(reproduce, "load_targets", lambda: toys)
    monkeypatch.setattr(reproduce, "REGISTRY", toys)
    reports = reproduce.run_all(Context(out=tmp_path, quick=True), progress=_print_line, jobs=2)
    assert list(reports) == ["toy-a", "toy-b", "toy-cc"] and reports["toy-cc"].markdown == "6 letters"
    out = capfd.readouterr().out
    for i, n in enumerate(["toy-a", "toy-b", "toy-cc"], 1):
        assert f"[{i}/3] {n}: started" in out and f"[{i}/3] {n}: done in" in out
    readme = (tmp_path / "README.md").read_text()
    assert readme.index("## toy-a") < readme.index("## toy-b") < readme.index("## toy-cc")
    with pytest.raises(ValueError, match="jobs"):
        reproduce.run_all(Context(out=tmp_path), jobs=0)
