"""The hopper-funnels and hopper-rrt reports' closed-form and reason checks (their --quick runs'
JSON keys and the step counts of thesis 5.5.3 are checked in tests/test_main_job.py, on the main job)."""


import pytest



def test_passive_cycle_spring_work_is_its_closed_form():
    """Eq 5.4's E^k integrated along the stance against k (l0 - l_min)^2 = F_max^2 / k, which holds
    for a passive stance (the spring stores and returns (k/2) (l0 - l_min)^2): Table II's cycles."""
    from stepmap.optim.core.limit_cycle import fixed_point
    from stepmap.tools.experiments.funnels import _energy_check

    for x in ((2.0, 1.2), (5.0, 2.0)):
        lc = fixed_point("hopper", list(x), free=("theta",))
        e = _energy_check(lc)
        assert lc.outputs["E_k"] == pytest.approx(e["closed_form_E_k"], rel=1e-6)
        assert lc.outputs["mcot"] == pytest.approx(lc.outputs["energy"] / (e["weight"] * e["step_length"]))


def test_rrt_step_count_reasons_name_the_planner_that_reaches_the_printed_count():
    """A differing step count is explained by the seeds' spread of the plain RRT, else by RRT*
    minimising the steps reaching the printed count; otherwise it stays unexplained."""
    from stepmap.tools.experiments.rrt import _steps_why

    def scen(rrt, star):
        st = {"runs": 4, "reached": 4, "min_steps": rrt[0] - 1, "max_steps": rrt[1] - 1}
        return {"rrt_over_seeds": st, "rrt_star_steps": {"reached": 4, "min_steps": star[0] - 1, "max_steps": star[1] - 1}}

    assert "printed count among them" in _steps_why(scen((5, 9), (5, 5)), 5) and "RRT*" not in _steps_why(
        scen((5, 9), (5, 5)), 5)
    assert "RRT* minimising the step count on the same seeds 6-7" in _steps_why(scen((8, 11), (6, 7)), 6)
    assert _steps_why(scen((8, 11), (7, 8)), 5) is None
