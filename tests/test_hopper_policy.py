"""`stepmap reproduce hopper-policy --quick` (thesis ch. 4): tabulation, the three policies,
verification, robustness and the UKF study end to end; the JSON keys the issue names."""

import json

import numpy as np

from stepmap.optim.control.tabulation import Tabulation
from stepmap.tools.cli import main


def test_reproduce_hopper_policy_quick(tmp_path, renders_from_data):
    assert main(["reproduce", "hopper-policy", "--quick", "--out", str(tmp_path), "--workers", "1"]) == 0
    out = tmp_path / "hopper-policy"
    renders_from_data("hopper-policy", out)
    data = json.loads((out / "data.json").read_text())["data"]
    ver = data["verification"]
    assert set(ver) == {"linear", "quadratic", "network"} and all(0.0 <= v <= 1.0 for v in ver.values())
    assert sum(data["tabulation"]["status_counts"].values()) == data["tabulation"]["samples"] == 105
    for s in data["peer"].values():                       # both formulations meet the issue's peer criteria
        assert s["feasible_where_peer_feasible"] == 1.0 and s["share_mcot_within_1e-3"] >= 0.95
    assert data["peer"]["structured"]["share_braking_and_thrust"] == 0.0
    assert set(data["thresholds"]) == {"theta", "P", "xdot", "y", "h"} and set(data["thresholds_ukf"]) == {"xdot", "y"}
    report = (out / "report.md").read_text()
    assert "Fig. 21" in report and "thesis" in report
    for f in ("fig19_controls.png", "fig21_verification.png", "fig22_damping.png", "fig23_noise.png",
              "fig24_lyapunov.png", "ukf_sensor.png", "policy_quadratic.c", "table-structured.csv"):
        assert (out / f).stat().st_size > 500, f
    tab = Tabulation.load(out / "table-structured")
    assert len(tab) == 105 and np.all(tab["Pt"][tab["switch_side"] > 0] == 0) and np.all(tab["Pb"][tab["switch_side"] < 0] == 0)
