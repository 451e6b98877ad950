"""The main job, ``stepmap reproduce all --quick``, run once (slow): a row beside every number the
thesis prints, each report rendered again from its data alone, and each target's promised data,
checked on that one run (the per-target checks used to run their targets again, in the fast suite
and the slow one, the stepping-stone report twice)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from stepmap.optim.control.tabulation import Tabulation
from stepmap.optim.infra.store import read_sealed_json
from stepmap.tools import reproduce
from stepmap.tools.cli import main
from stepmap.tools.comparison import ThesisComparison, keys_of, thesis_numbers

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def main_job(tmp_path_factory):
    """The folder of one ``stepmap reproduce all --quick`` run and what it printed to a pipe."""
    out = tmp_path_factory.mktemp("reproduce-all")
    run = subprocess.run([sys.executable, "-m", "stepmap.tools.cli", "reproduce", "all", "--quick", "--out", str(out)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-3000:]
    print(run.stdout)                                   # the targets' times, for the CI log
    return out, run.stdout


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


def test_every_comparison_row_is_well_formed(main_job):
    """Each target's run gives a row for each of its printed numbers (run_target refuses one that
    does not), every row a valid ThesisComparison, every difference with a reason."""
    for name in sorted(reproduce.load_targets()):
        rows = data(main_job, name)["comparisons"]
        assert sorted(r["key"] for r in rows) == sorted(keys_of(name))
        for r in rows:
            ThesisComparison(**r)
            assert r["verdict"] != "differs" or r["reason"], r["key"]


def test_hopper_policy(main_job):
    """ch. 4: tabulation, the three policies, verification, robustness and the UKF study."""
    out = main_job[0] / "hopper-policy"
    d = data(main_job, "hopper-policy")
    ver = d["verification"]
    assert set(ver) == {"linear", "quadratic", "network"} and all(0.0 <= v <= 1.0 for v in ver.values())
    assert sum(d["tabulation"]["status_counts"].values()) == d["tabulation"]["samples"] == 105
    for s in d["peer"].values():                       # both formulations meet the issue's peer criteria
        assert s["feasible_where_peer_feasible"] == 1.0 and s["share_mcot_within_1e-3"] >= 0.95
    assert d["peer"]["structured"]["share_braking_and_thrust"] == 0.0
    assert set(d["thresholds"]) == {"theta", "P", "xdot", "y", "h"} and set(d["thresholds_ukf"]) == {"xdot", "y"}
    assert set(d["thresholds_normal"]) == {"theta", "P", "xdot", "y"}
    rows = {r["key"]: r for r in d["comparisons"]}
    # the periodic motion's own step loses the printed 6 % and 10 % (4.4.3.5)
    assert all(rows[f"ch4.s4.4.3.5.energy_drop.c_v{v}"]["verdict"] == "match" for v in (100, 200))
    # a differing Fig. 21 share or Fig. 23 threshold says what each reading tried gave
    for k in ("linear", "quadratic", "network"):
        r = rows[f"ch4.fig21.below_0.1.{k}"]
        assert r["verdict"] != "differs" or all(w in r["reason"] for w in d["fig21_readings"])
    for k in ("theta", "P", "xdot", "y"):
        r = rows[f"ch4.fig23.threshold.{k}"]
        assert r["verdict"] != "differs" or "normal" in r["reason"]
    report = (out / "report.md").read_text()
    assert "Fig. 21" in report and "thesis" in report
    for f in ("fig19_controls.png", "fig21_verification.png", "fig22_damping.png", "fig23_noise.png",
              "fig24_lyapunov.png", "ukf_sensor.png", "policy_quadratic.c", "table-structured.csv"):
        assert (out / f).stat().st_size > 500, f
    tab = Tabulation.load(out / "table-structured")
    assert len(tab) == 105 and np.all(tab["Pt"][tab["switch_side"] > 0] == 0) and np.all(tab["Pb"][tab["switch_side"] < 0] == 0)


def test_peer_oclf(main_job):
    out = main_job[0] / "peer-oclf"
    d = data(main_job, "peer-oclf")
    assert {"rows_compared", "feasible_where_peer_feasible", "share_mcot_within_1e-3", "median_solve_ms"} <= set(d)
    assert d["feasible_where_peer_feasible"] == 1.0 and d["share_mcot_within_1e-3"] >= 0.95
    assert len(d["per_fixed_point"]) == 7
    assert (out / "control_maps.png").stat().st_size > 10_000 and (out / "rows.csv").exists()
    assert "SNOPT" in (out / "report.md").read_text()


def test_surrogate_and_its_resume(main_job, capsys):
    """ch. 7's dataset and fits; a second run with --resume reuses the first's chunks and gives the
    same counts and shares."""
    d = data(main_job, "surrogate")
    per_rule = d["failures"]["per_rule"]
    for rule in ("FELL_BACKWARDS", "BELOW_GROUND", "TOOK_OFF_DOWNWARDS", "APEX_BELOW_LEG_LENGTH"):
        assert rule in per_rule
    assert d["failures"]["total"] == sum(per_rule.values())
    assert d["failures"]["total"] + d["successes"] == 100_000
    assert set(d["within_90pct"]) == {"next_xdot", "next_y", "energy", "t_fall", "t_stance", "t_rise", "step_length"}
    for name in ("dataset.npz", "dataset.json", "surrogate_box.npz", "fit_quality.png", "report.md"):
        assert (main_job[0] / "surrogate" / name).exists()
    assert main(["reproduce", "surrogate", "--quick", "--out", str(main_job[0]), "--workers", "1", "--resume",
                 "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert again["failures"] == d["failures"] and again["within_90pct"] == d["within_90pct"]


def test_walker_robustness(main_job):
    d = data(main_job, "walker-robustness")
    assert set(d["readings"]) == {"uniform", "difference", "half_normal"}
    for study in d["readings"].values():
        assert set(study["labels"]) == {"passive", "oclf-0.25", "oclf-0.5", "oclf-1"}
        assert (study["n_terrains"], study["n_steps"]) == (3, 400)     # the thesis's 400 steps
        assert {0.005, 0.025, 0.05} <= set(study["sigmas"])                           # where it prints counts
        for r in study["rows"]:
            assert {"controller", "sigma", "steps_to_failure", "energy_per_step", "step_length", "max_torque"} <= set(r)
    assert "every compared count" in (main_job[0] / "walker-robustness" / "report.md").read_text()


def test_kuo_nominal(main_job):
    d = data(main_job, "kuo-nominal")
    assert set(d["state"]) == {"theta_dot", "phi", "phi_dot"} and set(d["controls"]) == {"phi_minus", "P"}
    assert d["speed"] == pytest.approx(0.41) and d["step_length"] > 0 and d["step_time"] > 0
    speeds = [r["speed"] for r in d["family"]]
    assert len(speeds) >= 3 and min(speeds) < 0.41 < max(speeds) and speeds == sorted(speeds)
    nominal = min(d["family"], key=lambda r: abs(r["speed"] - 0.41))
    assert nominal["theta_dot0"] == pytest.approx(d["state"]["theta_dot"], abs=1e-10)
    # the continued family stays on the nominal's branch (phi0 = 0: the swing leg passes at mid-stance)
    assert max(abs(r["phi0"]) for r in d["family"]) < 1e-7


def test_walker_basin(main_job):
    d = data(main_job, "walker-basin")
    assert set(d["ratios"]) == {"0.25", "0.5", "1"} and all(v > 1 for v in d["ratios"].values())
    assert len(d["slope_range"]) == 2
