"""The main job, ``stepmap reproduce all --quick``, run once (slow): a row beside every number the
thesis prints, and each target's promised data, checked on that one run (the per-target checks
used to run their targets again, the stepping-stone report twice)."""

import contextlib
import io

import pytest

from stepmap.optim.infra.store import read_sealed_json
from stepmap.tools import reproduce
from stepmap.tools.cli import main
from stepmap.tools.comparison import thesis_numbers

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def main_job(tmp_path_factory):
    """The folder of one ``reproduce all --quick`` run and what it printed."""
    out = tmp_path_factory.mktemp("reproduce-all")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert main(["reproduce", "all", "--quick", "--out", str(out)]) == 0
    return out, printed.getvalue()


def data(main_job, name):
    """Target ``name``'s saved data (its checksum verified)."""
    return read_sealed_json(main_job[0] / name / "data.json")["data"]


def test_reproduce_all_quick_has_a_row_for_every_printed_number(main_job):
    """A row beside every number of data/thesis_numbers.json in the targets' data, every "differs"
    row with its reason, the summary at the top of README.md, one progress line per target start
    and end on stdout."""
    out, printed = main_job
    names = sorted(reproduce.load_targets())
    for name in names:
        assert f"{name}: started" in printed and f"{name}: done in" in printed
    rows = {r["key"]: r for name in names for r in data(main_job, name)["comparisons"]}
    assert set(rows) == set(thesis_numbers())
    unexplained = sorted(k for k, r in rows.items() if r["verdict"] == "differs" and not r["reason"])
    assert not unexplained, f"differences without a reason: {unexplained}"
    readme = (out / "README.md").read_text()
    assert readme.index("## Summary") < readme.index("## ", readme.index("## Summary") + 3)


@pytest.mark.parametrize("name", sorted(reproduce.load_targets()))
def test_every_report_renders_again_from_its_data_alone(main_job, name, renders_from_data):
    out = main_job[0] / name
    assert (out / "report.md").exists() and any(out.glob("*.png"))
    renders_from_data(name, out)


def test_stepping_stones(main_job):
    d = data(main_job, "stepping-stones")
    for run in ("baseline", "mpc_exact", "mpc_surrogate"):
        r = d[run]
        assert r["footholds_on_stones"] is True
        assert {"median", "max"} <= set(r["solve_seconds"])
        assert r["steps"] > 0 and r["mcot"] > 0
    # the baseline sees the whole terrain and is seeded by the MPC runs, so it is no worse; up to the
    # smoothing: plans minimise the energy with |a| smoothed (eps = 1e-3), MCOT is measured with eps = 0
    assert d["baseline"]["mcot"] <= min(d["mpc_exact"]["mcot"], d["mpc_surrogate"]["mcot"]) + 1e-4
    assert "mpc_exact_converged" not in d                               # a full-size run only
    for run in ("mpc_exact", "mpc_surrogate", "mpc_surrogate_converged"):
        r = d[run]
        assert r["status"] == "solved" and len(r["initial_plan_seconds"]) == 1          # the first plan, apart
        assert r["plans"] == len(r["executed"]["x"])
    for run in ("mpc_exact", "mpc_surrogate"):          # prepared during the step before each apex
        r, after = d[run], d[f"{run}_unprepared"]
        assert r["preparation_seconds"]["prepared"] == r["plans"] - 1 and after["preparation_seconds"] == {"prepared": 0}
        # the apex measured exactly: the same plans, up to the SQP's convergence from another start
        # (the prepared plan starts from its prediction; 1.2e-9 apart measured; its tol is 1e-6)
        assert r["mcot"] == pytest.approx(after["mcot"], abs=1e-6)
    assert d["noisy_study"]["runs"] == 5                              # --quick: 5 seeded terrains
    assert d["terrain"]["goal"] > d["config"]["horizon"]            # the first plan does not see the goal
    fatrop = next(r for r in d["qp_solvers"] if r["qpsol"] == "fatrop")
    assert fatrop["converged"] == fatrop["problems"] or "fatrop failed" in fatrop["error"]


def test_hopper_funnels(main_job):
    d = data(main_job, "hopper-funnels")
    assert len(d["table_ii"]) == 5
    for r in d["table_ii"]:
        assert {"fixed_point", "theta", "max_eigenvalue", "E_k", "mcot"} <= set(r) and r["certified"]
        assert r["E_k"] == pytest.approx(r["closed_form_E_k"], rel=1e-6)      # eq 5.4 of a passive stance
    table2 = [r for r in d["comparisons"] if r["key"].startswith("ch5.table2.") and r["key"].endswith(".E_k")]
    assert len(table2) == 5 and all(r["verdict"] != "differs" or "closed form" in r["reason"] for r in table2)
    for plan in (d["example_2"]["plan"], d["example_3"]["a"], d["example_3"]["b"]):      # Tables I and III
        assert plan["rows"] and all({"x", "theta", "Pb", "Pt", "mcot"} <= set(r) for r in plan["rows"])
    assert abs(d["example_3"]["a"]["steps"] - 7) <= 2 and abs(d["example_3"]["b"]["steps"] - 9) <= 2


def test_hopper_rrt(main_job):
    d = data(main_job, "hopper-rrt")
    assert set(d["generalisation"]) == {"{3.5, 1.3}", "{2, 1.7}", "{7, 1.3}"}
    assert all(0 <= g["share_V1_below_0.3"] <= 1 for g in d["generalisation"].values())
    assert len(d["scenarios"]) == 4
    for s in d["scenarios"]:
        assert {"name", "reached", "steps", "energy", "rrt_star"} <= set(s)
        assert {"reached", "steps", "energy"} <= set(s["rrt_star"])
