"""ROA estimation (optim/agility/roa.py; thesis 5.4.3) and the Table II library (optim/agility/library.py).

The estimate is certified by sampling: every random state inside V_i <= c_i gets a feasible OCLF
control whose one-step decrease V(F(x, u)) <= (1 - alpha) V(x) holds when re-simulated, on the
exact step map and on the independent scipy DOP853 reference."""

import numpy as np
import pytest

from stepmap.optim.core import reference
from stepmap.optim.agility.library import CycleLibrary
from stepmap.optim.agility.roa import ROAProblem, ROASettings, certify_by_sampling, estimate_roa
from stepmap.optim.control.oclf import OCLFProblem
from stepmap.tools.experiments.funnels import TABLE_II, ground_touching_axes, hopper_library

#: Table II's printed S_i = {s_i1, s_i2} (thesis 5.5.3), 4-5 significant figures
TABLE_II_S = ((1, 25), (1, 6.25), (1, 2.7778), (1, 1.5625), (1, 1))


def test_ground_touching_ellipse_gives_table_ii_S():
    """5.4.3: S_i such that the level-1 ellipse touches y = l0 = 1; Table II prints them."""
    for x, S in zip(TABLE_II, TABLE_II_S):
        axes = ground_touching_axes(x, l0=1.0)
        np.testing.assert_allclose(1 / np.square(axes), S, rtol=5e-5)
    lib = hopper_library()
    np.testing.assert_allclose(lib.problem((5.0, 1.3)).spec.S, (1, 1 / 0.09))     # 5.5.1: S* = diag(1, 11.1)


def test_bad_inputs_name_the_argument():
    with pytest.raises(ValueError, match="fixed_point"):
        ground_touching_axes((2.0, 0.9))
    with pytest.raises(ValueError, match="tol"):
        ROASettings(tol=2.0)
    with pytest.raises(ValueError, match="c_max"):
        ROASettings(c_max=1.5)
    with pytest.raises(ValueError, match="S"):
        CycleLibrary("hopper", S=(1.0, -1.0)).add((2.0, 1.3))
    with pytest.raises(ValueError, match="fixed_point"):
        CycleLibrary("hopper").add((2.0, 0.5))


def test_table_ii_cycles(table_ii_library):
    """5.4.1: one multiplier of the passive hopper is 1, the other is the cycle's stability;
    E_i^k and MCOT are those of one step of the cycle (eq 5.4)."""
    rows = table_ii_library.table()
    assert [r.fixed_point for r in rows] == list(TABLE_II)
    for cyc, r in zip(table_ii_library.cycles, rows):
        lc = cyc.limit_cycle
        assert lc.ok and lc.controls["Pb"] == 0 and lc.controls["Pt"] == 0 and r.controls == lc.controls
        assert np.min(np.abs(np.abs(lc.multipliers) - 1)) < 1e-6
        assert r.max_eigenvalue == pytest.approx(np.abs(lc.nontrivial_multipliers()).max())
        assert r.outputs["E_k"] > 0
        assert r.cost == pytest.approx(lc.outputs["energy"] / (80 * 10 * lc.outputs["step_length"]), rel=1e-9)
        assert 0 < r.c <= 1


def test_bisection_bracket(table_ii_library):
    """Every level checked up to c is feasible; the level bracketing c from above is not."""
    for cyc in table_ii_library.cycles:
        est = cyc.roa
        lo, hi = est.bracket
        assert lo == est.c
        for lv in est.levels:
            if lv.c <= est.c:
                assert lv.feasible and len(lv.solves.status) == est.settings.points
        if hi is not None:
            assert hi - lo <= est.settings.tol and not [lv for lv in est.levels if lv.c == hi][0].feasible
            assert len(est.infeasible_states) > 0
        else:
            assert est.c == est.settings.c_max


@pytest.mark.parametrize("which", [0, 4])
def test_roa_estimate_certified_by_sampling(table_ii_library, which):
    cyc = table_ii_library.cycles[which]
    cert = certify_by_sampling(cyc.problem, cyc.c, 12, np.random.default_rng(which))
    assert cert.certified, cert.solves.states[~cert.holds]
    lyap = cyc.lyapunov
    assert np.all(lyap(cert.solves.states) <= cyc.c + 1e-12)
    for x, u in zip(cert.solves.states[::4], cert.solves.controls[::4]):
        ref = reference.hopper_step(*x, *u)
        assert lyap(ref.next_state) <= 0.1 * lyap(x) + 1e-7


def test_estimate_is_reproducible_and_uses_the_grid_then_bisection():
    """Small settings: same inputs, same estimate (no randomness)."""
    prob = ROAProblem((5.0, 1.3), OCLFProblem(model="hopper", S=(1.0, 1 / 0.09), control_switch=True))
    st = ROASettings(levels=2, points=6, tol=0.2)
    a, b = estimate_roa(prob, settings=st), estimate_roa(prob, settings=st)
    assert a.c == b.c and a.bracket == b.bracket
    assert {0.5, 1.0} <= {lv.c for lv in a.levels}


def test_library_caches_cycles_and_roa_on_disk(tmp_path):
    st = ROASettings(levels=1, points=4, tol=0.5)
    lib = CycleLibrary("hopper", roa=st, cache=tmp_path)
    c1 = lib.add((5.0, 1.3))
    assert lib.add((5.0, 1.3)) is c1 and lib.add(c1.limit_cycle) is c1 and len(lib) == 1
    lib.estimate_roas()
    again = CycleLibrary("hopper", roa=st, cache=tmp_path).add((5.0, 1.3))
    assert again.roa is not None and again.c == c1.c and again.roa.n_solves == c1.roa.n_solves
