"""The command line: JSON keys, exit codes, CSV batch form."""

import csv
import json

import pytest

from stepmap.tools.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_limit_cycle_hopper_json(capsys):
    code, out, _ = run(capsys, "limit-cycle", "hopper", "--state", "xdot=5", "y=1.3", "--json")
    assert code == 0
    data = json.loads(out)
    assert {"state", "controls", "multipliers", "residual", "period", "outputs"} <= set(data)
    assert abs(data["controls"]["theta"] - 0.3465) < 1e-4
    assert data["multipliers"] == sorted(data["multipliers"], reverse=True)


def test_limit_cycle_walker_json(capsys):
    code, out, _ = run(capsys, "limit-cycle", "simplest_walker", "--param", "gamma=0.009", "--json")
    assert code == 0
    assert abs(json.loads(out)["state"]["phi"] + 0.0532) < 1e-4


def test_step_json_and_failure_name(capsys):
    code, out, _ = run(capsys, "step", "hopper", "--state", "xdot=5", "y=1.3", "--control", "theta=0.3465",
                       "Pb=0", "Pt=0", "--json")
    data = json.loads(out)
    assert code == 0 and data["failure"] is None and set(data["next_state"]) == {"xdot", "y"}
    assert {"E_k", "E_b", "E_t", "step_length", "mcot", "t_fall", "t_compression", "t_restitution",
            "t_rise"} <= set(data["outputs"])
    code, out, _ = run(capsys, "step", "hopper", "--state", "xdot=5", "y=0.8", "--control", "theta=0.3", "--json")
    assert code == 0 and json.loads(out)["failure"] == "NO_TOUCHDOWN"


@pytest.mark.parametrize("argv,needle", [
    (["step", "biped", "--state", "x=1"], "neither a built-in model"),
    (["step", "hopper", "--state", "xdot=5", "height=1"], "height"),
    (["step", "hopper", "--state", "xdot=5", "y=1.3", "--param", "mass=3"], "mass"),
    (["step", "hopper", "--state", "xdot=nan", "y=1.3"], "xdot"),
    (["step", "hopper", "--state", "xdot=5"], "'y' is required"),
    (["step", "hopper", "--state", "xdot"], "NAME=VALUE"),
    (["limit-cycle", "hopper", "--state", "xdot=5"], "--state"),
    (["reproduce", "nothing-like-this"], "unknown reproduce target"),
])
def test_bad_usage_exits_2_naming_the_argument(capsys, argv, needle):
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert needle in err


def test_argparse_usage_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as e:
        main(["step"])
    assert e.value.code == 2


def test_step_csv_batch(tmp_path, capsys):
    src, dst = tmp_path / "in.csv", tmp_path / "out.csv"
    with src.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["xdot", "y", "theta", "Pb", "Pt", "g"])
        w.writerow([5, 1.3, 0.3465, 0, 0, 10])
        w.writerow([5, 0.8, 0.3, 0, 0, 10])
        w.writerow([5, 1.3, 0.3465, 0, 0, 9.81])
    code, _, _ = run(capsys, "step", "hopper", "--input", str(src), "--output", str(dst))
    assert code == 0
    rows = list(csv.DictReader(dst.open()))
    assert [r["failure"] for r in rows] == ["", "NO_TOUCHDOWN", ""]
    assert abs(float(rows[0]["next_y"]) - 1.3) < 1e-3
    assert float(rows[0]["next_y"]) != float(rows[2]["next_y"])        # per-row parameter g used
    assert {"next_xdot", "next_y", "step_length", "mcot", "E_k", "E_b", "E_t", "t_fall"} <= set(rows[0])


def test_step_csv_missing_column(tmp_path, capsys):
    src = tmp_path / "in.csv"
    src.write_text("xdot,theta,Pb,Pt\n5,0.3,0,0\n")
    code, _, err = run(capsys, "step", "hopper", "--input", str(src), "--output", str(tmp_path / "o.csv"))
    assert code == 2 and "missing columns ['y']" in err


def test_oclf_json(capsys):
    """`stepmap oclf --json` keys: controls, next_state, V, V_next, the declared cost and its name, status."""
    code, out, _ = run(capsys, "oclf", "hopper", "--fixed", "xdot=5", "y=1.3", "--state", "xdot=4.2", "y=1.48",
                       "--alpha", "0.9", "--S", "1,11.1", "--path-max", "F_max=9000", "--json")
    data = json.loads(out)
    assert code == 0 and data["status"] == "solved"
    assert {"controls", "next_state", "V", "V_next", "cost", "cost_name", "status", "seconds"} <= set(data)
    assert data["cost_name"] == "mcot" and data["cost"] == data["outputs"]["mcot"] and data["failure"] is None
    assert set(data["controls"]) == {"theta", "Pb", "Pt"} and set(data["next_state"]) == {"xdot", "y"}
    assert data["V_next"] <= 0.1 * data["V"] + 1e-9


def test_oclf_control_switch(capsys):
    """--control-switch: the hopper's declared switch; a start state below the cycle's energy (thesis Fig. 19) is pushed, never braked."""
    code, out, _ = run(capsys, "oclf", "hopper", "--fixed", "xdot=5", "y=1.3", "--state", "xdot=4.2", "y=1.48",
                       "--S", "1,11.1", "--control-switch", "--json")
    data = json.loads(out)
    assert code == 0 and data["status"] == "solved"
    assert data["controls"]["Pb"] == 0.0 and data["controls"]["Pt"] > 0.0


def test_oclf_ipopt_options(capsys, monkeypatch):
    """--ipopt: IPOPT's own options on top of the OCLF's reach the solver: one iteration per
    attempt does not solve what test_oclf_json solves, and the result says so (exit 1)."""
    monkeypatch.setenv("STEPMAP_JIT", "0")          # interpreted: no C compiled for this option set
    code, out, _ = run(capsys, "oclf", "hopper", "--fixed", "xdot=5", "y=1.3", "--state", "xdot=4.2", "y=1.48",
                       "--S", "1,11.1", "--ipopt", "max_iter=1", "mu_strategy=adaptive", "--json")
    data = json.loads(out)
    assert code == 1 and data["status"] == "failed" and data["solver_status"] == "Maximum_Iterations_Exceeded"
    assert "Maximum_Iterations_Exceeded" in data["message"] and 1 <= data["iterations"] <= data["attempts"]


@pytest.mark.parametrize("argv, match", [
    (["--alpha", "1.2"], "alpha"), (["--S", "1,-2"], "S"), (["--S", "1,x"], "--S"),
    (["--range", "theta=0.1"], "--range"), (["--range", "phi=0,1"], "phi"),
    (["--ipopt", "max_itr=5"], "--ipopt max_itr: IPOPT has no such option"),
    (["--ipopt", "max_iter=-1"], "--ipopt max_iter=-1: not a valid setting for IPOPT; allowed: 0 <="),
    (["--ipopt", "mu_strategy=fast"], "allowed: monotone, adaptive"), (["--ipopt", "max_iter"], "NAME=VALUE")])
def test_oclf_bad_usage_exits_2(capsys, argv, match):
    code, _, err = run(capsys, "oclf", "hopper", "--fixed", "xdot=5", "y=1.3", "--state", "xdot=4.2", "y=1.48", *argv)
    assert code == 2 and match in err


def test_oclf_state_outside_the_domain_exits_2(capsys):
    code, _, err = run(capsys, "oclf", "hopper", "--fixed", "xdot=5", "y=1.3", "--state", "xdot=-1", "y=1.48")
    assert code == 2 and "state: xdot" in err


def test_json_stdout_carries_only_the_document(capsys, monkeypatch):
    """Solver banners (qpOASES prints its licence through CasADi's stdout on first use) must not
    break ``--json``: everything else printed during the command goes to stderr."""
    from stepmap.optim.core import limit_cycle

    real = limit_cycle.fixed_point

    def chatty(*args, **kwargs):
        print("qpOASES -- a banner printed by a solver")
        return real(*args, **kwargs)

    monkeypatch.setattr(limit_cycle, "fixed_point", chatty)
    code, out, err = run(capsys, "limit-cycle", "hopper", "--state", "xdot=5", "y=1.3", "--json")
    assert code == 0 and "banner" in err and "banner" not in out
    assert json.loads(out)["controls"]["theta"] == pytest.approx(0.3465, abs=1e-4)   # thesis 5.5.1
