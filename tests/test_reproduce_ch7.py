"""The chapter 7 reproduce targets through the command line (--quick, --json)."""

import json


from stepmap.tools.cli import main
from stepmap.tools.reproduce import load_targets


def test_targets_are_registered():
    targets = load_targets()
    assert {"surrogate", "stepping-stones"} <= set(targets)


def test_surrogate_quick_json(tmp_path, capsys, renders_from_data):
    assert main(["reproduce", "surrogate", "--quick", "--out", str(tmp_path), "--workers", "2", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    renders_from_data("surrogate", tmp_path / "surrogate")
    per_rule = data["failures"]["per_rule"]
    for rule in ("FELL_BACKWARDS", "BELOW_GROUND", "TOOK_OFF_DOWNWARDS", "APEX_BELOW_LEG_LENGTH"):
        assert rule in per_rule
    assert data["failures"]["total"] == sum(per_rule.values())
    assert data["failures"]["total"] + data["successes"] == 100_000
    assert set(data["within_90pct"]) == {"next_xdot", "next_y", "energy", "t_fall", "t_stance", "t_rise", "step_length"}
    for name in ("dataset.npz", "dataset.json", "surrogate_box.npz", "fit_quality.png", "report.md"):
        assert (tmp_path / "surrogate" / name).exists()
    # resumable: the second run reuses the chunks of the first
    assert main(["reproduce", "surrogate", "--quick", "--out", str(tmp_path), "--workers", "1", "--resume",
                 "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["failures"] == data["failures"] and again["within_90pct"] == data["within_90pct"]


def test_always_faster_is_judged_plan_by_plan_and_explained_only_by_iterations():
    from stepmap.tools.experiments.stepping_stones import always_faster

    def plan(ms, iterations, solves=1):
        return {"seconds": ms / 1e3, "solver": "realtime-sqp", "solves": solves, "iterations": iterations}

    exact = [plan(10.0, 4), plan(12.0, 4), plan(9.0, 3)]
    row = always_faster([plan(1.0, 4), plan(2.0, 5), plan(1.5, 3)], exact)
    assert (row.verdict, row.ours, row.reason) == ("match", 3, None)
    # slower once, with more iterations (10 against 3): the reason names that plan; 10x per iteration
    row = always_faster([plan(1.0, 4), plan(1.2, 4), plan(10.0, 30)], exact)
    assert row.verdict == "differs" and row.ours == 2
    assert "plan 3 10.0 ms, 30 iterations" in row.reason and "10.0x faster" in row.reason
    # slower with no more iterations: nothing explains it
    row = always_faster([plan(1.0, 4), plan(20.0, 4), plan(1.0, 3)], exact)
    assert (row.verdict, row.reason) == ("differs", None)
    assert always_faster([], []).verdict == "differs"                   # no in-flight plan: not shown
