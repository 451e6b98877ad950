"""Walker robustness on random step terrain and basins of attraction (thesis 2.5.1-2.5.2, 3.5.3)."""

import numpy as np
import pytest

from stepmap.optim.control import walker_control as wc
from stepmap.optim.studies import basin
from stepmap.optim.studies.walker_robustness import ControllerSettings, RandomStepTerrain, robustness_study

SPECS = [ControllerSettings("passive"), ControllerSettings("oclf", 0.5), ControllerSettings("oclf", 1.0)]


@pytest.fixture(scope="module")
def cycle():
    return wc.passive_cycle()


@pytest.fixture(scope="module")
def study(cycle):
    return robustness_study(cycle, SPECS, [0.0, 0.01, 0.03], n_terrains=3, n_steps=30, seed=5,
                            controllers_per_task=3)


def test_counts_reproducible_from_seed(cycle, study):
    again = robustness_study(cycle, SPECS, [0.0, 0.01, 0.03], n_terrains=3, n_steps=30, seed=5)
    for k in ("steps", "failure", "hip_work", "distance", "tau_max"):
        np.testing.assert_array_equal(study.episodes[k], again.episodes[k])
    other = robustness_study(cycle, SPECS[:1], [0.01], n_terrains=3, n_steps=30, seed=6)
    assert not np.array_equal(RandomStepTerrain.random(3, 30, 5).unit, RandomStepTerrain.random(3, 30, 6).unit)
    assert other.rows[0].steps_to_failure >= 0


def test_rows_follow_the_thesis_definitions(study):
    """Flat ground: nobody falls and the passive walker does no hip work; step-downs: the passive
    walker falls within a few steps (thesis: 4 at sigma = 0.005) while the OCLF keeps walking."""
    flat = [study.row(s.label, 0.0) for s in SPECS]
    assert all(r.steps_to_failure == 30 for r in flat)
    assert study.row("passive", 0.0).energy_per_step == 0
    assert study.row("passive", 0.03).steps_to_failure < 5
    assert study.row("oclf-1", 0.03).steps_to_failure == 30
    # c = 1 uses less hip work per step than c = 0.5 on rough ground (Fig. 5b)
    assert study.row("oclf-1", 0.03).energy_per_step < study.row("oclf-0.5", 0.03).energy_per_step
    ep = study.episodes
    sel = (ep["spec"] == 1) & np.isclose(ep["sigma"], 0.03)
    r = study.row("oclf-0.5", 0.03)
    assert r.energy_per_step == pytest.approx(ep["hip_work"][sel].sum() / ep["steps"][sel].sum())
    assert r.step_length == pytest.approx(ep["distance"][sel].sum() / ep["steps"][sel].sum())


def test_terrain_is_common_to_controllers(cycle):
    """Every controller and every sigma walks the same unit draws (common random numbers)."""
    t = RandomStepTerrain.random(2, 5, 1)
    np.testing.assert_allclose(t.heights(0.02), 2 * t.heights(0.01))
    assert (t.unit >= 0).all() and (t.unit < 1).all()


def test_bad_input(cycle):
    with pytest.raises(ValueError, match="only step-downs"):
        robustness_study(cycle, SPECS, [-0.01, 0.01], n_terrains=1, n_steps=2)
    with pytest.raises(ValueError, match="kind"):
        ControllerSettings("lqr")
    with pytest.raises(ValueError, match="belief"):
        ControllerSettings("eigen", 0.9, belief=(("gamma", 0.01),))
    with pytest.raises(ValueError, match="c must be"):
        robustness_study(cycle, [ControllerSettings("oclf", 2.0)], [0.01], n_terrains=1, n_steps=2)
    with pytest.raises(ValueError, match="unique"):
        robustness_study(cycle, [SPECS[1], SPECS[1]], [0.01], n_terrains=1, n_steps=2)
    with pytest.raises(ValueError, match="n_terrains"):
        RandomStepTerrain.random(0, 5, 1)


def test_basin_oclf_contains_passive(cycle):
    """Fig. 3 at one slope: the passive basin lies around theta_dot_0, the OCLF's is wider."""
    passive, oclf = basin.basins([cycle], [ControllerSettings("passive"), ControllerSettings("oclf", 0.5)],
                                 n_steps=20, points=6, tol=2e-3)
    p, o = passive.slices[0], oclf.slices[0]
    assert p.lower < cycle.state["theta_dot"] < p.upper
    assert o.lower <= p.lower and o.upper >= p.upper and o.width > 5 * p.width


def test_terrain_readings():
    """The readings of 'random step heights of maximum height sigma' (walker_robustness)."""
    uniform = RandomStepTerrain.random(4, 50, 2)
    assert uniform.reading == "uniform" and (uniform.unit >= 0).all() and (uniform.unit < 1).all()
    diff = RandomStepTerrain.random(4, 50, 2, "difference")
    heights = np.random.default_rng(2).random((4, 51))             # the ground under each foot
    np.testing.assert_allclose(diff.unit, heights[:, :-1] - heights[:, 1:])
    assert (diff.unit < 0).any() and (diff.unit > 0).any()         # step-ups and step-downs
    half = RandomStepTerrain.random(4, 50, 2, "half_normal")
    assert (half.unit >= 0).all() and half.unit.max() > 1          # unbounded, unlike uniform
    with pytest.raises(ValueError, match="reading"):
        RandomStepTerrain.random(4, 50, 2, "gaussian")


def test_finding4_reason_reads_the_hip_cot_above_the_nominal():
    """3.6 finding 4's "half": the reason gives the ratio of the hip COT above the nominal cycle's
    (the thesis's nominal swing is passive); where that reading is half, it says so, else that no
    reading gives half (a study of two controllers, two sigmas, made up)."""
    from stepmap.tools.experiments.walkers import SavedStudy, _half_why

    def study(push, foot):
        rows = [{"controller": lab, "sigma": s, "hip_cot": v} for lab, vals in (("push-oclf-0.25", push),
                                                                             ("oclf-0.25", foot))
                for s, v in zip((0.0, 0.02), vals)]
        return SavedStudy({"labels": ["oclf-0.25", "push-oclf-0.25"], "sigmas": [0.0, 0.02], "n_terrains": 1,
                           "n_steps": 10, "seed": 0, "rows": rows})
    half = _half_why(study((0.2, 0.3), (0.2, 0.4)), [0.02])        # (0.3 - 0.2) / (0.4 - 0.2) = 0.5
    assert "0.50" in half and "gives half within the row's tolerance" in half
    other = _half_why(study((0.2, 0.38), (0.2, 0.4)), [0.02])       # 0.9: no reading gives half
    assert "0.90" in other and "no reading gives half" in other
