"""The ch. 2-3 reproduce targets (--quick): files written, the data they save, and their reports
rendered again from that data alone."""

import json
import shutil

import pytest

from stepmap.tools.comparison import keys_of
from stepmap.tools.reproduce import Context, render_target, run_target


def _run(name, tmp_path):
    report = run_target(name, Context(out=tmp_path, quick=True, seed=3, workers=1))
    out = tmp_path / name
    assert (out / "report.md").exists() and any(out.glob("*.png")) and any(out.glob("*.csv"))
    fresh = tmp_path / "fresh" / name
    fresh.mkdir(parents=True)
    shutil.copy(out / "data.json", fresh / "data.json")
    again = render_target(name, Context(out=fresh, quick=False, seed=99))
    assert again.markdown == report.markdown and (fresh / "report.md").read_text() == (out / "report.md").read_text()
    return report, json.loads((out / "data.json").read_text())["data"]


def test_walker_robustness_json(tmp_path):
    report, data = _run("walker-robustness", tmp_path)
    assert set(data["readings"]) == {"uniform", "difference", "half_normal"}
    for study in data["readings"].values():
        assert set(study["labels"]) == {"passive", "oclf-0.25", "oclf-0.5", "oclf-1"}
        assert (study["n_terrains"], study["n_steps"], study["seed"]) == (3, 400, 3)     # the thesis's 400 steps
        assert {0.005, 0.025, 0.05} <= set(study["sigmas"])                           # where it prints counts
        for r in study["rows"]:
            assert {"controller", "sigma", "steps_to_failure", "energy_per_step", "step_length", "max_torque"} <= set(r)
    assert "every compared count" in report.markdown
    assert {r["key"] for r in data["comparisons"]} == set(keys_of("walker-robustness"))


def test_kuo_nominal_json(tmp_path):
    report, data = _run("kuo-nominal", tmp_path)
    assert set(data["state"]) == {"theta_dot", "phi", "phi_dot"} and set(data["controls"]) == {"phi_minus", "P"}
    assert data["speed"] == pytest.approx(0.41) and data["step_length"] > 0 and data["step_time"] > 0
    speeds = [r["speed"] for r in data["family"]]
    assert len(speeds) >= 3 and min(speeds) < 0.41 < max(speeds) and speeds == sorted(speeds)
    nominal = min(data["family"], key=lambda r: abs(r["speed"] - 0.41))
    assert nominal["theta_dot0"] == pytest.approx(data["state"]["theta_dot"], abs=1e-10)
    # the continued family stays on the nominal's branch (phi0 = 0: the swing leg passes at mid-stance)
    assert max(abs(r["phi0"]) for r in data["family"]) < 1e-7


def test_walker_basin_json(tmp_path):
    _, data = _run("walker-basin", tmp_path)
    assert set(data["ratios"]) == {"0.25", "0.5", "1"} and all(v > 1 for v in data["ratios"].values())
    assert len(data["slope_range"]) == 2
