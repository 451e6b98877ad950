"""The chapter 7 reproduce targets: registered, and the report's judgement of "always faster" (their
--quick runs' data is checked on the main job in tests/test_main_job.py)."""


from stepmap.tools.reproduce import load_targets


def test_targets_are_registered():
    targets = load_targets()
    assert {"surrogate", "stepping-stones"} <= set(targets)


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
