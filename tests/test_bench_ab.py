"""`stepmap bench --ab` (tools/ab.py): this checkout's step map against a git revision's in one run.

The comparison is itself a check of "numbers unchanged": the revision's step map is the previous
formulation, run from its own files, and both sides step the same 20,000-row inputs."""

import json
import shutil

import numpy as np
import pytest

from stepmap.errors import InputError
from stepmap.tools import ab
from stepmap.tools.cli import main

needs_git = pytest.mark.skipif(not ab.is_checkout(), reason="the package is not a git checkout")


@needs_git
def test_an_unknown_revision_is_a_user_error(capsys):
    assert main(["bench", "--only", "ab", "--ab", "no-such-revision-here"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no-such-revision-here" in err[0] and "not a commit" in err[0]


def test_an_unknown_benchmark_is_a_user_error(capsys):
    assert main(["bench", "--only", "hopper,nonsense"]) == 2
    err = capsys.readouterr().err.strip()
    assert "nonsense" in err and "hopper" in err


def test_a_saved_baseline_gives_ratios_of_the_same_figures(tmp_path):
    saved = tmp_path / "before.json"
    saved.write_text(json.dumps({"hopper_steps_per_s_batched": 50_000.0, "hopper_steps_per_s_single": 10_000.0}))
    out = ab.compare_baseline({"hopper_steps_per_s_batched": 60_000.0, "walker_steps_per_s_single": 5.0}, saved)
    assert out["hopper_steps_per_s_batched_over_baseline"] == pytest.approx(1.2)
    assert "hopper_steps_per_s_single_over_baseline" not in out          # not measured in this run
    (tmp_path / "bad.json").write_text("[1, 2]")
    with pytest.raises(InputError, match="bench figures"):
        ab.compare_baseline({}, tmp_path / "bad.json")
    with pytest.raises(InputError, match="step rates"):
        ab.compare_baseline({"other": 1.0}, saved)


@needs_git
def test_a_revision_tree_holds_that_revisions_package(tmp_path):
    folder = ab.revision_tree("HEAD", tmp_path / "rev")
    assert (folder / "stepmap" / "optim" / "core" / "step_map.py").is_file()
    assert (folder / "stepmap" / "generated" / "hopper.py").is_file()


@pytest.mark.slow
@needs_git
def test_the_step_map_agrees_with_46ce775_on_the_bench_inputs():
    """The regression's baseline revision, imported from its own files, steps the same perturbed
    hopper inputs: every failure code agrees and every next state to 1e-12 (both sides compile
    their own step, ~30 s each into an empty cache).  With valgrind the instruction counts are
    measured too."""
    c = ab.compare_revision(ab.AB_BASELINE, steps=2_000, single=100, rounds=1,
                            callgrind=shutil.which("valgrind") is not None)
    assert c.failure_disagreements == 0
    assert c.max_next_state_difference <= 1e-12
    figures = c.figures()
    assert figures["ab_hopper_batched_ratio"] > 0 and np.isfinite(figures["ab_hopper_single_ratio"])
    if c.instructions is not None:
        assert min(c.instructions) > 1000             # a step is thousands of instructions, not none


#: the control ranges the nondimensional hoppers are also compared in (the ch. 7 grid's, where
#: most steps succeed; their declared theta range (-1.5, 1.5) mostly fails)
CH7_RANGES = {"theta": (0.0, 0.5), "Pb": (0.0, 10.0), "Pt": (0.0, 10.0)}


#: variants whose rule changed on purpose after ab.ENGINE_BASELINE (issue 25 item 6: the compass
#: gait's swing foot under the slope now fails by default, or strikes in Drake's variant; both are
#: checked against the reference simulation in tests/test_check.py): compared as the rule they had
#: there, the old rule is the "ignore" variant's
CHANGED_ON_PURPOSE = {"compass_gait", "compass_gait_under_slope_strike"}
BASELINE_OPTIONS = {"compass_gait_under_slope_ignore": {}}


@pytest.mark.slow
@needs_git
@pytest.mark.parametrize("name,ranges", [(n, None) for n in ab.built_in_models() if n not in CHANGED_ON_PURPOSE]
                         + [("hopper_nondim", CH7_RANGES), ("hopper_nondim_switch_ldot", CH7_RANGES)])
def test_every_built_in_model_steps_as_before_armed_guards(name, ranges):
    """The step map with armed guards, zero-duration phases and rises from zero located inside a
    step (integrate/7) against the one before it (ab.ENGINE_BASELINE), both from their own files
    in CasADi's virtual machine, on the same 150 steps around each built-in model's declared guess
    with controls in its declared ranges: every failure code the same, and every next state,
    output and duration to 1e-12 (relative to max(1, |value|); 2.3e-14 measured, from the
    Hermite root's quadratic start)."""
    a = ab.compare_results(ab.ENGINE_BASELINE, name, steps=150, ranges=ranges, baseline_options=BASELINE_OPTIONS.get(name))
    assert a.failure_disagreements == 0
    assert a.successes > 0
    assert a.max_difference <= 1e-12
