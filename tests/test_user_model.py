"""A model the package has never seen, declared here, through every capability (no package edit).

The toy is the ball on a kicking floor of toy_models: thrown up at speed v from the floor, it flies
ballistically, lands at speed v and leaves again at e v + P.  Closed forms: the flight time 2 v / g,
the step map v' = e v + P, the fixed point v* = P / (1 - e) with multiplier e, and the smallest kick
that meets the OCLF condition.
"""

import numpy as np
import pytest
import sympy as sp

import stepmap
import stepmap.optim as so
from stepmap.optim.agility.roa import ROAProblem, ROASettings, certify_by_sampling, estimate_roa
from stepmap.optim.control.policy import fit_policy, verify
from stepmap.optim.control.oclf import OCLFProblem
from stepmap.optim.control.tabulation import level_set_samples, tabulate
from stepmap.symbolic import ModelBuilder
from toy_models import E, G, kicked_ball_declaration


def bouncing_ball(e: float = E):
    return kicked_ball_declaration("bouncing_ball", e=e, kick=1.0).builder.freeze()


@pytest.fixture(scope="module")
def model():
    return stepmap.load_model(bouncing_ball())


@pytest.fixture(scope="module")
def F(model):
    return so.step_map(model)


def test_step_matches_the_closed_form(F):
    r = F({"v": 2.0}, {"P": 0.5})
    assert r.ok
    np.testing.assert_allclose(r.next_state["v"], E * 2.0 + 0.5, rtol=1e-12)
    np.testing.assert_allclose(r.outputs["flight_time"], 2 * 2.0 / G, rtol=1e-12)


def test_model_declared_failure_code_and_section_bounds(F):
    low = F({"v": 0.05}, {"P": 0.5})
    assert not low.ok and low.failure.name == "NO_LIFT" and int(low.failure) >= 100
    assert F.batch([[0.05], [2.0]], [[0.5], [0.5]]).failure_counts() == {"NO_LIFT": 1, "NONE": 1}
    outside = F({"v": 11.0}, {"P": 0.5})
    assert outside.failure.name == "OUTSIDE_SECTION"


def test_fixed_point_and_multiplier(F):
    lc = so.fixed_point(F, [2.0], {"P": 0.8})
    assert lc.ok
    np.testing.assert_allclose(lc.state["v"], 0.8 / (1 - E), rtol=1e-12)
    np.testing.assert_allclose(lc.max_multiplier, E, rtol=1e-9)
    held = so.fixed_point(F, [2.0], {"P": 0.3}, free=("P",))
    np.testing.assert_allclose(held.controls["P"], 2.0 * (1 - E), rtol=1e-10)


def test_oclf_takes_the_smallest_kick_that_meets_the_condition(F):
    """From below the cycle, V' = (1 - alpha) V at the optimum: v' = v* - sqrt(1 - alpha)(v* - v)."""
    v_star, v, alpha = 2.0, 1.0, 0.9
    oc = so.OCLF([v_star], model=F, alpha=alpha)            # S and cost: the model's declared defaults
    sol = oc.solve([v])
    assert sol.ok, sol.message
    target = v_star - np.sqrt(1 - alpha) * (v_star - v)
    np.testing.assert_allclose(sol.controls["P"], target - E * v, rtol=1e-6)
    assert sol.V_next <= (1 - alpha) * sol.V + 1e-9


def test_oclf_nlp_cache_follows_the_formulation(F):
    """A model rebuilt with another restitution in the same process gets its own NLP."""
    other = so.step_map(stepmap.load_model(bouncing_ball(e=0.3)))
    assert other is not F
    sol = so.OCLF([2.0], model=other, alpha=0.9).solve([1.0])
    target = 2.0 - np.sqrt(0.1) * 1.0
    np.testing.assert_allclose(sol.controls["P"], target - 0.3 * 1.0, rtol=1e-6)


def test_roa_tabulation_and_a_fitted_policy(model, F, tmp_path):
    spec = OCLFProblem(model=model, S=(1.0,), alpha=0.5, control_switch=False)
    assert spec.cost == "kick_energy"
    samples = level_set_samples([(2.0,)], spec.S, levels=3, points=3, c_max=0.5)
    assert len(samples) == 9
    np.testing.assert_allclose(np.abs(samples.state[samples.c > 0, 0] - 2.0) ** 2, samples.c[samples.c > 0])
    table = tabulate(spec, samples, directory=tmp_path / "tab", workers=1)
    assert table.ok.all()
    policy = fit_policy(table, "linear")
    ver = verify(policy, np.array([[1.6], [2.4]]))
    assert ver.summary()
    # the tabulated kicks are the closed-form minimum: v' on the level (1 - alpha) V below v*, or no
    # kick where the bounce alone meets the condition (IPOPT stops within ~1e-5 of that bound, where
    # the cost P^2 / 2 is flat)
    v = table.states[:, 0]
    s = np.sqrt(1 - 0.5)
    np.testing.assert_allclose(table.controls[:, 0], np.maximum(2.0 - s * np.abs(v - 2.0) - E * v, 0), atol=5e-5)
    # the linear policy is the least-squares line through them (no energy switch for this model)
    slope, intercept = np.polyfit(v - 2.0, table.controls[:, 0], 1)
    np.testing.assert_allclose(policy.coef[0], [intercept, slope], rtol=1e-9)
    np.testing.assert_allclose(policy.batch([[2.0]])[0, 0], np.clip(intercept, 0, 3), rtol=1e-9)

    problem = ROAProblem((2.0,), spec)
    est = estimate_roa(problem, settings=ROASettings(levels=2, points=2, tol=0.2, c_max=1.0))
    assert est.c > 0
    cert = certify_by_sampling(problem, est.c, 4, np.random.default_rng(0))
    assert cert.certified


def test_wrong_objects_say_what_to_pass():
    with pytest.raises(ValueError, match="stepmap.load_model"):
        so.step_map(bouncing_ball())
    with pytest.raises(ValueError, match="expected a built-in model name"):
        so.step_map(3.0)
    with pytest.raises(ValueError, match="FILE.py"):
        stepmap.load_model("no_such_model_anywhere")


# -- regressions -------------------------------------------------------------------------------
def test_oclf_nlp_cache_keys_on_the_formulation_hash(model):
    """Two formulations under one module name (a model edited and rebuilt in one process) must not
    share an NLP: before, the cache key was (formulation, module, cost)."""
    import dataclasses

    a = dataclasses.replace(model, module="bouncing_ball_edited")
    b = dataclasses.replace(stepmap.load_model(bouncing_ball(e=0.3)), module="bouncing_ball_edited")
    for m, e in ((a, E), (b, 0.3)):
        sol = so.OCLF([2.0], model=m, alpha=0.9).solve([1.0])
        np.testing.assert_allclose(sol.controls["P"], 2.0 - np.sqrt(0.1) - e, rtol=1e-6)


def test_fixed_point_from_outside_the_section_reports_it(F):
    lc = so.fixed_point(F, [11.0], {"P": 0.8}, settle=0)
    assert not lc.ok and lc.failure.name == "OUTSIDE_SECTION"


def test_a_guard_that_starts_on_the_wrong_side_says_so():
    """A ball that starts below the floor, falling: its impact guard z never goes from positive to
    zero, so the phase times out; the step says why (before: EVENT_NOT_FOUND)."""
    b = ModelBuilder("sunk_ball", doc="starts below the floor", thesis="test model")
    g = b.parameter("g", G, "m/s^2", (0, None))
    v_k = b.section_state("v", "m/s", (0, None), guess=2.0)
    z, zdot = sp.symbols("z zdot", real=True)
    b.enter({z: -0.1, zdot: -v_k})
    fly = b.numeric_phase("flight", (z, zdot))
    fly.set_flow({z: zdot, zdot: -g})
    fly.event("impact", z, terminal=True)
    fly.grid(1 / g, max_duration=10.0, steps_per_scale=4)
    fly.then({v_k: -zdot})
    b.output("flight_time", sp.Symbol("T_flight", real=True))
    r = so.step_map(stepmap.load_model(b.freeze()))([2.0])
    assert r.failure.name == "GUARD_STARTS_NEGATIVE"


def test_declarations_are_checked():
    from stepmap.symbolic import ModelError

    def toy(**change):
        b = ModelBuilder("toy", doc="", thesis="")
        v_k = b.section_state("v", bounds=(0, None))
        P = b.control("P", 0.0)
        z, zdot = sp.symbols("z zdot", real=True)
        b.enter({z: 0, zdot: v_k})
        fly = b.numeric_phase("flight", (z, zdot))
        fly.set_flow({z: zdot, zdot: -1})
        fly.event("impact", z, terminal=True, enabled=-zdot)
        fly.fails_if_negative(change.get("code", "FELL_BACKWARDS"), zdot + 100, at="path")
        if change.get("integration", True):
            fly.grid(1, max_duration=10.0, steps_per_scale=4)
        fly.then({v_k: -zdot + P})
        b.output("kick", P)
        b.defaults(**change.get("defaults", {}))
        return b.freeze()

    toy()
    with pytest.raises(ModelError, match="needs .grid"):
        toy(integration=False)           # never a silent default step count
    with pytest.raises(ModelError, match="ModelBuilder.failure_code"):
        toy(code="ROLLED_BACK")          # undeclared code
    with pytest.raises(ModelError, match="S needs one positive entry per section state"):
        toy(defaults={"S": {"w": 1.0}})
    with pytest.raises(ModelError, match="cost"):
        toy(defaults={"cost": "nope"})
    with pytest.raises(ModelError, match="free_controls"):
        toy(defaults={"free_controls": ("Q",)})
    with pytest.raises(ModelError, match=r"state_ranges names \['w'\]"):
        toy(defaults={"state_ranges": {"w": (0.0, 1.0)}})
    with pytest.raises(ModelError, match=r"state_ranges v = \(2.0, 1.0\) is empty"):
        toy(defaults={"state_ranges": {"v": (2.0, 1.0)}})


def test_a_declaration_with_three_mistakes_gets_one_error_naming_all_three():
    """freeze() runs every check and raises once (as sympy's validate_system collects its messages)."""
    from stepmap.symbolic import ModelError

    b = ModelBuilder("toy", doc="", thesis="")
    v_k = b.section_state("v", bounds=(0, None))
    z, zdot, stray = sp.symbols("z zdot stray", real=True)
    b.enter({z: 0, zdot: v_k})
    fly = b.numeric_phase("flight", (z, zdot))
    fly.set_flow({z: zdot, zdot: -1 + stray})                       # 1: a symbol out of scope
    fly.event("impact", z, terminal=True, enabled=-zdot)
    fly.fails_if_negative("ROLLED_BACK", zdot + 100, at="path")     # 2: an undeclared failure code
    fly.fails_if_negative("FELL_BACKWARDS", zdot + 100, at="exit")  # 3: a place a phase cannot check
    fly.grid(1, max_duration=10.0, steps_per_scale=4)
    fly.then({v_k: -zdot})
    with pytest.raises(ModelError) as err:
        b.freeze()
    text = str(err.value)
    assert "3 problems" in text, text
    assert "flow of flight uses ['stray']" in text and "ROLLED_BACK" in text and "at='exit'" in text, text
    assert len([line for line in text.splitlines() if line.startswith("  - ")]) == 3, text


def test_failures_are_declared_with_one_verb_at_four_places():
    """entry, path, end and exit failures land where the frozen model checks them."""
    b = ModelBuilder("toy", doc="", thesis="")
    v_k = b.section_state("v", bounds=(0, None))
    z, zdot = sp.symbols("z zdot", real=True)
    b.enter({z: 0, zdot: v_k})
    b.fails_if_negative("NO_TOUCHDOWN", v_k, "entry", at="entry")
    fly = b.numeric_phase("flight", (z, zdot))
    fly.set_flow({z: zdot, zdot: -1})
    fly.event("impact", z, terminal=True, enabled=-zdot)
    fly.fails_if_negative("BELOW_GROUND", z + 1, "path", at="path")
    fly.fails_if_negative("FELL_BACKWARDS", -zdot, "end", at="end")
    fly.grid(1, max_duration=10.0, steps_per_scale=4)
    fly.then({v_k: -zdot})
    b.fails_if_negative("APEX_BELOW_LEG_LENGTH", v_k - 0.1, "exit", at="exit")
    m = b.freeze()
    assert [f.doc for f in m.entry_failures] == ["entry"] and [f.doc for f in m.exit_failures] == ["exit"]
    assert [f.doc for f in m.phases[0].path_failures] == ["path"]
    assert [f.doc for f in m.phases[0].transition_failures] == ["end"]


# -- the command line on a model in a file -----------------------------------------------------
SOURCE = f"{__file__}:bouncing_ball"


def not_a_model():
    """A function that returns something other than a frozen model (for the CLI's message)."""
    return {"name": "bouncing_ball"}


def run(capsys, *argv):
    from stepmap.tools.cli import main

    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_codegen_out_and_check(capsys, tmp_path):
    out = tmp_path / "gen"
    assert run(capsys, "codegen", SOURCE, "--out", str(out))[0] == 0
    assert (out / "bouncing_ball.py").exists() and (out / "MANIFEST.json").exists()
    assert run(capsys, "codegen", SOURCE, "--out", str(out), "--check")[0] == 0
    (out / "bouncing_ball.py").write_text((out / "bouncing_ball.py").read_text() + "# edited\n")
    code, _, err = run(capsys, "codegen", SOURCE, "--out", str(out), "--check")
    assert code == 1 and "stale" in err
    # the committed generated module is a model source too
    code, text, _ = run(capsys, "step", str(out / "bouncing_ball.py"), "--state", "v=2", "--control", "P=0.5",
                        "--json")
    assert code == 0 and abs(__import__("json").loads(text)["next_state"]["v"] - (E * 2 + 0.5)) < 1e-12


def test_cli_step_limit_cycle_oclf(capsys):
    import json

    code, out, _ = run(capsys, "step", SOURCE, "--state", "v=2", "--control", "P=0.5", "--json")
    assert code == 0 and abs(json.loads(out)["next_state"]["v"] - (E * 2 + 0.5)) < 1e-12
    code, out, _ = run(capsys, "limit-cycle", SOURCE, "--control", "P=0.8", "--json")
    data = json.loads(out)
    assert code == 0 and abs(data["state"]["v"] - 2.0) < 1e-12 and abs(data["multipliers"][0] - E) < 1e-9
    code, out, _ = run(capsys, "oclf", SOURCE, "--fixed", "v=2", "--state", "v=1", "--S", "1", "--cost",
                       "kick_energy", "--json")
    data = json.loads(out)
    assert code == 0 and abs(data["controls"]["P"] - (2 - np.sqrt(0.1) - E)) < 1e-6


@pytest.mark.parametrize("argv, says", [
    (("step", f"{__file__}:no_such_function", "--state", "v=1"), "defines no function 'no_such_function'"),
    (("step", f"{__file__}:not_a_model", "--state", "v=1"), "expected a frozen stepmap.symbolic.Model"),
    (("step", "no_such_pkg.walker", "--state", "v=1"), "neither a built-in model"),
    (("step", "/no/such/file.py", "--state", "v=1"), "nor an existing file"),
    (("oclf", SOURCE, "--fixed", "v=2", "--state", "v=1", "--S", "1,2"), "--S: give 1"),
    (("step", SOURCE, "--state", "v=-1"), "outside the model's domain"),
])
def test_cli_bad_model_sources_exit_2_with_one_line(capsys, tmp_path, argv, says):
    code, out, err = run(capsys, *argv)
    assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err


def test_cli_failed_codegen_creates_no_folder(capsys, tmp_path):
    out = tmp_path / "never"
    code, _, err = run(capsys, "codegen", f"{__file__}:no_such_function", "--out", str(out))
    assert code == 2 and not out.exists()
